"""The bag is the write-ahead log: with both kept replay snapshots corrupt, `train --resume`
rebuilds the replay's buffer from the run's bag instead of refusing or running empty, and
the run finishes with every step stored once (real nodes, real processes, real DDS)."""
from __future__ import annotations

import json
import os
import signal
import time

import numpy as np
import pytest

pytestmark = [pytest.mark.graph, pytest.mark.slow]

SMALL = ['--set', 'agent.batch_size=64', '--set', 'agent.hidden=[64,64]', '--no-progress']
FIELDS = ('obs', 'action', 'reward', 'next_obs', 'terminated', 'truncated')


def test_resume_with_both_snapshots_corrupt_rebuilds_the_buffer_from_the_bag(spawn, tmp_path):
    from rpe_core.bags import load_transitions
    from rpe_core.replay.rebuild import bag_parts

    out = tmp_path / 'run'
    ckpts = out / 'checkpoints'
    proc = spawn(['ros2', 'run', 'rpe_learner_node', 'train', '--algo', 'td3', '--buffer', 'rpe',
                  '--env', 'Hopper-v5', '--steps', '100000', '--start-steps', '300',
                  '--eval-every', '100000', '--eval-episodes', '1', '--seed', '5',
                  '--out', str(out), '--namespace', f'/rpe_rebuild_{os.getpid()}',
                  '--snapshot-period', '1', '--checkpoint-every', '200', *SMALL], name='train')
    deadline = time.monotonic() + 300
    while not (ckpts / 'replay.1.npz').exists() or not (ckpts / 'latest').exists():
        assert time.monotonic() < deadline and proc.alive(), proc.log()[-3000:]
        time.sleep(0.5)
    os.killpg(proc.popen.pid, signal.SIGINT)
    assert proc.popen.wait(90) == 130, proc.log()[-3000:]
    with np.load(ckpts / 'replay.npz', allow_pickle=False) as f:
        first = int(f['storage/inserts'])
    assert first >= 300
    for name in ('replay.npz', 'replay.1.npz'):        # both kept snapshots truncated
        path = ckpts / name
        path.write_bytes(path.read_bytes()[:path.stat().st_size // 3])

    steps = first + 300
    resumed = spawn(['ros2', 'run', 'rpe_learner_node', 'train', '--resume', str(out),
                     '--steps', str(steps), '--no-progress'], name='resume')
    assert resumed.popen.wait(400) == 0, resumed.log()[-3000:]
    assert 'Traceback' not in resumed.log()
    replay_log = (out / 'logs' / 'replay.log').read_text()
    for name in ('replay.npz', 'replay.1.npz'):
        assert f'snapshot refused: {ckpts / name}: unreadable' in replay_log, replay_log[-3000:]
    rebuilt = [line for line in replay_log.splitlines()
               if 'rebuilt the buffer from the bag' in line]
    assert len(rebuilt) == 1, replay_log[-3000:]
    assert f'{first} transitions of 1 sims' in rebuilt[0], rebuilt[0]
    assert 'priorities: the strategy\'s insert rule' in rebuilt[0], rebuilt[0]

    summary = json.loads((out / 'summary.json').read_text())
    assert summary['steps'] == steps, summary
    assert summary['lost_transitions'] == 0 and not any(summary['sim_lost'].values()), summary
    with np.load(ckpts / 'replay.npz', allow_pickle=False) as f:
        stored = {k: f[k] for k in f.files}
    assert int(stored['storage/inserts']) == steps
    rows = np.concatenate([stored['storage/obs'], stored['storage/action']], axis=1)
    assert len(np.unique(rows, axis=0)) == steps, 'a step stored twice'
    # The rebuilt rows are the bag's, in recorded order, then the resumed session's.
    parts = bag_parts(out / 'bag')
    assert len(parts) == 2, parts
    bag = [load_transitions(p, obs_dim=11, act_dim=3, with_priorities=False)[0] for p in parts]
    for f in FIELDS:
        np.testing.assert_array_equal(
            stored[f'storage/{f}'], np.concatenate([getattr(b, f) for b in bag]), err_msg=f)
    # The refused snapshots are kept aside, never overwritten.
    assert (ckpts / 'replay.npz.corrupt').exists() and (ckpts / 'replay.1.npz.corrupt').exists()
