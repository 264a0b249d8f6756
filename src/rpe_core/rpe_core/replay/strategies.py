"""The replay strategies: the paper's uniform, PER, LAP, LA3P, MaPER, RPE-PER, and the
paper's two future-work variants, signed RPE (``signed_rpe``) and entropy RPE (``entropy_rpe``).

Each class implements both halves of ``ReplayStrategy`` (see api.py): the sampling half
(priorities in a sum tree, IS weights, roles) and the learning half (priorities from the
critics' errors, the per-sample TD loss). Forms follow the table in the algorithm spec.

Conventions shared by all strategies:

* ``update_priorities`` receives FINAL priorities (already raised to alpha), exactly what
  ``compute_priorities`` returns, so the replay side never needs to know the formula.
* New transitions enter with the running maximum priority (``SumTree.max_value``, starts
  at 1.0) so each is likely to be replayed at least once before it is scored.
* ``td_loss`` maps the twin critics' TD errors (2, B) to per-sample losses (2, B); the
  agents sum over the critics, apply IS weights and average.
* Every default is the paper's where it states one, else the authors' reference code's
  (the source is in each docstring); ``config.PRESETS`` switches to the reference code's.
"""
from __future__ import annotations

import numpy as np

from .api import (ROLE_ACTOR, ROLE_CRITIC_AND_ACTOR, ROLE_CRITIC_PRIORITISED,
                  ROLE_CRITIC_UNIFORM, CriticErrors, ReplayStrategy)
from .sum_tree import SumTree

