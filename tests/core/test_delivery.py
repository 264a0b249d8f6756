"""Exactly-once delivery: the consumers' ledgers, the sims' outbox, and the replay server
that stores through them (ROS-free units; the graph tests inject the same faults live)."""
from __future__ import annotations

import numpy as np
import pytest

from rpe_core.transport.delivery import Ledgers, Outbox
from rpe_core.replay.api import ROLE_SCORE, TransitionBatch
from rpe_core.replay.server import NOT_READY, OK, RATE_LIMITED, ReplayServer


class Msg:
    seq = 0
    declared_lost = 0


def batch(n, start=0, obs_dim=3, act_dim=2):
    """n distinct steps: obs[:, 0] carries the step index, so rows can be identified."""
    obs = np.zeros((n, obs_dim), np.float32)
    obs[:, 0] = np.arange(start, start + n)
    return TransitionBatch(obs, np.zeros((n, act_dim), np.float32), np.ones(n, np.float32),
                           obs + 1, np.zeros(n, np.float32), np.zeros(n, np.float32))


# ------------------------------------------------------------------ ledgers
def test_ledger_takes_in_order_skips_resends_and_discards_after_a_gap():
    g = Ledgers()
    assert g.admit('a', 0, 4, epoch=1).take == 4
    resend = g.admit('a', 2, 4, epoch=1)          # overlaps [2, 4): only [4, 6) is new
    assert (resend.skip, resend.take) == (2, 2)
    assert g.admit('a', 0, 4, epoch=1).take == 0   # a full duplicate
    gap = g.admit('a', 10, 2, epoch=1)
    assert gap.out_of_order and gap.take == 0 and g['a'].next_seq == 6
    declared = g.admit('a', 10, 2, epoch=1, declared_lost=4)   # the sim cannot fill [6, 10)
    assert (declared.lost, declared.take, g['a'].next_seq) == (4, 2, 12)


def test_ledger_new_epoch_from_an_older_point_orphans_what_only_this_consumer_had():
    g = Ledgers()
    g.admit('a', 0, 10, epoch=1)
    g.mark_durable()                               # all 10 flushed
    restarted = g.admit('a', 7, 3, epoch=2)        # the sim resumed at the replay's receipt 7
    assert (restarted.orphaned, restarted.take, g['a'].next_seq) == (3, 3, 10)
    # durable is the new stream's: steps 7..9 of the old process are not its steps 7..9
    assert g['a'].durable == 7
    assert all(d <= n for d, n in zip(g.receipts()[2], g.receipts()[1]))


def test_ledger_first_contact_and_unsequenced_publishers():
    g = Ledgers()
    assert g.admit('late', 500, 5, epoch=3).take == 5 and g['late'].next_seq == 505
    for _ in range(3):                             # epoch 0: no ledger, taken as they come
        assert g.admit('tool', 0, 2, epoch=0).take == 2
    assert 'tool' not in g
    restored = Ledgers.from_dict(g.to_dict())
    assert restored['late'].next_seq == 505 and restored['late'].durable == 505


# ------------------------------------------------------------------ outbox
def send(box, n, count=1):
    msgs = []
    for _ in range(n):
        m = Msg()
        box.add(m, count)
        msgs.append(m)
    return msgs


def test_outbox_window_counts_messages_unreceived_by_the_slowest_consumer():
    box = Outbox(('replay', 'recorder'), max_in_flight=5)
    assert not box.ready()
    box.on_receipts('replay', 1, 0, 0, now=0.0)
    box.on_receipts('recorder', 1, 0, 0, now=0.0)
    send(box, 5)
    assert not box.window_open()                   # 5 in flight
    box.on_receipts('replay', 1, 5, 0, now=1.0)
    assert not box.window_open()                   # the recorder has none of them
    box.on_receipts('recorder', 1, 3, 0, now=1.0)
    assert box.window_open() and box.in_flight_messages() == 2
    # K steps per message: the window counts messages, not steps
    box2 = Outbox(('replay',), max_in_flight=2)
    box2.on_receipts('replay', 1, 0, 0, now=0.0)
    send(box2, 1, count=8)
    assert box2.window_open()
    send(box2, 1, count=8)
    assert not box2.window_open()


