"""Preallocated ring buffer of transitions (float32 data, int64 write stamps; no objects).

Preallocating keeps memory flat and predictable (1M HalfCheetah transitions: ~180 MB),
and plain typed arrays make checkpoints simple ``np.savez`` files with no pickling.
"""
from __future__ import annotations

import numpy as np

from . import _kernels
from .api import TransitionBatch


class TransitionStorage:
    """Fixed-capacity FIFO of transitions; the oldest slot is overwritten when full.

    All float fields of a slot live in ONE float32 row (obs | action | reward | next_obs |
    terminated | truncated | log_prob), and ``obs``, ``action``, ... are column views of it. Sampling
    then costs one random-row gather instead of six: at 1M slots every random access is a
    cache miss, so this is the dominant cost of ``get``.

    ``write_stamp[slot]`` is the value of ``inserts`` right after the transition in that
    slot was written. A learner that sampled when ``inserts == g`` can tell that a slot
    was overwritten since (and its new priority would be stale) by ``write_stamp > g``.

    ``log_prob`` is the behaviour policy's log pi(a|s) when the action was taken, NaN where
    the producer did not record one (it only matters to ``entropy_rpe``).
    """

    def __init__(self, capacity: int, obs_dim: int, act_dim: int):
        if capacity <= 0 or obs_dim <= 0 or act_dim <= 0:
            raise ValueError(f'capacity, obs_dim and act_dim must be positive, got '
                             f'{capacity}, {obs_dim}, {act_dim}')
        self.capacity = int(capacity)
        self.obs_dim = int(obs_dim)
        self.act_dim = int(act_dim)
        o, a = self.obs_dim, self.act_dim
        self._columns = {'obs': slice(0, o), 'action': slice(o, o + a), 'reward': o + a,
                         'next_obs': slice(o + a + 1, 2 * o + a + 1),
                         'terminated': 2 * o + a + 1, 'truncated': 2 * o + a + 2,
                         'log_prob': 2 * o + a + 3}
        self._rows = np.zeros((capacity, 2 * o + a + 4), dtype=np.float32)
        for name, col in self._columns.items():
            setattr(self, name, self._rows[:, col])
        self.write_stamp = np.zeros(capacity, dtype=np.int64)
        self.pos = 0          # next slot to write
        self.size = 0         # filled slots
        self.inserts = 0      # transitions ever written

    _ARRAYS = ('obs', 'action', 'reward', 'next_obs', 'terminated', 'truncated', 'log_prob',
               'write_stamp')

    @property
    def nbytes(self) -> int:
        return int(self._rows.nbytes + self.write_stamp.nbytes)

    # ------------------------------------------------------------------ writing
    def add(self, obs, action, reward, next_obs, terminated, truncated,
            log_prob=None) -> np.ndarray:
        """Write one transition (1-D obs) or a batch (2-D obs); return the slots (int64).

        ``log_prob``: None (not recorded: NaN) or one float per transition (NaN allowed)."""
        obs = np.asarray(obs, dtype=np.float32)
        single = obs.ndim == 1
        obs = np.atleast_2d(obs)
        n = obs.shape[0]
        action = np.asarray(action, dtype=np.float32).reshape(n, -1) if single else \
            np.asarray(action, dtype=np.float32)
        next_obs = np.asarray(next_obs, dtype=np.float32).reshape(n, -1) if single else \
            np.asarray(next_obs, dtype=np.float32)
        reward = np.asarray(reward, dtype=np.float32).reshape(-1)
        terminated = np.asarray(terminated).reshape(-1)
        truncated = np.asarray(truncated).reshape(-1)
        self._validate(n, obs, action, reward, next_obs, terminated, truncated)
        if log_prob is None:
            log_prob = np.full(n, np.nan, dtype=np.float32)
        else:
            log_prob = np.asarray(log_prob, dtype=np.float32).reshape(-1)
            if log_prob.shape != (n,):
                raise ValueError(f'log_prob has shape {log_prob.shape}, expected ({n},)')
            if np.isinf(log_prob).any():
                raise ValueError('log_prob contains inf (NaN marks an unknown value)')

        slots = (self.pos + np.arange(n, dtype=np.int64)) % self.capacity
        self.obs[slots] = obs
        self.action[slots] = action
        self.reward[slots] = reward
        self.next_obs[slots] = next_obs
        self.terminated[slots] = terminated
        self.truncated[slots] = truncated
        self.log_prob[slots] = log_prob
        self.write_stamp[slots] = self.inserts + 1 + np.arange(n, dtype=np.int64)
        self.inserts += n
        self.pos = (self.pos + n) % self.capacity
        self.size = min(self.size + n, self.capacity)
        return slots

    def _validate(self, n, obs, action, reward, next_obs, terminated, truncated) -> None:
        if n == 0:
            raise ValueError('add() got an empty batch')
        if n > self.capacity:
            raise ValueError(f'batch of {n} transitions exceeds capacity {self.capacity}')
        expected = {'obs': (obs, (n, self.obs_dim)), 'action': (action, (n, self.act_dim)),
                    'next_obs': (next_obs, (n, self.obs_dim)), 'reward': (reward, (n,)),
                    'terminated': (terminated, (n,)), 'truncated': (truncated, (n,))}
        for name, (arr, shape) in expected.items():
            if arr.shape != shape:
                raise ValueError(f'{name} has shape {arr.shape}, expected {shape}')
        for name in ('obs', 'action', 'reward', 'next_obs'):
            if not np.isfinite(expected[name][0]).all():
                raise ValueError(f'{name} contains non-finite values (nan/inf)')
        for name in ('terminated', 'truncated'):
            flags = expected[name][0]
            if not ((flags == 0) | (flags == 1)).all():  # (np.isin costs ~30 us a call)
                raise ValueError(f'{name} must be 0/1 or bool')

    # ------------------------------------------------------------------ reading
    def get(self, indices) -> TransitionBatch:
        """Gather rows once, then split them into contiguous per-field arrays (cache-hot)."""
        if _kernels.NUMBA:     # the same copies in one pass (falls through on a bad index)
            idx = np.ascontiguousarray(indices, dtype=np.int64)
            if idx.ndim == 1:
                ok, _, *fields = _kernels.gather_rows(self._rows, idx, self.obs_dim,
                                                      self.act_dim)
                if ok:
                    return TransitionBatch(*fields, log_prob=self.log_prob[idx])
        rows = np.take(self._rows, np.asarray(indices, dtype=np.int64), axis=0)
        c = self._columns
        return TransitionBatch(
            obs=np.ascontiguousarray(rows[:, c['obs']]),
            action=np.ascontiguousarray(rows[:, c['action']]),
            reward=np.ascontiguousarray(rows[:, c['reward']]),
            next_obs=np.ascontiguousarray(rows[:, c['next_obs']]),
            terminated=np.ascontiguousarray(rows[:, c['terminated']]),
            truncated=np.ascontiguousarray(rows[:, c['truncated']]),
            log_prob=np.ascontiguousarray(rows[:, c['log_prob']]),
        )

    # ------------------------------------------------------------------ checkpoint
    def state_dict(self) -> dict:
        """Only the filled slots are saved (a half-full buffer makes a half-size file)."""
        state = {name: getattr(self, name)[: self.size].copy() for name in self._ARRAYS}
        state.update(capacity=np.int64(self.capacity), obs_dim=np.int64(self.obs_dim),
                     act_dim=np.int64(self.act_dim), pos=np.int64(self.pos),
                     size=np.int64(self.size), inserts=np.int64(self.inserts))
        return state

    def load_state_dict(self, state: dict) -> None:
        dims = (int(state['capacity']), int(state['obs_dim']), int(state['act_dim']))
        if dims != (self.capacity, self.obs_dim, self.act_dim):
            raise ValueError(f'checkpoint (capacity, obs_dim, act_dim) = {dims} does not '
                             f'match {(self.capacity, self.obs_dim, self.act_dim)}')
        size = int(state['size'])
        if not 0 <= size <= self.capacity or not 0 <= int(state['pos']) < self.capacity:
            raise ValueError(f'checkpoint size {size} / pos {int(state["pos"])} do not fit '
                             f'capacity {self.capacity}')
        for name in self._ARRAYS:   # check all before changing any
            if name in state and len(state[name]) != size:
                raise ValueError(f'checkpoint {name} holds {len(state[name])} rows, its size '
                                 f'is {size}')
            if name not in state and name != 'log_prob':
                raise ValueError(f'checkpoint has no {name}')
        for name in self._ARRAYS:
            arr = getattr(self, name)
            arr[:] = 0
            if name == 'log_prob' and name not in state:   # saved before the column existed
                arr[:size] = np.nan
                continue
            arr[:size] = state[name]
        self.pos, self.size, self.inserts = int(state['pos']), size, int(state['inserts'])
