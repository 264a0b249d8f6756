"""The contracts between replay storage, replay strategies and the agents.

These types are the seam between the replay node (which stores and samples) and the
learner node (which computes losses and new priorities): both sides instantiate the
same strategy class by name, the replay node uses its *sampling half*, the learner its
*learning half*. In the in-process trainer one object plays both parts.
"""
from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import ClassVar, Iterable, Mapping

import numpy as np

# Role of each sampled row. Most strategies return one batch whose rows train both the
# critic and the actor. LA3P splits its rows: a uniform half and a prioritised half for
# the critic, and an inverse-priority batch for the actor.
ROLE_CRITIC_AND_ACTOR = 0
ROLE_CRITIC_UNIFORM = 1
ROLE_CRITIC_PRIORITISED = 2
ROLE_ACTOR = 3
# Rows stored since the last batch, sent for scoring only (RPE-PER's Algorithm 1 scores a
# transition when it is stored; in the graph the learner, which has the critic, does it).
ROLE_SCORE = 4


@dataclass
class TransitionBatch:
    """Flat float32 arrays of B transitions (terminated/truncated as float32 0/1)."""

    obs: np.ndarray          # (B, obs_dim) float32
    action: np.ndarray       # (B, act_dim) float32, in [-1, 1] (normalised action space)
    reward: np.ndarray       # (B,) float32
    next_obs: np.ndarray     # (B, obs_dim) float32
    terminated: np.ndarray   # (B,) float32: 1 = no bootstrap
    truncated: np.ndarray    # (B,) float32: time limit; still bootstraps
    # (B,) float32 log pi(a|s) of the behaviour policy when the action was taken (NaN where
    # unknown); None: not recorded. ``entropy_rpe`` prioritises by it.
    log_prob: np.ndarray | None = None

    # The arrays every batch has, in field order (log_prob, optional, is not among them).
    ROW_FIELDS: ClassVar[tuple[str, ...]] = ('obs', 'action', 'reward', 'next_obs',
                                             'terminated', 'truncated')

    def __len__(self) -> int:
        return int(self.reward.shape[0])

    def arrays(self) -> dict[str, np.ndarray]:
        """The ``ROW_FIELDS`` arrays by name (views, not copies)."""
        return {'obs': self.obs, 'action': self.action, 'reward': self.reward,
                'next_obs': self.next_obs, 'terminated': self.terminated,
                'truncated': self.truncated}

    @classmethod
    def from_arrays(cls, arrays: Mapping[str, np.ndarray], prefix: str = '',
                    log_prob: np.ndarray | None = None) -> TransitionBatch:
        """The batch of ``arrays[prefix + name]`` for each of ``ROW_FIELDS`` (KeyError
        naming the first one missing)."""
        return cls(*(arrays[prefix + name] for name in cls.ROW_FIELDS), log_prob=log_prob)

    def _map(self, fn) -> TransitionBatch:
        lp = self.log_prob
        return TransitionBatch(fn(self.obs), fn(self.action), fn(self.reward),
                               fn(self.next_obs), fn(self.terminated), fn(self.truncated),
                               log_prob=None if lp is None else fn(lp))

    def slice(self, start: int | None = None, stop: int | None = None) -> TransitionBatch:
        """Rows [start, stop) of every array, log_prob included (numpy views)."""
        return self._map(lambda a: a[start:stop])

    def take(self, rows: np.ndarray) -> TransitionBatch:
        """The rows picked by ``rows`` (integer indices or a boolean mask) of every array,
        log_prob included (copies, in the order of ``rows``)."""
        return self._map(lambda a: a[rows])

    @classmethod
    def concat(cls, batches: Iterable[TransitionBatch]) -> TransitionBatch:
        """The batches' rows one after another. log_prob is kept only when every batch has
        it (None otherwise: unknown rows must not pass for recorded ones). One batch is
        returned as it is (no copy); none is a ValueError."""
        batches = list(batches)
        if not batches:
            raise ValueError('concat() needs at least one batch')
        if len(batches) == 1:
            return batches[0]
        log_probs = [b.log_prob for b in batches]
        return cls(*(np.concatenate([getattr(b, name) for b in batches])
                     for name in cls.ROW_FIELDS),
                   log_prob=None if any(lp is None for lp in log_probs)
                   else np.concatenate(log_probs))


@dataclass
class SampledBatch:
    """What a sample returns: the data plus what the learner needs to send priorities back."""

    data: TransitionBatch
    indices: np.ndarray      # (B,) int64 buffer slots
    weights: np.ndarray      # (B,) float32 importance-sampling weights (ones if unweighted)
    roles: np.ndarray        # (B,) uint8, ROLE_* above
    generation: int          # buffer insert count when sampled (stale-update detection)


