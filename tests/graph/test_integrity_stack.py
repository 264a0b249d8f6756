"""Corrupt files under a real stack: `train --resume` over a truncated replay snapshot and
a truncated agent checkpoint refuses both with an ERROR naming the file, continues from
the previous ones, never overwrites the corrupt ones, and stores every step once."""
from __future__ import annotations

import json
import os
import signal
import time

import numpy as np
import pytest

pytestmark = [pytest.mark.graph, pytest.mark.slow]

SMALL = ['--set', 'agent.batch_size=64', '--set', 'agent.hidden=[64,64]', '--no-progress']


def _train(out, *extra):
    return ['ros2', 'run', 'rpe_learner_node', 'train', '--algo', 'td3', '--buffer', 'rpe',
            '--env', 'Hopper-v5', '--start-steps', '300', '--eval-every', '100000', '--eval-episodes', '1',
            '--seed', '3', '--out', str(out), '--namespace',
            f'/rpe_integrity_{os.getpid()}', '--no-record', *SMALL, *extra]


def _inserts(path) -> int:
    with np.load(path, allow_pickle=False) as f:
        return int(f['storage/inserts'])


def _stopped_run(spawn, out):
    """A run stopped with Ctrl-C once it holds two snapshots and two checkpoints."""
    from rpe_core.training.checkpoint import list_checkpoints

    ckpts = out / 'checkpoints'
    proc = spawn(_train(out, '--steps', '100000', '--snapshot-period', '1',
                        '--checkpoint-every', '200'), name='train')
    deadline = time.monotonic() + 300
    while not ((ckpts / 'replay.1.npz').exists() and len(list_checkpoints(out)) >= 2):
        assert time.monotonic() < deadline and proc.alive(), proc.log()[-3000:]
        time.sleep(0.5)
    os.killpg(proc.popen.pid, signal.SIGINT)
    assert proc.popen.wait(90) == 130, proc.log()[-3000:]
    return ckpts


def test_resume_over_a_truncated_snapshot_and_checkpoint_uses_the_previous_ones(
        spawn, tmp_path):
    from rpe_core.training.checkpoint import list_checkpoints

    out = tmp_path / 'run'
    ckpts = _stopped_run(spawn, out)
    previous = _inserts(ckpts / 'replay.1.npz')
    snapshot = ckpts / 'replay.npz'
    snapshot.write_bytes(snapshot.read_bytes()[:snapshot.stat().st_size // 2])
    truncated = snapshot.read_bytes()
    (older_step, _), (newest_step, newest) = list_checkpoints(out)[-2:]
    agent = newest / 'agent.pt'
    agent.write_bytes(agent.read_bytes()[:100])

    steps = previous + 400
    resumed = spawn(['ros2', 'run', 'rpe_learner_node', 'train', '--resume', str(out),
                     '--steps', str(steps), '--no-record', '--no-progress'], name='resume')
    assert resumed.popen.wait(400) == 0, resumed.log()[-3000:]
    log = resumed.log()
    assert 'Traceback' not in log
    assert f'snapshot refused: {snapshot}: unreadable' in log, log[-3000:]
    replay_log = (out / 'logs' / 'replay.log').read_text()
    assert f'snapshot refused: {snapshot}: unreadable' in replay_log
    assert f'from {ckpts / "replay.1.npz"}' in replay_log   # the previous one restored
    learner_log = (out / 'logs' / 'learner.log').read_text()
    assert f'checkpoint refused: {agent}: checksum mismatch' in learner_log, learner_log[-2000:]
    assert f'resumed from {ckpts / f"step_{older_step}"}' in learner_log
    # The refused files are kept, unchanged, beside the ones written since.
    assert (ckpts / 'replay.npz.corrupt').read_bytes() == truncated
    assert (ckpts / f'step_{newest_step}.corrupt' / 'agent.pt').stat().st_size == 100
    # Every step stored once, from the previous snapshot on.
    summary = json.loads((out / 'summary.json').read_text())
    assert summary['steps'] == steps and summary['lost_transitions'] == 0, summary
    with np.load(snapshot, allow_pickle=False) as f:
        assert int(f['storage/inserts']) == steps
        rows = np.concatenate([f['storage/obs'], f['storage/action']], axis=1)
    assert len(np.unique(rows, axis=0)) == steps


def test_resume_with_no_intact_snapshot_refuses_in_one_line_and_keeps_the_files(
        spawn, tmp_path):
    out = tmp_path / 'run'
    ckpts = _stopped_run(spawn, out)
    for name in ('replay.npz', 'replay.1.npz'):   # a key missing from both
        path = ckpts / name
        with np.load(path, allow_pickle=False) as f:
            state = {k: f[k] for k in f.files if k != 'storage/reward'}
        with open(path, 'wb') as fh:
            np.savez(fh, **state)
    before = {p.name: p.read_bytes() for p in ckpts.glob('replay*.npz')}
    resumed = spawn(['ros2', 'run', 'rpe_learner_node', 'train', '--resume', str(out),
                     '--no-record', '--no-progress'], name='resume')
    assert resumed.popen.wait(120) == 2, resumed.log()[-3000:]
    log = resumed.log()
    assert 'Traceback' not in log
    assert 'key storage/reward missing' in log and 'no intact replay snapshot' in log, log
    assert {p.name: p.read_bytes() for p in ckpts.glob('replay*.npz')} == before
