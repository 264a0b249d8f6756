"""What the seed-batched learners share: S independent agents (one per seed, same config)
whose networks are batched parameters, trained in lockstep.

A seed-batched learner is built from S ordinary agents (``TD3Agent`` for
``SeedBatchedTD3``, ``SACAgent`` for ``SeedBatchedSAC``) and from then on trains all S:
one update of the batched learner is one ``update`` of every seed's agent, computed with
one batched matmul per layer instead of S separate passes, so the Python and autograd
overhead is paid once for all seeds and the GEMMs are S times larger. Per layer the
parameters are stacked along a leading axis:

    critics  (2S, in, out)   seed s owns rows 2s, 2s+1 (its twin critic, as in TwinCritic)
    actors   (S, in, out)    seed s owns row s (nn.Linear's (out, in) weight, transposed)

The seeds stay independent: each keeps its own replay buffer, strategy, xi, torch
generator (its update noise comes from the generator of its own agent, drawn with the
same shapes in the same order as a single-seed run) and its own losses; the batched loss
is the sum of the S per-seed losses, whose gradients with respect to the S disjoint
parameter blocks are each seed's own. Adam and Polyak averaging act elementwise, so per
seed they are exactly the single-seed maths. What differs from S separate runs is only
floating-point rounding: a batched matmul may sum in another order than the single
agent's ``addmm``, so a seed's trajectory is not bitwise the same as the same seed run
alone: each update agrees with the seed's own to float rounding (tests/core/
test_multiseed.py, to 1e-5), and whole runs part along a chaotic trajectory; whether they
are equivalent is bench/seed_batch_science.py's TOST, at the power it states.

An update follows each seed's strategy's ``update_plan`` as the single agent does (LA3P:
two critic steps; LA3P and signed RPE: actor rows apart from the critic rows). The plans
of seeds of one config have the same row counts, so every step is one batched step.
The losses, targets, priorities and the stats transfer are ``agents.maths``'s functions,
applied with a leading seed axis.

``export(s)`` writes seed ``s``'s weights, target weights and optimiser state back into
its agent, so evaluation, checkpoints (``state_dict``) and publishing use the single-seed
code unchanged; a checkpoint of a batched run resumes as a single-seed run.
"""
from __future__ import annotations

import math

import numpy as np
import torch
from torch import nn

from ..replay.api import SampledBatch, TransitionBatch
from .base import UpdateResult, _adam, _mean_stats, _Rows
from .maths import (critic_scalars, emcn_loss, insert_priorities, model_errors, priorities,
                    td_target, to_host)
from .nets import FusedLinear, TwinCritic, fp32_out
from .precision import autocast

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


def stacked_linears(linears: list) -> FusedLinear:
    """S ``nn.Linear`` layers (one per seed) as one FusedLinear: (S, B, in) -> (S, B, out)."""
    return FusedLinear.from_tensors(_gather(LINEAR_WEIGHT, [m.weight for m in linears]),
                                    _gather(LINEAR_BIAS, [m.bias for m in linears]))


