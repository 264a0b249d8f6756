"""The stored reference runs: name -> rpe-train arguments (without --out).

``python tests/data/reference_runs/runs.py`` (inside ``scripts/with-env``) rewrites every
NAME/ directory here from the code checked out; tests/core/test_reference_runs.py reruns
each command and requires the same eval.csv and train.csv, value for value, apart from
the timing columns in ``TIMING_COLUMNS``.

Each run is its own process under ``PORTABLE_NUMERICS``: the libraries pick their kernels
by CPU (MKL takes AVX-512 paths on Intel and AVX2 paths on AMD; ATen and NumPy dispatch
by ISA), and the last bits of a result follow the kernel, so without these an Intel and
an AMD machine disagree from the first evaluation on.
"""
from __future__ import annotations

import os
import platform
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

PORTABLE_NUMERICS = {
    'MKL_CBWR': 'COMPATIBLE',            # MKL's reproducible code path, the same on every x86 CPU
    'ATEN_CPU_CAPABILITY': 'default',    # ATen's baseline kernels (no AVX2/AVX-512 build)
    'NPY_ENABLE_CPU_FEATURES': 'X86_V2',  # NumPy's baseline loops (no AVX2/AVX-512 dispatch)
    'NUMBA_CPU_NAME': 'generic',         # the replay kernels compiled for no particular CPU
    'ONEDNN_MAX_CPU_ISA': 'SSE41',
    'OMP_NUM_THREADS': '1',
    'MKL_NUM_THREADS': '1',
}
# The stored runs hold x86-64 results: other CPUs have other kernels altogether.
PORTABLE_MACHINE = platform.machine() in ('x86_64', 'AMD64')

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


RPE_TRAIN = (sys.executable, '-m', 'rpe_core.cli.train')    # this checkout's rpe-train


def run(name: str, out: Path, program: tuple[str, ...] = RPE_TRAIN) -> int:
    """Run ``name`` into ``out`` under PORTABLE_NUMERICS; ``program`` is the rpe-train to run
    (another checkout's, to make the references from the code before a change)."""
    env = {**os.environ, **PORTABLE_NUMERICS}
    return subprocess.run([*program, *RUNS[name], '--out', str(out)], env=env,
                          stdout=subprocess.DEVNULL).returncode


def regenerate(here: Path, program: tuple[str, ...] = RPE_TRAIN) -> None:
    for name in RUNS:
        with tempfile.TemporaryDirectory() as tmp:
            out = Path(tmp) / name
            if run(name, out, program) != 0:
                raise SystemExit(f'{name}: rpe-train failed')
            dest = here / name
            shutil.rmtree(dest, ignore_errors=True)
            for d in run_dirs(out):
                target = dest / d.relative_to(out)
                target.mkdir(parents=True, exist_ok=True)
                for f in CSV_FILES:
                    shutil.copy(d / f, target / f)


if __name__ == '__main__':
    # runs.py [RPE_TRAIN ...]: the rpe-train command to make them with (default: this checkout's)
    regenerate(Path(__file__).resolve().parent, tuple(sys.argv[1:]) or RPE_TRAIN)
    sys.exit(0)
