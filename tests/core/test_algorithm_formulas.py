"""The formulas of TD3, SAC, LA3P, MaPER and the two future-work strategies, each pinned by
an expected value computed here, independently, on tiny networks and batches.

Random draws the agent makes (target smoothing noise, SAC samples) are replayed from a copy
of the agent's own torch generator, so the expected values use the very same numbers.
"""
import math

import numpy as np
import pytest
import torch

import rpe_core.agents.sac as sac_mod
import rpe_core.agents.td3 as td3_mod
from rpe_core.agents import SACAgent, TD3Agent
from rpe_core.config import AgentConfig
from rpe_core.replay.api import (ROLE_ACTOR, ROLE_CRITIC_AND_ACTOR, ROLE_CRITIC_PRIORITISED,
                                 ROLE_CRITIC_UNIFORM, CriticErrors, SampledBatch,
                                 TransitionBatch)
from rpe_core.replay.strategies import (EntropyRPEStrategy, LA3PStrategy, SignedRPEStrategy,
                                        make_strategy)

torch.set_num_threads(1)
OBS, ACT = 3, 2
TINY = dict(hidden=(8, 8))


class Recording:
    """Wraps a strategy; records each td handed to td_loss (its (2, B) twin errors)."""

    def __init__(self, strategy):
        self.inner, self.tds, self.errors = strategy, [], []

    def __getattr__(self, name):
        return getattr(self.inner, name)

    def td_loss(self, td, roles):
        self.tds.append(td.detach().clone())
        return self.inner.td_loss(td, roles)

    def compute_priorities(self, errors):
        self.errors.append(errors)
        return self.inner.compute_priorities(errors)


def batch(rng, n, roles=None, terminated=None, log_prob=None):
    data = TransitionBatch(
        obs=rng.standard_normal((n, OBS)).astype(np.float32),
        action=rng.uniform(-1, 1, (n, ACT)).astype(np.float32),
        reward=rng.standard_normal(n).astype(np.float32),
        next_obs=rng.standard_normal((n, OBS)).astype(np.float32),
        terminated=np.zeros(n, np.float32) if terminated is None else terminated,
        truncated=np.zeros(n, np.float32), log_prob=log_prob)
    return SampledBatch(data=data, indices=np.arange(n, dtype=np.int64),
                        weights=np.ones(n, np.float32),
                        roles=np.full(n, ROLE_CRITIC_AND_ACTOR, np.uint8) if roles is None
                        else roles, generation=0)


def t(x):
    return torch.as_tensor(np.asarray(x))


def generator_copy(agent):
    g = torch.Generator()
    g.set_state(agent.generator.get_state())
    return g


# ---------------------------------------------------------------- TD3 target smoothing
def test_td3_target_smoothing_sigma_clip_and_action_clamp():
    agent = TD3Agent(OBS, ACT, Recording(make_strategy('uniform', 1)),
                     AgentConfig(**TINY, gamma=0.9), seed=0)
    with torch.no_grad():   # target actor near +-1 so the final clamp to [-1, 1] acts
        agent.actor_target.layers[-1].bias.copy_(torch.tensor([3.0, -3.0]))
    n = 512                 # enough draws for |N(0, 1)| > 2.5 (the 0.5 clip at sigma 0.2)
    b = batch(np.random.default_rng(0), n)
    g = generator_copy(agent)
    s1 = t(b.data.next_obs)
    with torch.no_grad():
        mu = agent.actor_target(s1)
        z = torch.randn(mu.shape, generator=g)      # the agent's first draw of the update
        noise = torch.clamp(0.2 * z, -0.5, 0.5)
        a1 = torch.clamp(mu + noise, -1.0, 1.0)
        q1, _, _ = agent.critic_target(s1, a1, heads=False)
        y = t(b.data.reward) + 0.9 * q1.min(0).values
        q, _, _ = agent.critic(t(b.data.obs), t(b.data.action))
    assert (0.2 * z).abs().max() > 0.5                       # the noise clip is exercised
    assert ((mu + noise).abs() > 1.0).any()                  # and the action clamp
    agent.update(b)
    torch.testing.assert_close(agent.strategy.tds[0], q - y)
    # a target without the clip (or without the clamp) gives other values
    with torch.no_grad():
        q_noclip, _, _ = agent.critic_target(s1, torch.clamp(mu + 0.2 * z, -1, 1), heads=False)
        q_noclamp, _, _ = agent.critic_target(s1, mu + noise, heads=False)
    for wrong in (q_noclip, q_noclamp):
        y_wrong = t(b.data.reward) + 0.9 * wrong.min(0).values
        assert not torch.allclose(agent.strategy.tds[0], q - y_wrong)