def _kinds(module: nn.Module) -> list[str]:
    """The stacking kind of each parameter of a per-seed module, in parameters() order."""
    if isinstance(module, (SeedCritics, TwinCritic)):
        return [TWIN] * len(list(module.parameters()))
    return [LINEAR_WEIGHT, LINEAR_BIAS] * (len(list(module.parameters())) // 2)


def _gather_opt(opt, stacked, opts, modules) -> None:
    """Stack the per-seed optimisers' Adam state into ``opt`` (of ``stacked``)."""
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


def _adam_state_part(st: dict, part) -> dict:
    return {'step': st['step'].clone(),
            **{k: part(st[k]).clone().contiguous() for k in ('exp_avg', 'exp_avg_sq')}}


class SeedBatchedAgents:
    """S agents of one algorithm trained in lockstep with batched parameters (see the
    module docstring). Subclasses build the actor side (``_build_actor``) and give the
    target value and the actor step with a leading seed axis."""

    agent_class: type = object
    # (batched attribute, its optimiser attribute or None): the same names on each agent
    STACKED = (('critic', 'critic_opt'), ('critic_target', None))

    def __init__(self, agents: list):
        if not agents:
            raise ValueError(f'{type(self).__name__} needs at least one agent')
        a0 = agents[0]
        for ag in agents:
            if not isinstance(ag, self.agent_class):
                raise ValueError(f'{type(self).__name__} trains {self.agent_class.__name__} '
                                 f'agents, got {type(ag).__name__}')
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
        self.precision = a0.precision
        self.autocast = lambda: autocast(self.device, self.precision)
        self.critic = SeedCritics([ag.critic for ag in agents]).to(self.device)
        self.critic_target = SeedCritics([ag.critic_target for ag in agents]).to(self.device)
        self.critic_target.requires_grad_(False)
        self.critic_opt = _adam(self.critic.parameters(), self.cfg.critic_lr)
        self._build_actor()
        for name, opt_name in self.STACKED:
            if opt_name is not None:
                _gather_opt(getattr(self, opt_name), getattr(self, name),
                            [getattr(ag, opt_name) for ag in agents],
                            [getattr(ag, name) for ag in agents])
        self.updates = a0.updates
        self._xi_key, self._xi = None, None

    # ---- subclasses ---------------------------------------------------------------------
    def _build_actor(self) -> None:
        raise NotImplementedError

    def _target_value(self, next_obs: torch.Tensor) -> torch.Tensor:
        """V(s') of every seed's target, (S, B), under no_grad."""
        raise NotImplementedError

    def _actor_step(self, rows: _Rows) -> dict[str, torch.Tensor]:
        """Every seed's actor (+ alpha) step and the Polyak updates that fall on this
        update; stats as (S,) tensors."""
        raise NotImplementedError

    # ---- moving state between the batched learner and the per-seed agents ---------------
    @torch.no_grad()
    def export(self, s: int) -> None:
        """Write seed ``s``'s weights, targets and optimiser state into ``self.agents[s]``."""
        ag = self.agents[s]
        for name, opt_name in self.STACKED:
            stacked, single = getattr(self, name), getattr(ag, name)
            opt = getattr(self, opt_name) if opt_name else None
            for P, p, kind in zip(stacked.parameters(), single.parameters(), _kinds(single)):
                p.copy_(_part(kind, P, s))
                if opt is not None and P in opt.state:
                    getattr(ag, opt_name).state[p] = _adam_state_part(
                        opt.state[P], lambda t: _part(kind, t, s))
        ag.updates = self.updates

    def export_all(self) -> None:
        for s in range(self.S):
            self.export(s)

    # ---- helpers ----------------------------------------------------------------------------
    def _stack(self, arrays) -> torch.Tensor:
        return torch.as_tensor(np.stack([np.asarray(a, dtype=np.float32) for a in arrays]),
                               device=self.device)

    def _xi_tensor(self) -> torch.Tensor:
        key = tuple(ag.xi for ag in self.agents)
        if key != self._xi_key:
            self._xi_key = key
            self._xi = torch.tensor(key, dtype=torch.float32, device=self.device)   # (S, 3)
        return self._xi

    def _rows(self, batches: list[SampledBatch], sels: list) -> _Rows:
        """Every seed's rows ``sels[s]`` of its batch, stacked: tensors (S, B, ...); roles,
        indices and log_prob are lists of per-seed numpy arrays."""
        def pick(x, sel):
            return x if sel is None or len(sel) == len(x) else x[sel]
        ds = [b.data for b in batches]
        log_prob = None
        if ds[0].log_prob is not None:
            log_prob = [np.asarray(pick(d.log_prob, sel)) for d, sel in zip(ds, sels)]
        return _Rows(
            obs=self._stack([pick(d.obs, sel) for d, sel in zip(ds, sels)]),
            action=self._stack([pick(d.action, sel) for d, sel in zip(ds, sels)]),
            reward=self._stack([pick(d.reward, sel) for d, sel in zip(ds, sels)]),
            next_obs=self._stack([pick(d.next_obs, sel) for d, sel in zip(ds, sels)]),
            terminated=self._stack([pick(d.terminated, sel) for d, sel in zip(ds, sels)]),
            weights=self._stack([pick(b.weights, sel) for b, sel in zip(batches, sels)]),
            roles=[pick(np.asarray(b.roles), sel) for b, sel in zip(batches, sels)],
            indices=[np.asarray(pick(b.indices, sel), dtype=np.int64)
                     for b, sel in zip(batches, sels)],
            log_prob=log_prob)

    def _plans(self, batches: list[SampledBatch]) -> list[list[tuple]]:
        """Each seed's update plan; their steps must have equal row counts."""
        plans = [st.update_plan(b.roles) for st, b in zip(self.strategies, batches)]

        def counts(plan):
            return [(len(c), 0 if a is None else len(a), a is c) for c, a in plan]
        if any(counts(p) != counts(plans[0]) for p in plans):
            raise ValueError('seed-batched update: the seeds\' update plans differ in row '
                             'counts (their batches must come from one config)')
        return plans

    # ---- the update -----------------------------------------------------------------------
    def update(self, batches: list[SampledBatch]) -> list[UpdateResult]:
        """One update of every seed; ``batches[s]`` is seed s's sample. The steps of each
        seed's strategy's plan, in order (see ``base._Agent.update``)."""
        if len(batches) != self.S:
            raise ValueError(f'expected {self.S} batches, got {len(batches)}')
        plans = self._plans(batches)
        self.updates += 1
        indices = [[] for _ in range(self.S)]
        pris = [[] for _ in range(self.S)]
        step_stats = [[] for _ in range(self.S)]
        for j in range(len(plans[0])):
            crit_sels = [p[j][0] for p in plans]
            act_sels = [p[j][1] for p in plans]
            crit = self._rows(batches, crit_sels)
            act = None
            if act_sels[0] is not None and len(act_sels[0]):
                act = crit if act_sels[0] is crit_sels[0] else self._rows(batches, act_sels)
            step_pri, stats = self._step(crit, act)
            for s in range(self.S):
                indices[s].append(crit.indices[s])
                if step_pri is not None:
                    pris[s].append(step_pri[s])
                step_stats[s].append(stats[s])
        results = []
        for s, ag in enumerate(self.agents):
            stats = _mean_stats(step_stats[s])
            stats.setdefault('actor_loss', math.nan)
            stats['critic_steps'] = float(len(step_stats[s]))
            stats['xi1'], stats['xi2'], stats['xi3'] = (
                ag.xi if self.model_heads else (ag.xi[0], math.nan, math.nan))
            ag.updates = self.updates
            results.append(UpdateResult(indices=np.concatenate(indices[s]),
                                        priorities=np.concatenate(pris[s]) if pris[s] else None,
                                        generation=int(batches[s].generation), stats=stats))
        return results

    def _step(self, crit: _Rows, act: _Rows | None) -> tuple[list | None, list[dict]]:
        """One critic step of every seed on its ``crit`` rows (+ the actor step on ``act``):
        per seed, the new priorities of its critic rows (from the same forward pass as the
        loss) and its stats."""
        S, B = crit.obs.shape[:2]
        xi = self._xi_tensor()
        xi_cols = (xi[:, 0:1], xi[:, 1:2], xi[:, 2:3])                       # (S, 1) each

        # Critic forward of all seeds' twin critics at once.
        with self.autocast():
            q, r_hat, s_hat = self.critic(crit.obs, crit.action)
        with torch.no_grad():
            with self.autocast():
                v_next = self._target_value(crit.next_obs)
            y = td_target(r_hat if self.predicted_reward_target else None, crit.reward,
                          crit.terminated, v_next, self.cfg.gamma)           # (S, B)
        td = q - y.unsqueeze(-2)                                             # (S, 2, B)

        # Each seed's strategy's TD loss of its twin critics (the single-agent contract).
        l_q = torch.stack([self.strategies[s].td_loss(td[s], crit.roles[s]) for s in range(S)])
        assert l_q.shape == (S, 2, B)
        reward_err = state_err = None
        if self.model_heads:
            reward_err, state_err = model_errors(r_hat, s_hat, crit.reward, crit.next_obs)
        loss = emcn_loss(l_q, crit.weights, xi_cols, reward_err, state_err)
        self.critic_opt.zero_grad(set_to_none=True)
        loss.critic_loss.sum().backward()   # disjoint parameters: each seed gets its own grad
        self.critic_opt.step()

        actor_stats = self._actor_step(act) if act is not None else {}

        # One device->host transfer for every seed's errors and stats.
        scalars = critic_scalars(loss, crit.weights, q, td, y, reward_err)
        scalars.update(actor_stats)
        errors = [td] + ([reward_err, state_err] if self.model_heads else [])
        err_np, stat_np = to_host(errors, scalars)                           # (k, S, 2, B)

        pris, stats = ([] if self.prioritised else None), []
        for s, ag in enumerate(self.agents):
            td_np = err_np[0, s]
            rerr_np = err_np[1, s] if self.model_heads else None
            serr_np = err_np[2, s] if self.model_heads else None
            if not ag.xi_calibrated:
                ag._calibrate_xi(td_np, rerr_np, serr_np)
            if self.prioritised:
                pris.append(priorities(self.strategies[s], td_np, rerr_np, serr_np, ag.xi,
                                       ag.act_dim,
                                       None if crit.log_prob is None else crit.log_prob[s]))
            st = {k: float(v[s]) for k, v in stat_np.items()}
            for k in ('reward_loss', 'state_loss', 'rpe_mean'):
                st.setdefault(k, math.nan)
            stats.append(st)
        return pris, stats

    # ---- scoring ------------------------------------------------------------------------------
    @torch.no_grad()
    def score(self, datas: list[TransitionBatch]) -> list[np.ndarray]:
        """Insert-time priorities per seed from its reward/state heads (``_Agent.score``)."""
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
