"""The training graph end to end: sim, replay and learner nodes in real processes over DDS."""
from __future__ import annotations

import csv
import math
import os
import signal
import subprocess

import numpy as np
import pytest
import yaml

pytestmark = pytest.mark.graph

HOPPER_OBS, HOPPER_ACT = 11, 3


def read_csv(path):
    with open(path, newline='') as fh:
        return list(csv.DictReader(fh))


def replay_cmd(**params):
    base = {'env': 'Hopper-v5', 'buffer_size': 50_000, 'start_steps': 300,
            'stats_period': 0.25}
    base.update(params)
    return ['ros2', 'run', 'rpe_replay_node', 'replay', '--ros-args'] + _params(base)


def sim_cmd(name='sim', **params):
    base = {'env': 'Hopper-v5', 'start_steps': 300, 'eval_every': 0, 'stats_period': 0.25}
    base.update(params)
    return ['ros2', 'run', 'rpe_sim_node', 'sim', '--ros-args', '-r', f'__node:={name}'] + \
        _params(base)


def learner_cmd(config_file, **params):
    base = {'config': str(config_file), 'stats_period': 0.25}
    base.update(params)
    return ['ros2', 'run', 'rpe_learner_node', 'learner', '--ros-args'] + _params(base)


def _params(d):
    out = []
    for k, v in d.items():
        if isinstance(v, bool):
            v = 'true' if v else 'false'
        out += ['-p', f'{k}:={v}']
    return out


@pytest.fixture
def small_config(tmp_path):
    """A TrainConfig file with small networks and batches (learner reads it)."""
    path = tmp_path / 'config.yaml'
    path.write_text(yaml.safe_dump({
        'algo': 'td3', 'buffer': 'rpe', 'env': 'Hopper-v5', 'seed': 0, 'start_steps': 300,
        'agent': {'batch_size': 64, 'hidden': [64, 64]}}))
    return path


NS = '/rpe_test'


