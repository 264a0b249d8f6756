"""Rebuilding a replay buffer from recorded messages (rpe_core.replay.rebuild): each step
once, everything stored whatever the limiter allows, the limiter's credit at 0."""
from __future__ import annotations

import json

import numpy as np

from rpe_core.replay.api import TransitionBatch
from rpe_core.replay.rebuild import bag_parts, recorded_steps
from rpe_core.replay.server import ReplayServer


def _batch(start: int, n: int) -> TransitionBatch:
    obs = np.arange(start, start + n, dtype=np.float32)[:, None].repeat(3, 1)
    return TransitionBatch(obs, np.zeros((n, 2), np.float32), np.ones(n, np.float32),
                           obs + 1, np.zeros(n, np.float32), np.zeros(n, np.float32))


def test_recorded_messages_are_stored_once_and_the_limiter_continues_at_credit_zero():
    server = ReplayServer(1000, 'per', min_size_to_sample=10, samples_per_insert=1.0,
                          error_buffer=10.0)
    for seq in range(0, 100, 5):            # a stream of 100 steps, 5 per message
        server.insert('sim', seq, _batch(seq, 5), epoch=7)
    for seq in range(50, 70, 5):            # resent into a later bag part
        server.insert('sim', seq, _batch(seq, 5), epoch=7)
    assert server.stored < 100              # the limiter held most of them back (staged)
    assert server.finish_rebuild() == 100
    assert server.stored == 100 and server.staged_count == 0
    assert server.counters.duplicate_transitions == 20
    assert server.counters.batches_served == 90      # 1.0 * (100 - 10): credit 0
    assert server.limiter.credit(100, server.counters.batches_served) == 0
    assert server.ledgers['sim'].next_seq == 100 and server.ledgers['sim'].durable == 100
    np.testing.assert_array_equal(server.buffer.storage.obs[:100, 0], np.arange(100))
    # The strategy's insert rule: every rebuilt row has the same (maximum) priority.
    priorities = server.buffer.strategy.get_priorities(np.arange(100))
    assert np.all(priorities == priorities[0]) and priorities[0] > 0


def test_bag_parts_in_order_and_the_recorded_steps_of_the_newest_ledger(tmp_path):
    bag = tmp_path / 'bag'
    assert bag_parts(bag) == [] and recorded_steps(bag) is None
    for part in (bag, tmp_path / 'bag-1', tmp_path / 'bag-3'):   # bag-3: after a gap
        part.mkdir()
    assert bag_parts(bag) == [bag, tmp_path / 'bag-1']
    (bag / 'recorder_ledger.json').write_text(json.dumps(
        {'ledgers': {'a': {'next_seq': 40, 'epoch': 1}}}))
    assert recorded_steps(bag) == 40        # bag-1 has no ledger yet: the one before
    (tmp_path / 'bag-1' / 'recorder_ledger.json').write_text(json.dumps(
        {'ledgers': {'a': {'next_seq': 90, 'epoch': 1}, 'b': {'next_seq': 5, 'epoch': 2}}}))
    assert recorded_steps(bag) == 95
