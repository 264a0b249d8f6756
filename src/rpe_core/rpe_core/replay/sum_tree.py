"""A vectorised numpy sum tree for proportional sampling.

Why this shape: with numpy, the cost of a batched tree operation is dominated by the
number of numpy calls, not by the number of elements they touch. A binary tree over 2^20
leaves needs 20 levels x ~5 calls per descent; a 16-ary tree with a searched top, 2. So:

* Leaves are a power of two (>= ``branching``). Above them sit levels of node sums, each
  ``branching`` (16) times smaller, until a level has at most ``top_max`` (4096) nodes.
  For 1M leaves: 1_048_576 -> 65_536 -> 4_096 (the "top" level). (16/4096 measured
  fastest at 1M among 16/32/64-ary layouts.)
* Sampling does one ``np.searchsorted`` on the cumulative sum of the top level, then, for
  each lower level, gathers the K children of every sampled node as a (B, K) block and
  finds the child by counting how many inclusive prefix sums (``np.cumsum`` order) are
  <= the residual target.
* Updating writes the leaves and recomputes only the affected parents, level by level,
  from their children (a (B, K) gather and a pairwise sum). Parents are recomputed, never
  adjusted by deltas, so the sums do not drift. Duplicate parents in one level are
  written with identical values, so no ``np.unique`` is needed above the leaves.
* Every sum has a fixed order (sequential prefix sums, pairwise halving for a node's
  children; no BLAS, whose order is unspecified), so the numba kernels in _kernels.py,
  used when numba imports, reproduce the numpy path bit for bit: same tree, same samples
  for the same generator state. ``RPE_NO_NUMBA=1`` forces the numpy path. (The fixed
  order costs the numpy path some speed: ``np.cumsum(axis=1)`` is ~3x slower than the
  triangular matmul it replaced; with numba, the path that counts, a 1M-slot sample +
  update of 256 takes ~55 us instead of ~140 us.)

The tree is float64 (the transition storage is float32): sums of a million priorities
need the extra mantissa, and the tree is only ~9 MB at 1M capacity.
"""
from __future__ import annotations

import numpy as np

from . import _kernels
def _next_pow2(n: int) -> int:
    return 1 << max(0, int(n - 1).bit_length())


