"""What the training loop asks of a learner: S >= 1 seeds' agents behind one object.

Every method takes and returns one entry per seed, in the runs' order. Two kinds meet it:

* ``SeparateAgents``: S ordinary single-seed agents (``TD3Agent``, ``SACAgent``) called one
  after the other; ``SingleAgent`` is its S = 1 form, the single-seed run's learner.
* the seed-batched learners (``agents.batched_td3.SeedBatchedTD3``,
  ``agents.batched_sac.SeedBatchedSAC``): S seeds' networks as batched parameters, one
  batched pass per layer for all seeds; every replay strategy batches.

``seed_learner`` picks one for S seeds' agents.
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


class SeparateAgents:
    """S single-seed agents as one ``SeedLearner``, each updated on its own in turn (each is
    its own state: nothing to export)."""

    def __init__(self, agents: list):
        self.agents = list(agents)

    @property
    def updates(self) -> int:
        return self.agents[0].updates

    def act(self, obs: list, explore: bool, rngs: list, with_log_prob: bool = False):
        if with_log_prob:
            pairs = [ag.act(o, explore=explore, rng=rng, with_log_prob=True)
                     for ag, o, rng in zip(self.agents, obs, rngs)]
            return [a for a, _ in pairs], [lp for _, lp in pairs]
        return [ag.act(o, explore=explore, rng=rng)
                for ag, o, rng in zip(self.agents, obs, rngs)]

    def score(self, datas: list[TransitionBatch]) -> list[np.ndarray]:
        return [ag.score(d) for ag, d in zip(self.agents, datas)]

    def update(self, batches: list[SampledBatch]) -> list:
        return [ag.update(b) for ag, b in zip(self.agents, batches)]

    def export(self, s: int) -> None:
        pass

    def export_all(self) -> None:
        pass


class SingleAgent(SeparateAgents):
    """One single-seed agent as a ``SeedLearner`` with S = 1."""

    def __init__(self, agent):
        super().__init__([agent])
        self.agent = agent


LEARNER_KINDS = ('batched', 'separate')


def seed_learner(agents: list, kind: str = 'batched') -> SeedLearner:
    """The learner of S seeds' agents (one algorithm, one config): ``batched`` (the seeds'
    networks batched: ``SeedBatchedTD3`` / ``SeedBatchedSAC``) or ``separate``
    (``SeparateAgents``)."""
    if kind not in LEARNER_KINDS:
        raise ValueError(f'learner kind must be one of {LEARNER_KINDS}, got {kind!r}')
    if kind == 'separate':
        return SeparateAgents(agents)
    from ..agents.batched_sac import SeedBatchedSAC
    from ..agents.batched_td3 import SeedBatchedTD3
    batched = {'td3': SeedBatchedTD3, 'sac': SeedBatchedSAC}
    algorithm = agents[0].algorithm
    if algorithm not in batched:
        raise ValueError(f'no seed-batched learner for algorithm {algorithm!r}')
    return batched[algorithm](agents)
