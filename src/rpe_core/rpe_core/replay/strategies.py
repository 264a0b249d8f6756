"""The replay strategies compared in the paper: uniform, PER, LAP, LA3P, MaPER, RPE-PER.

Each class implements both halves of ``ReplayStrategy`` (see api.py): the sampling half
(priorities in a sum tree, IS weights, roles) and the learning half (priorities from the
critics' errors, the per-sample TD loss). Forms follow the table in the algorithm spec.

Conventions shared by all strategies:

* ``update_priorities`` receives FINAL priorities (already raised to alpha), exactly what
  ``compute_priorities`` returns, so the replay side never needs to know the formula.
* New transitions enter with the running maximum priority (``SumTree.max_value``, starts
  at 1.0) so each is likely to be replayed at least once before it is scored.
* ``td_loss`` returns a per-sample (B,) loss; the agents apply IS weights and average.
"""
from __future__ import annotations

import numpy as np

from .api import (ROLE_ACTOR, ROLE_CRITIC_AND_ACTOR, ROLE_CRITIC_PRIORITISED,
                  ROLE_CRITIC_UNIFORM, CriticErrors, ReplayStrategy)
from .sum_tree import SumTree

STRATEGY_NAMES = ('uniform', 'per', 'lap', 'la3p', 'maper', 'rpe')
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

    0.5 td^2 if |td| < 1 else |td|^1.4 / 1.4, divided by the detached batch mean of
    max(|td|, 1)^alpha (the mean priority that LAP would have sampled with).
    """
    import torch
    a = td.abs()
    loss = torch.where(a < 1.0, 0.5 * td ** 2, a.clamp(min=1.0) ** (1.0 + alpha) / (1.0 + alpha))
    norm = a.detach().clamp(min=1.0).pow(alpha).mean()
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


# ---------------------------------------------------------------------- proportional base
class _Proportional(ReplayStrategy):
    """Proportional sampling from a sum tree of final priorities, optional IS weights.

    IS weights: w_i = (N P(i))^-beta / max_j w_j over the batch. beta schedules:
    ``linear`` (default, Schaul et al. 2016): beta0 -> 1 linearly over
    ``beta_anneal_samples`` sample calls; ``constant``: beta0 throughout;
    ``reference`` (RPE-PER reference code): beta0 + 2e-7 per sampled transition, capped at 1.
    """

    alpha = 1.0
    eps = 0.0
    importance_weights = True
    default_beta0 = 0.4

    def __init__(self, capacity: int, alpha: float | None = None, eps: float | None = None,
                 beta0: float | None = None, beta_schedule: str = 'linear',
                 beta_anneal_samples: int = 1_000_000, beta_increment: float = 2e-7,
                 stratified: bool = False, **options):
        _no_options(self.name, options)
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
            return min(1.0, self.beta0 + self.beta_increment * self.sampled_transitions)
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


class PERStrategy(_Proportional):
    """PER (Schaul et al. 2016) on the twin critics: p = (max(|td1|, |td2|) + eps)^0.6.

    eps = 1e-6 is added before the exponent, as in Schaul's p = |delta| + eps, so no
    transition gets priority 0.
    """

    name = 'per'
    alpha = 0.6
    eps = 1e-6

    def compute_priorities(self, errors: CriticErrors) -> np.ndarray:
        td = np.abs(_twin(errors, 'td')).max(axis=0)
        return ((td + self.eps) ** self.alpha).astype(np.float32)


class LAPStrategy(_Proportional):
    """LAP (Fujimoto et al. 2020): p = max(|td1|, |td2|, 1)^0.4, no IS weights, LAP loss."""

    name = 'lap'
    alpha = 0.4
    importance_weights = False

    def compute_priorities(self, errors: CriticErrors) -> np.ndarray:
        td = np.abs(_twin(errors, 'td')).max(axis=0)
        return (np.maximum(td, 1.0) ** self.alpha).astype(np.float32)

    def td_loss(self, td, roles=None):
        return lap_loss(td)


class LA3PStrategy(LAPStrategy):
    """LA3P (Saglam et al. 2022): LAP priorities; each update samples

    * batch_size // 2 uniform rows (critic, PAL loss),
    * batch_size - batch_size // 2 prioritised rows (critic, LAP loss),
    * actor_batch_size rows with P proportional to 1/p (actor only).

    The inverse priorities live in a second sum tree updated together with the first, so
    the actor's draw never rebuilds anything from the whole buffer.
    """

    name = 'la3p'

    def __init__(self, capacity: int, **options):
        super().__init__(capacity, **options)
        self.inverse_tree = SumTree(capacity)

    def on_insert(self, indices) -> None:
        super().on_insert(indices)
        self.inverse_tree.update(indices, 1.0 / self.tree.max_value)

    def update_priorities(self, indices, priorities) -> None:
        priorities = np.asarray(priorities, dtype=np.float64)
        self.tree.update(indices, priorities)
        # Floor avoids 1/0 if a caller sets priority 0 (LAP priorities are >= 1 anyway).
        self.inverse_tree.update(indices, 1.0 / np.maximum(priorities, 1e-12))

    def sample(self, size, batch_size, actor_batch_size, rng):
        n_uniform = batch_size // 2
        n_prior = batch_size - n_uniform
        uniform = rng.integers(0, size, n_uniform, dtype=np.int64)
        prior, _ = self._prioritised(size, n_prior, rng)
        actor = self.inverse_tree.sample(actor_batch_size, rng) if actor_batch_size > 0 \
            else np.empty(0, dtype=np.int64)
        idx = np.concatenate([uniform, prior, actor])
        roles = np.concatenate([np.full(n_uniform, ROLE_CRITIC_UNIFORM, dtype=np.uint8),
                                np.full(n_prior, ROLE_CRITIC_PRIORITISED, dtype=np.uint8),
                                np.full(actor.size, ROLE_ACTOR, dtype=np.uint8)])
        return idx, np.ones(idx.size, dtype=np.float32), roles

    def td_loss(self, td, roles):
        """PAL on ROLE_CRITIC_UNIFORM rows (normalised over those rows), LAP on the rest."""
        import torch
        if not isinstance(roles, torch.Tensor):
            roles = torch.as_tensor(np.asarray(roles))
        roles = roles.to(td.device)
        uniform = roles == ROLE_CRITIC_UNIFORM
        loss = lap_loss(td)
        if bool(uniform.any()):
            loss = loss.clone()
            loss[uniform] = pal_loss(td[uniform], self.alpha)
        return loss

    def state_dict(self) -> dict:
        state = super().state_dict()
        state['inverse_leaves'] = self.inverse_tree.state_dict()['leaves']
        return state

    def load_state_dict(self, state: dict) -> None:
        super().load_state_dict(state)
        self.inverse_tree.load_state_dict({'leaves': state['inverse_leaves'],
                                           'max_value': np.float64(0.0)})


class MaPERStrategy(_Proportional):
    """MaPER (Oh et al. 2022) with a model-augmented critic (MaCN).

    p = (mean_k [td_k^2 + xi3 * state_err_k + xi2 * reward_err_k^2] + 1e-6)^0.7, IS weights
    with beta fixed at 1.0, MSE loss; the Q target uses the PREDICTED reward. xi comes from
    ``CriticErrors.xi`` = (xi1, xi2, xi3), all 1 if absent.
    """

    name = 'maper'
    alpha = 0.7
    eps = 1e-6
    default_beta0 = 1.0
    uses_model_heads = True
    q_target_uses_predicted_reward = True

    def __init__(self, capacity: int, beta_schedule: str = 'constant', **options):
        super().__init__(capacity, beta_schedule=beta_schedule, **options)

    def compute_priorities(self, errors: CriticErrors) -> np.ndarray:
        td = _twin(errors, 'td')
        reward_err = _twin(errors, 'reward_err')
        state_err = _twin(errors, 'state_err')
        _, xi2, xi3 = errors.xi if errors.xi is not None else (1.0, 1.0, 1.0)
        score = (td ** 2 + xi3 * state_err + xi2 * reward_err ** 2).mean(axis=0)
        return ((score + self.eps) ** self.alpha).astype(np.float32)


class RPEPERStrategy(_Proportional):
    """RPE-PER (this paper): priority from the critics' reward prediction error.

    ``priority_form='paper'`` (default, eq. 13-14): p = (RPE + eps)^0.7 with eps = 1e-6 and
    RPE = mean over the twin critics of |R_k(s,a) - r|. The paper writes one reward
    estimate; with twin EMCN critics we average the two (symmetric, no extra max bias).
    ``priority_form='reference'`` (authors' code): p = max(max_k 0.5 (R_k - r)^2, 1)^0.7.
    ``score_on_insert``: Algorithm 1 scores a transition when stored; the learner reads
    this flag and sends priorities for new slots (the strategy itself only stores it).
    """

    name = 'rpe'
    alpha = 0.7
    eps = 1e-6
    uses_model_heads = True
    PRIORITY_FORMS = ('paper', 'reference')

    def __init__(self, capacity: int, priority_form: str = 'paper',
                 score_on_insert: bool = False, **options):
        if priority_form not in self.PRIORITY_FORMS:
            raise ValueError(f'priority_form must be one of {self.PRIORITY_FORMS}, '
                             f'got {priority_form!r}')
        super().__init__(capacity, **options)
        self.priority_form = priority_form
        self.score_on_insert = bool(score_on_insert)

    def compute_priorities(self, errors: CriticErrors) -> np.ndarray:
        reward_err = _twin(errors, 'reward_err')
        if self.priority_form == 'reference':
            p = np.maximum((0.5 * reward_err ** 2).max(axis=0), 1.0) ** self.alpha
        else:
            p = (np.abs(reward_err).mean(axis=0) + self.eps) ** self.alpha
        return p.astype(np.float32)


# ---------------------------------------------------------------------- factory
_CLASSES = {'uniform': UniformStrategy, 'per': PERStrategy, 'lap': LAPStrategy,
            'la3p': LA3PStrategy, 'maper': MaPERStrategy, 'rpe': RPEPERStrategy}


# Every option any strategy takes. make_strategy passes a strategy only the ones it uses,
# so one ``replay:`` config block can be shared across strategies; a misspelt name raises.
_PROPORTIONAL_OPTIONS = ('alpha', 'eps', 'beta0', 'beta_schedule', 'beta_anneal_samples',
                         'beta_increment', 'stratified')
_OPTIONS = {'uniform': (), 'per': _PROPORTIONAL_OPTIONS, 'lap': _PROPORTIONAL_OPTIONS,
            'la3p': _PROPORTIONAL_OPTIONS, 'maper': _PROPORTIONAL_OPTIONS,
            'rpe': _PROPORTIONAL_OPTIONS + ('priority_form', 'score_on_insert')}
KNOWN_OPTIONS = frozenset(o for opts in _OPTIONS.values() for o in opts)


def make_strategy(name: str, capacity: int, **options) -> ReplayStrategy:
    """Build a strategy by name (one of STRATEGY_NAMES).

    Options that another strategy uses but this one does not (e.g. ``priority_form`` for
    PER, ``alpha`` for uniform) are ignored; names no strategy knows raise ValueError.
    """
    try:
        cls = _CLASSES[name]
    except KeyError:
        raise ValueError(f'unknown replay strategy {name!r}; choose from {STRATEGY_NAMES}') from None
    unknown = sorted(set(options) - KNOWN_OPTIONS)
    if unknown:
        raise ValueError(f'unknown options for replay strategy {name!r}: {unknown}; '
                         f'known: {sorted(KNOWN_OPTIONS)}')
    return cls(capacity, **{k: v for k, v in options.items() if k in _OPTIONS[name]})


def _no_options(name: str, options: dict) -> None:
    if options:
        raise ValueError(f'unknown options for replay strategy {name!r}: {sorted(options)}')
