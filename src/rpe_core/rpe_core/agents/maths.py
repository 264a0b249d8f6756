"""The TD3/SAC/EMCN maths shared by the single-seed agents (td3.py, sac.py) and the
seed-batched ones (batched_td3.py, batched_sac.py), as pure functions over tensors with
any leading axes.

Shapes: a leading ``...`` is empty for one agent and (S,) for S seeds. ``q``, ``r_hat``,
``td``, ``reward_err``, ``state_err``: (..., 2, B), the twin critics on axis -2;
``reward``, ``y``, ``w``: (..., B); ``s_hat``: (..., 2, B, obs); ``next_obs``: (..., B, obs).
``xi1, xi2, xi3`` are floats (one agent) or (S, 1) tensors (S seeds).

EMCN critic loss (paper eq. 12), per sample i, summed over the critics k = 1, 2:
    L_i = xi1 * td_loss(Q_k - y)_i + xi2 * (R_k - r)_i^2 + xi3 * mean_d (T_k - s')_{i,d}^2
    L   = mean_i  w_i * L_i          (w_i: importance-sampling weight, float)
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from ..replay.api import CriticErrors, ReplayStrategy


def td_target(r_hat, reward, terminated, v_next, gamma: float):
    """y = r + gamma (1 - terminated) V(s') (a truncated episode still bootstraps); with
    ``r_hat`` (MaCN's target) the critics' mean predicted reward replaces r."""
    r = reward if r_hat is None else r_hat.detach().mean(-2)
    return r + gamma * (1.0 - terminated) * v_next


def model_errors(r_hat, s_hat, reward, next_obs):
    """(R_k(s,a) - r signed, mean_d (T_k(s,a) - s')^2), each (..., 2, B)."""
    reward_err = r_hat - reward.unsqueeze(-2)
    state_err = (s_hat - next_obs.unsqueeze(-3)).pow(2).mean(-1)
    return reward_err, state_err


@dataclass
class EMCNLoss:
    """The critic loss and the terms its stats report."""

    critic_loss: torch.Tensor          # (...,)
    q_term: torch.Tensor               # (..., B) td_loss summed over the critics
    r_term: torch.Tensor | None        # (..., B) squared reward error, summed over critics
    s_term: torch.Tensor | None        # (..., B) state error, summed over critics


def emcn_loss(l_q, w, xi, reward_err=None, state_err=None) -> EMCNLoss:
    """Eq. 12 from the per-sample TD loss ``l_q`` (..., 2, B) of both critics and, with model
    heads, their errors (``model_errors``); without them only the xi1 term."""
    xi1, xi2, xi3 = xi
    q_term = l_q.sum(-2)
    if reward_err is None:
        r_term = s_term = None
        per_sample = xi1 * q_term
    else:
        r_term = reward_err.pow(2).sum(-2)
        s_term = state_err.sum(-2)
        per_sample = xi1 * q_term + xi2 * r_term + xi3 * s_term
    return EMCNLoss((w * per_sample).mean(-1), q_term, r_term, s_term)


def critic_scalars(loss: EMCNLoss, w, q, td, y, reward_err=None) -> dict:
    """The critic step's stats as tensors of shape (...,), in train.csv's order."""
    scalars = {
        'critic_loss': loss.critic_loss.detach(),
        'q_loss': (w * loss.q_term).mean(-1).detach(),
        'q_mean': q.detach().mean((-2, -1)),
        'td_abs_mean': td.detach().abs().mean((-2, -1)),
        'target_mean': y.mean(-1),
    }
    if reward_err is not None:
        scalars['reward_loss'] = (w * loss.r_term).mean(-1).detach()
        scalars['state_loss'] = (w * loss.s_term).mean(-1).detach()
        scalars['rpe_mean'] = reward_err.detach().abs().mean((-2, -1))
    return scalars


def to_host(errors: list, scalars: dict) -> tuple[np.ndarray, dict]:
    """One device->host transfer of the errors (each (..., 2, B)) and the scalars (each
    (...,)): (errors (len(errors), ..., 2, B) float32, {name: (...,) float32})."""
    err = torch.stack([e.detach() for e in errors])
    stats = torch.stack([v.float() for v in scalars.values()], -1)
    flat = torch.cat([err.reshape(-1), stats.reshape(-1)]).cpu().numpy()
    err_np = flat[:err.numel()].reshape(err.shape)
    stat_np = flat[err.numel():].reshape(stats.shape)
    return err_np, {k: stat_np[..., i] for i, k in enumerate(scalars)}


def smoothed_target_action(a_next, noise, policy_noise: float, noise_clip: float):
    """TD3's target policy smoothing: clip(a' + clip(sigma * noise, -c, c), -1, 1), with
    ``noise`` standard normal of a_next's shape."""
    noise = (noise * policy_noise).clamp(-noise_clip, noise_clip)
    return (a_next + noise).clamp(-1.0, 1.0)


def clipped_double_q(q_next):
    """min over the twin critics (axis -2): (..., 2, B) -> (..., B)."""
    return q_next.min(-2).values


def soft_value(q_next, logp_next, alpha):
    """SAC's soft value of s': min_k Q'_k(s', a') - alpha log pi(a'|s'), a' ~ pi(.|s'):
    q_next (..., 2, B), logp_next (..., B), alpha a scalar or (..., 1) -> (..., B)."""
    return clipped_double_q(q_next) - alpha * logp_next


def sac_actor_loss(q, logp, alpha):
    """SAC's policy loss mean_i (alpha log pi(a_i|s_i) - min_k Q_k(s_i, a_i)), a_i
    reparameterised: q (..., 2, B), logp (..., B) -> (...,)."""
    return (alpha * logp - clipped_double_q(q)).mean(-1)


def sac_alpha_loss(log_alpha, logp, target_entropy: float):
    """SAC's temperature loss -mean_i alpha (log pi(a_i|s_i) + target entropy): log_alpha a
    scalar or (..., 1), logp (..., B) -> (...,)."""
    return -(log_alpha.exp() * (logp.detach() + target_entropy)).mean(-1)


def explore(actions: np.ndarray, rngs: list, sigma: float) -> np.ndarray:
    """TD3's exploration: clip(a + N(0, sigma), -1, 1) for ``actions`` (S, ..., A), seed s's
    noise drawn from ``rngs[s]`` (float64, as numpy adds it)."""
    noise = np.stack([rng.normal(0.0, sigma, size=actions.shape[1:]) for rng in rngs])
    return np.clip(actions + noise, -1.0, 1.0)


def priorities(strategy: ReplayStrategy, td, reward_err, state_err, xi, act_dim: int,
               log_prob=None) -> np.ndarray:
    """The strategy's (B,) float32 priorities from one agent's numpy errors (each (2, B))."""
    errors = CriticErrors(td=td, reward_err=reward_err, state_err=state_err, xi=xi,
                          log_prob=log_prob, act_dim=act_dim)
    p = np.asarray(strategy.compute_priorities(errors), dtype=np.float32)
    B = np.shape(td)[-1]
    assert p.shape == (B,), f'priorities must be ({B},), got {p.shape}'
    return p


def insert_priorities(strategy: ReplayStrategy, reward_err, state_err, xi, act_dim: int,
                      log_prob=None) -> np.ndarray:
    """Priorities of transitions being stored (RPE-PER's Algorithm 1) from the reward and
    state heads alone: the TD error would need the targets and their noise (shifting the
    agent's random stream), and the RPE strategies' priorities do not use it."""
    return priorities(strategy, np.zeros_like(reward_err), reward_err, state_err, xi,
                      act_dim, None if log_prob is None else np.asarray(log_prob))
