"""S independent TD3 agents (one per seed) whose networks are batched parameters.

``SeedBatchedTD3`` is built from S ordinary ``TD3Agent`` objects (same config, one seed
each) and from then on trains all S in lockstep: one update of the batched agent is one
``TD3Agent.update`` of every seed, computed with one batched matmul per layer instead of
S separate passes, so the Python and autograd overhead is paid once for all seeds and the
GEMMs are S times larger. Per layer the parameters are stacked along a leading axis:

    critics  (2S, in, out)   seed s owns rows 2s, 2s+1 (its twin critic, as in TwinCritic)
    actors   (S, in, out)    seed s owns row s (nn.Linear's (out, in) weight, transposed)

The seeds stay independent: each keeps its own replay buffer, strategy, xi, torch
generator (its target-smoothing noise comes from the generator of its own ``TD3Agent``,
drawn with the same shapes in the same order as a single-seed run) and its own losses;
the batched loss is the sum of the S per-seed losses, whose gradients with respect to
the S disjoint parameter blocks are each seed's own. Adam and Polyak averaging act
elementwise, so per seed they are exactly the single-seed maths. What differs from S
separate runs is only floating-point rounding: a batched matmul may sum in another order
than the single agent's ``addmm`` (the actor and Q1), so a seed's trajectory is
statistically, not bitwise, the same as the same seed run alone.

The losses, target smoothing, exploration noise, priorities and the stats transfer are
the single-seed agent's own functions (``training.agent_maths``), applied with a leading
seed axis.

``export(s)`` writes seed ``s``'s weights, target weights and Adam state back into its
``TD3Agent``, so evaluation, checkpoints (``TD3Agent.state_dict``) and publishing use the
single-seed code unchanged; a checkpoint of a batched run resumes as a single-seed run.

Not covered: SAC, and LA3P (its actor rows are a separate sample per seed); both raise.
"""
from __future__ import annotations

import numpy as np
import torch
from torch import nn

from .base import TD3Agent, UpdateResult, _adam, polyak
from ..config import SEED_BATCHED_BUFFERS
from .nets import FusedLinear, TwinCritic, fp32_out
from .precision import autocast
from ..replay.api import ROLE_ACTOR, SampledBatch, TransitionBatch
from .maths import (clipped_double_q, critic_scalars, emcn_loss,
                                   insert_priorities, model_errors, priorities,
                                   smoothed_target_action, td_target, to_host)
from .maths import explore as explore_with_noise

# How one seed's tensor sits in a stacked tensor (also used for Adam's moments).
TWIN, LINEAR_WEIGHT, LINEAR_BIAS = 'twin', 'linear_weight', 'linear_bias'


def _gather(kind: str, parts: list[torch.Tensor]) -> torch.Tensor:
    if kind == TWIN:                        # (2, ...) each -> (2S, ...)
        return torch.cat(parts, 0)
    if kind == LINEAR_WEIGHT:               # (out, in) each -> (S, in, out)
        return torch.stack([p.t() for p in parts])
    return torch.stack(parts).unsqueeze(1)  # LINEAR_BIAS: (out,) each -> (S, 1, out)


def _part(kind: str, stacked: torch.Tensor, s: int) -> torch.Tensor:
    if kind == TWIN:
        return stacked[2 * s:2 * s + 2]
    if kind == LINEAR_WEIGHT:
        return stacked[s].t()
    return stacked[s, 0]