STRATEGY_NAMES = ('uniform', 'per', 'lap', 'la3p', 'maper', 'rpe', 'signed_rpe', 'entropy_rpe')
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
    """LA3P (Saglam et al. 2022): LAP priorities (max(|td1|, |td2|, 1)^0.4), no IS weights.

    ``la3p_structure='official'`` (default; the authors' ``update_parameters``, TD3 and SAC),
    with f = ``prioritized_fraction`` (0.5) and B the batch size, one update is two steps:

      1. uniform rows, int(B (1 - f)): critic step with the PAL loss; the same rows train
         the actor (TD3: on policy-delay updates);
      2. prioritised rows, int(B f): critic step with the LAP loss; then the actor trains
         on int(B_actor f) rows drawn with P(i) proportional to 1 / p_i.

    The priorities of both critic steps are returned (step 2's win for a slot in both).
    All rows of one update are drawn together when it starts: the official code draws
    step 2's rows after step 1's priority update, which the one-request sample/update seam
    of the stack cannot do; at most int(B (1 - f)) of N priorities are one update older.
    The official code draws the actor's rows with P ~ 1 / (p + 1e-6); LAP priorities are
    >= 1, so 1 / p differs from it by less than 1e-6 relative.

    ``la3p_structure='fused'``: one critic step on the B - int(B (1 - f)) prioritised (LAP
    loss) plus int(B (1 - f)) uniform rows (PAL loss) together, then one actor step on
    B_actor inverse-priority rows: one critic step per update like every other strategy
    (equal optimiser steps per update, half the critic cost), and the structure of runs
    made before the official one was the default.

    The inverse priorities live in a second sum tree updated together with the first, so
    the actor's draw never rebuilds anything from the whole buffer.
    """

    name = 'la3p'
    STRUCTURES = ('official', 'fused')

    def __init__(self, capacity: int, la3p_structure: str = 'official',
                 prioritized_fraction: float = 0.5, **options):
        if la3p_structure not in self.STRUCTURES:
            raise ValueError(f'la3p_structure must be one of {self.STRUCTURES}, '
                             f'got {la3p_structure!r}')
        if not 0.0 < float(prioritized_fraction) <= 1.0:
            raise ValueError(f'prioritized_fraction must be in (0, 1], got {prioritized_fraction!r}')
        super().__init__(capacity, **options)
        self.la3p_structure = la3p_structure
        self.prioritized_fraction = float(prioritized_fraction)
        self.inverse_tree = SumTree(capacity)

    def on_insert(self, indices) -> None:
        super().on_insert(indices)
        self.inverse_tree.update(indices, 1.0 / self.tree.max_value)

    def update_priorities(self, indices, priorities) -> None:
        priorities = np.asarray(priorities, dtype=np.float64)
        self.tree.update(indices, priorities)
        # Floor avoids 1/0 if a caller sets priority 0 (LAP priorities are >= 1 anyway).
        self.inverse_tree.update(indices, 1.0 / np.maximum(priorities, 1e-12))

    def batch_layout(self, batch_size: int, actor_batch_size: int) -> tuple[int, int, int]:
        """(uniform, prioritised, actor) row counts of one sample."""
        n_uniform = int(batch_size * (1.0 - self.prioritized_fraction))
        if self.la3p_structure == 'official':
            n_prior = int(batch_size * self.prioritized_fraction)
            n_actor = int(actor_batch_size * self.prioritized_fraction)
        else:
            n_prior, n_actor = batch_size - n_uniform, actor_batch_size
        return n_uniform, max(n_prior, 1), n_actor

    def sample(self, size, batch_size, actor_batch_size, rng):
        n_uniform, n_prior, n_actor = self.batch_layout(batch_size, actor_batch_size)
        uniform = rng.integers(0, size, n_uniform, dtype=np.int64)
        prior, _ = self._prioritised(size, n_prior, rng)
        actor = self.inverse_tree.sample(n_actor, rng) if n_actor > 0 \
            else np.empty(0, dtype=np.int64)
        idx = np.concatenate([uniform, prior, actor])
        roles = np.concatenate([np.full(n_uniform, ROLE_CRITIC_UNIFORM, dtype=np.uint8),
                                np.full(n_prior, ROLE_CRITIC_PRIORITISED, dtype=np.uint8),
                                np.full(actor.size, ROLE_ACTOR, dtype=np.uint8)])
        return idx, np.ones(idx.size, dtype=np.float32), roles

    def update_plan(self, roles):
        if self.la3p_structure == 'fused':
            return super().update_plan(roles)
        roles = np.asarray(roles)
        uniform = np.flatnonzero(roles == ROLE_CRITIC_UNIFORM)
        prior = np.flatnonzero(roles == ROLE_CRITIC_PRIORITISED)
        actor = np.flatnonzero(roles == ROLE_ACTOR)
        plan = [(uniform, uniform)] if uniform.size else []
        return plan + [(prior, actor if actor.size else None)]

    def td_loss(self, td, roles):
        """PAL on ROLE_CRITIC_UNIFORM rows (normalised over those rows), LAP on the rest."""
        import torch
        if not isinstance(roles, torch.Tensor):
            roles = torch.as_tensor(np.asarray(roles))
        uniform = roles.to(td.device) == ROLE_CRITIC_UNIFORM
        if bool(uniform.all()):
            return pal_loss(td, self.alpha)
        loss = lap_loss(td)
        if bool(uniform.any()):
            loss = loss.clone()
            loss[:, uniform] = pal_loss(td[:, uniform], self.alpha)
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

    p = (mean_k [xi1 td_k^2 + xi2 reward_err_k^2 + xi3 state_err_k] + 1e-6)^0.7: the
    critic's own loss weights xi = ``CriticErrors.xi`` (all 1 if absent) weight the three
    errors, so MaPER scores a transition by the same mix that it trains on. MSE loss; the
    Q target uses the PREDICTED reward. IS weights with beta constant at 0.4 (the RPE-PER
    paper: beta 0.4 "as described in" MaPER); the MaPER authors' code uses 1.0
    (``beta0=1.0``, the reference preset).
    """

    name = 'maper'
    alpha = 0.7
    eps = 1e-6
    default_beta0 = 0.4
    default_beta_schedule = 'constant'
    uses_model_heads = True
    q_target_uses_predicted_reward = True

    def compute_priorities(self, errors: CriticErrors) -> np.ndarray:
        td = _twin(errors, 'td')
        reward_err = _twin(errors, 'reward_err')
        state_err = _twin(errors, 'state_err')
        xi1, xi2, xi3 = errors.xi if errors.xi is not None else (1.0, 1.0, 1.0)
        score = (xi1 * td ** 2 + xi2 * reward_err ** 2 + xi3 * state_err).mean(axis=0)
        return ((score + self.eps) ** self.alpha).astype(np.float32)


class RPEPERStrategy(_Proportional):
    """RPE-PER (this paper): priority from the critics' reward prediction error.

    ``priority_form='paper'`` (default, eq. 13-14): p = (RPE + eps)^0.7, eps = 1e-6, with
    ``priority_norm='abs'`` (default; Algorithm 1 and eq. 14 write |.|):
    RPE = mean_k |R_k(s,a) - r|, or ``'squared'`` (eq. 13 names the norm "MSE"):
    RPE = mean_k (R_k(s,a) - r)^2. The paper writes one reward estimate; with twin EMCN
    critics we average the two (symmetric, no extra max bias).
    ``priority_form='reference'`` (authors' code): p = max(max_k 0.5 (R_k - r)^2, 1)^0.7.
    IS weights: beta constant at 0.4 (paper, section Experiments); the reference code's
    schedule is ``beta_schedule='reference'``.
    ``score_on_insert`` (default True, Algorithm 1: a transition is scored with the reward
    head when it is stored): the trainer sends priorities for new slots; False gives them
    the running maximum instead (the reference code). The strategy itself only stores it.
    """

    name = 'rpe'
    alpha = 0.7
    eps = 1e-6
    default_beta_schedule = 'constant'
    uses_model_heads = True
    PRIORITY_FORMS = ('paper', 'reference')
    PRIORITY_NORMS = ('abs', 'squared')

    def __init__(self, capacity: int, priority_form: str = 'paper', priority_norm: str = 'abs',
                 score_on_insert: bool = True, **options):
        if priority_form not in self.PRIORITY_FORMS:
            raise ValueError(f'priority_form must be one of {self.PRIORITY_FORMS}, '
                             f'got {priority_form!r}')
        if priority_norm not in self.PRIORITY_NORMS:
            raise ValueError(f'priority_norm must be one of {self.PRIORITY_NORMS}, '
                             f'got {priority_norm!r}')
        if not isinstance(score_on_insert, bool):
            raise ValueError(f'score_on_insert must be true or false, got {score_on_insert!r}')
        super().__init__(capacity, **options)
        self.priority_form = priority_form
        self.priority_norm = priority_norm
        self.score_on_insert = score_on_insert

    def rpe(self, reward_err: np.ndarray) -> np.ndarray:
        """(B,) RPE of twin signed reward errors (2, B) under ``priority_norm``."""
        if self.priority_norm == 'squared':
            return (reward_err ** 2).mean(axis=0)
        return np.abs(reward_err).mean(axis=0)

    def compute_priorities(self, errors: CriticErrors) -> np.ndarray:
        reward_err = _twin(errors, 'reward_err')
        if self.priority_form == 'reference':
            p = np.maximum((0.5 * reward_err ** 2).max(axis=0), 1.0) ** self.alpha
        else:
            p = (self.rpe(reward_err) + self.eps) ** self.alpha
        return p.astype(np.float32)


class SignedRPEStrategy(RPEPERStrategy):
    """Signed RPE (the paper's future work: "signed RPE for actor and critic networks
    inspired by the results of LA3P"): one signed score, two sampling distributions.

    Score of a transition: the signed reward prediction error of the twin EMCN critics,
        delta_i = mean_k R_k(s_i, a_i) - r_i      (> 0: the critic over-predicts the reward)
    Critic rows (B, IS weights as RPE-PER) are drawn by its size, as RPE-PER does:
        p_critic,i = (|delta_i| + eps)^alpha       (``priority_norm='squared'``: delta_i^2)
    Actor rows (B_actor, ROLE_ACTOR, no IS weights) are drawn by its sign and size:
        p_actor,i  = (1 + max(delta_i, 0))^-alpha  in (0, 1]

    Why this actor distribution: the policy step at s follows grad_a Q(s, a), and Q
    contains the predicted reward; where the critic over-predicts the reward, Q is likely
    over-estimated around a and the actor would chase the over-estimation (the failure
    TD3's clipped double Q exists to damp). Those rows are drawn less, the more so the
    larger the over-prediction, as LA3P draws its actor rows away from large TD errors.
    Under-predictions are the conservative direction and keep the full rate, so the actor
    still learns from the pleasant surprises. The bound (0, 1] means no row is starved,
    and new transitions (actor priority 1) are drawn at the full rate until scored.

    One critic step then one actor step per update. ``compute_priorities`` returns delta
    itself (``signed_priorities``): ``update_priorities`` maps it onto both trees, so the
    one-number-per-row priority path (and its ROS message) carries both priorities.
    """

    name = 'signed_rpe'
    signed_priorities = True

    def __init__(self, capacity: int, priority_form: str = 'paper', **options):
        if priority_form != 'paper':
            raise ValueError("signed_rpe uses the paper's priority form only (its score is "
                             f"the signed twin-mean RPE), got priority_form={priority_form!r}")
        super().__init__(capacity, priority_form=priority_form, **options)
        self.actor_tree = SumTree(capacity)

    def critic_priority(self, delta: np.ndarray) -> np.ndarray:
        size = delta ** 2 if self.priority_norm == 'squared' else np.abs(delta)
        return (size + self.eps) ** self.alpha

    def actor_priority(self, delta: np.ndarray) -> np.ndarray:
        return (1.0 + np.maximum(delta, 0.0)) ** -self.alpha

    def compute_priorities(self, errors: CriticErrors) -> np.ndarray:
        return _twin(errors, 'reward_err').mean(axis=0).astype(np.float32)

    def on_insert(self, indices) -> None:
        super().on_insert(indices)
        self.actor_tree.update(indices, 1.0)

    def update_priorities(self, indices, priorities) -> None:
        delta = np.asarray(priorities, dtype=np.float64)
        self.tree.update(indices, self.critic_priority(delta))
        self.actor_tree.update(indices, self.actor_priority(delta))

    def sample(self, size, batch_size, actor_batch_size, rng):
        critic, weights = self._prioritised(size, batch_size, rng)
        actor = self.actor_tree.sample(actor_batch_size, rng) if actor_batch_size > 0 \
            else np.empty(0, dtype=np.int64)
        idx = np.concatenate([critic, actor])
        roles = np.concatenate([np.full(batch_size, ROLE_CRITIC_PRIORITISED, dtype=np.uint8),
                                np.full(actor.size, ROLE_ACTOR, dtype=np.uint8)])
        return idx, np.concatenate([weights, np.ones(actor.size, dtype=np.float32)]), roles

    def state_dict(self) -> dict:
        state = super().state_dict()
        state['actor_leaves'] = self.actor_tree.state_dict()['leaves']
        return state

    def load_state_dict(self, state: dict) -> None:
        super().load_state_dict(state)
        self.actor_tree.load_state_dict({'leaves': state['actor_leaves'],
                                         'max_value': np.float64(1.0)})


class EntropyRPEStrategy(RPEPERStrategy):
    """Entropy RPE for SAC (the paper's future work: "integrate an entropy-based component
    ... prioritise transitions where the policy was more exploratory (higher entropy)").

    Each transition stores log pi_b(a_i | s_i), the behaviour policy's log-probability of
    its action when it was taken (the ``log_prob`` column; random warm-up actions store the
    uniform density's, -|A| log 2). Its per-dimension entropy estimate at that time is
        h_i = -log pi_b(a_i | s_i) / |A|,
    and the priority multiplies RPE-PER's by an entropy factor:
        p_i = ((RPE_i + eps) * exp(eta * clip(h_i, -c, c)))^alpha
            = p_rpe,i * exp(alpha * eta * clip(h_i, -c, c))
    with eta = ``entropy_weight`` (0.5) and c = ``entropy_clip`` (2); a row without a
    stored log-prob (NaN) gets factor 1. With ``priority_form='reference'`` p_rpe is the
    reference form.

    Why: multiplicative, so a transition without reward surprise stays rare however
    exploratory its action was (RPE leads, entropy modulates); the exponential of h is
    positive and, per action dimension, comparable across tasks (SAC's target entropy
    -|A| is h = -1, the factor e^-0.5; uniform warm-up actions h = log 2, the factor 1.41);
    the clip bounds the ratio between the most and the least exploratory row at
    e^(2 eta c) = e^2, so none is starved and none dominates. The log-prob is the one
    stored at collection, "the entropy of the action distribution at the time of
    experience" as the paper puts it, and not recomputed under today's policy (that would
    measure the current policy, and cost an actor pass per row).
    """

    name = 'entropy_rpe'
    needs_log_prob = True

    def __init__(self, capacity: int, entropy_weight: float = 0.5, entropy_clip: float = 2.0,
                 **options):
        for key, v in (('entropy_weight', entropy_weight), ('entropy_clip', entropy_clip)):
            if not (isinstance(v, (int, float)) and not isinstance(v, bool)
                    and np.isfinite(v) and v >= 0):
                raise ValueError(f'{key} must be a finite number >= 0, got {v!r}')
        super().__init__(capacity, **options)
        self.entropy_weight = float(entropy_weight)
        self.entropy_clip = float(entropy_clip)

    def entropy_factor(self, log_prob, act_dim) -> np.ndarray:
        """exp(eta * clip(-log_prob / act_dim, -c, c)), 1 where log_prob is NaN."""
        h = -np.asarray(log_prob, dtype=np.float64) / float(act_dim)
        f = np.exp(self.entropy_weight * np.clip(h, -self.entropy_clip, self.entropy_clip))
        return np.where(np.isnan(h), 1.0, f)

    def compute_priorities(self, errors: CriticErrors) -> np.ndarray:
        p = super().compute_priorities(errors).astype(np.float64)
        if errors.log_prob is None:
            return p.astype(np.float32)
        if errors.act_dim is None:
            raise ValueError('entropy_rpe: CriticErrors.act_dim is required with log_prob')
        factor = self.entropy_factor(errors.log_prob, errors.act_dim)
        return (p * factor ** self.alpha).astype(np.float32)


# ---------------------------------------------------------------------- factory
_CLASSES = {'uniform': UniformStrategy, 'per': PERStrategy, 'lap': LAPStrategy,
            'la3p': LA3PStrategy, 'maper': MaPERStrategy, 'rpe': RPEPERStrategy,
            'signed_rpe': SignedRPEStrategy, 'entropy_rpe': EntropyRPEStrategy}


# Every option any strategy takes. make_strategy passes a strategy only the ones it uses,
# so one ``replay:`` config block can be shared across strategies; a misspelt name raises.
_PROPORTIONAL_OPTIONS = ('alpha', 'eps', 'beta0', 'beta_schedule', 'beta_anneal_samples',
                         'beta_increment', 'stratified')
_RPE_OPTIONS = _PROPORTIONAL_OPTIONS + ('priority_form', 'priority_norm', 'score_on_insert')
_OPTIONS = {'uniform': (), 'per': _PROPORTIONAL_OPTIONS, 'lap': _PROPORTIONAL_OPTIONS,
            'la3p': _PROPORTIONAL_OPTIONS + ('la3p_structure', 'prioritized_fraction'),
            'maper': _PROPORTIONAL_OPTIONS, 'rpe': _RPE_OPTIONS,
            'signed_rpe': _PROPORTIONAL_OPTIONS + ('priority_norm', 'score_on_insert'),
            'entropy_rpe': _RPE_OPTIONS + ('entropy_weight', 'entropy_clip')}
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


# Sources of the strategies' option defaults (rpe-train writes them into config.yaml).
_RPE_SOURCES = {
    'alpha': '[paper] alpha 0.7', 'eps': '[paper] eq. 14: p = RPE + eps (eps 1e-6: [ref])',
    'beta0': '[paper] beta 0.4', 'beta_schedule': '[paper] beta set to 0.4 (constant)',
    'priority_form': '[paper] eq. 13-14',
    'priority_norm': '[paper] Algorithm 1 and eq. 14 write |R - r| (eq. 13 "MSE": squared)',
    'score_on_insert': '[paper] Algorithm 1: scored when stored',
}
_OPTION_SOURCES = {
    'per': {'alpha': '[PER] Schaul et al. 2016: alpha 0.6', 'eps': '[PER] p = |td| + eps',
            'beta0': '[PER] beta0 0.4', 'beta_schedule': '[PER] beta annealed linearly to 1',
            'beta_anneal_samples': '[choice] over 1M sample calls (the paper\'s 1M steps)'},
    'lap': {'alpha': '[LAP] Fujimoto et al. 2020: alpha 0.4, min priority 1'},
    'la3p': {'alpha': '[LA3P] Saglam et al. 2022: alpha 0.4, min priority 1',
             'la3p_structure': "[LA3P] the authors' update_parameters (two critic steps)",
             'prioritized_fraction': '[LA3P] --prioritized_fraction 0.5'},
    'maper': {'alpha': '[MaPER] alpha 0.7', 'eps': '[MaPER] 1e-6',
              'beta0': '[paper] beta 0.4 "as described in" MaPER',
              'beta_schedule': '[paper] beta 0.4 (constant)'},
    'rpe': _RPE_SOURCES,
    'signed_rpe': {**_RPE_SOURCES, 'priority_norm': '[choice] as RPE-PER (signed_rpe)'},
    'entropy_rpe': {**_RPE_SOURCES,
                    'entropy_weight': '[choice] eta 0.5: entropy factor in [e^-1, e^1]',
                    'entropy_clip': '[choice] h clipped to [-2, 2] nats per action dimension'},
}


def option_sources(strategy: ReplayStrategy) -> dict:
    """{option: (effective value, source)} of the options ``strategy`` takes."""
    out = {}
    table = {'beta_increment': '[ref] 2e-7 per sample call',
             'stratified': '[ref] independent draws, as the references\' sum trees',
             **_OPTION_SOURCES.get(strategy.name, {})}
    for name in _OPTIONS.get(strategy.name, ()):
        if name in ('beta_anneal_samples',) and getattr(strategy, 'beta_schedule', '') != 'linear':
            continue
        if name == 'beta_increment' and getattr(strategy, 'beta_schedule', '') != 'reference':
            continue
        if name == 'beta0' and not getattr(strategy, 'importance_weights', False):
            continue
        if name == 'beta_schedule' and not getattr(strategy, 'importance_weights', False):
            continue
        value = getattr(strategy, name, None)
        if isinstance(value, (bool, int, float, str)):
            out[name] = (value, table.get(name, '[choice]'))
    return out
