"""A simulator stepped through ROS 2's simulation_interfaces service layout, with sim time:
the diff-drive example (examples/diff_drive_robot, its own process, MuJoCo for real) as
``--env ros:robot.yaml`` in ``mode: step_service`` with ``clock: sim``, over real DDS. The
services' types are the tests' stand-in package rpe_test_sim_interfaces (tests/packages),
which has simulation_interfaces' layout.

The learning threshold. The task (diff_drive_task.py) pays ten times the progress to the
goal per step, less 0.01, plus 1 on arrival; episodes are 100 steps of 0.1 s of sim time.
A uniform random policy on this robot, measured over 30 episodes (seed 0): mean return
-1.23, sd 2.04, best 2.82. ``THRESHOLD = 3.0`` on the mean of a 10-episode evaluation is
6.5 standard errors of a random 10-episode mean above random's mean (the best of four such
means reaches it with probability ~1e-10), and above random's best single episode: only a
policy that drives to the goal meets it (one that does scores about 11). The budget (4,000
steps, batch 128, lr 1e-3, 64-64 networks) was measured through the stack: 5.8 at 2,000
steps and 10.2 at 4,000 in one run, 5.7 and -1.5 in another (the stack samples beside the
sim, so one seed does not give one run, and TD3 at lr 1e-3 can lose what it learned), and
-23.3 then 1.3 in a third: the test evaluates every 1,000 steps and asserts the best of the
four evaluations after learning began.
"""
from __future__ import annotations

import csv
import json
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

pytestmark = [pytest.mark.graph]

REPO = Path(__file__).resolve().parents[2]
ROBOT_DIR = REPO / 'examples' / 'diff_drive_robot'
ROBOT_YAML = ROBOT_DIR / 'robot.yaml'
THRESHOLD = 3.0


def robot_cmd(log: Path, *params):
    cmd = [sys.executable, str(ROBOT_DIR / 'diff_drive_robot.py'), '--ros-args',
           '-p', 'interfaces:=rpe_test_sim_interfaces', '-p', f'command_log:={log}']
    for p in params:
        cmd += ['-p', p]
    return cmd


def commands(log: Path) -> list[dict]:
    return [json.loads(x) for x in log.read_text().splitlines() if x.strip()]


def wait_for(pred, timeout: float, what: str):
    deadline = time.monotonic() + timeout
    while not pred():
        if time.monotonic() > deadline:
            raise AssertionError(f'timed out after {timeout:g} s waiting for {what}')
        time.sleep(0.05)


