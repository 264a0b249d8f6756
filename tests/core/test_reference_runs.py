"""Every stored reference run (tests/data/reference_runs) reproduces bit for bit.

Each run is rerun with the code under test; its eval.csv and train.csv must hold the same
columns and rows with every value equal (floats compared exactly, NaN equal to NaN),
the timing columns aside. A change that alters any result -- an RNG draw moved, an
operation reordered in the loss -- fails here. Each run is its own process under
``runs.PORTABLE_NUMERICS``, so that the same kernels run on every x86-64 CPU (README.md).
"""
from __future__ import annotations

import csv
import importlib.util
import math
from pathlib import Path

import pytest

HERE = Path(__file__).resolve().parents[1] / 'data' / 'reference_runs'
_spec = importlib.util.spec_from_file_location('reference_runs', HERE / 'runs.py')
refs = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(refs)


def _rows(path: Path) -> tuple[list[str], list[dict]]:
    with open(path, newline='') as f:
        reader = csv.DictReader(f)
        cols = [c for c in reader.fieldnames if c not in refs.TIMING_COLUMNS]
        return cols, [{c: r[c] for c in cols} for r in reader]


def _same(a: str, b: str) -> bool:
    if a == b:
        return True
    try:
        x, y = float(a), float(b)
    except ValueError:
        return False
    return x == y or (math.isnan(x) and math.isnan(y))


@pytest.mark.skipif(not refs.PORTABLE_MACHINE,
                    reason='the stored reference runs hold x86-64 results')
@pytest.mark.parametrize('name', sorted(refs.RUNS))
def test_reference_run_is_bit_identical(name, tmp_path):
    out = tmp_path / name
    assert refs.run(name, out) == 0
    stored = HERE / name
    expected_dirs = refs.run_dirs(stored)
    got_dirs = refs.run_dirs(out)
    assert [d.relative_to(stored) for d in expected_dirs] == \
        [d.relative_to(out) for d in got_dirs]
    for exp_dir, got_dir in zip(expected_dirs, got_dirs):
        for fname in refs.CSV_FILES:
            exp_cols, exp = _rows(exp_dir / fname)
            got_cols, got = _rows(got_dir / fname)
            where = f'{name}/{exp_dir.relative_to(stored)}/{fname}'
            assert got_cols == exp_cols, f'{where}: columns differ'
            assert len(got) == len(exp), f'{where}: {len(got)} rows, expected {len(exp)}'
            for i, (g, e) in enumerate(zip(got, exp)):
                diff = {c: (g[c], e[c]) for c in exp_cols if not _same(g[c], e[c])}
                assert not diff, f'{where} row {i} (step {e.get("step")}): {diff}'
