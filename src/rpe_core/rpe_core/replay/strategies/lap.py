"""LAP (Fujimoto et al. 2020) and LA3P (Saglam et al. 2022)."""
from __future__ import annotations

import numpy as np

from ..api import (ROLE_ACTOR, ROLE_CRITIC_PRIORITISED, ROLE_CRITIC_UNIFORM, CriticErrors)
from ..sum_tree import SumTree
from .base import _Proportional, _twin, lap_loss, pal_loss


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