def test_outbox_sends_one_message_until_every_consumer_knows_the_sim():
    """A consumer starts a sim's ledger at the first message it gets: were that a later
    one (the first overwritten in a full queue), the steps before it would be skipped
    unnoticed. So until both flows list the sim, one message at a time."""
    box = Outbox(('replay', 'recorder'), max_in_flight=100)
    box.on_receipts('replay', 1, 0, 0, now=0.0, knows_us=False, sims=1)
    box.on_receipts('recorder', 1, 0, 0, now=0.0, knows_us=False, sims=1)
    assert box.window() == 1 and box.window_open()
    send(box, 1)
    assert not box.window_open()                   # the first message, alone
    box.on_receipts('replay', 1, 1, 1, now=0.1, knows_us=True, sims=1)
    assert not box.window_open()                   # the recorder does not list us yet
    box.on_receipts('recorder', 1, 1, 1, now=0.1, knows_us=True, sims=1)
    assert box.window() == 100 and box.window_open()
    # the first message lost: the sim is not listed, its receipt stays at the stream start
    lost = Outbox(('replay',), max_in_flight=100, resend_after=5.0, start_seq=40)
    lost.on_receipts('replay', 1, 40, 40, now=0.0, knows_us=False)
    send(lost, 1)
    for t in (2.0, 3.0, 4.0, 5.5):
        lost.on_receipts('replay', 1, 40, 40, now=t, knows_us=False)
    assert lost.check_stalled(6.0) == ('replay', 40) and lost.next_resend().seq == 40


def test_outbox_shares_the_window_among_the_sims_of_one_queue():
    """The consumers' transitions queue is one for all sims (the topic has no key): with
    n sims listed, each may have max_in_flight // n messages in flight."""
    box = Outbox(('replay', 'recorder'), max_in_flight=500)
    box.on_receipts('replay', 1, 0, 0, now=0.0, knows_us=True, sims=8)
    box.on_receipts('recorder', 1, 0, 0, now=0.0, knows_us=True, sims=3)
    assert box.window() == 500 // 8
    send(box, 62)
    assert not box.window_open()
    box.on_receipts('replay', 1, 62, 0, now=1.0, knows_us=True, sims=1)
    box.on_receipts('recorder', 1, 62, 0, now=1.0, knows_us=True, sims=1)
    assert box.window() == 500 and box.window_open()


def test_outbox_retains_until_durable_and_resends_after_a_consumer_restart():
    box = Outbox(('replay',), max_in_flight=100)
    box.on_receipts('replay', 1, 0, 0, now=0.0)
    msgs = send(box, 10)
    box.on_receipts('replay', 1, 10, 4, now=1.0)   # received 10, 4 in the last snapshot
    assert box.retained_steps == 6
    # the replay restarts from its snapshot: receipts 4, a new epoch
    assert box.on_receipts('replay', 2, 4, 4, now=2.0) == 4
    resent = []
    while (m := box.next_resend()) is not None:
        resent.append(m.seq)
    assert resent == [4, 5, 6, 7, 8, 9] and box.resent == 6 and box.lost == 0
    assert box.cursor == box.next_seq == 10 and msgs[4].declared_lost == 0


def test_outbox_declares_lost_what_it_no_longer_retains():
    box = Outbox(('replay',), max_in_flight=100, retain_limit=3)
    box.on_receipts('replay', 1, 0, 0, now=0.0)
    send(box, 8)                                    # only steps 5, 6, 7 retained
    assert box.retained_steps == 3
    assert box.on_receipts('replay', 2, 2, 2, now=1.0) == 2
    first = box.next_resend()
    assert first.seq == 5 and first.declared_lost == 3 and box.lost == 3


def test_outbox_resends_after_a_stalled_receipt_but_not_for_one_stale_heartbeat():
    box = Outbox(('replay',), max_in_flight=100, resend_after=5.0)
    box.on_receipts('replay', 1, 0, 0, now=0.0)
    send(box, 4)
    box.on_receipts('replay', 1, 2, 0, now=1.0)
    box.on_receipts('replay', 1, 2, 0, now=4.0)
    assert box.check_stalled(now=6.2) is None      # two heartbeats since the progress
    box.on_receipts('replay', 1, 2, 0, now=6.5)
    assert box.check_stalled(now=6.6) == ('replay', 2)
    assert box.cursor == 2


