"""The robot YAML's safety layer, checked on the robot's side: the example pendulum robot
(its own process, MuJoCo for real, mode:=realtime at 25 Hz) logs every command it receives
(``command_log``), and these tests read that log. The env runs in period mode with the
robot's control period (0.04 s)."""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

pytestmark = [pytest.mark.graph]

REPO = Path(__file__).resolve().parents[2]
ROBOT_DIR = REPO / 'examples' / 'pendulum_robot'
PERIOD = 0.04
SAFE, DELTA, SCALE = 0.5, 0.3, 0.2        # band: 0.5 +- 0.2 * 6 / 2 = [-0.1, 1.1]
BAND = (SAFE - SCALE * 3.0, SAFE + SCALE * 3.0)
EPS = 1e-9


def robot_yaml(tmp_path: Path, mode: str = 'period', **safety) -> Path:
    d = yaml.safe_load((ROBOT_DIR / 'robot.yaml').read_text())
    d.update(mode=mode, control_period=PERIOD, max_age=0.5, max_episode_steps=40,
             connect_timeout=60.0)
    d['safety'] = {'safe_action': [SAFE], 'max_action_delta': [DELTA],
                   'warmup_action_scale': SCALE, **safety}
    path = tmp_path / 'robot.yaml'
    path.write_text(yaml.safe_dump(d))
    (tmp_path / 'pendulum_task.py').write_text((ROBOT_DIR / 'pendulum_task.py').read_text())
    return path


def start_robot(spawn, tmp_path: Path, mode: str = 'realtime'):
    log = tmp_path / 'commands.jsonl'
    spawn([sys.executable, str(ROBOT_DIR / 'pendulum_robot.py'), '--ros-args', '-p',
           f'mode:={mode}', '-p', f'command_log:={log}'], name='robot')
    return log


def commands(log: Path) -> tuple[np.ndarray, np.ndarray]:
    """(times, values) of the commands the robot received."""
    rows = [json.loads(x) for x in log.read_text().splitlines() if x.strip()] \
        if log.exists() else []
    return (np.array([r['t'] for r in rows]), np.array([r['data'][0] for r in rows]))


def wait_for(predicate, timeout: float, what: str, proc=None) -> None:
    deadline = time.monotonic() + timeout
    while not predicate():
        assert proc is None or proc.alive(), proc.log()[-3000:]
        assert time.monotonic() < deadline, f'timed out after {timeout:g} s waiting for {what}'
        time.sleep(0.02)


def assert_delta_respected(values: np.ndarray) -> None:
    """Every command is within max_action_delta of the one before, but the safe action
    (a stop is always allowed)."""
    jumps = np.abs(np.diff(values))
    moved = values[1:] != SAFE
    assert np.all(jumps[moved] <= DELTA + EPS), jumps[moved].max()


def train_cmd(yaml_path: Path, out: Path, steps: int) -> list[str]:
    return ['rpe-train', '--env', f'ros:{yaml_path}', '--algo', 'td3', '--steps', str(steps),
            '--start-steps', str(steps), '--eval-every', str(10 * steps), '--eval-episodes', '1', '--checkpoint-every', '0',
            '--no-progress', '--threads', '1', '--out', str(out)]


def test_warmup_in_band_every_command_within_the_delta_and_the_sent_action_stored(
        spawn, tmp_path):
    from rpe_core.envs import action_to_env, make_env
    from rpe_core.transport.collector import Collector

    log = start_robot(spawn, tmp_path)
    env = make_env(f'ros:{robot_yaml(tmp_path)}', seed=0)

    class NoPolicy:                     # the warm-up throughout
        version = 0

        def ready(self):
            return False
    collector = Collector(env, NoPolicy(), seed=0, start_steps=10**9)
    robot = env.unwrapped.robot
    stored = []
    for _ in range(60):
        step, _ = collector.step()
        # the transition holds what the robot was sent, in the agent's [-1, 1] space
        sent = action_to_env(step.action, [-3.0], [3.0])
        np.testing.assert_allclose(sent, robot.last_sent, atol=1e-5)
        stored.append(float(sent[0]))
    counters = env.unwrapped.safety_counters()
    env.close()
    _, values = commands(log)
    assert len(values) >= 60
    assert np.all((values >= BAND[0] - EPS) & (values <= BAND[1] + EPS)), values
    assert_delta_respected(values)
    jumps = np.abs(np.diff(values))
    assert np.any(np.isclose(jumps, DELTA)), 'the clamp never acted: the test shows nothing'
    assert counters['delta_clamps'] > 0
    assert values[-1] == SAFE                                 # close: the last command
    assert set(np.round(stored, 5)) <= set(np.round(values, 5))


