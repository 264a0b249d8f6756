"""Full training checkpoints: ``RUN/checkpoints/step_<N>/`` plus a ``latest`` pointer.

Contents of ``step_<N>/``:

- ``agent.pt``    the agent's ``state_dict()`` (networks, optimisers, counters) — torch.save
- ``torch.pt``    torch RNG states (CPU, and CUDA when available) — torch.save
- ``buffer.npz``  the replay buffer incl. priorities / strategy state, via ``buffer.save()``
                  (numpy npz, no pickle)
- ``state.json``  everything else: step counters, numpy ``Generator`` bit-generator
                  state, Python ``random`` state, the env's ``np_random`` state, episode
                  state, log accumulators. JSON, because PCG64 states are 128-bit ints.

Loading uses ``torch.load(..., weights_only=True)`` only, and ``np.load(allow_pickle=False)``
inside the buffer. Writes are atomic: everything goes to a hidden temporary directory
that is renamed to ``step_<N>`` when complete, and ``latest`` (a text file holding
``step_<N>``) is replaced atomically afterwards, so a crash mid-save leaves the previous
checkpoint intact and ``latest`` valid. Older checkpoints beyond ``keep`` are pruned.
"""
from __future__ import annotations

import json
import os
import re
import shutil
from dataclasses import dataclass, field
from pathlib import Path

import torch

from .run_dir import CHECKPOINTS, KEEP_CHECKPOINTS

LATEST = 'latest'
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


def _fsync_dir(path: Path) -> None:
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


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


def save_checkpoint(run_path, step: int, agent_state: dict, buffer, state: dict,
                    keep: int = KEEP_CHECKPOINTS) -> Path:
    """Write ``RUN/checkpoints/step_<step>/`` atomically and point ``latest`` at it."""
    d = checkpoints_dir(run_path)
    d.mkdir(parents=True, exist_ok=True)
    name = f'step_{int(step)}'
    final = d / name
    tmp = d / f'.tmp_{name}_{os.getpid()}'
    if tmp.exists():
        shutil.rmtree(tmp)
    tmp.mkdir()
    torch.save(agent_state, tmp / 'agent.pt')
    torch.save(torch_rng_state(), tmp / 'torch.pt')
    if buffer is not None:
        buffer.save(str(tmp / 'buffer.npz'))
    payload = dict(state)
    payload['step'] = int(step)
    payload['format'] = 1
    with open(tmp / 'state.json', 'w') as fh:
        json.dump(payload, fh)
        fh.flush()
        os.fsync(fh.fileno())
    _fsync_dir(tmp)
    if final.exists():
        old = d / f'.old_{name}_{os.getpid()}'
        os.rename(final, old)
        os.rename(tmp, final)
        shutil.rmtree(old, ignore_errors=True)
    else:
        os.rename(tmp, final)
    ptr_tmp = d / f'.{LATEST}.tmp'
    ptr_tmp.write_text(name + '\n')
    os.replace(ptr_tmp, d / LATEST)
    _fsync_dir(d)
    if keep and keep > 0:
        for s, p in list_checkpoints(run_path)[:-keep]:
            if p != final:
                shutil.rmtree(p, ignore_errors=True)
    return final


def load_checkpoint(path, map_location='cpu') -> Checkpoint:
    """Load a checkpoint directory, or the latest checkpoint of a run directory."""
    path = Path(path)
    if not (path / 'state.json').is_file():
        found = latest_checkpoint(path)
        if found is None:
            raise FileNotFoundError(f'no checkpoint in {path} (expected '
                                    f'{checkpoints_dir(path)}/step_<N>/)')
        path = found
    with open(path / 'state.json') as fh:
        state = json.load(fh)
    agent_state = torch.load(path / 'agent.pt', map_location=map_location, weights_only=True)
    torch_state = torch.load(path / 'torch.pt', map_location='cpu', weights_only=True)
    return Checkpoint(path=path, step=int(state['step']), agent_state=agent_state,
                      torch_state=torch_state, state=state)