class SeedCritics(nn.Module):
    """S twin critics. ``forward(obs (S,B,o), act (S,B,a))`` returns q (S,2,B),
    r_hat (S,2,B) or None, s_hat (S,2,B,o) or None -- fp32, as ``TwinCritic``."""

    def __init__(self, critics: list):
        super().__init__()
        c0 = critics[0]
        self.S, self.model_heads = len(critics), c0.model_heads
        self.layers = nn.ModuleList(
            FusedLinear.from_tensors(_gather(TWIN, [c.layers[i].weight for c in critics]),
                                     _gather(TWIN, [c.layers[i].bias for c in critics]))
            for i in range(len(c0.layers)))
        self.out = FusedLinear.from_tensors(_gather(TWIN, [c.out.weight for c in critics]),
                                            _gather(TWIN, [c.out.bias for c in critics]))

    def _features(self, obs, act):
        S, B = obs.shape[:2]
        h = torch.cat([obs, act], dim=-1)                            # (S, B, in)
        h = h.unsqueeze(1).expand(S, 2, B, h.shape[-1]).reshape(2 * S, B, h.shape[-1])
        for layer in self.layers:
            h = torch.relu_(layer(h))                                # (2S, B, hidden)
        return h

    def forward(self, obs, act, heads: bool = True):
        S, B = obs.shape[:2]
        h = self._features(obs, act)
        if not (heads and self.model_heads):
            q = fp32_out(lambda h: torch.baddbmm(self.out.bias[:, :, :1], h,
                                                 self.out.weight[:, :, :1]), h)
            return q.view(S, 2, B), None, None
        y = fp32_out(self.out, h).view(S, 2, B, -1)
        return y[..., 0], y[..., 1], y[..., 2:]

    def q1(self, obs, act):
        """Q of each seed's first critic, (S, B), with the critic weights detached (TD3's
        actor loss: the critic is frozen for the actor step)."""
        S = self.S
        h = torch.cat([obs, act], dim=-1)
        for layer in self.layers:
            w = layer.weight.detach().view(S, 2, *layer.weight.shape[1:])[:, 0]
            b = layer.bias.detach().view(S, 2, 1, -1)[:, 0]
            h = torch.relu_(torch.baddbmm(b, h, w))
        w = self.out.weight.detach().view(S, 2, *self.out.weight.shape[1:])[:, 0, :, :1]
        b = self.out.bias.detach().view(S, 2, 1, -1)[:, 0, :, :1]
        return fp32_out(lambda h: torch.baddbmm(b, h, w), h).squeeze(-1)


class SeedActors(nn.Module):
    """S deterministic actors: (S, B, obs) -> tanh(...) (S, B, act), fp32."""

    def __init__(self, actors: list):
        super().__init__()
        n = len(actors[0].layers)
        self.layers = nn.ModuleList(
            FusedLinear.from_tensors(_gather(LINEAR_WEIGHT, [a.layers[i].weight for a in actors]),
                                     _gather(LINEAR_BIAS, [a.layers[i].bias for a in actors]))
            for i in range(n))

    def forward(self, obs):
        h = obs
        for layer in self.layers[:-1]:
            h = torch.relu_(layer(h))
        return torch.tanh(fp32_out(self.layers[-1], h))