def test_outbox_does_not_resend_to_a_consumer_back_from_a_silence_until_it_stalls_again():
    """A consumer silent for longer than resend_after (stopped, cut off) sends its first
    heartbeats before it has taken what waited in its queue: its stall counts from its
    first word after the silence, not from its last progress."""
    box = Outbox(('replay',), max_in_flight=100, resend_after=5.0)
    box.on_receipts('replay', 1, 0, 0, now=0.0)
    send(box, 4)
    box.on_receipts('replay', 1, 2, 0, now=1.0)
    for t in (30.0, 30.5, 31.0, 31.5):             # back after 29 s of silence
        box.on_receipts('replay', 1, 2, 0, now=t)
    assert box.check_stalled(now=31.6) is None     # 31.6 - 1.0 > 5, yet no resend
    for t in (33.0, 35.0):                         # the same receipt for 5 s more: a gap
        box.on_receipts('replay', 1, 2, 0, now=t)
    assert box.check_stalled(now=35.1) == ('replay', 2)
    assert box.cursor == 2


def test_outbox_does_not_judge_stalled_a_consumer_to_which_nothing_was_outstanding():
    """Another consumer's receipts hold the window (a stopped recorder): the replay has
    everything sent, and its heartbeats repeat the same receipt for long. Once the
    window opens and new steps go out, its stall counts from then, not from its last
    receipt move."""
    box = Outbox(('replay', 'recorder'), max_in_flight=4, resend_after=5.0)
    for source in ('replay', 'recorder'):
        box.on_receipts(source, 1, 0, 0, now=0.0)
    send(box, 4)
    box.on_receipts('replay', 1, 4, 4, now=1.0)      # the replay has all; the recorder
    assert not box.window_open()                     # stopped at 0 holds the window
    for i in range(40):                              # 20 s of the same caught-up receipt
        box.on_receipts('replay', 1, 4, 4, now=1.5 + 0.5 * i)
    box.on_receipts('recorder', 1, 4, 4, now=21.5)   # back: the window opens
    send(box, 4)
    for t in (21.6, 22.0, 22.5, 23.0):               # the replay's queue still holds them
        box.on_receipts('replay', 1, 4, 4, now=t)
    assert box.check_stalled(now=23.1) is None
    assert box.resent == 0 and box.cursor == 8
    for t in (24.0, 25.0, 26.0, 27.0):               # the same receipt 5 s after: a gap
        box.on_receipts('replay', 1, 4, 4, now=t)
    assert box.check_stalled(now=27.1) == ('replay', 4)


# ------------------------------------------------------------------ server
def server(**kw):
    opts = dict(min_size_to_sample=4, error_buffer=4, obs_dim=3, act_dim=2)
    opts.update(kw)
    return ReplayServer(1000, kw.pop('strategy', 'uniform'), **{k: v for k, v in opts.items()
                                                                if k != 'strategy'})


def test_server_stores_each_step_once_whatever_arrives():
    s = server()
    s.insert('a', 0, batch(3, 0), epoch=1)
    s.insert('a', 1, batch(3, 1), epoch=1)        # resend overlap
    s.insert('a', 9, batch(1, 9), epoch=1)        # after a gap: discarded
    s.insert('a', 4, batch(2, 4), epoch=1)        # the rest, in order
    stored = s.buffer.storage.obs[: s.stored, 0].tolist()
    assert stored == [0, 1, 2, 3, 4, 5]
    assert s.counters.duplicate_transitions == 2 and s.counters.out_of_order_messages == 1
    assert s.flow().receipts == [6]


def test_server_stages_beyond_the_limiter_and_snapshots_everything(tmp_path):
    s = server()
    s.insert('a', 0, batch(12, 0), epoch=1)       # allowed: 4 + 4 / 1 = 8
    assert s.stored == 8 and s.staged_count == 4 and s.received == 12
    assert s.sample(2).status == OK
    assert s.stored == 9                           # one batch frees one insert
    path = str(tmp_path / 'snap.npz')
    assert s.snapshot(path) == 12 and s.flow().durable == [12]
    t = server()
    t.restore(path)
    assert (t.stored, t.staged_count, t.counters.batches_served) == (9, 3, 1)
    assert t.ledgers['a'].next_seq == 12 and t.flow().receipts == [12]
    np.testing.assert_array_equal(t.buffer.storage.obs[:9], s.buffer.storage.obs[:9])
    t.insert('a', 10, batch(4, 10), epoch=1)      # a resend after the restore
    assert t.received == 14 and t.counters.duplicate_transitions == 2