def test_train_command_end_to_end(spawn, tmp_path, listener):
    """`ros2 run rpe_learner_node train` runs the stack and writes rpe-train's run files;
    `ros2 topic echo` shows statistics while it runs; the recorder's bag holds exactly what
    the replay buffer received, read back by two independent readers."""
    from rpe_interfaces.msg import TrainingStats
    from rpe_graph import graph

    out, bag = tmp_path / 'run', tmp_path / 'bag'
    proc = spawn(['ros2', 'run', 'rpe_learner_node', 'train', '--algo', 'td3', '--buffer', 'rpe',
                  '--env', 'Hopper-v5', '--steps', '2000', '--start-steps', '500',
                  '--eval-every', '1000', '--eval-episodes', '2', '--seed', '3',
                  '--out', str(out), '--bag', str(bag), '--no-progress', '--namespace', NS,
                  '--set', 'agent.batch_size=64', '--set', 'agent.hidden=[64,64]'],
                 name='train')
    from diagnostic_msgs.msg import DiagnosticArray
    topic = f'{NS}/{graph.LEARNER_STATS}'
    listener.watch(TrainingStats, topic)
    listener.watch(DiagnosticArray, graph.DIAGNOSTICS)
    listener.spin_until(lambda: topic in listener.latest and
                        listener.latest[topic].updates > 0, 240,
                        'learner statistics with updates > 0')

    def learner_diagnostics():
        for array in listener.history.get(graph.DIAGNOSTICS, []):
            for status in array.status:
                if status.hardware_id.startswith(NS) and status.name.endswith(': learner'):
                    return {v.key: v.value for v in status.values}
    listener.spin_until(learner_diagnostics, 30, "the learner's diagnostics")
    # --threads unset: OMP_NUM_THREADS pins the learner's count (the suite sets it to 1);
    # unset too, it adapts within the cores the others leave
    pinned = os.environ.get('OMP_NUM_THREADS')
    assert learner_diagnostics()['threads_mode'] == ('fixed' if pinned else 'auto')
    assert learner_diagnostics()['threads'] == (pinned or learner_diagnostics()['threads'])
    echo = subprocess.run(['ros2', 'topic', 'echo', topic, '--once'],
                          capture_output=True, text=True, timeout=60)
    assert echo.returncode == 0, echo.stderr
    assert 'critic_loss:' in echo.stdout and 'strategy: rpe' in echo.stdout, echo.stdout
    assert proc.popen.wait(300) == 0, proc.log()[-3000:]

    config = yaml.safe_load((out / 'config.yaml').read_text())
    assert config['algo'] == 'td3' and config['buffer'] == 'rpe' and config['seed'] == 3
    assert config['agent']['batch_size'] == 64 and config['meta']['mode'] == 'ros2-stack'
    assert config['meta']['provenance']['threads'] == (int(pinned) if pinned else 'auto')
    evals = read_csv(out / 'eval.csv')
    assert [int(r['step']) for r in evals] == [0, 1000, 2000], evals
    with np.load(out / 'evaluations.npz', allow_pickle=False) as every:   # SB3's layout
        assert every['timesteps'].tolist() == [0, 1000, 2000]
        assert every['results'].shape == (3, 2) and (every['ep_lengths'] > 0).all()
    assert all(math.isfinite(float(r['return_mean'])) for r in evals)
    assert int(evals[-1]['updates']) > 0
    train = read_csv(out / 'train.csv')
    assert train and all(math.isfinite(float(r['critic_loss'])) for r in train)
    assert (out / 'checkpoints' / 'latest').read_text().strip() == 'step_2000'
    summary = yaml.safe_load((out / 'summary.json').read_text())
    assert summary['steps'] == 2000 and summary['evaluations'] == 3

    # The bag: every transition the replay stored, bit for bit (rosbags-based loader), and
    # the same message counts through the official mcap + mcap-ros2 reader.
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    from rpe_core.bags import load_transitions

    arrays, _, report = load_transitions(bag, obs_dim=HOPPER_OBS, act_dim=HOPPER_ACT)
    assert report.skipped == 0
    with np.load(out / 'checkpoints' / 'replay.npz', allow_pickle=False) as saved:
        stored = {k: saved[k] for k in saved.files}
    assert int(stored['storage/inserts']) == 2000 == len(arrays.reward)
    for field in ('obs', 'action', 'reward', 'next_obs', 'terminated', 'truncated'):
        np.testing.assert_array_equal(stored[f'storage/{field}'], getattr(arrays, field),
                                      err_msg=field)
    counts, first_eval = {}, None
    for mcap_file in sorted(bag.glob('*.mcap')):
        with open(mcap_file, 'rb') as fh:
            reader = make_reader(fh, decoder_factories=[DecoderFactory()])
            assert reader.get_header().profile == 'ros2'
            for schema, channel, message, decoded in reader.iter_decoded_messages():
                counts[channel.topic] = counts.get(channel.topic, 0) + (
                    decoded.count if channel.topic == f'{NS}/transitions' else 1)
                if channel.topic == f'{NS}/evaluation' and first_eval is None:
                    first_eval = decoded
    assert counts[f'{NS}/transitions'] == 2000
    assert counts[f'{NS}/evaluation'] == 3 and first_eval.env_steps == 0
    # The policy topic is throttled to one message per 10 s, plus the final one.
    assert 2 <= counts[f'{NS}/policy'] <= summary['wall_time'] / 10 + 2
    assert counts[f'{NS}/priority_updates'] > 100
    assert {f'{NS}/{t}' for t in ('learner/stats', 'replay/stats', 'episodes')} <= set(counts)
    # Only this run's namespace is recorded.
    assert all(t.startswith(NS + '/') for t in counts), sorted(counts)
    # Nothing lost; a step received twice (a resend) is never stored twice: the buffer
    # equals the bag above, step for step.
    assert summary['lost_transitions'] == 0 and not any(summary['sim_lost'].values())
    assert config['meta']['namespace'] == NS and config['meta']['run_id']


