"""What the TD3 and SAC agents (td3.py, sac.py) share: the twin critic, plain or with model
heads (EMCN / MaCN), its update, priorities, xi and state.

One ``update(batch)`` = the strategy's ``update_plan``: one critic gradient step (+ the
actor / target / entropy steps that fall on it) per planned step, two for LA3P's official
structure, one otherwise; it returns the new priorities of the critic rows computed from
the SAME critic forward pass as each step's loss. The replay strategy decides:
  * ``uses_model_heads``: the critic also predicts R(s,a) and T(s,a) (EMCN / MaCN);
  * ``q_target_uses_predicted_reward``: MaCN's target y = R(s,a) + gamma (1-d) V(s');
    otherwise (EMCN, RPE-PER and all TD baselines) y = r + gamma (1-d) V(s');
  * ``td_loss(td, roles)``: the per-sample TD loss of both critics (MSE, LAP, LA3P's PAL);
  * ``compute_priorities(CriticErrors)``: the new priorities;
  * ``update_plan(roles)``: which rows train the critic and which the actor in each step
    (LA3P, signed RPE: ROLE_ACTOR rows train the actor only).

The maths (EMCN loss, target smoothing, exploration noise, priorities, the stats
transfer) is ``agents.maths``'s, shared with the seed-batched learners.

EMCN critic loss (paper eq. 12), per sample i, summed over the critics k = 1, 2:
    L_i = xi1 * td_loss(Q_k - y)_i + xi2 * (R_k - r)_i^2 + xi3 * mean_d (T_k - s')_{i,d}^2
    L   = mean_i  w_i * L_i          (w_i: importance-sampling weight, float)
The model terms are the paper's full MSE (the reference code halves them; with the
calibrated xi the two forms give the same loss, since the halving cancels in the ratio).
"""
from __future__ import annotations

import copy
import math
from dataclasses import dataclass, field

import numpy as np
import torch

from ..config import AgentConfig
from ..replay.api import ReplayStrategy, SampledBatch
from .maths import (critic_scalars, emcn_loss, insert_priorities, model_errors, priorities,
                    td_target, to_host)
from .nets import TwinCritic
from .policy import PolicyParameters, actor_to_parameters
from .precision import autocast, resolve_precision


def _mean_stats(steps: list[dict]) -> dict:
    """Per key, the mean over the steps of one update that report it (NaN-aware)."""
    if len(steps) == 1:
        return dict(steps[0])
    keys = dict.fromkeys(k for s in steps for k in s)
    out = {}
    for k in keys:
        vals = [s[k] for s in steps if k in s and math.isfinite(s[k])]
        out[k] = float(np.mean(vals)) if vals else math.nan
    return out


@dataclass
class UpdateResult:
    indices: np.ndarray                # (Bc,) int64 buffer slots of the critic rows
    priorities: np.ndarray | None      # (Bc,) float32, None when the strategy is not prioritised
    generation: int                    # the sampled batch's generation (stale-update detection)
    stats: dict[str, float] = field(default_factory=dict)


def resolve_device(name: str) -> torch.device:
    """'cpu' | 'cuda' | 'cuda:N' | 'auto' (cuda when available, else cpu). An explicit CUDA
    device this machine lacks is a ValueError: a run asked for a GPU never trains on the
    CPU unnoticed."""
    if name == 'auto':
        return torch.device('cuda' if torch.cuda.is_available() else 'cpu')
    if name.startswith('cuda'):
        if not torch.cuda.is_available():
            raise ValueError(f'device {name!r}: CUDA is not available on this machine '
                             "(use --device cpu, or auto: cuda when available)")
        index = torch.device(name).index
        if index is not None and index >= torch.cuda.device_count():
            raise ValueError(f'device {name!r}: this machine has {torch.cuda.device_count()} '
                             'CUDA device(s)')
    return torch.device(name)


def _adam(params, lr: float) -> torch.optim.Adam:
    params = list(params)
    try:   # one fused kernel for all parameters (CPU since torch 2.4, CUDA)
        return torch.optim.Adam(params, lr=lr, fused=True)
    except (RuntimeError, TypeError, ValueError):
        return torch.optim.Adam(params, lr=lr)