def test_enable_and_estop_hold_the_safe_action_within_one_period_and_the_run_resumes(
        spawn, ros_context, tmp_path):
    import rclpy
    from std_msgs.msg import Bool

    log = start_robot(spawn, tmp_path)
    # a deadman fed every 0.05 s; its timeout leaves room for a loaded machine's pauses in
    # this test's own publisher (a stale enable holds too, as it should)
    yml = robot_yaml(tmp_path, enable={'topic': '/enable', 'timeout': 1.0},
                     estop={'topic': '/estop'})
    node = rclpy.create_node('safety_test', context=ros_context)
    enable = node.create_publisher(Bool, '/enable', 10)
    estop = node.create_publisher(Bool, '/estop', 10)
    state = {'enable': True, 'estop': False}

    def publish():
        enable.publish(Bool(data=state['enable']))
        estop.publish(Bool(data=state['estop']))
    node.create_timer(0.05, publish)
    executor = rclpy.executors.SingleThreadedExecutor(context=ros_context)
    executor.add_node(node)

    def spin_until(predicate, timeout, what):
        deadline = time.monotonic() + timeout
        while not predicate():
            assert train.alive(), train.log()[-3000:]
            assert time.monotonic() < deadline, f'timed out waiting for {what}'
            executor.spin_once(timeout_sec=0.02)

    steps = 150
    out = tmp_path / 'run'
    train = spawn(train_cmd(yml, out, steps), name='train')
    moving = lambda n: lambda: np.sum(commands(log)[1] != SAFE) >= n   # noqa: E731
    spin_until(moving(10), 90, 'the first commands')
    pauses = []
    for key, value in (('estop', True), ('enable', False)):
        state[key] = value
        publish()
        t0 = time.monotonic()
        spin_until(lambda: time.monotonic() > t0 + 1.0, 2, 'one second')
        state[key] = not value
        publish()
        t1 = time.monotonic()
        pauses.append((t0, t1))
        before = np.sum(commands(log)[1] != SAFE)
        spin_until(moving(before + 5), 10, f'commands after {key} cleared')
    deadline = time.monotonic() + 60        # enable must stay on until the run ends
    while train.alive() and time.monotonic() < deadline:
        executor.spin_once(timeout_sec=0.02)
    rc = train.popen.wait(5)
    assert rc == 0, train.log()[-3000:]
    times, values = commands(log)
    for t0, t1 in pauses:
        during = (times > t0 + PERIOD + 0.02) & (times < t1)
        assert during.sum() >= 10 and np.all(values[during] == SAFE), values[during]
    assert_delta_respected(values)
    text = train.log()
    assert 'waiting for e-stop /estop to be false' in text
    assert 'waiting for enable /enable to be true (younger than 1 s)' in text
    # The run's first step may come before the first enable message has arrived: it holds
    # too (nothing moves before enable is heard), so two or three holds, each resumed.
    holds = [line for line in text.splitlines() if line.startswith('topic env: holding')]
    assert len(holds) in (2, 3), text[-3000:]
    assert text.count('topic env: resumed after') == len(holds), text[-3000:]
    assert 'e-stop' in holds[-2] and 'enable' in holds[-1], holds
    summary = json.loads((out / 'summary.json').read_text())
    assert summary['steps'] == steps, summary                         # nothing lost
    node.destroy_node()