# ---------------------------------------------------------------- SAC
def _sac_sample(actor, obs, g):
    """a ~ tanh(N(mean, std)) and log pi(a|s), by torch.distributions (independent of
    GaussianActor.sample's stable form)."""
    mean, log_std = actor(obs)
    eps = torch.randn(mean.shape, generator=g)
    u = mean + log_std.exp() * eps
    a = torch.tanh(u)
    logp = torch.distributions.Normal(mean, log_std.exp()).log_prob(u).sum(-1)
    logp = logp - torch.log(1 - a.pow(2) + 1e-12).sum(-1)
    return a, logp


@pytest.mark.parametrize('terminated', [False, True])
def test_sac_soft_target_actor_and_temperature_losses(terminated):
    cfg = AgentConfig(**TINY, gamma=0.9, alpha_init=0.3, alpha_lr=1e-3)
    agent = SACAgent(OBS, ACT, Recording(make_strategy('uniform', 1)), cfg, seed=0)
    n = 16
    term = np.zeros(n, np.float32)
    if terminated:
        term[::2] = 1.0
    b = batch(np.random.default_rng(1), n, terminated=term)
    g = generator_copy(agent)
    s, s1, r = t(b.data.obs), t(b.data.next_obs), t(b.data.reward)
    with torch.no_grad():
        actor0 = [p.clone() for p in agent.actor.parameters()]
        a1, logp1 = _sac_sample(agent.actor, s1, g)               # draw 1: target
        q1, _, _ = agent.critic_target(s1, a1, heads=False)
        v1 = q1.min(0).values - 0.3 * logp1                       # soft value of s'
        y = r + 0.9 * (1 - t(term)) * v1
        q, _, _ = agent.critic(s, t(b.data.action))
    res = agent.update(b)
    torch.testing.assert_close(agent.strategy.tds[0], q - y, rtol=1e-4, atol=1e-4)
    # actor loss: mean(alpha log pi(a|s) - min_k Q_k(s, a)), a ~ pi (draw 2), with the
    # critic after its step and the actor and alpha before theirs
    with torch.no_grad():
        now = [p.clone() for p in agent.actor.parameters()]
        for p, p0 in zip(agent.actor.parameters(), actor0):
            p.copy_(p0)
        a, logp = _sac_sample(agent.actor, s, g)
        qa, _, _ = agent.critic(s, a, heads=False)
        for p, p1 in zip(agent.actor.parameters(), now):
            p.copy_(p1)
    actor_loss = float((0.3 * logp - qa.min(0).values).mean())
    assert res.stats['actor_loss'] == pytest.approx(actor_loss, rel=1e-4, abs=1e-5)
    # temperature: J(alpha) = mean(-alpha (log pi + target entropy)), target entropy -|A|
    assert agent.target_entropy == -ACT
    alpha_loss = float((-0.3 * (logp - ACT)).mean())
    assert res.stats['alpha_loss'] == pytest.approx(alpha_loss, rel=1e-4, abs=1e-5)
    # Adam's first step moves log alpha by lr against the sign of dJ/dlog alpha
    grad = float((-0.3 * (logp - ACT)).mean())
    assert float(agent.log_alpha.detach()) == pytest.approx(math.log(0.3) - 1e-3 * np.sign(grad),
                                                   abs=1e-6)


def test_sac_target_entropy_default_and_override():
    strategy = make_strategy('uniform', 1)
    assert SACAgent(OBS, 5, strategy, AgentConfig(**TINY), seed=0).target_entropy == -5.0
    assert SACAgent(OBS, 5, strategy, AgentConfig(**TINY, target_entropy=-1.5),
                    seed=0).target_entropy == -1.5


