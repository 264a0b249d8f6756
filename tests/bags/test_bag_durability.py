"""Durability of the bag writer and the recorder's ledger, without ROS processes: a step is
durable only once its chunk is fsynced (closed by size or by flush), a disk error names
the file and what is durable, and a restarted recorder takes its predecessor's tail (the
transitions written after its last ledger) as received, counting any step in it twice."""
from __future__ import annotations

import errno
import os
import pathlib
import sys

import pytest

HERE = pathlib.Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from pub_transitions import make_msg  # noqa: E402
from rpe_core import bags  # noqa: E402
from rpe_core.bags import writer as writer_mod  # noqa: E402
from rpe_core.disk import DiskError  # noqa: E402
from rpe_core.transport.delivery import Ledgers  # noqa: E402

T = 'rpe_interfaces/msg/Transitions'


def _payload(i: int, seq: int, epoch: int = 7, sim: str = 'sim', k: int = 2) -> bytes:
    from rclpy.serialization import serialize_message
    m = make_msg(0, i, k, 11, 3, sim_id=sim)
    m.seq, m.sim_epoch, m.run_id = seq, epoch, 'run'
    return serialize_message(m)


def test_a_size_closed_chunk_is_fsynced_and_counted_durable(tmp_path, monkeypatch):
    synced = []
    real = os.fsync
    monkeypatch.setattr(writer_mod.os, 'fsync', lambda fd: (synced.append(fd), real(fd)))
    w = bags.BagWriter(tmp_path / 'b', chunk_size=4096, compression='none').open()
    conn = w.add_topic('/x/transitions', T)
    seen = []
    w.on_durable = lambda: seen.append(w.durable_messages)
    data = _payload(0, 0)
    n = 0
    while not seen:                      # until the first chunk closes by size
        w.write(conn, n + 1, data)
        n += 1
    assert seen == [n] and w.durable_messages == n and w.synced == 1
    before = len(synced)
    w.write(conn, n + 1, data)           # in the open chunk: written, not durable
    assert w.durable_messages == n and w.message_count == n + 1
    w.flush()                            # the deadline: closes it and fsyncs
    assert w.durable_messages == n + 1 and seen == [n, n + 1] and len(synced) > before
    w.flush()                            # nothing new: no fsync, no durable call
    assert seen == [n, n + 1]
    w.close()
    assert w.durable_messages == n + 1


def test_a_write_error_names_the_file_and_claims_nothing_unwritten(tmp_path, monkeypatch):
    w = bags.BagWriter(tmp_path / 'b', chunk_size=4096, compression='none').open()
    conn = w.add_topic('/x/transitions', T)
    data = _payload(0, 0)
    for i in range(3):
        w.write(conn, i + 1, data)
    w.flush()
    assert w.durable_messages == 3

    def full(self, data):
        raise OSError(errno.ENOSPC, 'No space left on device')
    monkeypatch.setattr(writer_mod._CountingFile, 'write', full)
    with pytest.raises(DiskError) as info:
        while True:                      # fills the chunk until mcap writes it out
            w.write(conn, 9, data)
    exc = info.value
    assert exc.errno == errno.ENOSPC and exc.filename.endswith('b_0.mcap')
    line = exc.line()
    assert 'ENOSPC' in line and 'b_0.mcap' in line and '3 messages' in line, line
    assert w.durable_messages == 3


def _bag_with(path: pathlib.Path, payloads) -> None:
    w = bags.BagWriter(path, chunk_size=1 << 20, compression='zstd').open()
    conn = w.add_topic('/x/transitions', T)
    other = w.add_topic('/x/priority_updates', 'rpe_interfaces/msg/PriorityUpdate')
    for i, data in enumerate(payloads):
        w.write(conn, i + 1, data)
        if i % 2:
            w.write(other, i + 1, b'\x00\x01\x00\x00' + b'\x00' * 8)
    w.flush()                            # on disk, not finalised: as a kill -9 leaves it
    w._file.stream.close()


def test_a_restart_takes_the_tail_after_the_ledger_as_received(tmp_path):
    from rpe_replay_node.recorder import take_previous_tail
    part = tmp_path / 'bag'
    _bag_with(part, [_payload(i, 2 * i) for i in range(10)])
    # The ledger was saved after the first 6 messages; 4 more reached the disk after it.
    ledgers = Ledgers.from_dict({'sim': {'next_seq': 12, 'epoch': 7}})
    taken, dups = take_previous_tail(ledgers, part, 6)
    assert (taken, dups) == (4, 0)
    assert ledgers['sim'].next_seq == 20
    # The sims resend from 12: all of it is a duplicate now, none is written again.
    for seq in range(12, 20, 2):
        assert ledgers.admit('sim', seq, 2, 7).take == 0
    assert ledgers.admit('sim', 20, 2, 7).take == 2


def test_steps_in_the_tail_twice_are_counted(tmp_path):
    from rpe_replay_node.recorder import take_previous_tail
    part = tmp_path / 'bag'
    _bag_with(part, [_payload(i, s) for i, s in enumerate([0, 2, 4, 2, 4, 6])])
    ledgers = Ledgers.from_dict({'sim': {'next_seq': 2, 'epoch': 7}})
    assert take_previous_tail(ledgers, part, 1) == (5, 4)
    assert ledgers['sim'].next_seq == 8


def test_an_older_ledger_without_a_count_takes_nothing(tmp_path):
    from rpe_replay_node.recorder import take_previous_tail
    part = tmp_path / 'bag'
    _bag_with(part, [_payload(i, 2 * i) for i in range(3)])
    ledgers = Ledgers.from_dict({'sim': {'next_seq': 2, 'epoch': 7}})
    assert take_previous_tail(ledgers, part, None) == (0, 0)
    assert ledgers['sim'].next_seq == 2


def test_bag_info_counts_steps_stored_twice(tmp_path):
    part = tmp_path / 'bag'
    _bag_with(part, [_payload(i, s) for i, s in enumerate([0, 2, 4, 2, 6])]
              + [_payload(9, 0, epoch=8)])          # a new epoch: another stream, no dup
    info = bags.bag_info(part, duplicates=True)
    assert info['transition_steps'] == 12 and info['duplicate_steps'] == 2, info
    assert 'Transitions:       12 steps, 2 duplicate' in bags.format_info(info)