@pytest.mark.parametrize('sig', [signal.SIGTERM, signal.SIGINT])
def test_the_last_command_after_a_signal_is_the_safe_action(spawn, tmp_path, sig):
    log = start_robot(spawn, tmp_path)
    train = spawn(train_cmd(robot_yaml(tmp_path), tmp_path / 'run', 100000), name='train')
    wait_for(lambda: np.sum(commands(log)[1] != SAFE) >= 20, 90, 'commands', train)
    os.kill(train.popen.pid, sig)
    train.popen.wait(30)
    time.sleep(3 * PERIOD)                 # a late command would show in the log now
    _, values = commands(log)
    assert np.sum(values != SAFE) >= 20 and values[-1] == SAFE, values[-5:]
    assert_delta_respected(values)


def test_while_the_learner_is_stopped_the_robot_gets_the_safe_action(spawn, tmp_path):
    """Through the stack, on a period-mode robot: SIGSTOP the learner, so the replay's
    limiter holds the sim (no step, no command from the policy); the safety layer's keeper
    sends the safe action within two control periods, at the control rate, until SIGCONT;
    then the policy commands again and the run finishes with nothing lost."""
    log = start_robot(spawn, tmp_path)
    out = tmp_path / 'run'
    steps = 600
    train = spawn(['ros2', 'run', 'rpe_learner_node', 'train', '--env',
                   f'ros:{robot_yaml(tmp_path, restart=False)}', '--algo', 'td3',
                   '--steps', str(steps), '--start-steps', '200', '--eval-every', str(steps),
                   '--eval-episodes', '1', '--batch-size', '64', '--hidden', '32', '32',
                   '--checkpoint-every', '0', '--no-record', '--no-progress', '--threads', '1',
                   '--error-buffer', '1', '--out', str(out)], name='train')
    # past the 200 warm-up steps: the learner trains and the limiter paces the sim by it
    wait_for(lambda: len(commands(log)[0]) > 300, 120, 'training to start', train)
    pids = subprocess.run(['pgrep', '-f', f'rpe_learner_node/learner.*{out}'],
                          capture_output=True, text=True).stdout.split()
    assert len(pids) == 1, pids
    pid = int(pids[0])
    os.kill(pid, signal.SIGSTOP)
    try:
        stopped = time.monotonic()
        time.sleep(2.0)
        held_until = time.monotonic()
    finally:
        os.kill(pid, signal.SIGCONT)
    assert train.popen.wait(240) == 0, train.log()[-3000:]
    times, values = commands(log)
    # the sim runs on until the limiter holds it (a batch of slack); the policy's last
    # command is followed by the safe action within two control periods
    window = (times > stopped) & (times < held_until)
    policy = np.where(window & (values != SAFE))[0]
    last = policy[-1] if policy.size else np.where(times > stopped)[0][0]
    assert times[last + 1] - times[last] <= 2 * PERIOD + 0.02, times[last:last + 3]
    # then safe actions only, at the control rate (none further apart than two periods)
    settle = times[last] + 2 * PERIOD
    during = (times > settle) & (times < held_until)
    assert held_until - settle > 1.0, 'the sim was not held within a second of the stop'
    assert during.sum() >= (held_until - settle) / (2 * PERIOD), during.sum()
    assert np.all(values[during] == SAFE), values[during]
    gaps = np.diff(times[during])
    assert gaps.max() <= 2 * PERIOD + 0.02, gaps.max()
    assert np.any(values[times > held_until] != SAFE)          # the policy again
    summary = json.loads((out / 'summary.json').read_text())
    assert summary['steps'] == steps and summary['lost_transitions'] == 0, summary
    # the counters are train.csv columns too: the warm-up's uniform draws in the band
    # (1.2 wide) jump by more than max_action_delta (0.3) most of the time
    last = safety_rows(out)[-1]
    assert last['delta_clamps'] > 0, last
    assert last['delta_clamps'] == summary['sim_safety']['delta_clamps']['sim'], summary


SAFETY_COLUMNS = ['safety_holds', 'estops', 'limit_terminations', 'delta_clamps']
SLIDER_SPEED = 0.15   # observation_limits on the slider's velocity (observation[2])


def safety_rows(out: Path) -> list[dict]:
    """train.csv's rows, once its header is checked: the usual columns, then the safety
    counters (docs/robots.md)."""
    from rpe_core.training.run_dir import TRAIN_COLUMNS, read_csv
    with open(out / 'train.csv') as fh:
        header = fh.readline().strip().split(',')
    assert header == TRAIN_COLUMNS + SAFETY_COLUMNS, header
    rows = read_csv(out / 'train.csv')
    assert rows, 'train.csv has no rows'
    return rows


