"""S independent SAC agents (one per seed) whose networks are batched parameters.

``SeedBatchedSAC`` is built from S ordinary ``SACAgent`` objects (same config, one seed
each) and trains all S in lockstep (``batched``'s module docstring says how, and what
differs from S separate runs: floating-point rounding only). The SAC maths is the single
agent's own (``sac.soft_target_value``, ``sac.policy_and_alpha_step``, ``sac.policy_actions``)
with a leading seed axis: each seed's reparameterisation noise comes from the generator
of its own ``SACAgent``, its exploration noise from its own numpy Generator, and its
temperature log alpha is row s of an (S, 1) parameter with its own Adam moments.
"""
from __future__ import annotations


import torch
from torch import nn

from .base import _adam
from .batched import SeedBatchedAgents, _adam_state_part, stacked_linears
from .nets import fp32_out, tanh_gaussian
from .sac import SACAgent, policy_actions, policy_and_alpha_step, soft_target_value


class SeedGaussianActors(nn.Module):
    """S tanh-Gaussian actors (``GaussianActor``): (S, B, obs) -> (mean, log_std) (S, B, A)."""

    def __init__(self, actors: list):
        super().__init__()
        a0 = actors[0]
        self.log_std_min, self.log_std_max = a0.log_std_min, a0.log_std_max
        self.layers = nn.ModuleList(stacked_linears([a.layers[i] for a in actors])
                                    for i in range(len(a0.layers)))
        self.mean = stacked_linears([a.mean for a in actors])
        self.log_std = stacked_linears([a.log_std for a in actors])

    def forward(self, obs):
        h = obs
        for layer in self.layers:
            h = torch.relu_(layer(h))
        log_std = fp32_out(self.log_std, h).clamp(self.log_std_min, self.log_std_max)
        return fp32_out(self.mean, h), log_std

    def sample(self, obs, generators: list):
        """Reparameterised samples, seed s's noise from ``generators[s]``: (actions (S, B, A),
        log_prob (S, B)), as ``GaussianActor.sample`` per seed."""
        mean, log_std = self(obs)
        eps = torch.stack([torch.randn(mean.shape[1:], generator=g, device=mean.device,
                                       dtype=mean.dtype) for g in generators])
        return tanh_gaussian(mean, log_std, eps)


class SeedBatchedSAC(SeedBatchedAgents):
    """S SAC agents trained in lockstep with batched parameters."""

    agent_class = SACAgent
    STACKED = SeedBatchedAgents.STACKED + (('actor', 'actor_opt'),)

    def _build_actor(self) -> None:
        agents = self.agents
        self.generators = [ag.generator for ag in agents]
        self.target_entropy = agents[0].target_entropy
        self.actor = SeedGaussianActors([ag.actor for ag in agents]).to(self.device)
        self.actor_opt = _adam(self.actor.parameters(), self.cfg.actor_lr)
        autotune = agents[0].alpha_opt is not None
        self.log_alpha = torch.stack([ag.log_alpha.detach() for ag in agents]).reshape(
            self.S, 1).clone().requires_grad_(autotune)
        self.alpha_opt = _adam([self.log_alpha], self.cfg.alpha_lr) if autotune else None
        states = [ag.alpha_opt.state.get(ag.log_alpha) for ag in agents] if autotune else []
        if any(states):
            if not all(states) or len({float(st['step']) for st in states}) != 1:
                raise ValueError('seed-batched agents must have taken the same optimiser steps')
            self.alpha_opt.state[self.log_alpha] = {
                'step': states[0]['step'].clone(),
                **{k: torch.stack([st[k] for st in states]).reshape(self.S, 1)
                   for k in ('exp_avg', 'exp_avg_sq')}}

    @property
    def alpha(self) -> torch.Tensor:
        return self.log_alpha.detach().exp()                                 # (S, 1)

    def _target_value(self, next_obs):
        return soft_target_value(self, next_obs, self.generators)

    def _actor_step(self, rows):
        return policy_and_alpha_step(self, rows.obs, self.generators)

    @torch.no_grad()
    def export(self, s: int) -> None:
        super().export(s)
        ag = self.agents[s]
        ag.log_alpha.copy_(self.log_alpha[s, 0])
        if self.alpha_opt is not None and self.log_alpha in self.alpha_opt.state:
            ag.alpha_opt.state[ag.log_alpha] = _adam_state_part(
                self.alpha_opt.state[self.log_alpha], lambda t: t[s, 0])

    @torch.no_grad()
    def act(self, obs: list, explore: bool, rngs: list, with_log_prob: bool = False):
        """One action per seed, as ``SACAgent.act`` (noise from each seed's numpy Generator);
        ``with_log_prob``: (actions, log pi(a|s) per seed)."""
        mean, log_std = self.actor(self._stack(obs).unsqueeze(1))            # (S, 1, A)
        a, logp = policy_actions(mean, log_std, explore, rngs)
        out = list(a[:, 0])
        if with_log_prob:
            return out, list(logp[:, 0])
        return out


__all__ = ['SeedBatchedSAC', 'SeedGaussianActors']