@pytest.mark.slow
def test_the_stack_trains_the_stepped_robot_and_policy_runner_deploys_it(spawn, tmp_path):
    """`train --env ros:...` in step-service mode learns to drive to the goal; every command
    the robot got was followed by one step of 0.1 s of sim time (paused, stepped); the
    lifecycle policy_runner then drives the robot from the export and leaves it at the
    safe action."""
    log = tmp_path / 'commands.jsonl'
    spawn(robot_cmd(log, 'real_time_factor:=3.0'), name='robot')
    out = tmp_path / 'run'
    proc = spawn(['ros2', 'run', 'rpe_learner_node', 'train', '--env', f'ros:{ROBOT_YAML}',
                  '--algo', 'td3', '--buffer', 'rpe', '--seed', '0', '--steps', '4000',
                  '--start-steps', '500', '--eval-every', '1000', '--eval-episodes', '10',
                  '--batch-size', '128', '--hidden', '64', '64', '--actor-lr', '1e-3',
                  '--critic-lr', '1e-3', '--checkpoint-every', '4000',
                  '--no-record', '--no-progress', '--threads', '1', '--out', str(out)],
                 name='train')
    assert proc.popen.wait(600) == 0, proc.log()[-3000:]
    with open(out / 'eval.csv') as fh:
        rows = list(csv.DictReader(fh))
    assert [int(r['step']) for r in rows] == [0, 1000, 2000, 3000, 4000], rows
    assert max(float(r['return_mean']) for r in rows[1:]) >= THRESHOLD, rows
    summary = json.loads((out / 'summary.json').read_text())
    assert summary['lost_transitions'] == 0 and sum(summary['sim_lost'].values()) == 0
    # the safety layer's counters reach summary.json per sim (nothing held or clamped here)
    assert summary['sim_safety'] == {k: {'sim': 0} for k in (
        'safety_holds', 'estops', 'limit_terminations', 'delta_clamps')}, summary['sim_safety']
    # Stepped, not playing: between two commands of one episode the sim time moved by
    # whole steps of 0.1 s (10 physics steps of 0.01 s), never by a playing clock's drift.
    cmds = commands(log)
    assert len(cmds) >= 4000
    gaps = np.diff([c['sim'] for c in cmds])
    steps = gaps / 0.1
    assert np.all(np.abs(steps - np.round(steps)) < 1e-6), gaps[:20]
    assert np.mean(np.round(steps) == 1) > 0.9          # a reset between episodes: 0

    actor = tmp_path / 'actor.pt'
    export = spawn(['rpe-eval', str(out), '--export', str(actor)], name='export')
    assert export.popen.wait(120) == 0, export.log()[-2000:]
    before = len(commands(log))
    runner = spawn(['ros2', 'run', 'rpe_learner_node', 'policy_runner', '--autostart',
                    '--robot', str(ROBOT_YAML), '--actor', str(actor), '--episodes', '2'],
                   name='runner')
    assert runner.popen.wait(180) == 0, runner.log()[-3000:]
    ran = commands(log)[before:]
    assert len(ran) >= 2 * 10, len(ran)                 # two episodes of at least 10 steps
    assert (ran[-1]['v'], ran[-1]['w']) == (0.0, 0.0)   # the safe action, last


def test_period_mode_keeps_to_a_sim_clock_faster_than_real_time(spawn, tmp_path):
    """`mode: period` with `clock: sim` on a simulator that plays at twice real time: each
    step covers one control period of sim time, so 20 steps of 0.1 s take 2 s of sim time
    and about 1 s of wall time; a stopped clock is an error within `timeout`, not a hang."""
    from rpe_topic_env import TopicError
    from rpe_topic_env.env import make_topic_env

    log = tmp_path / 'commands.jsonl'
    robot = spawn(robot_cmd(log, 'real_time_factor:=2.0', 'odom_every:=2'), name='robot')
    d = yaml.safe_load(ROBOT_YAML.read_text())
    for key in ('step', 'pause'):
        d.pop(key)
    d.update({'mode': 'period', 'clock': 'sim', 'control_period': 0.1, 'max_age': 0.1,
              'timeout': 2.0, 'connect_timeout': 60.0})
    path = tmp_path / 'robot.yaml'
    path.write_text(yaml.safe_dump(d))
    (tmp_path / 'diff_drive_task.py').write_text((ROBOT_DIR / 'diff_drive_task.py').read_text())
    env = make_topic_env(str(path))
    try:
        env.reset(seed=0)
        clock = env.robot.clock
        sim0, wall0 = clock.now(), time.monotonic()
        for _ in range(20):
            env.step(np.array([0.2, 0.0], dtype=np.float32))
        sim, wall = clock.now() - sim0, time.monotonic() - wall0
        assert 1.9 <= sim <= 2.2, sim                   # 20 periods of 0.1 s, sim time
        assert 0.8 <= wall <= 1.6, wall                 # at 2x real time
        robot.stop()                                    # the clock stops with the robot
        t0 = time.monotonic()
        with pytest.raises(TopicError, match=r'the clock did not reach the end of the '
                                             r'control period within 2 s'):
            for _ in range(5):
                env.step(np.array([0.0, 0.0], dtype=np.float32))
        assert time.monotonic() - t0 < 2.0 * 5 + 1
    finally:
        env.close()