# ---------------------------------------------------------------- terminal steps
@pytest.mark.parametrize('name', ['rpe', 'maper'])
def test_next_state_loss_applies_at_terminal_steps(name):
    """A terminal transition's next observation is real (gymnasium returns it), so the
    state head learns from it: the Q target drops V(s'), the model losses do not."""
    cfg = AgentConfig(**TINY, xi_mode='fixed', xi=(1.0, 2.0, 3.0), gamma=0.9)
    agent = TD3Agent(OBS, ACT, Recording(make_strategy(name, 1)), cfg, seed=0)
    n = 8
    term = np.array([1, 0, 1, 1, 0, 0, 1, 0], np.float32)
    b = batch(np.random.default_rng(2), n, terminated=term)
    with torch.no_grad():
        q, r_hat, s_hat = agent.critic(t(b.data.obs), t(b.data.action))
    res = agent.update(b)
    state_err = ((s_hat - t(b.data.next_obs)) ** 2).mean(-1)            # (2, B)
    np.testing.assert_allclose(agent.strategy.errors[0].state_err, state_err.numpy(),
                               rtol=1e-5)
    assert res.stats['state_loss'] == pytest.approx(float(state_err.sum(0).mean()), rel=1e-5)
    assert (state_err[:, term == 1] > 0).all()
    # and the Q target of the terminal rows is the reward alone
    td = agent.strategy.tds[0]
    y_term = (r_hat.mean(0) if name == 'maper' else t(b.data.reward))[term == 1]
    torch.testing.assert_close(td[:, term == 1], q[:, term == 1] - y_term)


# ---------------------------------------------------------------- LA3P
class Spy:
    def __init__(self):
        self.calls = []


def _la3p_agent(algo, monkeypatch, **cfg):
    strategy = Recording(LA3PStrategy(64))
    cls = TD3Agent if algo == 'td3' else SACAgent
    agent = cls(OBS, ACT, strategy, AgentConfig(**TINY, **cfg), seed=0)
    events = []
    critic_step, actor_step = agent.critic_opt.step, agent.actor_opt.step

    def on_critic_step(*a, **k):
        events.append('critic')
        return critic_step(*a, **k)

    def on_actor_step(*a, **k):
        events.append('actor')
        return actor_step(*a, **k)
    agent.critic_opt.step, agent.actor_opt.step = on_critic_step, on_actor_step
    actor_inputs = []
    actor_forward = agent.actor.forward

    def on_actor(obs):
        actor_inputs.append(obs.detach().clone())
        return actor_forward(obs)
    agent.actor.forward = on_actor
    real_polyak = td3_mod.polyak

    def on_polyak(target, online, tau):
        events.append('polyak')
        real_polyak(target, online, tau)
    for mod in (td3_mod, sac_mod):      # each algorithm's module calls it
        monkeypatch.setattr(mod, 'polyak', on_polyak)
    return agent, events, actor_inputs


def _la3p_batch(n_u=4, n_p=4, n_a=4):
    roles = np.array([ROLE_CRITIC_UNIFORM] * n_u + [ROLE_CRITIC_PRIORITISED] * n_p
                     + [ROLE_ACTOR] * n_a, np.uint8)
    b = batch(np.random.default_rng(3), roles.size, roles=roles)
    b.data.obs[:, 0] = np.arange(roles.size)          # tag each row by its position
    return b, roles


def test_la3p_td3_step_structure_and_actor_rows(monkeypatch):
    agent, events, actor_inputs = _la3p_agent('td3', monkeypatch)    # policy delay 2
    b, roles = _la3p_batch()
    res1 = agent.update(b)
    assert events == ['critic', 'critic']                 # update 1: no actor step (delay)
    events.clear()
    res2 = agent.update(b)
    # update 2: uniform critic step, actor on the uniform rows (+ targets), prioritised
    # critic step, actor on the inverse-priority rows (+ targets)
    assert events == ['critic', 'actor', 'polyak', 'polyak',
                      'critic', 'actor', 'polyak', 'polyak']
    # the rows the actor trained on: obs column 0 holds the batch position
    actor_rows = [x[:, 0].round().long().tolist() for x in actor_inputs]
    assert actor_rows == [[0, 1, 2, 3], [8, 9, 10, 11]]
    # td_loss saw the uniform rows, then the prioritised rows, one step each
    assert [td.shape for td in agent.strategy.tds] == [(2, 4)] * 4
    # priorities: both critic steps, uniform rows first, each LAP's max(|td|, 1)^0.4
    for res, tds in ((res1, agent.strategy.tds[:2]), (res2, agent.strategy.tds[2:])):
        assert res.indices.tolist() == [0, 1, 2, 3, 4, 5, 6, 7]
        expected = torch.cat([td.abs().max(0).values.clamp(min=1.0) ** 0.4 for td in tds])
        np.testing.assert_allclose(res.priorities, expected.numpy(), rtol=1e-5)
        assert res.stats['critic_steps'] == 2.0


