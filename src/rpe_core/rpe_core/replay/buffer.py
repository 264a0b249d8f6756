"""The replay buffer facade: transition storage + a replay strategy.

This is what the replay node (and the in-process trainer) talks to. It owns the checks
that make asynchronous priority updates safe: priorities that arrive for slots that have
been overwritten since the batch was sampled are dropped rather than applied to the new
transition.
"""
from __future__ import annotations

import numpy as np

from . import _kernels
from .api import ReplayStrategy, SampledBatch
from .storage import TransitionStorage
from .strategies import make_strategy


class ReplayBuffer:
    """Ring buffer of transitions sampled by ``strategy`` (a ReplayStrategy or its name)."""

    def __init__(self, capacity: int, obs_dim: int, act_dim: int,
                 strategy: ReplayStrategy | str = 'uniform', **strategy_options):
        if isinstance(strategy, str):
            strategy = make_strategy(strategy, capacity, **strategy_options)
        elif strategy_options:
            raise ValueError('strategy_options are only used when strategy is a name')
        self.storage = TransitionStorage(capacity, obs_dim, act_dim)
        self.strategy = strategy

    # ------------------------------------------------------------------ sizes
    @property
    def capacity(self) -> int:
        return self.storage.capacity

    @property
    def size(self) -> int:
        return self.storage.size

    @property
    def inserts(self) -> int:
        return self.storage.inserts

    @property
    def nbytes(self) -> int:
        return self.storage.nbytes

    def __len__(self) -> int:
        return self.storage.size

    # ------------------------------------------------------------------ data flow
    def add(self, obs, action, reward, next_obs, terminated, truncated,
            log_prob=None) -> np.ndarray:
        """Store one transition or a batch; new slots get the running max priority.

        ``log_prob``: the behaviour policy's log pi(a|s) per transition (None: unknown)."""
        indices = self.storage.add(obs, action, reward, next_obs, terminated, truncated,
                                   log_prob)
        self.strategy.on_insert(indices)
        return indices

    def sample(self, batch_size: int, rng: np.random.Generator,
               actor_batch_size: int | None = None) -> SampledBatch:
        """Sample per the strategy. ``actor_batch_size`` (LA3P only) defaults to batch_size."""
        if self.storage.size == 0:
            raise ValueError('cannot sample from an empty replay buffer')
        if batch_size <= 0:
            raise ValueError(f'batch_size must be positive, got {batch_size}')
        if actor_batch_size is None:
            actor_batch_size = batch_size
        indices, weights, roles = self.strategy.sample(
            self.storage.size, batch_size, actor_batch_size, rng)
        return SampledBatch(data=self.storage.get(indices), indices=indices, weights=weights,
                            roles=roles, generation=self.storage.inserts)

    def update_priorities(self, indices, priorities, generation: int) -> tuple[int, int]:
        """Apply priorities computed on a batch sampled at ``generation``.

        Dropped silently: indices outside [0, size), non-finite or negative priorities
        (negative ones are kept for strategies whose scores are signed: ``signed_rpe``).
        Dropped and counted as stale: slots overwritten after the batch was sampled.
        Returns (n_applied, n_stale).
        """
        idx = np.asarray(indices, dtype=np.int64).ravel()
        pri = np.asarray(priorities, dtype=np.float64).ravel()
        if idx.size != pri.size:
            raise ValueError(f'{idx.size} indices but {pri.size} priorities')
        if idx.size == 0:
            return 0, 0
        signed = self.strategy.signed_priorities
        if signed or not (_kernels.NUMBA and _kernels.all_valid(idx, pri, self.storage.size)):
            # (pri >= 0) & (pri < inf) is False for nan too: one pass covers all bad values.
            valid = np.isfinite(pri) if signed else (pri >= 0) & (pri < np.inf)
            if not (valid.all() and idx.min() >= 0 and idx.max() < self.storage.size):
                valid &= (idx >= 0) & (idx < self.storage.size)
                idx, pri = idx[valid], pri[valid]
        n_stale = 0
        if self.storage.inserts > generation:     # nothing written since: nothing stale
            stale = self.storage.write_stamp[idx] > generation
            n_stale = int(np.count_nonzero(stale))
            if n_stale:
                idx, pri = idx[~stale], pri[~stale]
        if idx.size and self.strategy.prioritised:
            self.strategy.update_priorities(idx, pri)
        return int(idx.size), n_stale

    def priority_stats(self) -> dict:
        """min / max / mean priority over the filled slots (all 1.0 for uniform)."""
        if self.storage.size == 0:
            return {'min': 0.0, 'max': 0.0, 'mean': 0.0}
        p = self.strategy.get_priorities(np.arange(self.storage.size))
        return {'min': float(p.min()), 'max': float(p.max()), 'mean': float(p.mean())}

    # ------------------------------------------------------------------ checkpoint
    def state_dict(self) -> dict:
        """Flat dict of numpy arrays ('storage/...', 'strategy/...'): np.savez-able."""
        state = {f'storage/{k}': v for k, v in self.storage.state_dict().items()}
        state.update({f'strategy/{k}': v for k, v in self.strategy.state_dict().items()})
        state['strategy_name'] = np.array(self.strategy.name)
        return state

    def load_state_dict(self, state: dict) -> None:
        name = str(state['strategy_name'])
        if name != self.strategy.name:
            raise ValueError(f'checkpoint holds a {name!r} buffer, this one is '
                             f'{self.strategy.name!r}')
        self.storage.load_state_dict(_sub(state, 'storage/'))
        self.strategy.load_state_dict(_sub(state, 'strategy/'))

    def save(self, path) -> None:
        """np.savez to exactly ``path`` (through a file object, so no '.npz' is appended)."""
        with open(path, 'wb') as f:
            np.savez(f, **self.state_dict())

    def load(self, path) -> None:
        with np.load(path, allow_pickle=False) as f:
            self.load_state_dict({k: f[k] for k in f.files})


def _sub(state: dict, prefix: str) -> dict:
    return {k[len(prefix):]: v for k, v in state.items() if k.startswith(prefix)}
