"""Republishing a bag onto the graph (`ros2 bag play`): a live replay node ingests it as
if live and ends up with exactly the recorded transitions; a raw subscriber receives the
recorded CDR bytes unchanged, with the recorded timing scaled by --rate."""
from __future__ import annotations

import os
import pathlib
import subprocess
import time

import numpy as np
import pytest

from helpers import spin_until, wait_for

REPO = pathlib.Path(__file__).resolve().parents[2]
SAMPLE = REPO / 'bags' / 'sample_hopper'
ENV = str(REPO / 'scripts' / 'with-env')
pytestmark = pytest.mark.graph
# Other stacks on this machine may share a domain id by chance: play into our own namespace.
NS = f'/play{os.getpid()}'
REMAP = ['--remap', f'/transitions:={NS}/transitions']

from rpe_core import bags  # noqa: E402


def _play(*args, timeout=120):
    return subprocess.run([ENV, 'ros2', 'bag', 'play', str(SAMPLE), *args],
                          capture_output=True, text=True, timeout=timeout, cwd=REPO)


def test_play_into_raw_subscriber_exact_bytes_and_timing(ros_context):
    import rclpy
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
    from rpe_interfaces.msg import Transitions
    # the recorded CDR, as this version's Transitions (the sample predates its last fields)
    schema = bags.bag_topics(SAMPLE)['/transitions']['msgdef']
    recorded = [bags.current_cdr(bags.TRANSITIONS, schema, d)
                for t, _ty, _ts, d, _q in bags.iter_messages(SAMPLE, {'/transitions'})]
    times = [ts for _t, _ty, ts, _d, _q in bags.iter_messages(SAMPLE, {'/transitions'})]
    node = rclpy.create_node('play_sink', context=ros_context)
    got, when = [], []
    node.create_subscription(Transitions, f'{NS}/transitions',
                             lambda d: (got.append(d), when.append(time.monotonic())),
                             QoSProfile(history=HistoryPolicy.KEEP_ALL, depth=1,
                                        reliability=ReliabilityPolicy.RELIABLE), raw=True)
    rate = 4.0
    proc = subprocess.Popen([ENV, 'ros2', 'bag', 'play', str(SAMPLE), '--rate', str(rate),
                             '--topics', '/transitions', '--delay', '2', *REMAP], cwd=REPO,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        try:
            spin_until(node, lambda: len(got) >= len(recorded) or proc.poll() not in (None, 0),
                       20, what='all played messages')
        except AssertionError:
            raise AssertionError(f'got {len(got)} of {len(recorded)}; player: '
                                 f'{proc.poll()} {proc.stdout.read() if proc.poll() is not None else ""}')
        out = proc.communicate(timeout=60)[0]
    finally:
        if proc.poll() is None:
            proc.kill()
        node.destroy_node()
    assert proc.returncode == 0, out
    assert len(got) == len(recorded)
    assert got == recorded                     # byte for byte
    span = (times[-1] - times[0]) / 1e9 / rate
    assert 0.6 * span < when[-1] - when[0] < 1.6 * span + 0.3


def test_play_into_live_replay_node_fills_buffer_exactly(ros_context, spawn):
    import rclpy
    from rpe_interfaces.msg import ReplayStats
    from rpe_interfaces.srv import SampleBatch
    data, _, rep = bags.load_transitions(SAMPLE)
    n = rep.loaded
    replay = spawn([ENV, 'ros2', 'run', 'rpe_replay_node', 'replay', '--ros-args',
                    '-r', f'__ns:={NS}', '-p', 'buffer:=uniform', '-p', 'buffer_size:=20000',
                    '-p', 'start_steps:=1', '-p', 'updates_per_step:=0.0',
                    '-p', 'env:=Hopper-v5', '-p', 'stats_period:=0.2'], name='replay')
    wait_for(lambda: 'replay ready' in replay.log() or not replay.alive(), 60,
             what='replay node ready')
    assert replay.alive(), replay.log()
    r = _play('--rate', '10', '--topics', '/transitions', '--delay', '2', *REMAP)
    assert r.returncode == 0, r.stdout + r.stderr
    node = rclpy.create_node('play_check', context=ros_context)
    stats = []
    node.create_subscription(ReplayStats, f'{NS}/replay/stats', stats.append, 10)
    spin_until(node, lambda: stats and stats[-1].inserts >= n, 30, what='inserts == bag')
    assert stats[-1].inserts == n and stats[-1].size == n, replay.log()
    assert stats[-1].rejected_transitions == 0
    client = node.create_client(SampleBatch, f'{NS}/sample_batch')
    assert client.wait_for_service(timeout_sec=20)
    seen = np.zeros(n, bool)
    for _ in range(4):
        fut = client.call_async(SampleBatch.Request(batch_size=4096))
        spin_until(node, fut.done, 30, what='sample_batch')
        res = fut.result()
        assert res.status == 0, res.message
        idx = np.asarray(res.indices)
        assert idx.min() >= 0 and idx.max() < n
        # buffer slot i holds the bag's i-th transition, value for value
        np.testing.assert_array_equal(np.asarray(res.obs, np.float32).reshape(-1, 11),
                                      data.obs[idx])
        np.testing.assert_array_equal(np.asarray(res.action, np.float32).reshape(-1, 3),
                                      data.action[idx])
        np.testing.assert_array_equal(np.asarray(res.reward, np.float32), data.reward[idx])
        np.testing.assert_array_equal(np.asarray(res.next_obs, np.float32).reshape(-1, 11),
                                      data.next_obs[idx])
        np.testing.assert_array_equal(np.asarray(res.terminated), data.terminated[idx])
        np.testing.assert_array_equal(np.asarray(res.truncated), data.truncated[idx])
        seen[idx] = True
    assert seen.mean() > 0.95
    node.destroy_node()


def test_replay_node_preload_bag_parameter(ros_context, spawn):
    import rclpy
    from rpe_interfaces.msg import ReplayStats
    replay = spawn([ENV, 'ros2', 'run', 'rpe_replay_node', 'replay', '--ros-args',
                    '-r', f'__ns:={NS}', '-p', f'preload_bag:={SAMPLE}', '-p', 'env:=Hopper-v5',
                    '-p', 'buffer_size:=20000', '-p', 'stats_period:=0.2'], name='replay')
    node = rclpy.create_node('preload_check', context=ros_context)
    stats = []
    node.create_subscription(ReplayStats, f'{NS}/replay/stats', stats.append, 10)
    spin_until(node, lambda: bool(stats), 60, what='replay stats')
    assert stats[-1].size == bags.load_transitions(SAMPLE)[2].loaded, replay.log()
    node.destroy_node()