class SumTree:
    """Sum tree over ``capacity`` non-negative values with batched update and sampling.

    ``max_value`` is the running maximum of every value ever written (it never decreases,
    even if that value is later overwritten): PER gives new transitions the largest
    priority seen so far, and the reference implementations keep it monotone.
    """

    def __init__(self, capacity: int, branching: int = 16, top_max: int = 4096):
        if capacity <= 0:
            raise ValueError(f'SumTree capacity must be positive, got {capacity}')
        if branching < 2 or branching & (branching - 1):
            raise ValueError(f'branching must be a power of two >= 2, got {branching}')
        self.capacity = int(capacity)
        self.branching = int(branching)
        self.top_max = int(top_max)
        n_leaves = max(_next_pow2(capacity), branching)
        # levels[0] is the top (<= top_max nodes), levels[-1] the leaves.
        sizes = [n_leaves]
        while sizes[-1] > top_max and sizes[-1] % branching == 0:
            sizes.append(sizes[-1] // branching)
        # All levels are views of one flat array (top first), which the kernels index
        # through the level offsets.
        sizes = sizes[::-1]
        self._offsets = np.concatenate([[0], np.cumsum(sizes)]).astype(np.int64)
        self._flat = np.zeros(int(self._offsets[-1]), dtype=np.float64)
        self._levels = [self._flat[a:b] for a, b in zip(self._offsets[:-1], self._offsets[1:])]
        self._blocks = [lvl.reshape(-1, branching) for lvl in self._levels[1:]]
        self._shift = self.branching.bit_length() - 1
        # Counts inclusive prefix sums 1..K-1 of a (B, K+1) prefix row (see _descend).
        self._count_weights = np.ones(branching + 1, dtype=np.float64)
        self._count_weights[[0, -1]] = 0.0
        self._top_cumsum = np.zeros(self._levels[0].size + 1, dtype=np.float64)
        self.max_value = 0.0

    # ------------------------------------------------------------------ reading
    @property
    def leaves(self) -> np.ndarray:
        """Read-only view of the leaf values (slot priorities)."""
        view = self._levels[-1][: self.capacity]
        view.flags.writeable = False
        return view

    @property
    def total(self) -> float:
        return float(self._levels[0].sum())

    def get(self, indices) -> np.ndarray:
        return np.take(self._levels[-1], np.asarray(indices, dtype=np.int64))

    # ------------------------------------------------------------------ writing
    def update(self, indices, values) -> None:
        """Set ``values`` at ``indices``; for duplicate indices the last one wins."""
        idx = np.asarray(indices, dtype=np.int64).ravel()
        val = np.asarray(values, dtype=np.float64).ravel()
        if val.size == 1 and idx.size != 1:
            val = np.full(idx.size, val[0])
        if idx.size != val.size:
            raise ValueError(f'{idx.size} indices but {val.size} values')
        if idx.size == 0:
            return
        if _kernels.NUMBA:
            status, vmax = _kernels.update(self._flat, self._offsets, self._shift,
                                           self.branching, self.capacity, idx, val)
            if status == 0:
                self.max_value = max(self.max_value, float(vmax))
                return
            if status == 1:
                raise ValueError(f'indices must be in [0, {self.capacity})')
            # status 2: a bad value, which is fine if a later duplicate overwrites it
        idx, val = _last_write_wins(idx, val)
        if idx[0] < 0 or idx[-1] >= self.capacity:      # idx is sorted now
            raise ValueError(f'indices must be in [0, {self.capacity})')
        vmax = val.max()
        if not (val.min() >= 0 and vmax < np.inf):       # also rejects nan
            raise ValueError('SumTree values must be finite and non-negative')
        self._levels[-1][idx] = val
        self.max_value = max(self.max_value, float(vmax))
        self._propagate(idx)

    def _propagate(self, leaf_idx: np.ndarray) -> None:
        """Recompute the parents of ``leaf_idx`` (sorted), bottom level first."""
        node = leaf_idx
        for depth in range(len(self._levels) - 1, 0, -1):
            node = node >> self._shift
            self._levels[depth - 1][node] = _block_sums(
                np.take(self._blocks[depth - 1], node, axis=0))

    def rebuild(self) -> None:
        """Recompute every internal node from the leaves (after loading leaves)."""
        for depth in range(len(self._levels) - 1, 0, -1):
            self._levels[depth - 1][:] = _block_sums(self._blocks[depth - 1])

    # ------------------------------------------------------------------ sampling
    def sample(self, batch_size: int, rng: np.random.Generator,
               stratified: bool = False) -> np.ndarray:
        """``batch_size`` leaf indices drawn with replacement, P(i) = v_i / total.

        ``stratified``: one draw per equal-mass segment of [0, total) (lower variance).
        Leaves with value 0 (empty slots) are never returned: a draw that lands on one
        through float rounding is redrawn.
        """
        return self.sample_with_values(batch_size, rng, stratified)[0]

    def sample_with_values(self, batch_size: int, rng: np.random.Generator,
                           stratified: bool = False):
        """``sample`` plus the sampled leaf values and the total they were drawn against
        (what IS weights need, without a second pass over the tree)."""
        cs = self._top_cumsum
        if _kernels.NUMBA:
            total = _kernels.top_cumsum(self._flat, self._levels[0].size, cs)
        else:
            np.cumsum(self._levels[0], out=cs[1:])
            total = float(cs[-1])
        if not total > 0:
            raise ValueError('cannot sample from a sum tree whose total is 0')
        if stratified:
            u = (np.arange(batch_size) + rng.random(batch_size)) * (total / batch_size)
        else:
            u = rng.random(batch_size) * total
        idx = self._descend(u)
        values = np.take(self._levels[-1], idx)
        bad = values <= 0
        for _ in range(4):          # float rounding only: essentially never loops
            if not bad.any():
                return idx, values, total
            idx[bad] = self._descend(rng.random(int(bad.sum())) * total)
            values = np.take(self._levels[-1], idx)
            bad = values <= 0
        if bad.any():               # last resort: a uniform draw among non-zero leaves
            nonzero = np.flatnonzero(self._levels[-1])
            idx[bad] = nonzero[rng.integers(0, nonzero.size, int(bad.sum()))]
            values = np.take(self._levels[-1], idx)
        return idx, values, total

    def _descend(self, u: np.ndarray) -> np.ndarray:
        """Leaf index for each target u in [0, total); needs ``_top_cumsum`` up to date."""
        if _kernels.NUMBA:
            return _kernels.descend(self._flat, self._offsets, self.branching, self._top_cumsum,
                                    np.ascontiguousarray(u, dtype=np.float64))[0]
        return self._descend_numpy(u)

    def _descend_numpy(self, u: np.ndarray) -> np.ndarray:
        """The numpy descent (the kernel does the same arithmetic, one target at a time).

        At every level the child is the number of inclusive prefix sums <= u, counted over
        all children but the last: that is the first child whose prefix exceeds u (never a
        zero-valued child), and is at most K-1 even if rounding puts u past the row's sum.
        """
        cs = self._top_cumsum                    # (0, inclusive prefix sums of the top)
        node = np.searchsorted(cs[1:-1], u, side='right')
        k = self.branching
        for depth, blocks in enumerate(self._blocks):
            u = u - np.take(cs, node) if depth == 0 else u - np.take(prefix, base + child)
            rows = np.take(blocks, node, axis=0)            # (B, K) children
            prefix = np.zeros((u.size, k + 1))              # (B, K+1): 0, inclusive sums
            np.cumsum(rows, axis=1, out=prefix[:, 1:])
            child = ((prefix <= u[:, None]) @ self._count_weights).astype(np.int64)
            node = node * k + child
            if depth == 0:
                base = np.arange(u.size) * (k + 1)
        return node

    # ------------------------------------------------------------------ checkpoint
    def state_dict(self) -> dict:
        return {'leaves': self._levels[-1][: self.capacity].copy(),
                'max_value': np.float64(self.max_value)}

    def load_state_dict(self, state: dict) -> None:
        leaves = np.asarray(state['leaves'], dtype=np.float64)
        if leaves.shape != (self.capacity,):
            raise ValueError(f'leaves shape {leaves.shape} != ({self.capacity},)')
        self._levels[-1][:] = 0.0
        self._levels[-1][: self.capacity] = leaves
        self.max_value = float(state['max_value'])
        self.rebuild()


def _block_sums(rows: np.ndarray) -> np.ndarray:
    """Row sums of a (N, K) block by pairwise halving (K a power of two).

    A fixed order, unlike BLAS: the numba update kernel adds in exactly this order.
    """
    k = rows.shape[1]
    while k > 1:
        k //= 2
        rows = rows[:, :k] + rows[:, k:]
    return rows[:, 0]


def _last_write_wins(idx: np.ndarray, val: np.ndarray):
    """Sorted unique indices with, for each, the value of its last occurrence.

    numpy does not guarantee which write wins for repeated fancy-index assignment, so
    duplicates are resolved explicitly (a stable sort keeps occurrence order).
    """
    order = np.argsort(idx, kind='stable')
    idx = idx[order]
    keep = np.empty(idx.size, dtype=bool)
    keep[-1] = True
    np.not_equal(idx[1:], idx[:-1], out=keep[:-1])
    val = val[order]
    if keep.all():
        return idx, val
    return idx[keep], val[keep]