def test_server_sampling_statuses():
    s = server()
    assert s.sample(2).status == NOT_READY
    s.insert('a', 0, batch(4), epoch=1)
    for _ in range(4):
        assert s.sample(2).status == OK
    assert s.sample(2).status == RATE_LIMITED      # credit used up
    assert s.sample(0).status != OK and s.sample(10**6).status != OK


def test_server_sends_new_rows_for_scoring_after_the_warm_up():
    s = server(strategy='rpe')
    s.insert('a', 0, batch(6), epoch=1)            # rows 0-3: warm-up; 4, 5: to score
    result = s.sample(2)
    roles, idx = result.batch.roles, result.batch.indices
    assert sorted(idx[roles == ROLE_SCORE].tolist()) == [4, 5]
    assert (roles != ROLE_SCORE).sum() == 2
    assert not (s.sample(2).batch.roles == ROLE_SCORE).any()   # each row scored once
    s.insert('a', 6, batch(1, 6), epoch=1)
    assert s.sample(2).batch.indices[-1] == 6


@pytest.mark.parametrize('strategy', ['uniform', 'per', 'lap'])
def test_server_sends_no_rows_to_score_for_strategies_that_do_not_score(strategy):
    s = server(strategy=strategy)
    s.insert('a', 0, batch(8), epoch=1)
    assert not (s.sample(2).batch.roles == ROLE_SCORE).any()


def test_outbox_a_message_added_during_a_resend_waits_its_turn():
    box = Outbox(('replay',), max_in_flight=100)
    box.on_receipts('replay', 1, 0, 0, now=0.0)
    send(box, 4)
    box.on_receipts('replay', 2, 1, 1, now=1.0)   # restarted with step 0 only
    assert box.cursor == 1
    late = send(box, 1)[0]                         # a step taken meanwhile
    assert box.cursor == 1 and late.seq == 4
    order = []
    while (m := box.next_resend()) is not None:
        order.append(m.seq)
    assert order == [1, 2, 3, 4] and box.cursor == box.next_seq == 5


def test_outbox_declared_losses_go_on_the_next_message_and_the_consumer_steps_over_them():
    box = Outbox(('replay',), max_in_flight=100)
    box.on_receipts('replay', 1, 0, 0, now=0.0)
    first = send(box, 2)                           # steps 0, 1
    box.declare_lost(3)                            # steps 2..4 could not be encoded
    assert (box.next_seq, box.cursor, box.lost) == (5, 5, 3)
    after = send(box, 1)[0]
    assert (after.seq, after.declared_lost, box.pending_lost) == (5, 3, 0)
    g = Ledgers()
    for m in first + [after]:
        admission = g.admit('a', m.seq, 1, epoch=1, declared_lost=m.declared_lost)
    assert (admission.lost, admission.take, g['a'].next_seq) == (3, 1, 6)


def test_outbox_a_loss_declared_during_a_resend_leaves_the_resend_in_order():
    box = Outbox(('replay',), max_in_flight=100)
    box.on_receipts('replay', 1, 0, 0, now=0.0)
    send(box, 4)
    box.on_receipts('replay', 2, 1, 1, now=1.0)    # restarted: resend from step 1
    box.declare_lost(2)                            # steps 4, 5
    assert box.cursor == 1 and box.next_seq == 6
    order = []
    while (m := box.next_resend()) is not None:
        order.append(m.seq)
    assert order == [1, 2, 3] and box.cursor == 6 and send(box, 1)[0].declared_lost == 2


def test_outbox_starts_the_stream_where_the_receipts_end():
    box = Outbox(('replay',), start_seq=10)
    box.start_at(250)
    assert (box.next_seq, box.cursor) == (250, 250) and send(box, 1)[0].seq == 250