def limited_robot_yaml(tmp_path: Path) -> Path:
    return robot_yaml(tmp_path, mode='lockstep', observation_limits=[
        {'joint': 'slider', 'field': 'velocity', 'low': -SLIDER_SPEED, 'high': SLIDER_SPEED}])


def test_an_observation_outside_its_limits_ends_the_episode_and_sends_the_safe_action(
        spawn, tmp_path):
    """The robot's own state leaves ``observation_limits`` (the slider pushed along):
    that step terminates, says which component left (info), and the robot's next command
    is the safe action; each is counted in ``limit_terminations``. In lockstep nothing
    else sends the safe action between a step and the next reset."""
    from rpe_core.envs import make_env

    log = start_robot(spawn, tmp_path, mode='lockstep')
    env = make_env(f'ros:{limited_robot_yaml(tmp_path)}', seed=0)
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    push, left = 1.0, 0
    for _ in range(400):
        # a push one way (the delta clamp ramps it up), reversed each episode
        obs, _, terminated, truncated, info = env.step(
            np.array([push * rng.uniform(0.5, 1.0)], dtype=np.float32))
        outside = abs(float(obs[2])) > SLIDER_SPEED
        assert bool(info.get('observation_limits')) == outside, (obs, info)
        if outside:
            left += 1
            assert terminated, (obs, info)
            assert info['observation_limits'].startswith('observation[2] = '), info
            wait_for(lambda: commands(log)[1][-1] == SAFE, 2.0, 'the safe action')
            _, values = commands(log)
            assert values[-2] != SAFE, values[-3:]      # the step's own command, then safe
        if terminated or truncated:
            push = -push
            env.reset()
        if left >= 3:
            break
    counters = env.unwrapped.safety_counters()
    env.close()
    assert left >= 3, f'the slider left its limits {left} times only: the test shows nothing'
    assert counters['limit_terminations'] == left, counters


