"""Disk faults on a running stack (real processes, real DDS): a full disk under the bag
stops the run loudly and nothing unwritten is claimed durable; a recorder killed with -9
mid-run leaves a bag with every step once.

The bag is read back with mcap's own stream reader and mcap-ros2-support's decoder, not
with the project's reader. Root only (the full disk is a 256 KiB tmpfs).
"""
from __future__ import annotations

import json
import os
import pathlib
import re
import signal
import subprocess
import time

import pytest

from test_faults import assert_complete, bag_parts, child_pid, train_cmd, unique_ns

pytestmark = [pytest.mark.graph, pytest.mark.slow]


def bag_steps(part: pathlib.Path) -> list[tuple[str, int, int, int]]:
    """(sim, epoch, seq, count) of every Transitions message on disk in a bag part, read
    leniently (a part whose recorder was killed or failed has no summary)."""
    from mcap.exceptions import McapError
    from mcap.stream_reader import StreamReader
    from mcap.records import Channel, Chunk, Message, Schema
    from mcap_ros2.decoder import DecoderFactory
    from mcap.reader import breakup_chunk

    out, schemas, channels = [], {}, {}
    decoders = {}
    for f in sorted(part.glob('*.mcap')):
        with open(f, 'rb') as fh:
            records = StreamReader(fh, skip_magic=False).records
            try:
                for rec in records:
                    inner = breakup_chunk(rec, validate_crc=True) if isinstance(rec, Chunk) \
                        else [rec]
                    for r in inner:
                        if isinstance(r, Schema):
                            schemas[r.id] = r
                        elif isinstance(r, Channel):
                            channels[r.id] = r
                        elif isinstance(r, Message):
                            schema = schemas[channels[r.channel_id].schema_id]
                            if schema.name != 'rpe_interfaces/msg/Transitions':
                                continue
                            if schema.id not in decoders:
                                decoders[schema.id] = DecoderFactory().decoder_for('cdr', schema)
                            m = decoders[schema.id](r.data)
                            out.append((m.sim_id, int(m.sim_epoch), int(m.seq), int(m.count)))
            except (McapError, EOFError, ValueError, KeyError, AssertionError):
                pass   # the cut at the end of an unfinished file
    return out


def covered(rows) -> dict:
    """sim -> the set of step indices the rows hold."""
    steps = {}
    for sim, _epoch, seq, count in rows:
        steps.setdefault(sim, set()).update(range(seq, seq + count))
    return steps


@pytest.fixture
def small_disk(tmp_path):
    if os.geteuid() != 0:
        pytest.skip('mounting a tmpfs needs root')
    mnt = tmp_path / 'disk'
    mnt.mkdir()
    subprocess.run(['mount', '-t', 'tmpfs', '-o', 'size=256k', 'tmpfs', str(mnt)], check=True)
    try:
        yield mnt
    finally:
        subprocess.run(['umount', '-l', str(mnt)], check=False)


def test_a_full_disk_under_the_bag_stops_the_run_naming_the_file(spawn, tmp_path, small_disk):
    """The bag fills a 256 KiB tmpfs: the recorder stops with one ERROR naming the .mcap
    and what is durable, `train` stops the run with exit 5, and neither the recorder's
    ledger nor summary.json claims a step durable that the bag does not hold."""
    out, ns, bag = tmp_path / 'run', unique_ns('full'), small_disk / 'bag'
    proc = spawn(train_cmd(out, ns, 20000, 1000, '--bag', str(bag), '--checkpoint-every',
                           '1000', '--bag-chunk-size', '32768'), name='train')
    code = proc.popen.wait(300)
    log = proc.log()
    assert code == 5, log[-3000:]
    errors = [ln for ln in log.splitlines() if 'ERROR' in ln and 'disk error' in ln]
    assert errors, log[-3000:]
    assert re.search(r'ENOSPC.*writing \S*/disk/bag/bag_0\.mcap; durable: \d+ messages',
                     errors[0]), errors
    rec_log = (out / 'logs' / 'recorder.log').read_text()
    assert 'recorder: ERROR: disk error (ENOSPC' in rec_log, rec_log[-2000:]
    rows = bag_steps(bag)
    on_disk = covered(rows)
    assert rows and len(rows) == len({(s, e, q) for s, e, q, _ in rows}), 'a step twice'
    ledger = json.loads((bag / 'recorder_ledger.json').read_text())['ledgers']
    summary = json.loads((out / 'summary.json').read_text())
    assert summary['bag_durable'] == {s: g['next_seq'] for s, g in ledger.items()}, summary
    assert summary['bag_duplicates'] == 0 and summary['interrupted'], summary
    assert 'disk error' in summary['error'], summary
    for sim, durable in summary['bag_durable'].items():
        assert durable > 0
        missing = set(range(durable)) - on_disk.get(sim, set())
        assert not missing, f'{sim}: {len(missing)} steps claimed durable, not in the bag'
    # The run was well past its first chunks when the disk filled.
    assert sum(summary['bag_durable'].values()) >= 500, summary


def test_kill_9_of_the_recorder_leaves_every_step_in_the_bag_once(spawn, tmp_path):
    """Small chunks close by size many times a second; the recorder is killed with -9
    mid-run and restarted: its successor takes what the killed one wrote after its last
    ledger as received, so the sims' resends are not written twice; nothing is lost."""
    out, ns = tmp_path / 'run', unique_ns('reckill')
    steps = 1500
    proc = spawn(train_cmd(out, ns, steps, 800, '--bag-chunk-size', '4096'), name='train')
    recorder = child_pid(ns, 'recorder')
    ledger = out / 'bag' / 'recorder_ledger.json'
    deadline = time.monotonic() + 240
    while True:
        assert time.monotonic() < deadline and proc.alive(), proc.log()[-3000:]
        try:
            durable = sum(g['next_seq'] for g in
                          json.loads(ledger.read_text())['ledgers'].values())
        except (OSError, ValueError, KeyError):
            durable = 0
        if durable >= 700:
            break
        time.sleep(0.05)
    os.kill(recorder, signal.SIGKILL)
    assert proc.popen.wait(400) == 0, proc.log()[-3000:]
    summary = assert_complete(out, steps)
    assert summary['restarts'] == {'recorder': 1}, summary
    assert summary['bag_duplicates'] == 0, summary
    parts = bag_parts(out)
    assert len(parts) == 2, parts
    rows = [r for p in parts for r in bag_steps(p)]
    keys = [(s, e, q) for s, e, q, _ in rows]
    assert len(keys) == len(set(keys)), 'a (sim, epoch, seq) in the bag twice'
    assert sum(c for *_, c in rows) == steps
    assert list(covered(rows).values()) == [set(range(steps))]   # the one sim's stream
