"""The numba kernels (replay/_kernels.py) against the numpy path: bit-identical results.

numba is in requirements.txt, so a missing or broken numba FAILS these tests (each one
names numba's import error); only the explicit opt-out ``RPE_NO_NUMBA=1`` skips them. Each
case runs the same operations twice, once with the kernels and once with the numpy code
(``_kernels.NUMBA`` switched off), with generators in the same state.
"""
import numpy as np
import pytest

from rpe_core.replay import _kernels
from rpe_core.replay.buffer import ReplayBuffer
from rpe_core.replay.storage import TransitionStorage
from rpe_core.replay.sum_tree import SumTree

pytestmark = pytest.mark.skipif(_kernels.OPTED_OUT, reason='RPE_NO_NUMBA is set: the numpy '
                                'path was asked for')


@pytest.fixture(autouse=True)
def fast_path_present():
    """Without the kernels every comparison below would compare numpy with numpy."""
    if not _kernels.NUMBA:
        pytest.fail(f'the numba fast path is missing ({_kernels.NUMBA_ERROR}); fix numba, or '
                    'set RPE_NO_NUMBA=1 to run on the numpy path on purpose', pytrace=False)


def test_fast_path_is_active():
    assert _kernels.NUMBA and _kernels.NUMBA_ERROR is None
    for kernel in ('descend', 'top_cumsum', 'update', 'all_valid', 'gather_rows'):
        assert callable(getattr(_kernels, kernel)), kernel

LAYOUTS = [dict(), dict(branching=2, top_max=2), dict(branching=4, top_max=8),
           dict(branching=16, top_max=16)]


def both(monkeypatch, fn):
    """(fn() with the kernels, fn() with numpy)."""
    fast = fn()
    with monkeypatch.context() as m:
        m.setattr(_kernels, 'NUMBA', False)
        slow = fn()
    return fast, slow


def tree_run(capacity, layout, steps=60, batch=64, stratified=False):
    rng = np.random.default_rng(capacity)
    tree = SumTree(capacity, **layout)
    out = []
    tree.update(np.arange(capacity), rng.random(capacity) * 3)
    for step in range(steps):
        idx = rng.integers(0, capacity, batch)          # with duplicates
        if step % 7 == 0:
            vals = 0.5                                  # scalar broadcast
        else:
            vals = rng.random(batch) * 10
            vals[rng.random(batch) < 0.1] = 0.0         # some emptied slots
        tree.update(idx, vals)
        if tree.total == 0:
            tree.update([0], [1.0])
        s_idx, s_val, s_tot = tree.sample_with_values(batch, rng, stratified=stratified)
        out.append((s_idx, s_val, s_tot, tree.total, tree.max_value))
    return tree, out


@pytest.mark.parametrize('layout', LAYOUTS)
@pytest.mark.parametrize('capacity', [1, 5, 37, 1000, 5000])
@pytest.mark.parametrize('stratified', [False, True])
def test_tree_kernels_match_numpy(monkeypatch, capacity, layout, stratified):
    (t1, r1), (t2, r2) = both(monkeypatch, lambda: tree_run(capacity, layout,
                                                               stratified=stratified))
    np.testing.assert_array_equal(t1._flat, t2._flat)       # every node, bit for bit
    for (i1, v1, s1, tot1, m1), (i2, v2, s2, tot2, m2) in zip(r1, r2):
        np.testing.assert_array_equal(i1, i2)
        np.testing.assert_array_equal(v1, v2)
        assert (s1, tot1, m1) == (s2, tot2, m2)
        assert i1.dtype == i2.dtype == np.int64


def test_large_tree_kernels_match_numpy(monkeypatch):
    (t1, r1), (t2, r2) = both(monkeypatch, lambda: tree_run(1_000_000, {}, steps=20,
                                                               batch=256))
    np.testing.assert_array_equal(t1._flat, t2._flat)
    for a, b in zip(r1, r2):
        np.testing.assert_array_equal(a[0], b[0])
        assert a[2:] == b[2:]


def test_rebuild_matches_incremental_bitwise():
    tree, _ = tree_run(5000, {})
    fresh = SumTree(5000)
    fresh.load_state_dict(tree.state_dict())
    np.testing.assert_array_equal(fresh._flat, tree._flat)


def test_update_semantics_match_numpy(monkeypatch):
    def run():
        tree = SumTree(10)
        tree.update([3, 5, 3, 3, 5], [1.0, 2.0, 7.0, 4.0, 9.0])
        tree.update([4, 4], [-1.0, 2.0])        # bad value overwritten: accepted
        tree.update([6, 6], [100.0, 1.0])       # max_value only sees kept values
        errors = []
        for idx, val in [([10], [1.0]), ([-1], [1.0]), ([1, 1], [2.0, np.nan]),
                         ([2], [np.inf]), ([0, 11], [-1.0, 1.0])]:
            with pytest.raises(ValueError) as e:
                tree.update(idx, val)
            errors.append(str(e.value))
        return tree._flat.copy(), tree.max_value, errors

    (f1, m1, e1), (f2, m2, e2) = both(monkeypatch, run)
    np.testing.assert_array_equal(f1, f2)
    assert m1 == m2 == 9.0
    assert e1 == e2


def test_gather_matches_numpy(monkeypatch):
    rng = np.random.default_rng(5)
    st = TransitionStorage(100, 17, 6)
    st.add(rng.standard_normal((100, 17)), rng.uniform(-1, 1, (100, 6)),
           rng.standard_normal(100), rng.standard_normal((100, 17)),
           rng.random(100) < 0.5, rng.random(100) < 0.5)
    for indices in [rng.integers(0, 100, 256), [3, -1, 99], np.arange(0)]:
        a, b = both(monkeypatch, lambda: st.get(indices))
        for name in ('obs', 'action', 'reward', 'next_obs', 'terminated', 'truncated'):
            x, y = getattr(a, name), getattr(b, name)
            assert x.dtype == y.dtype == np.float32 and x.flags.c_contiguous
            np.testing.assert_array_equal(x, y)
    for bad in ([100], [-101]):
        for use in (True, False):
            with monkeypatch.context() as m:
                m.setattr(_kernels, 'NUMBA', use)
                with pytest.raises(IndexError):
                    st.get(bad)


@pytest.mark.parametrize('name', ['rpe', 'la3p'])
def test_buffer_sample_matches_numpy(monkeypatch, name):
    def run():
        rng = np.random.default_rng(6)
        buf = ReplayBuffer(2000, 17, 6, name)
        buf.add(rng.standard_normal((2000, 17)), rng.uniform(-1, 1, (2000, 6)),
                rng.standard_normal(2000), rng.standard_normal((2000, 17)),
                np.zeros(2000, bool), np.zeros(2000, bool))
        out = []
        for _ in range(20):
            b = buf.sample(64, rng)
            buf.update_priorities(b.indices[:64], rng.uniform(0.1, 3, 64), b.generation)
            out.append((b.indices, b.weights, b.roles, b.data.obs, b.data.reward))
        return out

    for a, b in zip(*both(monkeypatch, run)):
        for x, y in zip(a, b):
            np.testing.assert_array_equal(x, y)
