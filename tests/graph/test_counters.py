"""Counters across lifetimes: a replay restarted from its snapshot continues its loss,
declared-loss, duplicate and rejection counts instead of starting again at 0."""
from __future__ import annotations

import numpy as np
import pytest
from helpers import sealed_hopper_transitions

pytestmark = pytest.mark.graph


def test_replay_counts_add_up_across_a_restart(spawn, listener, tmp_path):
    from rpe_interfaces.msg import ReplayStats, Transitions
    from rpe_graph import graph

    snapshot = tmp_path / 'replay.npz'
    cmd = ['ros2', 'run', 'rpe_replay_node', 'replay', '--ros-args', '-p', 'env:=Hopper-v5',
           '-p', 'stats_period:=0.2', '-p', 'start_steps:=1000', '-p',
           f'buffer_file:={snapshot}', '-p', 'snapshot_period:=0.0']
    listener.watch(ReplayStats, graph.REPLAY_STATS)
    pub = listener.node.create_publisher(Transitions, graph.TRANSITIONS, graph.TRANSITIONS_QOS)
    rng = np.random.default_rng(0)

    def send(seq, n=5, declared_lost=0, corrupt=False):
        raw = bytearray(sealed_hopper_transitions(rng, '/count/sim', seq, 7, n, declared_lost))
        if corrupt:
            raw[-8] ^= 0xFF
        pub.publish(bytes(raw))
        listener.spin_for(0.3)

    def stats():
        return listener.latest.get(graph.REPLAY_STATS)

    def counts(s):
        return (s.inserts, s.lost_transitions, s.duplicate_transitions, s.rejected_transitions)

    replay = spawn(cmd, name='replay')
    listener.spin_until(lambda: pub.get_subscription_count() > 0 and stats() is not None,
                        60, 'the replay')
    send(0)                         # 5 stored
    send(0)                         # 5 duplicates (a resend)
    send(8, declared_lost=3)        # 3 declared lost, 5 stored
    send(13, corrupt=True)          # rejected (checksum)
    listener.spin_until(lambda: counts(stats()) == (10, 3, 5, 1), 30, 'the counts')
    assert replay.stop() == 0
    listener.latest.clear()
    restarted = spawn(cmd, name='replay-again')
    listener.spin_until(lambda: stats() is not None, 60, 'the restarted replay')
    assert counts(stats()) == (10, 3, 5, 1), counts(stats())
    send(13, corrupt=True)          # the new process' own rejection adds to them
    listener.spin_until(lambda: stats().rejected_transitions == 2, 30, 'the new count')
    restarted.stop()


def test_sim_counts_and_restarts_add_up_over_processes_and_sessions(ros_domain, tmp_path):
    """train's view: a restarted sim's counters start at 0, the monitor adds its earlier
    processes' counts; a resumed session adds the earlier session's summary."""
    import rclpy
    from rpe_core.training.run_dir import RunDir
    from rpe_interfaces.msg import SimStats
    from rpe_learner_node.stack.monitor import Monitor
    from rpe_learner_node.stack.summary import added as _added

    rclpy.init()
    try:
        # a resumed ros: run's train.csv said 5 clamps so far (its safety columns)
        monitor = Monitor(RunDir(tmp_path / 'run'), 1, '/counts',
                          safety_before={'delta_clamps': 5})
        monitor.on_sim(SimStats(sim_id='/counts/sim', lost=4, rejected_policies=2,
                                delta_clamps=7, estops=1))
        monitor.process_started('sim')          # train restarts it
        monitor.on_sim(SimStats(sim_id='/counts/sim', lost=1, rejected_policies=0,
                                delta_clamps=3))
        assert monitor.sim_counts('lost') == {'sim': 5}
        assert monitor.sim_counts('rejected_policies') == {'sim': 2}
        assert monitor.sim_counts('delta_clamps') == {'sim': 10}
        assert monitor.safety_totals() == {'safety_holds': 0, 'estops': 1,
                                           'limit_terminations': 0, 'delta_clamps': 15}
        monitor.destroy_node()
        # an env without a safety layer: no such columns
        plain = Monitor(RunDir(tmp_path / 'run2'), 1, '/counts')
        assert plain.safety_totals() == {}
        plain.destroy_node()
    finally:
        rclpy.try_shutdown()
    assert _added({'sim': 5, 'replay': 1}, {'sim': 2}) == {'sim': 7, 'replay': 1}
