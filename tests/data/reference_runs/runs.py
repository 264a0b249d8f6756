"""The stored reference runs: name -> rpe-train arguments (without --out).

``python tests/data/reference_runs/runs.py`` (inside ``scripts/with-env``) rewrites every
NAME/ directory here from the code checked out; tests/core/test_reference_runs.py reruns
each command and requires the same eval.csv and train.csv, value for value, apart from
the timing columns in ``TIMING_COLUMNS``.
"""
from __future__ import annotations

import shutil
import sys
import tempfile
from pathlib import Path

COMMON = ['--env', 'Pendulum-v1', '--steps', '2000', '--start-steps', '600',
          '--hidden', '32', '32', '--batch-size', '32', '--buffer-size', '3000',
          '--eval-every', '100', '--eval-episodes', '1', '--checkpoint-every', '500',
          '--threads', '1', '--no-progress']

RUNS = {
    'td3_rpe': ['--algo', 'td3', '--buffer', 'rpe', '--seed', '3', *COMMON],
    'td3_per': ['--algo', 'td3', '--buffer', 'per', '--seed', '4', *COMMON],
    'sac_entropy_rpe': ['--algo', 'sac', '--buffer', 'entropy_rpe', '--seed', '5', *COMMON],
    # two seeds trained batched (SeedBatchedTD3) in one process: OUT/seed_1, OUT/seed_2
    'td3_rpe_seeds': ['--algo', 'td3', '--buffer', 'rpe', '--seeds', '1', '2', *COMMON],
}

CSV_FILES = ('eval.csv', 'train.csv')
TIMING_COLUMNS = ('wall_time', 'steps_per_s', 'updates_per_s')


def run_dirs(out: Path) -> list[Path]:
    """The single-seed run directories under one run's --out (itself, or its seed_<k>/)."""
    seeds = sorted(out.glob('seed_*'))
    return seeds if seeds else [out]


def run(name: str, out: Path) -> int:
    from rpe_core.cli.train import main
    return main([*RUNS[name], '--out', str(out)])


def regenerate(here: Path) -> None:
    for name in RUNS:
        with tempfile.TemporaryDirectory() as tmp:
            out = Path(tmp) / name
            if run(name, out) != 0:
                raise SystemExit(f'{name}: rpe-train failed')
            dest = here / name
            shutil.rmtree(dest, ignore_errors=True)
            for d in run_dirs(out):
                target = dest / d.relative_to(out)
                target.mkdir(parents=True, exist_ok=True)
                for f in CSV_FILES:
                    shutil.copy(d / f, target / f)


if __name__ == '__main__':
    regenerate(Path(__file__).resolve().parent)
    sys.exit(0)