def test_two_sims_feed_one_replay_and_ratio_holds(spawn, small_config, listener):
    """Two sims (own names and seeds) feed one replay; the sample-to-insert ratio stays
    within the limiter's stated tolerance."""
    from rpe_interfaces.msg import ReplayStats, SimStats, TrainingStats
    from rpe_graph import graph

    error_buffer, in_flight = 10.0, 4
    spawn(replay_cmd(error_buffer=error_buffer), name='replay')
    spawn(sim_cmd('sim_a', seed=1), name='sim_a')
    spawn(sim_cmd('sim_b', seed=2), name='sim_b')
    spawn(learner_cmd(small_config, requests_in_flight=in_flight), name='learner')
    listener.watch(ReplayStats, graph.REPLAY_STATS)
    listener.watch(SimStats, graph.SIM_STATS)
    listener.watch(TrainingStats, graph.LEARNER_STATS)
    listener.spin_until(lambda: graph.REPLAY_STATS in listener.latest and
                        listener.latest[graph.REPLAY_STATS].batches_served >= 400, 240,
                        '400 batches served')
    sims = {m.sim_id for m in listener.history.get(graph.SIM_STATS, []) if m.env_steps > 0}
    assert sims == {'/sim_a', '/sim_b'}, sims
    for stats in listener.history[graph.REPLAY_STATS]:
        learning_inserts = int(stats.inserts) - 300
        if learning_inserts <= 0:
            continue
        # |batches - ratio * inserts| <= error_buffer, plus what is in flight: the
        # learner's requests and one message per sim (K = 1) sent before the flow update.
        slack = error_buffer + in_flight + 2 + 1
        assert abs(int(stats.batches_served) - learning_inserts) <= slack, (
            stats.batches_served, stats.inserts)
    final = listener.latest[graph.REPLAY_STATS]
    assert abs(final.sample_insert_ratio - 1.0) <= (error_buffer + 7) / (final.inserts - 300)


def test_learner_restart_resumes_with_buffer_intact(spawn, small_config, listener, tmp_path):
    """Kill the learner mid-run (SIGKILL), restart it with resume:=true: it continues from
    its checkpoint (rpe-train's layout, every checkpoint_every env steps) and the replay
    buffer keeps everything it had."""
    from rpe_core.training.checkpoint import list_checkpoints, load_checkpoint
    from rpe_interfaces.msg import ReplayStats, TrainingStats
    from rpe_graph import graph

    out = tmp_path / 'run'
    spawn(replay_cmd(), name='replay')
    spawn(sim_cmd(), name='sim')
    learner = spawn(learner_cmd(small_config, out=str(out), checkpoint_every=100),
                    name='learner')
    listener.watch(ReplayStats, graph.REPLAY_STATS)
    listener.watch(TrainingStats, graph.LEARNER_STATS)
    listener.spin_until(lambda: graph.LEARNER_STATS in listener.latest and
                        listener.latest[graph.LEARNER_STATS].updates >= 250, 240,
                        '250 learner updates')
    learner.stop(signal.SIGKILL)
    saved = load_checkpoint(out)
    saved_updates = int(saved.agent_state['updates'])
    assert saved_updates >= 100 and saved.state['mode'] == 'ros2-stack'
    # Every 100 env steps (replay inserts), from the first batch drawn at or after each
    # multiple: the limiter keeps those within error_buffer + in flight of it.
    steps = [s for s, _ in list_checkpoints(out)]
    assert len(steps) == 2 and all(0 <= s % 100 <= 20 for s in steps), steps
    assert steps[1] // 100 == steps[0] // 100 + 1, steps
    listener.spin_for(1.0)
    size_before = listener.latest[graph.REPLAY_STATS].size
    assert size_before >= 300

    listener.latest.pop(graph.LEARNER_STATS)
    seen_before = len(listener.history[graph.LEARNER_STATS])
    spawn(learner_cmd(small_config, out=str(out), checkpoint_every=100,
                      resume=True), name='learner2')
    listener.spin_until(lambda: graph.LEARNER_STATS in listener.latest and
                        listener.latest[graph.LEARNER_STATS].updates > saved_updates + 50, 240,
                        'the restarted learner to continue')
    stats = listener.latest[graph.REPLAY_STATS]
    assert stats.size >= size_before          # nothing lost, still growing
    # The first statistics of the restarted learner already count the saved updates: a
    # learner that restarted from 0 would report fewer.
    first = listener.history[graph.LEARNER_STATS][seen_before]
    assert first.updates >= saved_updates, (first.updates, saved_updates)