def test_la3p_sac_step_structure(monkeypatch):
    agent, events, actor_inputs = _la3p_agent('sac', monkeypatch)
    b, roles = _la3p_batch()
    agent.update(b)
    # SAC has no delay: both steps train the actor (and alpha), one target update each
    assert events == ['critic', 'actor', 'polyak', 'critic', 'actor', 'polyak']


def test_la3p_fused_structure_is_one_step(monkeypatch):
    strategy = LA3PStrategy(64, la3p_structure='fused')
    agent = TD3Agent(OBS, ACT, Recording(strategy), AgentConfig(**TINY, policy_delay=1), seed=0)
    b, roles = _la3p_batch()
    res = agent.update(b)
    assert [td.shape for td in agent.strategy.tds] == [(2, 8)]
    assert res.stats['critic_steps'] == 1.0 and res.indices.tolist() == list(range(8))


# ---------------------------------------------------------------- MaPER's xi
def test_maper_priority_weights_td_by_xi1():
    td = np.array([[1.0, -0.5], [2.0, 0.5]])
    rerr = np.array([[0.5, 1.0], [-1.0, 0.0]])
    serr = np.array([[0.2, 0.4], [0.6, 0.0]])
    s = make_strategy('maper', 2)
    p = s.compute_priorities(CriticErrors(td=td, reward_err=rerr, state_err=serr,
                                          xi=(2.0, 3.0, 0.5)))
    # sample 0 by hand: (2*1 + 3*0.25 + 0.5*0.2 + 2*4 + 3*1 + 0.5*0.6) / 2 = 7.075
    # sample 1 by hand: (2*0.25 + 3*1 + 0.5*0.4 + 2*0.25 + 0 + 0) / 2 = 2.1
    np.testing.assert_allclose(p, (np.array([7.075, 2.1]) + 1e-6) ** 0.7, rtol=1e-6)
    p1 = s.compute_priorities(CriticErrors(td=td, reward_err=rerr, state_err=serr,
                                           xi=(1.0, 3.0, 0.5)))
    assert not np.allclose(p, p1)                    # xi1 matters


def test_maper_agent_hands_its_xi_to_the_priority():
    cfg = AgentConfig(**TINY, xi_mode='fixed', xi=(2.0, 3.0, 0.5))
    agent = TD3Agent(OBS, ACT, Recording(make_strategy('maper', 1)), cfg, seed=0)
    agent.update(batch(np.random.default_rng(4), 8))
    e = agent.strategy.errors[0]
    assert e.xi == (2.0, 3.0, 0.5)
    score = (2.0 * e.td.astype(np.float64) ** 2 + 3.0 * e.reward_err.astype(np.float64) ** 2
             + 0.5 * e.state_err).mean(0)
    np.testing.assert_allclose(agent.strategy.inner.compute_priorities(e),
                               (score + 1e-6) ** 0.7, rtol=1e-5)


# ---------------------------------------------------------------- RPE norm
def test_rpe_priority_norm_abs_and_squared():
    rerr = np.array([[0.5, -2.0], [1.5, 0.0]])
    errors = CriticErrors(td=np.zeros((2, 2)), reward_err=rerr)
    # twin_reduce 'max' (default, the reference code's torch.max over the critics)
    np.testing.assert_allclose(make_strategy('rpe', 2).compute_priorities(errors),
                               (np.array([1.5, 2.0]) + 1e-6) ** 0.7, rtol=1e-6)
    np.testing.assert_allclose(
        make_strategy('rpe', 2, priority_norm='squared').compute_priorities(errors),
        (np.array([2.25, 4.0]) + 1e-6) ** 0.7, rtol=1e-6)
    # twin_reduce 'mean': the twins averaged
    np.testing.assert_allclose(
        make_strategy('rpe', 2, twin_reduce='mean').compute_priorities(errors),
        (np.array([1.0, 1.0]) + 1e-6) ** 0.7, rtol=1e-6)
    np.testing.assert_allclose(
        make_strategy('rpe', 2, priority_norm='squared', twin_reduce='mean')
        .compute_priorities(errors), (np.array([(0.25 + 2.25) / 2, 2.0]) + 1e-6) ** 0.7,
        rtol=1e-6)
    with pytest.raises(ValueError, match='twin_reduce'):
        make_strategy('rpe', 2, twin_reduce='min')
    with pytest.raises(ValueError, match='priority_norm'):
        make_strategy('rpe', 2, priority_norm='huber')


