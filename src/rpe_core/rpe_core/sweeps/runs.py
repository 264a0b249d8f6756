"""The sweep's grid: one ``Run`` per (env, algo, buffer, seed), where it writes, and what
state its run directory is in (done, resumable, to restart, new)."""
from __future__ import annotations

import dataclasses
import json
import os
import time
from pathlib import Path

from ..training.run_dir import CHECKPOINTS, RunDir, holds_run
from ..training.seeds import SEED_DIR


@dataclasses.dataclass(frozen=True)
class Run:
    env: str
    algo: str
    buffer: str
    seed: int

    @property
    def group(self) -> str:
        return f'{self.env} {self.algo}/{self.buffer}'

    def group_path(self, out: Path) -> Path:
        return Path(out) / self.env.replace('/', '_') / f'{self.algo}-{self.buffer}'

    def path(self, out: Path) -> Path:
        return self.group_path(out) / SEED_DIR.format(self.seed)


def grid(envs, algos, buffers, seeds) -> list[Run]:
    """Seed-major order: the first seeds of every group come first, so a grid cut short
    still has comparable columns."""
    return [Run(e, a, b, s) for s in seeds for e in envs for a in algos for b in buffers]


def finished_steps(run_dir: Path) -> int | None:
    """Steps of a finished run (its summary.json), or None."""
    try:
        s = json.loads((Path(run_dir) / RunDir.SUMMARY).read_text())
    except (OSError, ValueError):
        return None
    if s.get('interrupted'):
        return None
    return int(s.get('steps', 0))


def has_checkpoint(run_dir: Path) -> bool:
    d = Path(run_dir) / CHECKPOINTS
    return d.is_dir() and any(d.iterdir())


def run_state(run_dir: Path, steps: int) -> str:
    """'done' (finished with >= steps), 'resume' (a run with a checkpoint is there),
    'restart' (a run that never reached a checkpoint) or 'new'."""
    done = finished_steps(run_dir)
    if done is not None and done >= steps:
        return 'done'
    run_dir = Path(run_dir)
    if (run_dir / RunDir.CONFIG).is_file() and has_checkpoint(run_dir):
        return 'resume'
    if (run_dir / RunDir.CONFIG).exists() or holds_run(run_dir):
        return 'restart'
    return 'new'


def set_aside(run_dir: Path, out: Path) -> Path:
    """Move a run that has nothing to resume from to OUT/.partial/... (kept, for its logs;
    rpe-report ignores dot-directories) so the run can start over in its own place."""
    rel = Path(run_dir).resolve().relative_to(Path(out).resolve())
    dest = Path(out) / '.partial' / f'{rel}-{time.strftime("%Y%m%d-%H%M%S")}'
    n = 0
    while dest.exists():
        n += 1
        dest = dest.with_name(f'{dest.name}-{n}')
    dest.parent.mkdir(parents=True, exist_ok=True)
    os.replace(run_dir, dest)
    return dest


def run_progress(run_dir: Path, steps: int) -> float:
    """Fraction of ``steps`` in the run's train.csv (its last row's step)."""
    try:
        with open(Path(run_dir) / RunDir.TRAIN, 'rb') as fh:
            fh.seek(0, os.SEEK_END)
            fh.seek(max(0, fh.tell() - 4096))
            last = fh.read().decode(errors='replace').strip().splitlines()[-1]
        return min(1.0, float(last.split(',')[0]) / steps)
    except (OSError, IndexError, ValueError):
        return 0.0
