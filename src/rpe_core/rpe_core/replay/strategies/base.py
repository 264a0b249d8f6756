"""What the strategies share: the TD losses, uniform sampling, and the proportional
(sum-tree) base with its importance-sampling weights and beta schedules."""
from __future__ import annotations

import numpy as np

from ..api import ROLE_CRITIC_AND_ACTOR, CriticErrors, ReplayStrategy
from ..sum_tree import SumTree

BETA_SCHEDULES = ('linear', 'constant', 'reference')


# ---------------------------------------------------------------------- losses
def mse_loss(td):
    """Per-sample squared TD error (the agents average and apply IS weights)."""
    return td ** 2


def lap_loss(td):
    """LAP (Fujimoto et al. 2020): 0.5 td^2 if |td| < 1 else |td| (Huber-like, delta 1).

    Same gradient as the Huber loss; the value differs from Huber by 0.5 above 1, as in
    the LAP paper's form.
    """
    import torch
    a = td.abs()
    return torch.where(a < 1.0, 0.5 * td ** 2, a)


def pal_loss(td, alpha: float = 0.4):
    """PAL (Fujimoto et al. 2020): the uniform-sampling loss equivalent to LAP.

    td: (2, B), the twin critics' TD errors. Per critic and sample
    0.5 td^2 if |td| < 1 else |td|^(1+alpha) / (1+alpha), divided by the detached batch mean
    of max(|td_1|, |td_2|, 1)^alpha: the mean LAP priority of the rows, taken from the max
    over the twin critics as in the official LA3P code (``train_critic``, uniform branch).
    """
    import torch
    a = td.abs()
    loss = torch.where(a < 1.0, 0.5 * td ** 2, a.clamp(min=1.0) ** (1.0 + alpha) / (1.0 + alpha))
    norm = a.detach().max(0).values.clamp(min=1.0).pow(alpha).mean()
    return loss / norm


def _twin(errors: CriticErrors, name: str) -> np.ndarray:
    arr = getattr(errors, name)
    if arr is None:
        raise ValueError(f'CriticErrors.{name} is required by this strategy')
    arr = np.asarray(arr, dtype=np.float64)
    if arr.ndim != 2 or arr.shape[0] != 2:
        raise ValueError(f'CriticErrors.{name} must have shape (2, B), got {arr.shape}')
    return arr


# ---------------------------------------------------------------------- uniform


def _no_options(name: str, options: dict) -> None:
    if options:
        raise ValueError(f'unknown options for replay strategy {name!r}: {sorted(options)}')


class UniformStrategy(ReplayStrategy):
    """Uniform sampling with replacement; priorities are ignored."""

    name = 'uniform'
    prioritised = False

    def __init__(self, capacity: int, **options):
        _no_options(self.name, options)
        self.capacity = int(capacity)

    def on_insert(self, indices) -> None:
        pass

    def sample(self, size, batch_size, actor_batch_size, rng):
        idx = rng.integers(0, size, batch_size, dtype=np.int64)
        return (idx, np.ones(batch_size, dtype=np.float32),
                np.full(batch_size, ROLE_CRITIC_AND_ACTOR, dtype=np.uint8))

    def update_priorities(self, indices, priorities) -> None:
        pass

    def compute_priorities(self, errors: CriticErrors) -> np.ndarray:
        return np.ones(np.shape(errors.td)[1], dtype=np.float32)

    def get_priorities(self, indices) -> np.ndarray:
        return np.ones(np.shape(indices), dtype=np.float64)

    def td_loss(self, td, roles=None):
        return mse_loss(td)

    def state_dict(self) -> dict:
        return {}

    def load_state_dict(self, state: dict) -> None:
        pass


class EMCNUniformStrategy(UniformStrategy):
    """Uniform sampling with RPE-PER's EMCN critic (reward and next-state heads, the
    eq. 12 loss): the critic's extra heads without the prioritisation, the ablation that
    separates the two things RPE-PER changes."""

    name = 'emcn_uniform'
    uses_model_heads = True