@dataclass
class CriticErrors:
    """Per-sample errors of the twin critics on the critic rows of a batch (numpy, float32).

    ``td`` is Q_k(s,a) - y; ``reward_err`` is R_k(s,a) - r (signed); ``state_err`` is the
    mean over state dims of (T_k(s,a) - s')^2. First axis: critic k in {0, 1}.
    ``reward_err``/``state_err`` are None for critics without model heads.
    ``xi`` = (xi1, xi2, xi3), the critic's loss weights (eq. 12); MaPER's priority uses
    xi2 and xi3 (None: all 1). ``log_prob``: the rows' stored behaviour log-probabilities
    (``entropy_rpe``).
    """

    td: np.ndarray                       # (2, B)
    reward_err: np.ndarray | None = None  # (2, B)
    state_err: np.ndarray | None = None   # (2, B)
    xi: tuple | None = None              # (xi1, xi2, xi3) or None
    log_prob: np.ndarray | None = None   # (B,) behaviour log pi(a|s) of the rows, or None
    act_dim: int | None = None           # |A|, with log_prob (per-dimension entropy)


class ReplayStrategy(ABC):
    """One replay strategy: how to sample, how to weight, how to score, which TD loss.

    Sampling half (replay side): ``on_insert``, ``sample``, ``update_priorities``,
    ``get_priorities``.
    Learning half (learner side): ``compute_priorities``, ``td_loss``, and the flags
    ``uses_model_heads`` / ``q_target_uses_predicted_reward`` that pick the critic.
    The loops read the capabilities ``score_on_insert`` and ``needs_log_prob``.
    """

    name: str = ''
    prioritised: bool = True          # False: priorities are ignored (uniform)
    uses_model_heads: bool = False    # critic predicts reward + next state (EMCN / MaCN)
    q_target_uses_predicted_reward: bool = False  # MaCN (MaPER): y uses R(s,a), not r
    # RPE-PER's Algorithm 1: the learner scores each transition when it is stored (its
    # priority is then compute_priorities of the reward head's error, not the running max).
    score_on_insert: bool = False
    # Each stored transition carries the behaviour policy's log pi(a|s) (entropy_rpe).
    needs_log_prob: bool = False
    # Importance-sampling weights and their exponent's schedule (proportional strategies:
    # 'constant' | 'linear' | 'reference'); None where samples are unweighted.
    importance_weights: bool = False
    beta_schedule: str | None = None

    @abstractmethod
    def on_insert(self, indices: np.ndarray) -> None:
        """New transitions were written at ``indices`` (give them the running max priority)."""

    @abstractmethod
    def sample(self, size: int, batch_size: int, actor_batch_size: int,
               rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Return (indices int64, weights float32, roles uint8) over slots [0, size)."""

    @abstractmethod
    def update_priorities(self, indices: np.ndarray, priorities: np.ndarray) -> None:
        """Set final priorities (already exponentiated by alpha) for ``indices``."""

    def get_priorities(self, indices: np.ndarray) -> np.ndarray:
        """The current final priorities of ``indices`` (train.csv's priority stats); this
        default, all 1, is a strategy that keeps none."""
        return np.ones(np.shape(indices), dtype=np.float64)

    @abstractmethod
    def compute_priorities(self, errors: CriticErrors) -> np.ndarray:
        """Final (B,) float32 priorities of the critic rows from the critics' errors."""

    # Whether ``compute_priorities`` returns a signed score (``signed_rpe``) that
    # ``update_priorities`` maps onto its trees, rather than non-negative final priorities.
    signed_priorities: bool = False

    @abstractmethod
    def td_loss(self, td, roles):
        """Per-sample TD loss of the twin critics: td (2, B) torch -> (2, B); MSE by default."""

    def update_plan(self, roles: np.ndarray) -> list[tuple[np.ndarray, np.ndarray | None]]:
        """The steps of one update as (critic rows, actor rows) index arrays into the batch.

        Each entry is one critic gradient step on its critic rows followed by the actor
        step (TD3: on policy-delay updates) on its actor rows (None: no actor step).
        Default: one step; ROLE_ACTOR rows train the actor only, the rest the critic; with
        no ROLE_ACTOR rows the critic rows train the actor too.
        """
        roles = np.asarray(roles)
        actor = np.flatnonzero(roles == ROLE_ACTOR)
        critic = np.flatnonzero(roles != ROLE_ACTOR)
        return [(critic, actor if actor.size else critic)]
