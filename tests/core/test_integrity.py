"""Files checked and never trusted blindly: replay snapshots and agent checkpoints carry a
manifest (step, checksums); a truncated one, one with a key missing or a checksum
mismatch is refused with an error naming the file, set aside, and the previous one used."""
from __future__ import annotations

import json
import zipfile

import numpy as np
import pytest
import torch

from rpe_core import integrity
from rpe_core.training.checkpoint import list_checkpoints, load_checkpoint, save_checkpoint
from rpe_core.integrity import CorruptFile
from rpe_core.replay.api import TransitionBatch
from rpe_core.replay.server import ReplayServer


def _server(steps: int, seed: int = 0) -> ReplayServer:
    server = ReplayServer(1000, 'per', seed=seed, obs_dim=3, act_dim=2)
    rng = np.random.default_rng(seed)
    n = steps
    batch = TransitionBatch(rng.normal(size=(n, 3)).astype(np.float32),
                            rng.uniform(-1, 1, (n, 2)).astype(np.float32),
                            rng.normal(size=n).astype(np.float32),
                            rng.normal(size=(n, 3)).astype(np.float32),
                            np.zeros(n, np.float32), np.zeros(n, np.float32))
    server.insert('/sim', 0, batch, epoch=1)
    return server


def _rewrite_without(path, key):
    with np.load(path, allow_pickle=False) as f:
        state = {k: f[k] for k in f.files if k != key}
    with open(path, 'wb') as fh:
        np.savez(fh, **state)


def test_a_snapshot_carries_its_step_and_a_checksum_per_entry(tmp_path):
    path = tmp_path / 'replay.npz'
    _server(40).snapshot(str(path))
    state, manifest = integrity.read_npz(path)
    assert manifest['step'] == 40 and manifest['format'] == 1
    assert set(manifest['sha256']) == set(state) and 'storage/obs' in state


