"""Full training checkpoints: ``RUN/checkpoints/step_<N>/`` plus a ``latest`` pointer.

Contents of ``step_<N>/``:

- ``agent.pt``    the agent's ``state_dict()`` (networks, optimisers, counters) — torch.save
- ``torch.pt``    torch RNG states (CPU, and CUDA when available) — torch.save
- ``buffer.npz``  the replay buffer incl. priorities / strategy state, via ``buffer.save()``
                  (numpy npz, no pickle)
- ``state.json``  everything else: step counters, numpy ``Generator`` bit-generator
                  state, Python ``random`` state, the env's ``np_random`` state, episode
                  state, log accumulators. JSON, because PCG64 states are 128-bit ints.
- ``manifest.json`` the step and the SHA-256 of every file above (``rpe_core.integrity``)

Loading uses ``torch.load(..., weights_only=True)`` only, and ``np.load(allow_pickle=False)``
inside the buffer. Writes are atomic: everything goes to a hidden temporary directory
that is renamed to ``step_<N>`` when complete, and ``latest`` (a text file holding
``step_<N>``) is replaced atomically afterwards, so a crash mid-save leaves the previous
checkpoint intact and ``latest`` valid; every file and directory is fsynced before the
rename that publishes it. Older checkpoints beyond ``keep`` are pruned.

Nothing is trusted blindly: ``load_checkpoint`` of a run checks the manifest of the
newest checkpoint first; one that fails (a file truncated or missing, a checksum
mismatch, no manifest, a manifest that does not list exactly the files above, bytes
that do not load) is refused with an ERROR naming the file, set aside as
``step_<N>.corrupt`` (never overwritten or pruned), and the previous one is used. When
every checkpoint is refused it raises ``CorruptFile``, so a caller never starts fresh
over a corrupt one. A failure that is not the checkpoint's (out of memory, a read error
such as EIO) sets nothing aside: it is raised (``CheckpointUnreadable``, an OSError, or
MemoryError) naming the checkpoint.
"""
from __future__ import annotations

import io
import json
import os
import pickle
import re
import shutil
import sys
from dataclasses import dataclass, field
from pathlib import Path

import torch

from ..disk import writing
from ..integrity import CorruptFile, fsync_dir, quarantine, verify_dir, write_dir_manifest
from .run_dir import CHECKPOINTS, KEEP_CHECKPOINTS

LATEST = 'latest'
# What a checkpoint holds: its manifest must list exactly these (buffer.npz: rpe-train's)
CHECKPOINT_FILES = ('agent.pt', 'torch.pt', 'state.json')
OPTIONAL_FILES = ('buffer.npz',)
_STEP_RE = re.compile(r'^step_(\d+)$')


@dataclass
class Checkpoint:
    path: Path
    step: int
    agent_state: dict
    torch_state: dict
    state: dict = field(default_factory=dict)

    @property
    def buffer_path(self) -> Path:
        return self.path / 'buffer.npz'


def checkpoints_dir(run_path) -> Path:
    return Path(run_path) / CHECKPOINTS


def torch_rng_state() -> dict:
    out = {'cpu': torch.get_rng_state()}
    if torch.cuda.is_available() and torch.cuda.is_initialized():
        out['cuda'] = torch.cuda.get_rng_state_all()
    return out


def set_torch_rng_state(state: dict) -> None:
    if 'cpu' in state:
        torch.set_rng_state(state['cpu'])
    if 'cuda' in state and torch.cuda.is_available():
        try:
            torch.cuda.set_rng_state_all(state['cuda'])
        except Exception:  # different GPU count: not exactly reproducible anyway
            pass


def list_checkpoints(run_path) -> list[tuple[int, Path]]:
    d = checkpoints_dir(run_path)
    if not d.is_dir():
        return []
    out = []
    for p in d.iterdir():
        m = _STEP_RE.match(p.name)
        if m and p.is_dir():
            out.append((int(m.group(1)), p))
    return sorted(out)


def latest_checkpoint(run_path) -> Path | None:
    """The checkpoint that ``latest`` points at (or the highest step if it is missing)."""
    d = checkpoints_dir(run_path)
    ptr = d / LATEST
    if ptr.is_file():
        name = ptr.read_text().strip()
        if _STEP_RE.match(name) and (d / name / 'state.json').is_file():
            return d / name
    found = [p for _, p in list_checkpoints(run_path) if (p / 'state.json').is_file()]
    return found[-1] if found else None


def non_finite_tensors(state, prefix: str = '') -> list[str]:
    """Paths ('actor/net.0.weight', ...) of the floating tensors in a (nested) state dict
    that hold NaN or inf."""
    found = []
    if isinstance(state, dict):
        for key, value in state.items():
            found += non_finite_tensors(value, f'{prefix}{key}/')
    elif isinstance(state, (list, tuple)):
        for i, value in enumerate(state):
            found += non_finite_tensors(value, f'{prefix}{i}/')
    elif isinstance(state, torch.Tensor) and state.is_floating_point() and \
            not bool(torch.isfinite(state).all()):
        found.append(prefix.rstrip('/'))
    return found


def _torch_save(obj, path: Path) -> None:
    buf = io.BytesIO()
    torch.save(obj, buf)
    with open(path, 'wb') as fh:
        fh.write(buf.getbuffer())