# ---------------------------------------------------------------- signed RPE
def test_signed_rpe_scores_and_both_trees():
    s = make_strategy('signed_rpe', 4)
    s.on_insert(np.arange(4))
    np.testing.assert_array_equal(s.actor_tree.get(np.arange(4)), 1.0)   # new: full rate
    rerr = np.array([[1.0, -2.0, 0.0, 3.0], [3.0, -1.0, 0.0, -3.0]])      # R_k - r
    delta = s.compute_priorities(CriticErrors(td=np.zeros((2, 4)), reward_err=rerr))
    np.testing.assert_allclose(delta, [2.0, -1.5, 0.0, 0.0])             # signed twin mean
    s.update_priorities(np.arange(4), delta)
    np.testing.assert_allclose(s.tree.get(np.arange(4)),
                               (np.array([2.0, 1.5, 0.0, 0.0]) + 1e-6) ** 0.7, rtol=1e-12)
    # over-prediction (delta 2) drawn less by the actor; under-prediction at the full rate
    np.testing.assert_allclose(s.actor_tree.get(np.arange(4)),
                               [3.0 ** -0.7, 1.0, 1.0, 1.0], rtol=1e-12)
    sq = make_strategy('signed_rpe', 4, priority_norm='squared')
    sq.update_priorities(np.arange(2), np.array([2.0, -1.5]))
    np.testing.assert_allclose(sq.tree.get(np.arange(2)), (np.array([4.0, 2.25]) + 1e-6) ** 0.7)
    with pytest.raises(ValueError, match='priority form'):
        SignedRPEStrategy(4, priority_form='reference')


def test_signed_rpe_sampling_and_buffer_path(chi2_test):
    from rpe_core.replay.buffer import ReplayBuffer
    n = 8
    buf = ReplayBuffer(16, OBS, ACT, 'signed_rpe')
    rng = np.random.default_rng(5)
    buf.add(rng.standard_normal((n, OBS)), rng.uniform(-1, 1, (n, ACT)), rng.standard_normal(n),
            rng.standard_normal((n, OBS)), np.zeros(n), np.zeros(n))
    delta = np.linspace(-2.0, 2.0, n).astype(np.float32)
    applied, stale = buf.update_priorities(np.arange(n), delta, buf.inserts)   # signed kept
    assert (applied, stale) == (n, 0)
    counts = {ROLE_CRITIC_PRIORITISED: np.zeros(n), ROLE_ACTOR: np.zeros(n)}
    for _ in range(40):
        sb = buf.sample(500, rng, actor_batch_size=500)
        for role in counts:
            counts[role] += np.bincount(sb.indices[sb.roles == role], minlength=n)
    p_critic = (np.abs(delta.astype(np.float64)) + 1e-6) ** 0.7
    p_actor = (1.0 + np.maximum(delta.astype(np.float64), 0.0)) ** -0.7
    chi2_test(counts[ROLE_CRITIC_PRIORITISED], p_critic / p_critic.sum())
    chi2_test(counts[ROLE_ACTOR], p_actor / p_actor.sum())
    assert buf.update_priorities([0], [np.nan], buf.inserts) == (0, 0)   # still dropped


def test_signed_rpe_agent_trains_the_actor_on_the_actor_rows():
    strategy = Recording(make_strategy('signed_rpe', 64))
    agent = TD3Agent(OBS, ACT, strategy, AgentConfig(**TINY, policy_delay=1), seed=0)
    roles = np.array([ROLE_CRITIC_PRIORITISED] * 6 + [ROLE_ACTOR] * 3, np.uint8)
    b = batch(np.random.default_rng(6), 9, roles=roles)
    b.data.reward[6:] = np.nan                     # actor rows never reach the critic
    res = agent.update(b)
    assert res.indices.tolist() == list(range(6)) and math.isfinite(res.stats['critic_loss'])
    np.testing.assert_allclose(res.priorities, strategy.errors[0].reward_err.mean(0), rtol=1e-6)
    assert (res.priorities < 0).any() or (res.priorities > 0).any()


