"""SAC (Haarnoja et al. 2018) on the shared twin (EMCN) critic of ``base._Agent``."""
from __future__ import annotations

import math

import numpy as np
import torch

from .base import _Agent, _adam, polyak
from .maths import sac_actor_loss, sac_alpha_loss, soft_value
from .nets import GaussianActor, tanh_gaussian


def policy_actions(mean, log_std, explore: bool, rngs: list):
    """Actions of S tanh-Gaussian policies: ``mean``, ``log_std`` (S, N, A) -> (actions
    float32 (S, N, A) in [-1, 1], log pi(a|s) float32 (S, N)); seed s's noise from
    ``rngs[s]`` (a numpy Generator; None: a fresh one). Not exploring: tanh(mean) and NaN
    log-probs."""
    if not explore:
        a = torch.tanh(mean).cpu().numpy()
        logp = np.full(mean.shape[:-1], np.nan, dtype=np.float32)
    else:
        eps = np.stack([(rng if rng is not None else np.random.default_rng())
                        .standard_normal(size=tuple(mean.shape[1:])).astype(np.float32)
                        for rng in rngs])
        a, logp = tanh_gaussian(mean, log_std, torch.as_tensor(eps, device=mean.device))
        a, logp = a.cpu().numpy(), logp.cpu().numpy().astype(np.float32)
    return a.clip(-1.0, 1.0).astype(np.float32), logp


def soft_target_value(sac, next_obs, generators):
    """V(s') = min_k Q'_k(s', a') - alpha log pi(a'|s'), a' ~ pi(.|s'), of ``sac`` (a
    ``SACAgent``, or ``SeedBatchedSAC`` with a leading seed axis on every tensor and one
    generator per seed)."""
    a_next, logp_next = sac.actor.sample(next_obs, generators)
    q_next, _, _ = sac.critic_target(next_obs, a_next, heads=False)
    return soft_value(q_next, logp_next, sac.alpha)


def policy_and_alpha_step(sac, obs, generators) -> dict:
    """SAC's actor step on ``obs``, the temperature step and the Polyak update of the target
    critic, for a ``SACAgent`` or a ``SeedBatchedSAC`` (see ``soft_target_value``); the stats
    as tensors of shape (...,)."""
    alpha = sac.alpha
    # policy: minimise alpha log pi(a|s) - min_k Q_k(s, a), a reparameterised
    sac.critic.requires_grad_(False)
    with sac.autocast():
        a, logp = sac.actor.sample(obs, generators)
        q, _, _ = sac.critic(obs, a, heads=False)
    assert q.shape[-1] == logp.shape[-1] == obs.shape[-2]
    actor_loss = sac_actor_loss(q, logp, alpha)
    sac.actor_opt.zero_grad(set_to_none=True)
    actor_loss.sum().backward()         # seeds' parameters are disjoint: each its own grad
    sac.actor_opt.step()
    sac.critic.requires_grad_(True)
    per_seed = logp.shape[:-1]
    stats = {'actor_loss': actor_loss.detach(), 'entropy': -logp.detach().mean(-1),
             'alpha': alpha.reshape(per_seed)}
    # temperature: minimise -alpha (log pi + target entropy)
    if sac.alpha_opt is not None:
        alpha_loss = sac_alpha_loss(sac.log_alpha, logp, sac.target_entropy)
        sac.alpha_opt.zero_grad(set_to_none=True)
        alpha_loss.sum().backward()
        sac.alpha_opt.step()
        stats['alpha_loss'] = alpha_loss.detach()
    # one Polyak update of the target critic per update (the reference did two)
    polyak(sac.critic_target, sac.critic, sac.cfg.tau)
    return stats


class SACAgent(_Agent):
    """SAC (Haarnoja et al. 2018) with automatic entropy tuning; target critic only."""

    algorithm = 'sac'

    def _build_actor(self) -> None:
        c = self.cfg
        self.actor = GaussianActor(self.obs_dim, self.act_dim, c.hidden,
                                   c.log_std_min, c.log_std_max).to(self.device)
        self.actor_opt = _adam(self.actor.parameters(), c.actor_lr)
        self.target_entropy = (float(-self.act_dim) if c.target_entropy is None
                               else float(c.target_entropy))
        self.log_alpha = torch.tensor(math.log(c.alpha_init), device=self.device,
                                      requires_grad=c.autotune_alpha)
        self.alpha_opt = _adam([self.log_alpha], c.alpha_lr) if c.autotune_alpha else None

    @property
    def alpha(self) -> torch.Tensor:
        return self.log_alpha.detach().exp()

    def _target_value(self, next_obs):
        return soft_target_value(self, next_obs, self.generator)

    def _actor_step(self, rows):
        return policy_and_alpha_step(self, rows.obs, self.generator)

    @torch.no_grad()
    def act(self, obs, explore: bool, rng: np.random.Generator, with_log_prob: bool = False):
        """Action(s) in [-1, 1]; ``with_log_prob``: (action, log pi(a|s)) of the tanh-Gaussian
        (the stored behaviour log-prob ``entropy_rpe`` reads; NaN when not exploring)."""
        x, single = self._obs_tensor(obs)
        mean, log_std = self.actor(x)
        a, logp = policy_actions(mean[None], log_std[None], explore, [rng])
        a, logp = a[0], logp[0]
        a = a[0] if single else a
        if not with_log_prob:
            return a
        return a, (logp[0] if single else logp)

    def _modules(self):
        m = super()._modules()
        if self.alpha_opt is not None:
            m['alpha_opt'] = self.alpha_opt
        return m

    def state_dict(self):
        d = super().state_dict()
        d['log_alpha'] = self.log_alpha.detach().clone()
        return d

    def load_state_dict(self, d):
        super().load_state_dict(d)
        with torch.no_grad():
            self.log_alpha.copy_(d['log_alpha'])