@torch.no_grad()
def polyak(target: torch.nn.Module, online: torch.nn.Module, tau: float) -> None:
    """target <- (1 - tau) target + tau online, all tensors in one foreach call."""
    torch._foreach_lerp_(list(target.parameters()), list(online.parameters()), tau)


@dataclass
class _Rows:
    """Torch tensors of the rows that train one network. A seed-batched learner's have a
    leading seed axis, and its roles, indices and log_prob are lists of per-seed arrays."""

    obs: torch.Tensor
    action: torch.Tensor
    reward: torch.Tensor
    next_obs: torch.Tensor
    terminated: torch.Tensor
    weights: torch.Tensor
    roles: np.ndarray
    indices: np.ndarray
    log_prob: np.ndarray | None = None   # numpy: only the priorities read it


class _Agent:
    """What TD3 and SAC share: the twin (EMCN) critic, its loss, priorities, xi, state."""

    algorithm = ''

    def __init__(self, obs_dim: int, act_dim: int, strategy: ReplayStrategy,
                 config: AgentConfig, seed: int):
        config.validate()
        self.obs_dim, self.act_dim = int(obs_dim), int(act_dim)
        self.strategy, self.cfg, self.seed = strategy, config, int(seed)
        self.device = resolve_device(config.device)
        self.precision = resolve_precision(config.precision, self.device)  # agent.precision
        self.autocast = lambda: autocast(self.device, self.precision)
        self.model_heads = bool(strategy.uses_model_heads)
        self.predicted_reward_target = bool(strategy.q_target_uses_predicted_reward)
        if self.predicted_reward_target and not self.model_heads:
            raise ValueError(f'strategy {strategy.name!r}: q_target_uses_predicted_reward needs '
                             'uses_model_heads')
        # networks initialised from ``seed`` without touching the global torch RNG
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(self.seed)
            self.critic = TwinCritic(obs_dim, act_dim, config.hidden, self.model_heads)
            self._build_actor()
        self.critic.to(self.device)
        self.critic_target = copy.deepcopy(self.critic).requires_grad_(False)
        self.critic_opt = _adam(self.critic.parameters(), config.critic_lr)
        # noise of the updates (target smoothing, SAC samples) from the agent's own generator
        self.generator = torch.Generator(device=self.device)
        self.generator.manual_seed(self.seed)
        # loss scales (xi1, xi2, xi3); 'calibrate' re-sets xi2, xi3 once after update 1
        self.xi = tuple(float(x) for x in config.xi)
        self.xi_calibrated = config.xi_mode == 'fixed' or not self.model_heads
        self.updates = 0

    # ---- subclasses ---------------------------------------------------------------
    def _build_actor(self) -> None:
        raise NotImplementedError

    def _target_value(self, next_obs: torch.Tensor) -> torch.Tensor:
        """V(s') of the target, (B,), under no_grad."""
        raise NotImplementedError

    def _actor_step(self, rows: _Rows) -> dict[str, torch.Tensor]:
        """Actor (+ alpha) step and Polyak updates that fall on this update."""
        raise NotImplementedError

    # ---- batch handling -------------------------------------------------------------
    def _tensor(self, x, dtype=torch.float32) -> torch.Tensor:
        return torch.as_tensor(np.asarray(x), dtype=dtype, device=self.device)

    def _rows(self, batch: SampledBatch, sel: np.ndarray | None) -> _Rows:
        d = batch.data
        if sel is not None and len(sel) == len(d):   # a plan's "all rows" (unique, sorted)
            sel = None

        def pick(x):
            return x if sel is None else x[sel]
        rows = _Rows(
            obs=self._tensor(pick(d.obs)), action=self._tensor(pick(d.action)),
            reward=self._tensor(pick(d.reward)), next_obs=self._tensor(pick(d.next_obs)),
            terminated=self._tensor(pick(d.terminated)),
            weights=self._tensor(pick(batch.weights)),      # stays float (reference cast to int)
            roles=pick(batch.roles), indices=np.asarray(pick(batch.indices), dtype=np.int64),
            log_prob=None if d.log_prob is None else np.asarray(pick(d.log_prob)))
        n = rows.obs.shape[0]
        assert rows.obs.shape == (n, self.obs_dim) and rows.next_obs.shape == (n, self.obs_dim)
        assert rows.action.shape == (n, self.act_dim)
        assert rows.reward.shape == rows.terminated.shape == rows.weights.shape == (n,), \
            'reward, terminated and weights must be flat (B,) arrays'
        return rows

    # ---- the update -----------------------------------------------------------------
    def update(self, batch: SampledBatch) -> UpdateResult:
        """One update: the strategy's plan of (critic step, actor step) pairs, in order.

        Every strategy but LA3P's official structure plans one pair; LA3P plans two
        (uniform rows, then prioritised and inverse-priority rows). The priorities of all
        critic rows come back in plan order (a later step's value wins for a slot)."""
        self.updates += 1
        indices, priorities, step_stats = [], [], []
        for critic_sel, actor_sel in self.strategy.update_plan(batch.roles):
            crit = self._rows(batch, critic_sel)
            act = None
            if actor_sel is not None and len(actor_sel):
                act = crit if actor_sel is critic_sel else self._rows(batch, actor_sel)
            pri, stats = self._step(crit, act)
            indices.append(crit.indices)
            if pri is not None:
                priorities.append(pri)
            step_stats.append(stats)
        stats = _mean_stats(step_stats)
        stats.setdefault('actor_loss', math.nan)
        stats['critic_steps'] = float(len(step_stats))
        stats['xi1'], stats['xi2'], stats['xi3'] = (self.xi if self.model_heads
                                                    else (self.xi[0], math.nan, math.nan))
        return UpdateResult(indices=np.concatenate(indices),
                            priorities=np.concatenate(priorities) if priorities else None,
                            generation=int(batch.generation), stats=stats)

    def _step(self, crit: _Rows, act: _Rows | None) -> tuple[np.ndarray | None, dict]:
        """One critic gradient step on ``crit`` (+ the actor step on ``act``); returns the
        new priorities of the critic rows, from the SAME forward pass as the loss."""
        B = crit.obs.shape[0]

        # Critic forward: both critics at once. q (2,B), r_hat (2,B), s_hat (2,B,obs_dim)
        with self.autocast():
            q, r_hat, s_hat = self.critic(crit.obs, crit.action)
        assert q.shape == (2, B)

        # Q target: real reward (EMCN / all TD baselines) or predicted reward (MaCN).
        with torch.no_grad():
            with self.autocast():
                v_next = self._target_value(crit.next_obs)
            assert v_next.shape == (B,)
            y = td_target(r_hat if self.predicted_reward_target else None, crit.reward,
                          crit.terminated, v_next, self.cfg.gamma)
            assert y.shape == (B,)
        td = q - y.unsqueeze(-2)                                           # (2, B)

        # L_Q: the strategy's per-sample TD loss of both critics, summed over the critics.
        l_q = self.strategy.td_loss(td, crit.roles)
        assert l_q.shape == (2, B), f'td_loss must return (2, {B}), got {tuple(l_q.shape)}'
        w = crit.weights
        reward_err = state_err = None
        if self.model_heads:
            reward_err, state_err = model_errors(r_hat, s_hat, crit.reward, crit.next_obs)
        loss = emcn_loss(l_q, w, self.xi, reward_err, state_err)
        assert loss.q_term.shape == w.shape == (B,)

        self.critic_opt.zero_grad(set_to_none=True)
        loss.critic_loss.backward()
        self.critic_opt.step()

        # Actor / targets / alpha (subclass), on the actor rows.
        actor_stats = self._actor_step(act) if act is not None else {}

        # One device->host transfer: errors for the priorities + all scalar stats.
        scalars = critic_scalars(loss, w, q, td, y, reward_err)
        scalars.update(actor_stats)
        errors = [td] + ([reward_err, state_err] if self.model_heads else [])
        err_np, stat_np = to_host(errors, scalars)
        td_np, rerr_np, serr_np = err_np[0], None, None
        if self.model_heads:
            rerr_np, serr_np = err_np[1], err_np[2]
        stats = {k: float(v) for k, v in stat_np.items()}
        for key in ('reward_loss', 'state_loss', 'rpe_mean'):
            stats.setdefault(key, math.nan)

        if not self.xi_calibrated:
            self._calibrate_xi(td_np, rerr_np, serr_np)

        pri = None
        if self.strategy.prioritised:
            pri = priorities(self.strategy, td_np, rerr_np, serr_np, self.xi, self.act_dim,
                             crit.log_prob)
        return pri, stats

    @torch.no_grad()
    def score(self, data) -> np.ndarray:
        """Priorities for transitions being stored (RPE-PER's Algorithm 1 scores a
        transition when it enters the buffer; ``score_on_insert``).

        One critic forward: RPE = R(s,a) - r from the reward heads. The TD error is not
        computed (it would need the target networks and their noise, which would shift
        the agent's random stream); the RPE strategies' priorities do not use it.
        """
        if not self.model_heads:
            raise ValueError(f'{self.strategy.name}: scoring at insert needs the reward head')
        obs, action = self._tensor(data.obs), self._tensor(data.action)
        _, r_hat, s_hat = self.critic(obs, action)
        reward_err, state_err = model_errors(r_hat, s_hat, self._tensor(data.reward),
                                             self._tensor(data.next_obs))
        return insert_priorities(self.strategy, reward_err.cpu().numpy(),
                                 state_err.cpu().numpy(), self.xi, self.act_dim, data.log_prob)

    def _calibrate_xi(self, td, reward_err, state_err) -> None:
        """Reference code, once after the first update: xi2 = mean(TD^2)/mean(reward err),
        xi3 = mean(TD^2)/mean(state err) (means over both critics and the batch), xi1 kept.
        A zero or non-finite ratio keeps the configured value."""
        td_mse = float(np.mean(np.square(td, dtype=np.float64)))
        r_mse = float(np.mean(np.square(reward_err, dtype=np.float64)))
        s_mse = float(np.mean(state_err, dtype=np.float64))
        xi1, xi2, xi3 = self.xi

        def ratio(num, den, fallback):
            r = xi1 * num / den if den > 0 else math.nan
            return r if math.isfinite(r) and r > 0 else fallback
        self.xi = (xi1, ratio(td_mse, r_mse, xi2), ratio(td_mse, s_mse, xi3))
        self.xi_calibrated = True

    # ---- acting ------------------------------------------------------------------------
    def _obs_tensor(self, obs) -> tuple[torch.Tensor, bool]:
        x = np.asarray(obs, dtype=np.float32)
        if x.ndim not in (1, 2) or x.shape[-1] != self.obs_dim:
            raise ValueError(f'obs must have shape ({self.obs_dim},) or (N, {self.obs_dim}), '
                             f'got {x.shape}')
        single = x.ndim == 1
        return self._tensor(x[None] if single else x), single

    # ---- publishing and checkpoints ---------------------------------------------------
    def policy_parameters(self, version: int) -> PolicyParameters:
        return actor_to_parameters(self.actor, self.algorithm, version)

    def _modules(self) -> dict:
        return {'actor': self.actor, 'critic': self.critic, 'critic_target': self.critic_target,
                'actor_opt': self.actor_opt, 'critic_opt': self.critic_opt}

    def state_dict(self) -> dict:
        """Tensors, numbers, strings, lists and dicts only (torch.load(weights_only=True))."""
        d = {k: m.state_dict() for k, m in self._modules().items()}
        d.update(algorithm=self.algorithm, obs_dim=self.obs_dim, act_dim=self.act_dim,
                 model_heads=self.model_heads, xi=list(self.xi),
                 xi_calibrated=bool(self.xi_calibrated), updates=int(self.updates),
                 generator=self.generator.get_state())
        return d

    def load_state_dict(self, d: dict) -> None:
        for key, mine in (('algorithm', self.algorithm), ('obs_dim', self.obs_dim),
                          ('act_dim', self.act_dim), ('model_heads', self.model_heads)):
            if d.get(key) != mine:
                raise ValueError(f'checkpoint {key}={d.get(key)!r} does not match agent {mine!r}')
        for k, m in self._modules().items():
            m.load_state_dict(d[k])
        self.xi = tuple(float(x) for x in d['xi'])
        self.xi_calibrated = bool(d['xi_calibrated'])
        self.updates = int(d['updates'])
        self.generator.set_state(d['generator'].cpu())
