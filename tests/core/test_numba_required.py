"""The replay-kernel tests fail, not skip, when numba is broken; only RPE_NO_NUMBA skips them.

Each case runs pytest on tests/core/test_replay_kernels.py in a subprocess. A broken numba
is a ``numba`` package that raises on import, put first on PYTHONPATH.
"""
import os
import subprocess
import sys
from pathlib import Path

KERNEL_TESTS = Path(__file__).with_name('test_replay_kernels.py')


def run_kernel_tests(tmp_path, **env):
    full = {k: v for k, v in os.environ.items() if k != 'RPE_NO_NUMBA'}
    full.update(env)
    return subprocess.run(
        [sys.executable, '-m', 'pytest', str(KERNEL_TESTS), '-q', '-p', 'no:cacheprovider',
         '-k', 'fast_path_is_active or gather', '-x'],
        capture_output=True, text=True, env=full, cwd=str(tmp_path), timeout=300)


def broken_numba(tmp_path) -> str:
    pkg = tmp_path / 'broken' / 'numba'
    pkg.mkdir(parents=True)
    (pkg / '__init__.py').write_text("raise ImportError('numba is broken on purpose')\n")
    return os.pathsep.join([str(tmp_path / 'broken'), os.environ.get('PYTHONPATH', '')])


def test_broken_numba_fails_the_kernel_tests(tmp_path):
    r = run_kernel_tests(tmp_path, PYTHONPATH=broken_numba(tmp_path))
    assert r.returncode == 1, r.stdout + r.stderr
    assert 'the numba fast path is missing (ImportError: numba is broken on purpose)' in r.stdout
    assert ' skipped' not in r.stdout.splitlines()[-1]


def test_only_the_explicit_opt_out_skips_them(tmp_path):
    r = run_kernel_tests(tmp_path, PYTHONPATH=broken_numba(tmp_path), RPE_NO_NUMBA='1')
    assert r.returncode == 0, r.stdout + r.stderr
    last = r.stdout.strip().splitlines()[-1]
    assert 'skipped' in last and 'passed' not in last and 'failed' not in last, last