# ---------------------------------------------------------------- entropy RPE
def test_entropy_rpe_formula_by_hand():
    s = EntropyRPEStrategy(4)
    rerr = np.array([[0.5, 1.0, 2.0, 0.1], [1.0, 1.0, 0.0, 0.1]])           # RPE 1, 1, 2, .1
    log_prob = np.array([-4.0, 2.0, 10.0, np.nan])                          # |A| = 2
    p = s.compute_priorities(CriticErrors(td=np.zeros((2, 4)), reward_err=rerr,
                                          log_prob=log_prob, act_dim=2))
    # h = -log_prob / 2 = 2, -1, -5 (clipped to -2), NaN (factor 1)
    h = np.array([2.0, -1.0, -2.0, 0.0])
    rpe = np.array([1.0, 1.0, 2.0, 0.1])       # the larger of the twins' |R_k - r|
    np.testing.assert_allclose(p, ((rpe + 1e-6) * np.exp(0.5 * h)) ** 0.7, rtol=1e-6)
    # no log-prob: RPE-PER's priority
    plain = s.compute_priorities(CriticErrors(td=np.zeros((2, 4)), reward_err=rerr))
    np.testing.assert_allclose(plain, (rpe + 1e-6) ** 0.7, rtol=1e-6)
    strong = EntropyRPEStrategy(4, entropy_weight=1.0, entropy_clip=0.5)
    p = strong.compute_priorities(CriticErrors(td=np.zeros((2, 4)), reward_err=rerr,
                                               log_prob=log_prob, act_dim=2))
    np.testing.assert_allclose(p, ((rpe + 1e-6) * np.exp([0.5, -0.5, -0.5, 0.0])) ** 0.7,
                               rtol=1e-6)
    with pytest.raises(ValueError, match='entropy_weight'):
        EntropyRPEStrategy(4, entropy_weight=-1.0)


def test_entropy_rpe_agent_passes_the_stored_log_prob():
    strategy = Recording(make_strategy('entropy_rpe', 64))
    agent = SACAgent(OBS, ACT, strategy, AgentConfig(**TINY), seed=0)
    log_prob = np.linspace(-3, 3, 8).astype(np.float32)
    res = agent.update(batch(np.random.default_rng(7), 8, log_prob=log_prob))
    e = strategy.errors[0]
    np.testing.assert_array_equal(e.log_prob, log_prob)
    assert e.act_dim == ACT
    rpe = np.abs(e.reward_err.astype(np.float64)).max(0)
    h = np.clip(-log_prob / ACT, -2, 2)
    np.testing.assert_allclose(res.priorities, ((rpe + 1e-6) * np.exp(0.5 * h)) ** 0.7,
                               rtol=1e-5)


def test_sac_act_returns_the_log_prob_of_its_action():
    agent = SACAgent(OBS, ACT, make_strategy('uniform', 1), AgentConfig(**TINY), seed=0)
    obs = np.random.default_rng(8).standard_normal((5, OBS)).astype(np.float32)
    a, logp = agent.act(obs, True, np.random.default_rng(9), with_log_prob=True)
    # the same action as without the flag (same rng stream), and its density by hand
    np.testing.assert_array_equal(a, agent.act(obs, True, np.random.default_rng(9)))
    eps = np.random.default_rng(9).standard_normal((5, ACT)).astype(np.float32)
    with torch.no_grad():
        mean, log_std = agent.actor(t(obs))
        u = mean + log_std.exp() * t(eps)
        expected = torch.distributions.Normal(mean, log_std.exp()).log_prob(u).sum(-1) \
            - torch.log(1 - torch.tanh(u) ** 2).sum(-1)
    np.testing.assert_allclose(logp, expected.numpy(), rtol=1e-4, atol=1e-4)
    a1, lp1 = agent.act(obs[0], True, np.random.default_rng(9), with_log_prob=True)
    assert a1.shape == (ACT,) and np.ndim(lp1) == 0 and lp1 == pytest.approx(logp[0], rel=1e-5)
    _, lp_det = agent.act(obs, False, None, with_log_prob=True)
    assert np.isnan(lp_det).all()