def _kinds(module: nn.Module) -> list[str]:
    """The stacking kind of each parameter of a per-seed module, in parameters() order."""
    if isinstance(module, (SeedCritics, TwinCritic)):
        return [TWIN] * len(list(module.parameters()))
    return [LINEAR_WEIGHT, LINEAR_BIAS] * (len(list(module.parameters())) // 2)


class SeedBatchedTD3:
    """S TD3 agents trained in lockstep with batched parameters (see the module docstring)."""

    def __init__(self, agents: list[TD3Agent]):
        if not agents:
            raise ValueError('SeedBatchedTD3 needs at least one agent')
        a0 = agents[0]
        for ag in agents:
            if not isinstance(ag, TD3Agent):
                raise ValueError(f'seed-batched training supports TD3 only, got '
                                 f'{type(ag).__name__}')
            if ag.strategy.name not in SEED_BATCHED_BUFFERS:
                raise ValueError(f'seed-batched training does not support '
                                 f'{ag.strategy.name} (its actor rows are sampled apart '
                                 f'from the critic rows)')
            if (ag.cfg.to_dict() != a0.cfg.to_dict() or ag.obs_dim != a0.obs_dim
                    or ag.act_dim != a0.act_dim or ag.strategy.name != a0.strategy.name
                    or ag.updates != a0.updates):
                raise ValueError('seed-batched agents must share config, dimensions, strategy '
                                 'and update count')
        self.agents, self.S = list(agents), len(agents)
        self.cfg, self.device = a0.cfg, a0.device
        self.model_heads, self.predicted_reward_target = a0.model_heads, a0.predicted_reward_target
        self.strategies = [ag.strategy for ag in agents]
        self.prioritised = bool(a0.strategy.prioritised)
        self.autocast = lambda: autocast(self.device, self.cfg.precision)
        self.critic = SeedCritics([ag.critic for ag in agents]).to(self.device)
        self.critic_target = SeedCritics([ag.critic_target for ag in agents]).to(self.device)
        self.critic_target.requires_grad_(False)
        self.actor = SeedActors([ag.actor for ag in agents]).to(self.device)
        self.actor_target = SeedActors([ag.actor_target for ag in agents]).to(self.device)
        self.actor_target.requires_grad_(False)
        self.critic_opt = _adam(self.critic.parameters(), self.cfg.critic_lr)
        self.actor_opt = _adam(self.actor.parameters(), self.cfg.actor_lr)
        self._gather_opt(self.critic_opt, self.critic, [ag.critic_opt for ag in agents],
                         [ag.critic for ag in agents])
        self._gather_opt(self.actor_opt, self.actor, [ag.actor_opt for ag in agents],
                         [ag.actor for ag in agents])
        self.updates = a0.updates
        self._xi_key, self._xi = None, None

    # ---- moving state between the batched agent and the per-seed agents -----------------
    @staticmethod
    def _gather_opt(opt, stacked, opts, modules) -> None:
        kinds = _kinds(modules[0])
        per_seed = [list(m.parameters()) for m in modules]
        for j, (P, kind) in enumerate(zip(stacked.parameters(), kinds)):
            states = [o.state.get(ps[j], {}) for o, ps in zip(opts, per_seed)]
            if not any(states):
                continue
            if not all(states) or len({float(st['step']) for st in states}) != 1:
                raise ValueError('seed-batched agents must have taken the same optimiser steps')
            opt.state[P] = {'step': states[0]['step'].clone(),
                            **{k: _gather(kind, [st[k] for st in states]).contiguous()
                               for k in ('exp_avg', 'exp_avg_sq')}}

    @torch.no_grad()
    def export(self, s: int) -> None:
        """Write seed ``s``'s weights, targets and Adam state into ``self.agents[s]``."""
        ag = self.agents[s]
        pairs = ((self.critic, ag.critic, self.critic_opt, ag.critic_opt),
                 (self.critic_target, ag.critic_target, None, None),
                 (self.actor, ag.actor, self.actor_opt, ag.actor_opt),
                 (self.actor_target, ag.actor_target, None, None))
        for stacked, single, opt, single_opt in pairs:
            for P, p, kind in zip(stacked.parameters(), single.parameters(), _kinds(single)):
                p.copy_(_part(kind, P, s))
                if opt is not None and P in opt.state:
                    st = opt.state[P]
                    single_opt.state[p] = {'step': st['step'].clone(),
                                           **{k: _part(kind, st[k], s).clone().contiguous()
                                              for k in ('exp_avg', 'exp_avg_sq')}}
        ag.updates = self.updates

    def export_all(self) -> None:
        for s in range(self.S):
            self.export(s)

    # ---- helpers --------------------------------------------------------------------------
    def _stack(self, arrays) -> torch.Tensor:
        return torch.as_tensor(np.stack([np.asarray(a, dtype=np.float32) for a in arrays]),
                               device=self.device)

    def _xi_tensor(self) -> torch.Tensor:
        key = tuple(ag.xi for ag in self.agents)
        if key != self._xi_key:
            self._xi_key = key
            self._xi = torch.tensor(key, dtype=torch.float32, device=self.device)   # (S, 3)
        return self._xi

    def _target_value(self, next_obs):
        """Clipped double-Q value of s' with target policy smoothing, (S, B)."""
        a_next = self.actor_target(next_obs)                                 # (S, B, A)
        noise = torch.stack([torch.randn(a_next.shape[1:], generator=ag.generator,
                                         device=self.device) for ag in self.agents])
        a_next = smoothed_target_action(a_next, noise, self.cfg.policy_noise, self.cfg.noise_clip)
        q_next, _, _ = self.critic_target(next_obs, a_next, heads=False)    # (S, 2, B)
        return clipped_double_q(q_next)

    # ---- the update -------------------------------------------------------------------
    def update(self, batches: list[SampledBatch]) -> list[UpdateResult]:
        """One TD3 update of every seed; ``batches[s]`` is seed s's sample."""
        if len(batches) != self.S:
            raise ValueError(f'expected {self.S} batches, got {len(batches)}')
        for b in batches:
            if (np.asarray(b.roles) == ROLE_ACTOR).any():
                raise ValueError('seed-batched training does not support actor-only rows')
        S = self.S
        obs = self._stack([b.data.obs for b in batches])                     # (S, B, o)
        action = self._stack([b.data.action for b in batches])
        reward = self._stack([b.data.reward for b in batches])               # (S, B)
        next_obs = self._stack([b.data.next_obs for b in batches])
        terminated = self._stack([b.data.terminated for b in batches])
        w = self._stack([b.weights for b in batches])
        B = obs.shape[1]
        self.updates += 1
        xi = self._xi_tensor()
        xi_cols = (xi[:, 0:1], xi[:, 1:2], xi[:, 2:3])                       # (S, 1) each

        # Critic forward of all seeds' twin critics at once.
        with self.autocast():
            q, r_hat, s_hat = self.critic(obs, action)
        with torch.no_grad():
            with self.autocast():
                v_next = self._target_value(next_obs)
            y = td_target(r_hat if self.predicted_reward_target else None, reward, terminated,
                          v_next, self.cfg.gamma)                            # (S, B)
        td = q - y.unsqueeze(-2)                                             # (S, 2, B)

        # Each seed's strategy's TD loss on each of its critics (the single-agent contract).
        l_q = torch.stack([torch.stack([self.strategies[s].td_loss(td[s, k], batches[s].roles)
                                        for k in range(2)]) for s in range(S)])
        assert l_q.shape == (S, 2, B)
        reward_err = state_err = None
        if self.model_heads:
            reward_err, state_err = model_errors(r_hat, s_hat, reward, next_obs)
        loss = emcn_loss(l_q, w, xi_cols, reward_err, state_err)
        critic_loss = loss.critic_loss                                       # (S,)
        self.critic_opt.zero_grad(set_to_none=True)
        critic_loss.sum().backward()          # disjoint parameters: each seed gets its own grad
        self.critic_opt.step()

        # Delayed actor step and Polyak updates (all seeds share the update count).
        actor_loss = None
        if self.updates % self.cfg.policy_delay == 0:
            with self.autocast():
                q1 = self.critic.q1(obs, self.actor(obs))                    # (S, B)
            actor_loss = -q1.mean(-1)                                        # (S,)
            self.actor_opt.zero_grad(set_to_none=True)
            actor_loss.sum().backward()
            self.actor_opt.step()
            polyak(self.critic_target, self.critic, self.cfg.tau)
            polyak(self.actor_target, self.actor, self.cfg.tau)

        # One device->host transfer for every seed's errors and stats.
        scalars = critic_scalars(loss, w, q, td, y, reward_err)
        if actor_loss is not None:
            scalars['actor_loss'] = actor_loss.detach()
        errors = [td] + ([reward_err, state_err] if self.model_heads else [])
        err_np, stat_np = to_host(errors, scalars)                         # (k, S, 2, B)

        results = []
        for s, ag in enumerate(self.agents):
            td_np = err_np[0, s]
            rerr_np = err_np[1, s] if self.model_heads else None
            serr_np = err_np[2, s] if self.model_heads else None
            if not ag.xi_calibrated:
                ag._calibrate_xi(td_np, rerr_np, serr_np)
            pri = None
            if self.prioritised:
                pri = priorities(self.strategies[s], td_np, rerr_np, serr_np, ag.xi, ag.act_dim,
                                 batches[s].data.log_prob)
            stats = {k: float(v[s]) for k, v in stat_np.items()}
            for k in ('reward_loss', 'state_loss', 'rpe_mean', 'actor_loss'):
                stats.setdefault(k, float('nan'))
            stats['xi1'], stats['xi2'], stats['xi3'] = (
                ag.xi if self.model_heads else (ag.xi[0], float('nan'), float('nan')))
            ag.updates = self.updates
            results.append(UpdateResult(indices=np.asarray(batches[s].indices, dtype=np.int64),
                                        priorities=pri,
                                        generation=int(batches[s].generation), stats=stats))
        return results

    # ---- acting and scoring ---------------------------------------------------------------
    @torch.no_grad()
    def act(self, obs: list, explore: bool, rngs: list, with_log_prob: bool = False):
        """One action per seed (fp32); exploration noise N(0, exploration_noise) drawn from
        each seed's own numpy generator, as ``TD3Agent.act`` draws it. ``with_log_prob``:
        (actions, NaN log-probs), as ``TD3Agent.act`` gives them."""
        a = self.actor(self._stack(obs).unsqueeze(1)).cpu().numpy()         # (S, 1, A)
        if explore:
            a = explore_with_noise(a, rngs, self.cfg.exploration_noise)
        out = list(a[:, 0].astype(np.float32))
        if with_log_prob:
            return out, [np.float32(np.nan)] * self.S
        return out

    @torch.no_grad()
    def score(self, datas: list[TransitionBatch]) -> list[np.ndarray]:
        """Insert-time priorities per seed from its reward/state heads (``TD3Agent.score``)."""
        if not self.model_heads:
            raise ValueError(f'{self.strategies[0].name}: scoring at insert needs the reward head')
        obs = self._stack([d.obs for d in datas])
        _, r_hat, s_hat = self.critic(obs, self._stack([d.action for d in datas]))
        reward_err, state_err = model_errors(r_hat, s_hat, self._stack([d.reward for d in datas]),
                                             self._stack([d.next_obs for d in datas]))
        reward_err, state_err = reward_err.cpu().numpy(), state_err.cpu().numpy()
        return [insert_priorities(self.strategies[s], reward_err[s], state_err[s], ag.xi,
                                  ag.act_dim, d.log_prob)
                for s, (ag, d) in enumerate(zip(self.agents, datas))]
