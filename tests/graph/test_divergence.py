"""Divergence is an error: a learner whose weights become NaN (debug_poison_update) stops
updating with an ERROR naming the update, publishes and checkpoints nothing non-finite,
and exits with graph.EXIT_DIVERGED (after restoring the last good checkpoint, bounded,
with on_divergence:=restore)."""
from __future__ import annotations

import numpy as np
import pytest
import yaml

pytestmark = pytest.mark.graph


def _params(d):
    return [a for k, v in d.items() for a in ('-p', f'{k}:={v}')]


def test_a_poisoned_learner_restores_once_then_exits_and_nothing_non_finite_leaves_it(
        spawn, listener, tmp_path):
    from rpe_core.transport import wire
    from rpe_core.training.checkpoint import list_checkpoints, load_checkpoint, non_finite_tensors
    from rpe_interfaces.msg import PolicyParameters
    from rpe_graph import graph

    config = tmp_path / 'config.yaml'
    config.write_text(yaml.safe_dump({'algo': 'td3', 'buffer': 'rpe', 'env': 'Hopper-v5',
                                      'seed': 0, 'start_steps': 200,
                                      'agent': {'batch_size': 64, 'hidden': [64, 64]}}))
    out = tmp_path / 'run'
    policies = []
    listener.node.create_subscription(PolicyParameters, graph.POLICY, policies.append,
                                      graph.LATCHED_QOS)
    spawn(['ros2', 'run', 'rpe_replay_node', 'replay', '--ros-args'] + _params({
        'env': 'Hopper-v5', 'buffer_size': 50_000, 'start_steps': 200}), name='replay')
    spawn(['ros2', 'run', 'rpe_sim_node', 'sim', '--ros-args'] + _params({
        'env': 'Hopper-v5', 'start_steps': 200, 'eval_every': 0}), name='sim')
    learner = spawn(['ros2', 'run', 'rpe_learner_node', 'learner', '--ros-args'] + _params({
        'config': str(config), 'out': str(out), 'checkpoint_every': 100,
        'policy_period': 5, 'debug_poison_update': 150, 'on_divergence': 'restore',
        'max_restores': 1}), name='learner')
    listener.spin_until(lambda: learner.popen.poll() is not None, 400, 'the learner to stop')
    log = learner.log()
    assert learner.popen.returncode == graph.EXIT_DIVERGED, log[-3000:]
    errors = [line for line in log.splitlines() if '[ERROR]' in line]
    assert any('update 150: non-finite weights' in e and 'updates stopped' in e
               for e in errors), errors
    assert any('restored the last good checkpoint' in e and 'restore 1 of 1' in e
               for e in errors), errors
    assert sum('updates stopped' in e for e in errors) == 2, errors   # once more: exit
    listener.spin_for(1.0)
    assert policies, 'no policy heard'
    for msg in policies:   # every policy that left the learner is finite
        params = wire.read_policy(msg)
        assert np.isfinite(params.data).all(), params.version
    saved = list_checkpoints(out)
    assert saved
    for _, path in saved:
        assert non_finite_tensors(load_checkpoint(path).agent_state) == [], path