@pytest.mark.parametrize('runner', ['stack', 'rpe-train'])
def test_the_safety_counters_reach_train_csv(spawn, tmp_path, runner):
    """Both ways to train a ros: env write the four counters as train.csv columns; the
    warm-up leaves the observation limits and is clamped, so both counters move."""
    start_robot(spawn, tmp_path, mode='lockstep')
    yml, out, steps = limited_robot_yaml(tmp_path), tmp_path / 'run', 240
    if runner == 'stack':
        train = spawn(['ros2', 'run', 'rpe_learner_node', 'train', '--env', f'ros:{yml}',
                       '--algo', 'td3', '--steps', str(steps), '--start-steps', str(steps),
                       '--eval-every', str(steps), '--eval-episodes', '1', '--batch-size',
                       '32', '--hidden', '32', '32', '--checkpoint-every', '0',
                       '--no-record', '--no-progress', '--threads', '1', '--out', str(out)],
                      name='train')
        assert train.popen.wait(180) == 0, train.log()[-3000:]
        sim_safety = json.loads((out / 'summary.json').read_text())['sim_safety']
        rows = safety_rows(out)
        for key in SAFETY_COLUMNS:       # train.csv's last row is summary.json's count
            assert rows[-1][key] == sim_safety[key]['sim'], (rows[-1], sim_safety)
    else:
        from rpe_core.config import AgentConfig, TrainConfig
        from rpe_core.training.loop import train
        cfg = TrainConfig(algo='td3', buffer='uniform', env=f'ros:{yml}', steps=steps,
                          start_steps=steps, eval_every=10 * steps, eval_episodes=1,
                          checkpoint_every=0, agent=AgentConfig(batch_size=32, hidden=(32, 32)))
        summary = train(cfg, out, progress=False, threads=1, log_every=steps // 3)
        rows = safety_rows(out)
        assert len(rows) == 3, rows
        for key in SAFETY_COLUMNS:       # totals since the run began
            assert all(a[key] <= b[key] for a, b in zip(rows, rows[1:])), rows
        # summary.json has them too (the final evaluation may add to the last row's)
        written = json.loads((out / 'summary.json').read_text())
        assert written['safety'] == summary['safety'], written
        assert all(written['safety'][k] >= rows[-1][k] for k in SAFETY_COLUMNS), written
    assert rows[-1]['limit_terminations'] > 0 and rows[-1]['delta_clamps'] > 0, rows[-1]
    assert rows[-1]['estops'] == rows[-1]['safety_holds'] == 0, rows[-1]


def test_a_stop_while_the_estop_holds_the_robot_is_graceful(spawn, ros_context, tmp_path):
    """A hold longer than train's stall and hang timeouts is a pause, not a fault: the held
    sim keeps sending its statistics (marked as a hold, with the e-stop counted), so no
    stall ERROR and no hang kill. Then Ctrl-C of the stack's train while the e-stop holds
    the robot: the sim node's hold ends at the stop, so it delivers its steps and exits in
    time (not killed after STOP_S), nothing is lost, and the robot's last command is the
    safe action."""
    import rclpy
    from rpe_learner_node.stack.supervisor import STOP_S
    from std_msgs.msg import Bool

    log = start_robot(spawn, tmp_path)
    node = rclpy.create_node('estop_test', context=ros_context)
    estop = node.create_publisher(Bool, '/estop', 10)
    state = {'estop': False}
    node.create_timer(0.05, lambda: estop.publish(Bool(data=state['estop'])))
    executor = rclpy.executors.SingleThreadedExecutor(context=ros_context)
    executor.add_node(node)
    out, steps = tmp_path / 'run', 100000
    train = spawn(['ros2', 'run', 'rpe_learner_node', 'train', '--env',
                   f'ros:{robot_yaml(tmp_path, estop={"topic": "/estop"})}', '--algo', 'td3',
                   '--steps', str(steps), '--start-steps', str(steps), '--eval-every',
                   str(steps), '--batch-size', '32', '--hidden', '32', '32',
                   '--checkpoint-every', '0', '--no-record', '--no-progress', '--threads',
                   '1', '--stall-timeout', '4', '--hang-timeout', '8',
                   '--out', str(out)], name='train')
    sim_log = out / 'logs' / 'sim.log'

    def spin_until(predicate, timeout, what):
        deadline = time.monotonic() + timeout
        while not predicate():
            assert time.monotonic() < deadline, f'timed out waiting for {what}'
            executor.spin_once(timeout_sec=0.02)

    spin_until(lambda: np.sum(commands(log)[1] != SAFE) >= 20, 120, 'the first commands')
    assert train.alive(), train.log()[-3000:]
    state['estop'] = True
    spin_until(lambda: 'holding the safe action' in sim_log.read_text(), 10, 'the hold')
    held_from, before_hold = time.monotonic(), len(train.log())
    spin_until(lambda: time.monotonic() - held_from > 12, 20, 'a hold past both timeouts')
    assert train.alive(), train.log()[-3000:]
    during = train.log()[before_hold:]     # (start-up may take longer than 4 s)
    assert 'no progress for' not in during and 'hang-timeout' not in during, during
    t0 = time.monotonic()
    os.kill(train.popen.pid, signal.SIGINT)
    spin_until(lambda: not train.alive(), 3 * STOP_S, 'train to stop')   # e-stop still on
    stopped_in = time.monotonic() - t0
    rc = train.popen.wait(5)
    node.destroy_node()
    text = train.log()
    assert rc == 130 and 'did not stop within' not in text, text[-3000:]
    assert stopped_in < STOP_S, stopped_in
    assert 'stopped holding (the process stops)' in sim_log.read_text()
    assert commands(log)[1][-1] == SAFE
    summary = json.loads((out / 'summary.json').read_text())
    assert summary['lost_transitions'] == 0 and sum(summary['sim_lost'].values()) == 0, summary
    estops = summary['sim_safety']['estops']
    assert (sum(estops.values()) if isinstance(estops, dict) else estops) >= 1, estops
    # the sim left its loop, delivered every step it had sent, and closed the robot
    text = sim_log.read_text()
    assert 'done: ' in text and 'not received by every consumer' not in text, text[-3000:]