class _Proportional(ReplayStrategy):
    """Proportional sampling from a sum tree of final priorities, optional IS weights.

    IS weights: w_i = (N P(i))^-beta / max_j w_j over the batch. beta schedules:
    ``linear`` (PER's default, Schaul et al. 2016): beta0 -> 1 linearly over
    ``beta_anneal_samples`` sample calls; ``constant``: beta0 throughout;
    ``reference`` (RPE-PER reference code, ``PrioritizedReplayBuffer.sample``): beta0 +
    2e-7 per sample call, capped at 1.
    """

    alpha = 1.0
    eps = 0.0
    importance_weights = True
    default_beta0 = 0.4
    default_beta_schedule = 'linear'

    def __init__(self, capacity: int, alpha: float | None = None, eps: float | None = None,
                 beta0: float | None = None, beta_schedule: str | None = None,
                 beta_anneal_samples: int = 1_000_000, beta_increment: float = 2e-7,
                 stratified: bool = False, **options):
        _no_options(self.name, options)
        beta_schedule = self.default_beta_schedule if beta_schedule is None else beta_schedule
        if beta_schedule not in BETA_SCHEDULES:
            raise ValueError(f'beta_schedule must be one of {BETA_SCHEDULES}, got {beta_schedule!r}')
        if alpha is not None:        # override the class default (the paper's value)
            self.alpha = float(alpha)
        if eps is not None:
            self.eps = float(eps)
        self.capacity = int(capacity)
        self.beta0 = self.default_beta0 if beta0 is None else float(beta0)
        self.beta_schedule = beta_schedule
        self.beta_anneal_samples = int(beta_anneal_samples)
        self.beta_increment = float(beta_increment)
        self.stratified = bool(stratified)
        self.tree = SumTree(capacity)
        self.tree.max_value = 1.0
        self.sample_calls = 0          # beta progress
        self.sampled_transitions = 0

    # -- beta
    @property
    def beta(self) -> float:
        if self.beta_schedule == 'constant':
            return self.beta0
        if self.beta_schedule == 'reference':
            return min(1.0, self.beta0 + self.beta_increment * self.sample_calls)
        frac = min(1.0, self.sample_calls / max(1, self.beta_anneal_samples))
        return self.beta0 + frac * (1.0 - self.beta0)

    # -- sampling half
    def on_insert(self, indices) -> None:
        self.tree.update(indices, self.tree.max_value)

    def update_priorities(self, indices, priorities) -> None:
        self.tree.update(indices, priorities)

    def get_priorities(self, indices) -> np.ndarray:
        return self.tree.get(indices)

    def _prioritised(self, size, n, rng):
        """(indices, IS weights) of n proportional draws; advances beta."""
        idx, p, _ = self.tree.sample_with_values(n, rng, stratified=self.stratified)
        if self.importance_weights:
            # (N P(i))^-beta / max_j (N P(j))^-beta = (min_j p_j / p_i)^beta
            weights = ((p.min() / p) ** self.beta).astype(np.float32)
        else:
            weights = np.ones(n, dtype=np.float32)
        self.sample_calls += 1
        self.sampled_transitions += n
        return idx, weights

    def sample(self, size, batch_size, actor_batch_size, rng):
        idx, weights = self._prioritised(size, batch_size, rng)
        return idx, weights, np.full(batch_size, ROLE_CRITIC_AND_ACTOR, dtype=np.uint8)

    # -- learning half
    def td_loss(self, td, roles=None):
        return mse_loss(td)

    # -- checkpoint
    def state_dict(self) -> dict:
        tree = self.tree.state_dict()
        return {'leaves': tree['leaves'], 'max_priority': tree['max_value'],
                'sample_calls': np.int64(self.sample_calls),
                'sampled_transitions': np.int64(self.sampled_transitions)}

    def load_state_dict(self, state: dict) -> None:
        self.tree.load_state_dict({'leaves': state['leaves'], 'max_value': state['max_priority']})
        self.sample_calls = int(state['sample_calls'])
        self.sampled_transitions = int(state['sampled_transitions'])
