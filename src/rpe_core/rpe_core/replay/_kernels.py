"""Optional numba kernels for the replay hot loops (sum tree descent/update, row gather).

Selected once at import: ``NUMBA`` is True when numba imports and ``RPE_NO_NUMBA`` is not
set to a non-empty value other than ``0``; otherwise every kernel is None and the callers
use their numpy code. ``OPTED_OUT`` says the numpy path was asked for; ``NUMBA_ERROR``
holds why numba did not import otherwise (the test suite fails on it). The kernels do exactly the floating-point operations of the numpy
code, in the same order (see sum_tree.py), so both paths give bit-identical trees and
samples for the same random numbers; the random numbers are always drawn with numpy.

``cache=True`` stores the compiled code next to this file (``__pycache__``), or in
numba's user cache directory when that is not writable; if no cache location works the
kernels are compiled without caching (once per process, on first call).
"""
from __future__ import annotations

import os

import numpy as np

NUMBA = False
NUMBA_ERROR: str | None = None
OPTED_OUT = os.environ.get('RPE_NO_NUMBA', '') not in ('', '0')
descend = top_cumsum = update = all_valid = gather_rows = None

if not OPTED_OUT:
    try:
        import numba
    except Exception as exc:  # not installed, or broken against this numpy
        numba = None
        NUMBA_ERROR = f'{type(exc).__name__}: {exc}'
    if numba is not None:
        def _jit(fn):
            try:
                return numba.njit(cache=True, nogil=True)(fn)
            except Exception:     # no usable cache locator: compile per process
                return numba.njit(cache=False, nogil=True)(fn)

        @_jit
        def _descend(flat, offsets, k, cs, u):
            """Leaf index per target u (see SumTree._descend_numpy for the arithmetic).

            Level by level over all targets, like the numpy code: the loads of one level
            are independent of each other, so their cache misses overlap.
            """
            n = u.size
            n_levels = offsets.size - 1
            n_top = offsets[1] - offsets[0]
            node = np.empty(n, dtype=np.int64)
            x = np.empty(n, dtype=np.float64)
            # np.searchsorted(cs[1:-1], xi, side='right') = how many of a = cs[1:n_top]
            # are <= xi (a is sorted): count the 64-blocks of a whose last element is
            # <= xi, then the elements <= xi in the next block. Counting loops are
            # branch-free and vectorise, unlike a binary search.
            m = n_top - 1
            block = 64
            n_full = m // block
            last = np.empty(n_full, dtype=np.float64)
            for j in range(n_full):
                last[j] = cs[(j + 1) * block]          # a[(j + 1) * block - 1]
            for i in range(n):
                xi = u[i]
                nb = 0
                for j in range(n_full):
                    nb += last[j] <= xi
                start = nb * block
                stop = min(start + block, m)
                cnt = 0
                for t in range(start, stop):
                    cnt += cs[1 + t] <= xi
                lo = start + cnt
                node[i] = lo
                x[i] = xi - cs[lo]
            touch = 0.0
            for d in range(1, n_levels):
                # Touch each row's cache lines first (independent loads, the misses
                # overlap), then do the branch-free scans from cache.
                for i in range(n):
                    base = offsets[d] + node[i] * k
                    for c in range(0, k, 8):
                        touch += flat[base + c]
                for i in range(n):
                    base = offsets[d] + node[i] * k
                    xi = x[i]
                    # child = how many inclusive prefix sums (np.cumsum order) of the
                    # first k-1 children are <= xi; sub = the last of those (0 if none).
                    run = 0.0
                    sub = 0.0
                    child = 0
                    for c in range(k - 1):
                        run = run + flat[base + c]
                        le = run <= xi
                        child += le
                        sub = run if le else sub
                    x[i] = xi - sub
                    node[i] = node[i] * k + child
            # (returning ``touch`` keeps the compiler from dropping the touch loops)
            return node, touch

        @_jit
        def _top_cumsum(flat, n_top, cs):
            """cs[1:] = np.cumsum(flat[:n_top]) (sequential, like numpy); returns the total."""
            run = 0.0
            for i in range(n_top):
                run = run + flat[i]
                cs[i + 1] = run
            return run

        @_jit
        def _update(flat, offsets, shift, k, capacity, idx, val):
            """Write val at idx (last write wins) and recompute their ancestors.

            Returns (status, vmax): status 1 = an index out of range, 2 = some value is
            negative/inf/nan (nothing written in both cases: the caller decides, since a
            bad value overwritten by a later duplicate is allowed); vmax = max of the
            values that were kept.
            """
            n = idx.size
            for i in range(n):
                if idx[i] < 0 or idx[i] >= capacity:
                    return 1, 0.0
            for i in range(n):
                v = val[i]
                if not (v >= 0.0 and v < np.inf):
                    return 2, 0.0
            n_levels = offsets.size - 1
            leaf0 = offsets[n_levels - 1]
            for i in range(n):
                flat[leaf0 + idx[i]] = val[i]
            vmax = flat[leaf0 + idx[0]]
            for i in range(1, n):
                v = flat[leaf0 + idx[i]]
                if v > vmax:
                    vmax = v
            tmp = np.empty(k, dtype=np.float64)
            s = 0
            for d in range(n_levels - 1, 0, -1):
                s += shift
                child0, parent0 = offsets[d], offsets[d - 1]
                prev = -1
                for i in range(n):
                    node = idx[i] >> s
                    if node == prev:
                        continue
                    prev = node
                    base = child0 + node * k
                    for c in range(k):
                        tmp[c] = flat[base + c]
                    h = k >> 1            # pairwise halving, as SumTree._block_sums
                    while h >= 1:
                        for c in range(h):
                            tmp[c] = tmp[c] + tmp[c + h]
                        h >>= 1
                    flat[parent0 + node] = tmp[0]
            return 0, vmax

        @_jit
        def _all_valid(idx, pri, size):
            """All idx in [0, size) and all pri finite and >= 0 (one pass, no temporaries)."""
            for i in range(idx.size):
                if idx[i] < 0 or idx[i] >= size or not (pri[i] >= 0.0 and pri[i] < np.inf):
                    return False
            return True

        @_jit
        def _gather_rows(rows, idx, o, a):
            """(ok, touch, obs, action, reward, next_obs, terminated, truncated) of rows[idx].

            ok is False when an index is out of [0, rows) (nothing copied; the caller
            uses numpy, which raises or wraps negative indices). ``touch`` is junk.
            """
            n = idx.size
            cap = rows.shape[0]
            obs = np.empty((n, o), dtype=np.float32)
            action = np.empty((n, a), dtype=np.float32)
            reward = np.empty(n, dtype=np.float32)
            next_obs = np.empty((n, o), dtype=np.float32)
            terminated = np.empty(n, dtype=np.float32)
            truncated = np.empty(n, dtype=np.float32)
            for i in range(n):
                if idx[i] < 0 or idx[i] >= cap:
                    return (False, np.float32(0.0), obs, action, reward, next_obs,
                            terminated, truncated)
            # Touch every cache line of every row first (4 loads a row, no dependencies,
            # so the misses overlap), then copy from cache.
            touch = np.float32(0.0)
            w = rows.shape[1]
            for i in range(n):
                r = idx[i]
                touch += rows[r, 0]
                for j in range(16, w, 16):
                    touch += rows[r, j]
                touch += rows[r, w - 1]
            for i in range(n):
                r = rows[idx[i]]
                for j in range(o):
                    obs[i, j] = r[j]
                for j in range(a):
                    action[i, j] = r[o + j]
                reward[i] = r[o + a]
                for j in range(o):
                    next_obs[i, j] = r[o + a + 1 + j]
                terminated[i] = r[2 * o + a + 1]
                truncated[i] = r[2 * o + a + 2]
            # (returning ``touch`` keeps the compiler from dropping the touch loop)
            return True, touch, obs, action, reward, next_obs, terminated, truncated

        NUMBA = True
        descend, top_cumsum, update = _descend, _top_cumsum, _update
        all_valid, gather_rows = _all_valid, _gather_rows
