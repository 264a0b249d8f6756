"""RPE-PER (this paper) and its two future-work variants: signed RPE and entropy RPE."""
from __future__ import annotations

import numpy as np

from ..api import ROLE_ACTOR, ROLE_CRITIC_PRIORITISED, CriticErrors
from ..sum_tree import SumTree
from .base import _Proportional, _twin


class RPEPERStrategy(_Proportional):
    """RPE-PER (this paper): priority from the critics' reward prediction error.

    ``priority_form='paper'`` (default, eq. 13-14): p = (RPE + eps)^0.7, eps = 1e-6, with
    ``priority_norm='abs'`` (default; Algorithm 1 and eq. 14 write |.|):
    RPE = max_k |R_k(s,a) - r|, or ``'squared'`` (eq. 13 names the norm "MSE"):
    RPE = max_k (R_k(s,a) - r)^2. The paper writes one reward estimate; with twin EMCN
    critics ``twin_reduce='max'`` (default) takes the larger error, as the reference code
    does (``torch.max`` of the two critics' errors); ``'mean'`` averages the two.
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
    TWIN_REDUCTIONS = ('max', 'mean')

    def __init__(self, capacity: int, priority_form: str = 'paper', priority_norm: str = 'abs',
                 twin_reduce: str = 'max', score_on_insert: bool = True, **options):
        if priority_form not in self.PRIORITY_FORMS:
            raise ValueError(f'priority_form must be one of {self.PRIORITY_FORMS}, '
                             f'got {priority_form!r}')
        if priority_norm not in self.PRIORITY_NORMS:
            raise ValueError(f'priority_norm must be one of {self.PRIORITY_NORMS}, '
                             f'got {priority_norm!r}')
        if twin_reduce not in self.TWIN_REDUCTIONS:
            raise ValueError(f'twin_reduce must be one of {self.TWIN_REDUCTIONS}, '
                             f'got {twin_reduce!r}')
        if not isinstance(score_on_insert, bool):
            raise ValueError(f'score_on_insert must be true or false, got {score_on_insert!r}')
        super().__init__(capacity, **options)
        self.priority_form = priority_form
        self.priority_norm = priority_norm
        self.twin_reduce = twin_reduce
        self.score_on_insert = score_on_insert

    def rpe(self, reward_err: np.ndarray) -> np.ndarray:
        """(B,) RPE of twin signed reward errors (2, B) under ``priority_norm`` and
        ``twin_reduce``."""
        size = reward_err ** 2 if self.priority_norm == 'squared' else np.abs(reward_err)
        return size.max(axis=0) if self.twin_reduce == 'max' else size.mean(axis=0)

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
