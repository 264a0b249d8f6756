"""What the training loop asks of a learner: S >= 1 seeds' agents behind one object.

Every method takes and returns one entry per seed, in the runs' order. ``SingleAgent``
adapts one single-seed agent (``TD3Agent``, ``SACAgent``) as S = 1; ``SeedBatchedTD3``
(batched.py) trains S TD3 seeds with batched networks and meets the same interface.
"""
from __future__ import annotations

from typing import Protocol

import numpy as np

from ..replay.api import SampledBatch, TransitionBatch


class SeedLearner(Protocol):
    updates: int      # updates made so far (each one updates every seed once)

    def act(self, obs: list, explore: bool, rngs: list, with_log_prob: bool = False):
        """One action per seed (and, with ``with_log_prob``, the list of their behaviour
        log-probs too); exploration noise from each seed's own numpy Generator."""

    def score(self, datas: list[TransitionBatch]) -> list[np.ndarray]:
        """Insert-time priorities of each seed's new transitions (``score_on_insert``)."""

    def update(self, batches: list[SampledBatch]) -> list:
        """One update of every seed on its own batch; one ``UpdateResult`` per seed."""

    def export(self, s: int) -> None:
        """Make seed ``s``'s own agent hold its current state (before it is evaluated or
        checkpointed)."""

    def export_all(self) -> None:
        """``export`` every seed."""


class SingleAgent:
    """One single-seed agent as a ``SeedLearner`` with S = 1 (it is its own state)."""

    def __init__(self, agent):
        self.agent = agent

    @property
    def updates(self) -> int:
        return self.agent.updates

    def act(self, obs: list, explore: bool, rngs: list, with_log_prob: bool = False):
        if with_log_prob:
            action, log_prob = self.agent.act(obs[0], explore=explore, rng=rngs[0],
                                              with_log_prob=True)
            return [action], [log_prob]
        return [self.agent.act(obs[0], explore=explore, rng=rngs[0])]

    def score(self, datas: list[TransitionBatch]) -> list[np.ndarray]:
        return [self.agent.score(datas[0])]

    def update(self, batches: list[SampledBatch]) -> list:
        return [self.agent.update(batches[0])]

    def export(self, s: int) -> None:
        pass

    def export_all(self) -> None:
        pass
