"""SumTree: sums, duplicate updates, proportional sampling (chi-square), rounding guard."""
import math

import numpy as np
import pytest

from rpe_core.replay.sum_tree import SumTree

def rebuilt(tree: SumTree) -> SumTree:
    fresh = SumTree(tree.capacity, tree.branching, tree.top_max)
    fresh.update(np.arange(tree.capacity), np.asarray(tree.leaves))
    return fresh


# Small branching/top_max force many levels even for small capacities.
LAYOUTS = [dict(), dict(branching=2, top_max=2), dict(branching=4, top_max=8)]


@pytest.mark.parametrize('layout', LAYOUTS)
def test_total_and_get(layout):
    tree = SumTree(37, **layout)
    values = np.arange(37, dtype=np.float64)
    tree.update(np.arange(37), values)
    assert tree.total == pytest.approx(values.sum())
    np.testing.assert_array_equal(tree.get([0, 5, 36]), [0.0, 5.0, 36.0])


@pytest.mark.parametrize('layout', LAYOUTS)
def test_proportional_sampling_matches_chi_square(layout, chi2_test):
    rng = np.random.default_rng(0)
    p = np.array([1, 2, 3, 4, 0, 0, 1, 1, 2, 6, 0.5, 3.5, 0, 2, 1, 5, 0.25, 0.75, 3, 4.0])
    tree = SumTree(p.size, **layout)
    tree.update(np.arange(p.size), p)
    counts = np.bincount(tree.sample(200_000, rng), minlength=p.size)
    chi2_test(counts, p / p.sum())


def test_stratified_sampling_one_draw_per_segment(chi2_test):
    rng = np.random.default_rng(1)
    p = np.array([1.0, 3.0, 0.0, 4.0])   # cumulative edges 0, 1, 4, 4, 8
    tree = SumTree(4)
    tree.update(np.arange(4), p)
    idx = tree.sample(8, rng, stratified=True)
    # segment k = [k, k+1): slot 0 for k=0, slot 1 for k=1..3, slot 3 for k=4..7
    np.testing.assert_array_equal(idx, [0, 1, 1, 1, 3, 3, 3, 3])
    counts = np.bincount(tree.sample(80_000, rng, stratified=True), minlength=4)
    chi2_test(counts, p / p.sum())


def test_large_tree_samples_only_set_slots():
    rng = np.random.default_rng(2)
    tree = SumTree(1_000_000)
    slots = rng.choice(1_000_000, 500, replace=False)
    tree.update(slots, rng.random(500) + 0.1)
    idx = tree.sample(10_000, rng)
    assert np.isin(idx, slots).all()
    assert tree.total == pytest.approx(tree.get(slots).sum())


class _AlmostOne:
    """An rng whose draws are the largest float below 1: pushes u to the tree's total."""

    def random(self, n):
        return np.full(n, np.nextafter(1.0, 0.0))

    def integers(self, low, high, n):
        return np.full(n, high - 1)


def test_rounding_never_returns_a_zero_priority_slot():
    # Only slot 0 is set; u ~ total must not fall through to the empty slots after it.
    tree = SumTree(100)
    tree.update([0, 1, 2], [0.1, 0.2, 0.3])
    tree.update([1, 2], [0.0, 0.0])
    idx = tree.sample(16, _AlmostOne())
    np.testing.assert_array_equal(idx, 0)


def test_sampling_an_empty_tree_raises():
    with pytest.raises(ValueError, match='total is 0'):
        SumTree(8).sample(4, np.random.default_rng(0))


def test_duplicate_indices_last_write_wins():
    tree = SumTree(10)
    tree.update([3, 5, 3, 3, 5], [1.0, 2.0, 7.0, 4.0, 9.0])
    assert tree.get([3, 5]).tolist() == [4.0, 9.0]
    assert tree.total == pytest.approx(13.0)


def test_scalar_value_broadcasts():
    tree = SumTree(10)
    tree.update([1, 2, 3], 2.5)
    assert tree.total == pytest.approx(7.5)


def test_max_value_is_a_running_max():
    tree = SumTree(10)
    tree.update([0], [5.0])
    tree.update([0], [1.0])        # overwritten, but the max remembers it
    assert tree.max_value == 5.0
    tree.update([1], [6.0])
    assert tree.max_value == 6.0


@pytest.mark.parametrize('bad', [[-1.0], [np.nan], [np.inf]])
def test_rejects_invalid_values(bad):
    with pytest.raises(ValueError, match='finite and non-negative'):
        SumTree(4).update([0], bad)


def test_rejects_out_of_range_indices():
    with pytest.raises(ValueError, match='indices'):
        SumTree(4).update([4], [1.0])
    with pytest.raises(ValueError, match='indices'):
        SumTree(4).update([-1], [1.0])


@pytest.mark.parametrize('layout', LAYOUTS)
def test_incremental_updates_equal_a_rebuilt_tree(layout):
    rng = np.random.default_rng(3)
    tree = SumTree(5000, **layout)
    for _ in range(300):
        idx = rng.integers(0, 5000, 64)
        tree.update(idx, rng.random(64) * 10)
    fresh = rebuilt(tree)
    for mine, ref in zip(tree._levels, fresh._levels):
        np.testing.assert_allclose(mine, ref, rtol=1e-12, atol=1e-12)


def test_state_dict_round_trip():
    rng = np.random.default_rng(4)
    tree = SumTree(300)
    tree.update(np.arange(300), rng.random(300))
    state = tree.state_dict()
    assert all(isinstance(v, (np.ndarray, np.generic)) for v in state.values())
    other = SumTree(300)
    other.load_state_dict(state)
    np.testing.assert_array_equal(other.leaves, tree.leaves)
    assert other.total == pytest.approx(tree.total, rel=1e-12)
    assert other.max_value == tree.max_value
    a, b = np.random.default_rng(9), np.random.default_rng(9)
    np.testing.assert_array_equal(tree.sample(64, a), other.sample(64, b))


def test_pvalue_helper_is_calibrated(chi2_pvalue_fn):
    # Sanity of the helper against textbook values: chi2(df=9) 0.999 quantile = 27.877.
    probs = np.full(10, 0.1)
    # counts giving statistic exactly 27.877: put the excess in one pair of cells
    n = 10_000
    d = math.sqrt(27.877 * 1000 / 2)
    counts = np.full(10, 1000.0)
    counts[0] += d
    counts[1] -= d
    assert chi2_pvalue_fn(counts, probs) == pytest.approx(1e-3, rel=1e-3)
    assert n == counts.sum()


def test_draws_landing_on_empty_slots_are_redrawn():
    tree = SumTree(16)
    tree.update([0], [1.0])
    descend, calls = tree._descend, []

    def first_call_lands_on_empty_slot(u):
        calls.append(u.size)
        return np.full(u.size, 7) if len(calls) == 1 else descend(u)

    tree._descend = first_call_lands_on_empty_slot
    np.testing.assert_array_equal(tree.sample(5, np.random.default_rng(0)), 0)
    assert calls == [5, 5]