@pytest.mark.parametrize('damage, says', [
    ('truncate', 'unreadable'),
    ('drop_key', 'key storage/reward missing'),
    ('flip', 'checksum mismatch in storage/obs'),
    ('no_manifest', 'no manifest'),
])
def test_a_corrupt_snapshot_is_refused_naming_the_file(tmp_path, damage, says):
    path = tmp_path / 'replay.npz'
    _server(40).snapshot(str(path))
    if damage == 'truncate':
        path.write_bytes(path.read_bytes()[:len(path.read_bytes()) // 2])
    elif damage == 'drop_key':
        with np.load(path, allow_pickle=False) as f:
            state = {k: f[k] for k in f.files if k != 'storage/reward'}
        with open(path, 'wb') as fh:
            np.savez(fh, **state)
    elif damage == 'flip':   # rewritten with a changed value: the zip CRCs are right
        with np.load(path, allow_pickle=False) as f:
            state = {k: f[k] for k in f.files}
        state['storage/obs'][3, 1] += 1.0
        with open(path, 'wb') as fh:
            np.savez(fh, **state)
    else:
        _rewrite_without(path, integrity.MANIFEST_KEY)
    with pytest.raises(CorruptFile) as err:
        integrity.read_npz(path)
    assert str(path) in str(err.value) and says in str(err.value), str(err.value)
    assert '\n' not in str(err.value)


def test_the_previous_snapshot_is_kept_and_used_when_the_newest_is_corrupt(tmp_path):
    path = tmp_path / 'replay.npz'
    server = _server(40)
    server.snapshot(str(path))
    server.insert('/sim', 40, epoch=1, batch=TransitionBatch(*(np.asarray(getattr(server.buffer.storage, f)
                                                           [:10]) for f in
                                                ('obs', 'action', 'reward', 'next_obs',
                                                 'terminated', 'truncated'))))
    server.snapshot(str(path))
    previous = integrity.previous_path(path)
    assert integrity.read_npz(previous)[1]['step'] == 40
    assert integrity.read_npz(path)[1]['step'] == 50
    path.write_bytes(path.read_bytes()[:1000])   # the newest, truncated
    corrupt_bytes = path.read_bytes()
    refused = []
    restored = ReplayServer(1000, 'per', obs_dim=3, act_dim=2)
    used = restored.restore_newest(str(path), lambda exc, moved: refused.append((exc, moved)))
    assert used == str(previous) and restored.received == 40
    assert restored.ledgers['/sim'].next_seq == 40
    assert len(refused) == 1 and str(path) in str(refused[0][0])
    moved = refused[0][1]
    assert moved.name == 'replay.npz.corrupt' and moved.read_bytes() == corrupt_bytes
    # The next snapshot neither overwrites the corrupt file nor the one restored.
    restored.snapshot(str(path))
    assert moved.read_bytes() == corrupt_bytes
    assert integrity.read_npz(previous)[1]['step'] == 40
    assert integrity.read_npz(path)[1]['step'] == 40


def test_no_intact_snapshot_raises_and_none_at_all_is_none(tmp_path):
    path = tmp_path / 'replay.npz'
    server = ReplayServer(1000, 'per', obs_dim=3, act_dim=2)
    assert server.restore_newest(str(path)) is None
    _server(40).snapshot(str(path))
    _rewrite_without(path, 'storage/obs')
    with pytest.raises(CorruptFile):
        server.restore_newest(str(path))
    assert (tmp_path / 'replay.npz.corrupt').exists() and not path.exists()


def _other_dims_server(steps: int) -> ReplayServer:
    server = ReplayServer(1000, 'per', obs_dim=3, act_dim=1)
    server.insert('/sim', 0, TransitionBatch(
        np.ones((steps, 3), np.float32), np.zeros((steps, 1), np.float32),
        np.ones(steps, np.float32), np.ones((steps, 3), np.float32),
        np.zeros(steps, np.float32), np.zeros(steps, np.float32)), epoch=1)
    return server


def test_a_snapshot_of_other_dims_is_refused_like_a_corrupt_one(tmp_path):
    """Its checksums are right, but it is not this replay's buffer: refused naming the
    dims, set aside, and the previous one used; with no other, no intact snapshot."""
    path = tmp_path / 'replay.npz'
    _server(40).snapshot(str(path))                # (3, 2): becomes the previous one
    _other_dims_server(30).snapshot(str(path))     # (3, 1), checksums valid
    other_bytes = path.read_bytes()
    refused = []
    restored = ReplayServer(1000, 'per', obs_dim=3, act_dim=2)
    used = restored.restore_newest(str(path), lambda exc, moved: refused.append((exc, moved)))
    assert restored.dims == (3, 2), 'a snapshot of other dims resized the replay'
    assert used == str(integrity.previous_path(path)) and restored.received == 40
    assert len(refused) == 1
    assert str(refused[0][0]) == f'{path}: obs/act dims (3, 1), this replay takes (3, 2)'
    assert refused[0][1].name == 'replay.npz.corrupt'
    assert refused[0][1].read_bytes() == other_bytes
    # The only snapshot of other dims: none intact (the node then rebuilds from the bag).
    alone = tmp_path / 'alone' / 'replay.npz'
    alone.parent.mkdir()
    _other_dims_server(30).snapshot(str(alone))
    server = ReplayServer(1000, 'per', obs_dim=3, act_dim=2)
    with pytest.raises(CorruptFile, match=r'dims \(3, 1\)'):
        server.restore_newest(str(alone))
    assert server.dims == (3, 2) and server.received == 0
    assert (alone.parent / 'replay.npz.corrupt').exists() and not alone.exists()
    with pytest.raises(CorruptFile, match=r'dims \(3, 1\)'):   # restore() checks alike
        server.restore(str(alone.parent / 'replay.npz.corrupt'))
    # A replay not sized yet takes the snapshot's dims.
    unsized = ReplayServer(1000, 'per')
    unsized.restore(str(alone.parent / 'replay.npz.corrupt'))
    assert unsized.dims == (3, 1)


def test_train_resume_counts_the_snapshot_the_replay_restores(tmp_path, capsys):
    """train --resume takes its step count from the snapshot the replay will restore: a
    newest one of other dims is refused by both (the same check), and both fall back to
    the previous one; with no other, train has no intact snapshot to resume from."""
    from rpe_core.training.run_dir import CHECKPOINTS, REPLAY_FILE
    from rpe_learner_node.stack.summary import saved_inserts

    def stored(steps, act_dim):          # no rate limit: every step is in storage
        server = ReplayServer(1000, 'uniform', obs_dim=3, act_dim=act_dim,
                              samples_per_insert=0.0)
        server.insert('/sim', 0, TransitionBatch(
            np.ones((steps, 3), np.float32), np.zeros((steps, act_dim), np.float32),
            np.ones(steps, np.float32), np.ones((steps, 3), np.float32),
            np.zeros(steps, np.float32), np.zeros(steps, np.float32)), epoch=1)
        return server

    out = tmp_path / 'run'
    path = out / CHECKPOINTS / REPLAY_FILE
    path.parent.mkdir(parents=True)
    stored(40, 2).snapshot(str(path))              # (3, 2): becomes the previous one
    stored(30, 1).snapshot(str(path))              # (3, 1), checksums valid
    previous = integrity.previous_path(path)
    assert saved_inserts(out, None, (3, 2)) == 40
    assert 'train: ERROR: snapshot refused: ' in capsys.readouterr().err
    replay = ReplayServer(1000, 'uniform', obs_dim=3, act_dim=2)
    assert replay.restore_newest(str(path)) == str(previous)
    alone = tmp_path / 'alone'
    (alone / CHECKPOINTS).mkdir(parents=True)
    stored(30, 1).snapshot(str(alone / CHECKPOINTS / REPLAY_FILE))
    with pytest.raises(ValueError, match=r'no intact replay snapshot .*dims \(3, 1\)'):
        saved_inserts(alone, None, (3, 2))


def test_a_durable_write_leaves_no_temporary_file(tmp_path):
    path = tmp_path / 'x.npz'
    integrity.save_npz(path, {'a': np.arange(3)}, 7)
    assert sorted(p.name for p in tmp_path.iterdir()) == ['x.npz']
    assert zipfile.is_zipfile(path)


# --------------------------------------------------------------------------- checkpoints
def _save(run, step, value):
    return save_checkpoint(run, step, {'w': torch.full((3,), float(value))}, None,
                           {'updates': step})


def test_a_checkpoint_has_a_manifest_of_every_file(tmp_path):
    path = _save(tmp_path, 100, 1)
    manifest = json.loads((path / 'manifest.json').read_text())
    assert manifest['step'] == 100
    assert set(manifest['sha256']) == {'agent.pt', 'torch.pt', 'state.json'}


@pytest.mark.parametrize('damage', ['truncate', 'delete', 'flip'])
def test_a_corrupt_checkpoint_is_refused_and_the_previous_one_used(tmp_path, damage):
    _save(tmp_path, 100, 1)
    newest = _save(tmp_path, 200, 2)
    agent = newest / 'agent.pt'
    if damage == 'truncate':
        agent.write_bytes(agent.read_bytes()[:20])
    elif damage == 'delete':
        agent.unlink()
    else:
        data = bytearray(agent.read_bytes())
        data[-30] ^= 0xFF
        agent.write_bytes(bytes(data))
    refused = []
    ckpt = load_checkpoint(tmp_path, on_refused=lambda exc, moved: refused.append((exc, moved)))
    assert ckpt.step == 100 and float(ckpt.agent_state['w'][0]) == 1.0
    assert len(refused) == 1 and str(newest) in str(refused[0][0])
    assert refused[0][1].name == 'step_200.corrupt' and refused[0][1].is_dir()
    # Saving again (even at the refused step) and pruning never touch the set-aside one.
    _save(tmp_path, 200, 3)
    _save(tmp_path, 300, 4)
    assert (tmp_path / 'checkpoints' / 'step_200.corrupt').is_dir()
    assert [s for s, _ in list_checkpoints(tmp_path)] == [200, 300]


def test_every_checkpoint_corrupt_raises_instead_of_starting_fresh(tmp_path, capsys):
    path = _save(tmp_path, 100, 1)
    (path / 'manifest.json').unlink()
    with pytest.raises(CorruptFile, match='no intact checkpoint'):
        load_checkpoint(tmp_path)
    assert 'ERROR: checkpoint refused' in capsys.readouterr().err
    with pytest.raises(FileNotFoundError):
        load_checkpoint(tmp_path / 'elsewhere')


def test_counters_travel_with_the_snapshot(tmp_path):
    """Loss, declared loss, duplicates and the caller's rejection counts add up across
    a restart from the snapshot instead of starting again at 0."""
    path = tmp_path / 'replay.npz'
    server = _server(40)
    storage = server.buffer.storage
    again = TransitionBatch(*(np.asarray(getattr(storage, f)[:10]) for f in
                              ('obs', 'action', 'reward', 'next_obs', 'terminated', 'truncated')))
    server.insert('/sim', 30, again, epoch=1)                    # 10 duplicates
    server.insert('/sim', 45, again, epoch=1, declared_lost=5)   # 5 declared lost
    assert (server.counters.duplicate_transitions, server.counters.lost_transitions) == (10, 5)
    server.snapshot(str(path), {'rejected_transitions': 3})
    restored = ReplayServer(1000, 'per', obs_dim=3, act_dim=2)
    restored.restore_newest(str(path))
    assert restored.counters == server.counters
    assert restored.restored_counters == {'rejected_transitions': 3}


def _rewrite_manifest(path, edit):
    manifest = json.loads((path / 'manifest.json').read_text())
    edit(manifest['sha256'])
    (path / 'manifest.json').write_text(json.dumps(manifest))


@pytest.mark.parametrize('edit, says', [
    (lambda files: files.pop('agent.pt'), 'agent.pt not listed'),
    (lambda files: files.update({'../escape': '0' * 64}), 'not a file of this directory'),
])
def test_a_manifest_must_list_exactly_the_checkpoints_files(tmp_path, edit, says):
    """A manifest that leaves out agent.pt would leave the weights unchecked (here
    replaced by other ones): refused like a checksum mismatch, and the previous one used."""
    _save(tmp_path, 100, 1)
    newest = _save(tmp_path, 200, 2)
    torch.save({'w': torch.full((3,), 99.0)}, newest / 'agent.pt')
    _rewrite_manifest(newest, edit)
    refused = []
    ckpt = load_checkpoint(tmp_path, on_refused=lambda exc, moved: refused.append(str(exc)))
    assert ckpt.step == 100 and float(ckpt.agent_state['w'][0]) == 1.0
    assert len(refused) == 1 and says in refused[0]


@pytest.mark.parametrize('failure', [OSError(5, 'Input/output error'), MemoryError()])
def test_a_failure_that_is_not_the_checkpoints_sets_nothing_aside(tmp_path, monkeypatch,
                                                                  failure):
    """A read error or no memory says nothing about the checkpoint: raised, naming it,
    and every checkpoint stays where it is (none quarantined, none skipped)."""
    import rpe_core.training.checkpoint as checkpoint
    _save(tmp_path, 100, 1)
    newest = _save(tmp_path, 200, 2)

    def load(*args, **kwargs):
        raise failure
    monkeypatch.setattr(checkpoint.torch, 'load', load)
    raised = checkpoint.CheckpointUnreadable if isinstance(failure, OSError) else MemoryError
    with pytest.raises(raised, match=f'checkpoint {newest}') as info:
        load_checkpoint(tmp_path)
    assert not isinstance(info.value, FileNotFoundError)   # never "no checkpoint: start fresh"
    assert [s for s, _ in list_checkpoints(tmp_path)] == [100, 200]
    assert not list((tmp_path / 'checkpoints').glob('*.corrupt*'))


def test_intact_bytes_of_another_format_are_refused(tmp_path):
    _save(tmp_path, 100, 1)
    newest = _save(tmp_path, 200, 2)
    (newest / 'state.json').write_text('[1, 2]')          # JSON, but not a state
    _rewrite_manifest(newest, lambda files: files.update(
        {'state.json': integrity.sha256_file(newest / 'state.json')}))
    refused = []
    assert load_checkpoint(tmp_path, on_refused=lambda exc, moved: refused.append(moved)
                           ).step == 100
    assert [p.name for p in refused] == ['step_200.corrupt']