def save_checkpoint(run_path, step: int, agent_state: dict, buffer, state: dict,
                    keep: int = KEEP_CHECKPOINTS) -> Path:
    """Write ``RUN/checkpoints/step_<step>/`` atomically and point ``latest`` at it.
    Non-finite weights are never saved: ValueError naming them, nothing written."""
    bad = non_finite_tensors(agent_state)
    if bad:
        raise ValueError(f'checkpoint step_{int(step)} not saved: non-finite values in '
                         f'{", ".join(bad[:3])}' + (f' and {len(bad) - 3} more' if len(bad) > 3
                                                    else ''))
    d = checkpoints_dir(run_path)
    name = f'step_{int(step)}'
    final = d / name
    tmp = d / f'.tmp_{name}_{os.getpid()}'
    previous = latest_checkpoint(run_path) if d.is_dir() else None
    durable = f'the previous checkpoint, {previous}' if previous else 'no checkpoint yet'
    # A full disk is a DiskError naming the file (torch.save's own writer says only "file
    # write failed", so it serializes to memory); the partial directory is removed.
    with writing(final, durable):
        try:
            d.mkdir(parents=True, exist_ok=True)
            if tmp.exists():
                shutil.rmtree(tmp)
            tmp.mkdir()
            _torch_save(agent_state, tmp / 'agent.pt')
            _torch_save(torch_rng_state(), tmp / 'torch.pt')
            if buffer is not None:
                buffer.save(str(tmp / 'buffer.npz'))
            payload = dict(state)
            payload['step'] = int(step)
            payload['format'] = 1
            with open(tmp / 'state.json', 'w') as fh:
                json.dump(payload, fh)
            write_dir_manifest(tmp, step)   # fsyncs every file, the manifest and the directory
        except OSError:
            shutil.rmtree(tmp, ignore_errors=True)
            raise
    if final.exists():
        try:
            verify_dir(final, CHECKPOINT_FILES, OPTIONAL_FILES)
        except CorruptFile:   # never overwrite a refused checkpoint: set it aside
            quarantine(final)
    if final.exists():
        old = d / f'.old_{name}_{os.getpid()}'
        os.rename(final, old)
        os.rename(tmp, final)
        shutil.rmtree(old, ignore_errors=True)
    else:
        os.rename(tmp, final)
    fsync_dir(d)
    ptr_tmp = d / f'.{LATEST}.tmp'
    with writing(d / LATEST, f'{final} (complete; {LATEST} still names {durable})'), \
            open(ptr_tmp, 'w') as fh:
        fh.write(name + '\n')
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(ptr_tmp, d / LATEST)
    fsync_dir(d)
    if keep and keep > 0:
        for s, p in list_checkpoints(run_path)[:-keep]:
            if p != final:
                shutil.rmtree(p, ignore_errors=True)
    return final


def _report_refused(exc: CorruptFile, moved: Path) -> None:
    print(f'ERROR: checkpoint refused: {exc}; kept as {moved}', file=sys.stderr, flush=True)


# Intact bytes that do not load as a checkpoint: a format mismatch, so the checkpoint is
# refused and set aside. Anything else (no memory, a read error) says nothing about it.
_FORMAT_ERRORS = (ValueError, KeyError, TypeError, AttributeError, EOFError, RuntimeError,
                  pickle.UnpicklingError)


class CheckpointUnreadable(OSError):
    """A checkpoint that could not be read (EIO, ...): not refused, not set aside."""


def _load_dir(path: Path, map_location) -> Checkpoint:
    """One checkpoint directory, checked against its manifest first. CorruptFile for a
    hash or format mismatch; a failure that is not the checkpoint's (out of memory, a
    read error) is raised as CheckpointUnreadable or MemoryError naming it."""
    try:
        verify_dir(path, CHECKPOINT_FILES, OPTIONAL_FILES)
        with open(path / 'state.json') as fh:
            state = json.load(fh)
        agent_state = torch.load(path / 'agent.pt', map_location=map_location,
                                 weights_only=True)
        torch_state = torch.load(path / 'torch.pt', map_location='cpu', weights_only=True)
        step = int(state['step'])
    except CorruptFile:
        raise
    except (MemoryError, torch.OutOfMemoryError) as exc:
        raise MemoryError(f'checkpoint {path}: out of memory while loading it ({exc}); '
                          'not set aside') from exc
    except OSError as exc:
        raise CheckpointUnreadable(exc.errno, f'checkpoint {path}: cannot be read '
                                   f'({exc.strerror or exc}); not set aside: the disk may '
                                   'be at fault, not the checkpoint') from exc
    except _FORMAT_ERRORS as exc:   # intact bytes that still do not load
        raise CorruptFile(path, f'unloadable ({type(exc).__name__}: {exc})'[:300]) from None
    return Checkpoint(path=path, step=step, agent_state=agent_state,
                      torch_state=torch_state, state=state)


def load_checkpoint(path, map_location='cpu', on_refused=_report_refused) -> Checkpoint:
    """Load a checkpoint directory, or the newest intact checkpoint of a run directory
    (``latest`` first, then by step, newest first). In a run directory a refused one goes
    to ``on_refused(CorruptFile, moved_to)`` (default: an ERROR on stderr) and is renamed
    to step_<N>.corrupt; CorruptFile when none is intact, FileNotFoundError when there
    is none."""
    path = Path(path)
    if (path / 'state.json').is_file():
        return _load_dir(path, map_location)
    candidates = [p for _, p in reversed(list_checkpoints(path))]
    latest = latest_checkpoint(path)
    if latest in candidates:
        candidates.remove(latest)
        candidates.insert(0, latest)
    if not candidates:
        raise FileNotFoundError(f'no checkpoint in {path} (expected '
                                f'{checkpoints_dir(path)}/step_<N>/)')
    refused = None
    for candidate in candidates:
        try:
            return _load_dir(candidate, map_location)
        except CorruptFile as exc:
            refused = exc
            moved = quarantine(candidate)
            if on_refused is not None:
                on_refused(exc, moved)
    raise CorruptFile(checkpoints_dir(path), f'no intact checkpoint ({len(candidates)} '
                      f'refused; the last: {refused})')