def test_bad_inputs_are_rejected_and_counted_while_training_continues(
        spawn, small_config, listener, ros_context):
    """Malformed transitions (wrong dims, NaN) and bad service requests are rejected with
    a reason, counted on replay/stats, and the graph keeps training."""
    import rclpy
    from rpe_interfaces.msg import ReplayStats, TrainingStats, Transitions
    from rpe_interfaces.srv import SampleBatch
    from rpe_graph import graph

    spawn(replay_cmd(max_batch_size=1024), name='replay')
    spawn(sim_cmd(), name='sim')
    spawn(learner_cmd(small_config), name='learner')
    listener.watch(ReplayStats, graph.REPLAY_STATS)
    listener.watch(TrainingStats, graph.LEARNER_STATS)
    listener.spin_until(lambda: graph.LEARNER_STATS in listener.latest and
                        listener.latest[graph.LEARNER_STATS].updates > 20, 240, 'training')
    updates_before = listener.latest[graph.LEARNER_STATS].updates

    node = listener.node
    pub = node.create_publisher(Transitions, graph.TRANSITIONS, graph.TRANSITIONS_QOS)

    def transitions(obs_dim, reward):
        m = Transitions()
        m.env_id, m.sim_id, m.count = 'Hopper-v5', 'bad_sim', 1
        m.obs_dim, m.act_dim = obs_dim, HOPPER_ACT
        m.episode_id, m.step_index = np.zeros(1, np.uint64), np.zeros(1, np.uint32)
        m.obs = np.zeros(obs_dim, np.float32)
        m.next_obs = np.zeros(obs_dim, np.float32)
        m.action = np.zeros(HOPPER_ACT, np.float32)
        m.reward = np.array([reward], np.float32)
        m.terminated, m.truncated = np.zeros(1, np.uint8), np.zeros(1, np.uint8)
        return m

    listener.spin_until(lambda: pub.get_subscription_count() > 0, 30, 'replay subscription')
    pub.publish(transitions(HOPPER_OBS + 2, 0.0))      # wrong dims
    pub.publish(transitions(HOPPER_OBS, float('nan')))  # NaN reward
    bad_lengths = transitions(HOPPER_OBS, 0.0)
    bad_lengths.obs = np.zeros(HOPPER_OBS - 1, np.float32)  # says 11, carries 10
    pub.publish(bad_lengths)

    client = node.create_client(SampleBatch, graph.SAMPLE_BATCH)
    assert client.wait_for_service(timeout_sec=30)
    for size in (0, 5000):
        future = client.call_async(SampleBatch.Request(batch_size=size))
        rclpy.spin_until_future_complete(node, future, executor=listener.executor,
                                         timeout_sec=30)
        assert future.result().status == SampleBatch.Response.BAD_SIZE, future.result().message
        assert 'batch_size' in future.result().message
    good = client.call_async(SampleBatch.Request(batch_size=8))
    rclpy.spin_until_future_complete(node, good, executor=listener.executor, timeout_sec=30)
    assert good.result().status in (SampleBatch.Response.OK, SampleBatch.Response.RATE_LIMITED)

    def rejections_counted():
        stats = listener.latest.get(graph.REPLAY_STATS)
        return stats is not None and stats.rejected_transitions >= 3 \
            and stats.rejected_requests >= 2
    listener.spin_until(rejections_counted, 30, 'the rejections to be counted')
    stats = listener.latest[graph.REPLAY_STATS]
    assert stats.last_rejection  # a reason is reported
    listener.spin_until(lambda: listener.latest[graph.LEARNER_STATS].updates >
                        updates_before + 50, 120, 'training to continue')


def test_parameters_file_configures_the_nodes(spawn, listener, tmp_path):
    """A ROS parameters file (as `ros2 param dump` writes one) configures a node, and the
    installed launch file compiles."""
    import py_compile

    from ament_index_python.packages import get_package_share_directory
    from rpe_interfaces.msg import ReplayStats
    from rpe_graph import graph

    share = get_package_share_directory('rpe_learner_node')
    py_compile.compile(f'{share}/launch/train.launch.py', doraise=True)
    params = {'replay': {'ros__parameters': {'buffer': 'lap', 'buffer_size': 1000}}}
    path = tmp_path / 'stack.yaml'
    path.write_text(yaml.safe_dump(params))
    spawn(['ros2', 'run', 'rpe_replay_node', 'replay', '--ros-args', '--params-file', str(path),
           '-p', 'stats_period:=0.2'], name='replay')
    listener.watch(ReplayStats, graph.REPLAY_STATS)
    listener.spin_until(lambda: graph.REPLAY_STATS in listener.latest, 60, 'replay stats')
    stats = listener.latest[graph.REPLAY_STATS]
    assert stats.strategy == 'lap' and stats.capacity == 1000
    assert stats.target_ratio == pytest.approx(1.0)


def test_ctrl_c_stops_the_stack_cleanly_and_resume_continues(spawn, tmp_path, listener):
    """SIGINT to `train` stops every child, saves the learner and the buffer; `--resume`
    continues the run from there (evaluations after the resumed step are appended)."""
    import os

    from rpe_interfaces.msg import TrainingStats
    from rpe_graph import graph

    out = tmp_path / 'run'
    small = ['--set', 'agent.batch_size=64', '--set', 'agent.hidden=[64,64]']
    proc = spawn(['ros2', 'run', 'rpe_learner_node', 'train', '--algo', 'sac', '--buffer',
                  'la3p', '--env', 'Hopper-v5', '--steps', '100000', '--start-steps', '300',
                  '--eval-every', '500', '--eval-episodes', '1', '--out', str(out),
                  '--no-record', '--no-progress'] + small, name='train')
    topic = f'/rpe/run/{graph.LEARNER_STATS}'   # the default namespace: /rpe/<run name>
    listener.watch(TrainingStats, topic)
    listener.spin_until(lambda: topic in listener.latest and
                        listener.latest[topic].updates > 300, 240, 'training')
    os.kill(proc.popen.pid, signal.SIGINT)
    assert proc.popen.wait(60) == 130, proc.log()[-2000:]
    leftovers = subprocess.run(['pgrep', '-f', str(out)], capture_output=True, text=True)
    assert leftovers.stdout.strip() == '', 'children outlived the launcher'
    assert (out / 'checkpoints' / 'latest').is_file()
    with np.load(out / 'checkpoints' / 'replay.npz', allow_pickle=False) as saved:
        stored = int(saved['storage/inserts'])
    assert stored >= 600
    evals_before = read_csv(out / 'eval.csv')

    resumed = spawn(['ros2', 'run', 'rpe_learner_node', 'train', '--resume', str(out),
                     '--steps', str(stored + 600), '--no-record', '--no-progress'],
                    name='resume')
    code = resumed.popen.wait(300)
    assert code == 0, resumed.log()[-3000:] + ''.join(
        f'\n--- {log.name} ---\n' + log.read_text(errors='replace')[-3000:]
        for log in sorted((out / 'logs').glob('*.log')))
    evals = read_csv(out / 'eval.csv')
    steps = [int(r['step']) for r in evals]
    assert steps == sorted(set(steps)), steps                 # no duplicates
    assert steps[:len(evals_before)] == [int(r['step']) for r in evals_before]
    assert steps[-1] == stored + 600 and len(steps) > len(evals_before)
    assert int(evals[-1]['updates']) > int(evals_before[-1]['updates'])
