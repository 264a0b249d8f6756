"""TD3/SAC agents with plain and EMCN/MaCN critics, NumpyPolicy, and the configs.

The replay strategies are faked here (the contract is rpe_core/replay/api.py), so these
tests pin the agent's side of it: targets, losses, xi, priorities, roles, state.
"""
import io
import math

import numpy as np
import pytest
import torch

from rpe_core.agents import SACAgent, TD3Agent, UpdateResult
from rpe_core.config import AgentConfig, TrainConfig
from rpe_core.agents.policy import NumpyPolicy, PolicyParameters
from rpe_core.replay.api import (ROLE_ACTOR, ROLE_CRITIC_AND_ACTOR, ROLE_CRITIC_PRIORITISED,
                                 ROLE_CRITIC_UNIFORM, CriticErrors, ReplayStrategy,
                                 SampledBatch, TransitionBatch)

torch.set_num_threads(1)
OBS, ACT, B = 4, 2, 32
SMALL = dict(hidden=(32, 32), batch_size=B)
AGENTS = {'td3': TD3Agent, 'sac': SACAgent}


class FakeStrategy(ReplayStrategy):
    """Records what the agent hands it; MSE loss; priority = max |td| (or RPE with heads)."""

    def __init__(self, name='fake', prioritised=True, heads=False, predicted=False):
        self.name, self.prioritised = name, prioritised
        self.uses_model_heads, self.q_target_uses_predicted_reward = heads, predicted
        self.errors, self.tds, self.roles = [], [], []

    def on_insert(self, indices):
        pass

    def sample(self, size, batch_size, actor_batch_size, rng):
        raise NotImplementedError

    def update_priorities(self, indices, priorities):
        pass

    def compute_priorities(self, errors):
        self.errors.append(errors)
        if errors.reward_err is not None:
            return (np.abs(errors.reward_err).max(0) + 1e-6).astype(np.float32)
        return np.abs(errors.td).max(0).astype(np.float32)

    def td_loss(self, td, roles):
        self.tds.append(td.detach().clone())
        self.roles.append(np.array(roles))
        return td.pow(2)


FLAGS = {   # the paper's strategies, by their flags
    'uniform': dict(prioritised=False),
    'per': dict(prioritised=True),
    'maper': dict(prioritised=True, heads=True, predicted=True),
    'rpe': dict(prioritised=True, heads=True),
}


def make_batch(rng, n=B, roles=None, reward_scale=1.0, terminated=None, weights=None):
    data = TransitionBatch(
        obs=rng.standard_normal((n, OBS), dtype=np.float32),
        action=rng.uniform(-1, 1, (n, ACT)).astype(np.float32),
        reward=(reward_scale * rng.standard_normal(n)).astype(np.float32),
        next_obs=rng.standard_normal((n, OBS), dtype=np.float32),
        terminated=(np.zeros(n, np.float32) if terminated is None else terminated),
        truncated=np.zeros(n, np.float32))
    return SampledBatch(
        data=data, indices=np.arange(100, 100 + n, dtype=np.int64),
        weights=np.ones(n, np.float32) if weights is None else weights,
        roles=np.full(n, ROLE_CRITIC_AND_ACTOR, np.uint8) if roles is None else roles,
        generation=7)


def params_of(module):
    return [p.detach().clone() for p in module.parameters()]


def changed(before, module):
    return any(not torch.equal(a, b) for a, b in zip(before, module.parameters()))


# ---------------------------------------------------------------- updates, all flags
@pytest.mark.parametrize('algo', ['td3', 'sac'])
@pytest.mark.parametrize('flags', list(FLAGS))
def test_update_runs_and_changes_parameters(algo, flags):
    strat = FakeStrategy(flags, **FLAGS[flags])
    agent = AGENTS[algo](OBS, ACT, strat, AgentConfig(**SMALL), seed=0)
    assert agent.critic.model_heads == strat.uses_model_heads
    rng = np.random.default_rng(0)
    c0, a0 = params_of(agent.critic), params_of(agent.actor)
    ct0 = params_of(agent.critic_target)
    results = [agent.update(make_batch(rng)) for _ in range(2)]
    assert agent.updates == 2
    assert changed(c0, agent.critic) and changed(a0, agent.actor) and changed(ct0, agent.critic_target)
    for res in results:
        assert isinstance(res, UpdateResult) and res.generation == 7
        assert res.indices.dtype == np.int64 and res.indices.shape == (B,)
        if strat.prioritised:
            assert res.priorities.dtype == np.float32 and res.priorities.shape == (B,)
            assert np.all(np.isfinite(res.priorities))
        else:
            assert res.priorities is None
        s = res.stats
        for key in ('critic_loss', 'q_loss', 'reward_loss', 'state_loss', 'actor_loss',
                    'q_mean', 'rpe_mean', 'td_abs_mean', 'xi2', 'xi3'):
            assert key in s and isinstance(s[key], float)
        assert math.isfinite(s['critic_loss'])
        assert math.isfinite(s['rpe_mean']) == strat.uses_model_heads
    if algo == 'td3':   # delayed actor: no actor step on update 1, one on update 2
        assert math.isnan(results[0].stats['actor_loss'])
        assert math.isfinite(results[1].stats['actor_loss'])
    else:
        assert all(math.isfinite(r.stats['actor_loss']) for r in results)
        assert 'alpha' in results[0].stats and 'entropy' in results[0].stats
    if strat.prioritised:   # priorities come from the critic forward of that very update
        e = strat.errors[0]
        assert e.td.shape == (2, B)
        if strat.uses_model_heads:
            assert e.reward_err.shape == e.state_err.shape == (2, B)
            assert np.all(e.state_err >= 0)


def test_td3_delay_holds_targets_and_actor():
    agent = TD3Agent(OBS, ACT, FakeStrategy(), AgentConfig(**SMALL), seed=0)
    a0, at0, ct0 = params_of(agent.actor), params_of(agent.actor_target), params_of(agent.critic_target)
    agent.update(make_batch(np.random.default_rng(0)))
    assert not changed(a0, agent.actor) and not changed(at0, agent.actor_target)
    assert not changed(ct0, agent.critic_target)


def test_sac_single_polyak_per_update():
    cfg = AgentConfig(**SMALL, tau=0.5)
    agent = SACAgent(OBS, ACT, FakeStrategy(), cfg, seed=0)
    tgt0 = params_of(agent.critic_target)
    agent.update(make_batch(np.random.default_rng(0)))
    for t0, t1, p in zip(tgt0, agent.critic_target.parameters(), agent.critic.parameters()):
        torch.testing.assert_close(t1, 0.5 * t0 + 0.5 * p.detach())


# ---------------------------------------------------------------- Q targets
def _forward_before(agent, batch):
    with torch.no_grad():
        q, r_hat, _ = agent.critic(torch.as_tensor(batch.data.obs), torch.as_tensor(batch.data.action))
    return q, r_hat


@pytest.mark.parametrize('algo', ['td3', 'sac'])
@pytest.mark.parametrize('flags', ['rpe', 'maper'])
def test_q_target_real_reward_for_emcn_predicted_for_maper(algo, flags):
    strat = FakeStrategy(flags, **FLAGS[flags])
    # gamma = 0: y is the reward term alone. Rewards far from the (untrained) predictions.
    agent = AGENTS[algo](OBS, ACT, strat, AgentConfig(**SMALL, gamma=0.0), seed=1)
    batch = make_batch(np.random.default_rng(2), reward_scale=50.0)
    q, r_hat = _forward_before(agent, batch)
    agent.update(batch)
    td = strat.tds[0]                    # the td handed to td_loss, per critic
    y_real = torch.as_tensor(batch.data.reward)
    y_pred = r_hat.mean(0)
    assert (y_real - y_pred).abs().min() > 1.0         # the two targets really differ
    expected = q - (y_pred if flags == 'maper' else y_real)
    torch.testing.assert_close(td, expected)


def test_terminated_cuts_bootstrap_truncated_does_not():
    agent = TD3Agent(OBS, ACT, FakeStrategy(), AgentConfig(**SMALL, policy_noise=0.0), seed=0)
    rng = np.random.default_rng(0)
    batch = make_batch(rng, terminated=np.ones(B, np.float32))
    batch.data.truncated[:] = 1.0
    q, _ = _forward_before(agent, batch)
    agent.update(batch)
    torch.testing.assert_close(agent.strategy.tds[0],
                               q - torch.as_tensor(batch.data.reward))
    # truncated only: y = r + gamma * V(s')
    agent2 = TD3Agent(OBS, ACT, FakeStrategy(), AgentConfig(**SMALL, policy_noise=0.0), seed=0)
    batch.data.terminated[:] = 0.0
    with torch.no_grad():
        nxt = torch.as_tensor(batch.data.next_obs)
        v = agent2.critic_target(nxt, agent2.actor_target(nxt))[0].min(0).values
    agent2.update(batch)
    y = torch.as_tensor(batch.data.reward) + 0.99 * v
    torch.testing.assert_close(agent2.strategy.tds[0], q - y)


# ---------------------------------------------------------------- loss, weights, shapes
def test_emcn_loss_formula_and_float_weights():
    strat = FakeStrategy('rpe', **FLAGS['rpe'])
    cfg = AgentConfig(**SMALL, gamma=0.0, xi_mode='fixed', xi=(1.0, 2.0, 3.0))
    agent = TD3Agent(OBS, ACT, strat, cfg, seed=0)
    rng = np.random.default_rng(0)
    w = rng.uniform(0.1, 1.0, B).astype(np.float32)
    batch = make_batch(rng, weights=w)
    d = batch.data
    with torch.no_grad():
        q, r_hat, s_hat = agent.critic(torch.as_tensor(d.obs), torch.as_tensor(d.action))
    r, s1 = torch.as_tensor(d.reward), torch.as_tensor(d.next_obs)
    per_sample = ((q - r) ** 2 + 2.0 * (r_hat - r) ** 2 + 3.0 * ((s_hat - s1) ** 2).mean(-1)).sum(0)
    expected = (torch.as_tensor(w) * per_sample).mean()
    stats = agent.update(batch).stats
    assert stats['critic_loss'] == pytest.approx(float(expected), rel=1e-5)
    assert (stats['xi1'], stats['xi2'], stats['xi3']) == (1.0, 2.0, 3.0)


def test_no_bb_broadcasting():
    agent = TD3Agent(OBS, ACT, FakeStrategy(), AgentConfig(**SMALL), seed=0)
    batch = make_batch(np.random.default_rng(0))
    batch.data.reward = batch.data.reward.reshape(-1, 1)       # the reference's (B,1) shape
    with pytest.raises(AssertionError):
        agent.update(batch)
    batch = make_batch(np.random.default_rng(0))
    batch.weights = batch.weights.reshape(-1, 1)
    with pytest.raises(AssertionError):
        agent.update(batch)


# ---------------------------------------------------------------- xi calibration
def test_xi_calibration_hand_case():
    agent = TD3Agent(OBS, ACT, FakeStrategy('rpe', **FLAGS['rpe']),
                     AgentConfig(**SMALL, xi_mode='calibrate'), seed=0)
    td = np.array([[1.0, 3.0], [1.0, 3.0]], np.float32)          # mean td^2 = 5
    reward_err = np.array([[1.0, -1.0], [1.0, -1.0]], np.float32)  # mean err^2 = 1
    state_err = np.array([[0.5, 0.5], [0.5, 0.5]], np.float32)     # mean = 0.5
    agent._calibrate_xi(td, reward_err, state_err)
    assert agent.xi == pytest.approx((1.0, 5.0, 10.0))
    assert agent.xi_calibrated


@pytest.mark.parametrize('algo', ['td3', 'sac'])
def test_xi_calibrated_once_after_first_update(algo):
    strat = FakeStrategy('rpe', **FLAGS['rpe'])
    agent = AGENTS[algo](OBS, ACT, strat, AgentConfig(**SMALL, xi_mode='calibrate'), seed=0)
    rng = np.random.default_rng(0)
    first = agent.update(make_batch(rng))
    assert first.stats['critic_loss'] > 0
    e = strat.errors[0]   # the errors of update 1 (same forward as its loss)
    td2 = np.mean(e.td.astype(np.float64) ** 2)
    xi_expected = (1.0, td2 / np.mean(e.reward_err.astype(np.float64) ** 2),
                   td2 / np.mean(e.state_err.astype(np.float64)))
    assert agent.xi == pytest.approx(xi_expected, rel=1e-5)
    agent.update(make_batch(rng))
    assert agent.xi == pytest.approx(xi_expected, rel=1e-5)     # fixed afterwards
    assert strat.errors[1].xi == pytest.approx(xi_expected, rel=1e-5)


def test_xi_fixed_mode_never_changes():
    cfg = AgentConfig(**SMALL, xi_mode='fixed', xi=(1.0, 4.0, 0.5))
    agent = TD3Agent(OBS, ACT, FakeStrategy('rpe', **FLAGS['rpe']), cfg, seed=0)
    agent.update(make_batch(np.random.default_rng(0)))
    assert agent.xi == (1.0, 4.0, 0.5)


# ---------------------------------------------------------------- LA3P roles
@pytest.mark.parametrize('algo', ['td3', 'sac'])
def test_la3p_roles_split_critic_and_actor_rows(algo):
    strat = FakeStrategy('la3p')
    agent = AGENTS[algo](OBS, ACT, strat, AgentConfig(**SMALL, policy_delay=1), seed=0)
    n_u, n_p, n_a = 8, 8, 16
    roles = np.array([ROLE_CRITIC_UNIFORM] * n_u + [ROLE_CRITIC_PRIORITISED] * n_p
                     + [ROLE_ACTOR] * n_a, np.uint8)
    batch = make_batch(np.random.default_rng(0), n=n_u + n_p + n_a, roles=roles)
    # actor rows carry NaN rewards: they must never reach the critic loss
    batch.data.reward[roles == ROLE_ACTOR] = np.nan
    res = agent.update(batch)
    assert res.indices.tolist() == list(range(100, 100 + n_u + n_p))
    assert res.priorities.shape == (n_u + n_p,)
    assert math.isfinite(res.stats['critic_loss']) and math.isfinite(res.stats['actor_loss'])
    assert strat.roles[0].tolist() == roles[:n_u + n_p].tolist()


# ---------------------------------------------------------------- acting
@pytest.mark.parametrize('algo', ['td3', 'sac'])
def test_act_shapes_and_range(algo):
    agent = AGENTS[algo](OBS, ACT, FakeStrategy(), AgentConfig(**SMALL), seed=0)
    rng = np.random.default_rng(0)
    obs = rng.standard_normal((5, OBS)).astype(np.float32) * 10
    for explore in (False, True):
        a = agent.act(obs, explore, rng)
        assert a.shape == (5, ACT) and a.dtype == np.float32 and np.abs(a).max() <= 1
        assert agent.act(obs[0], explore, rng).shape == (ACT,)
    np.testing.assert_array_equal(agent.act(obs, False, rng), agent.act(obs, False, rng))
    assert not np.array_equal(agent.act(obs, True, rng), agent.act(obs, True, rng))
    with pytest.raises(ValueError):
        agent.act(np.zeros(OBS + 1), False, rng)


# ---------------------------------------------------------------- state round trip
@pytest.mark.parametrize('algo', ['td3', 'sac'])
@pytest.mark.parametrize('flags', ['per', 'rpe'])
def test_state_dict_round_trip(algo, flags):
    cls = AGENTS[algo]
    a = cls(OBS, ACT, FakeStrategy(flags, **FLAGS[flags]), AgentConfig(**SMALL), seed=0)
    rng = np.random.default_rng(0)
    for _ in range(3):
        a.update(make_batch(rng))
    buf = io.BytesIO()
    torch.save(a.state_dict(), buf)
    buf.seek(0)
    state = torch.load(buf, weights_only=True)
    b = cls(OBS, ACT, FakeStrategy(flags, **FLAGS[flags]), AgentConfig(**SMALL), seed=123)
    b.load_state_dict(state)
    assert b.updates == 3 and b.xi == a.xi
    obs = rng.standard_normal((6, OBS)).astype(np.float32)
    np.testing.assert_array_equal(a.act(obs, False, None), b.act(obs, False, None))
    batch = make_batch(rng)
    ra, rb = a.update(batch), b.update(batch)       # same next update, noise included
    assert ra.stats == pytest.approx(rb.stats, nan_ok=True)
    np.testing.assert_array_equal(ra.priorities, rb.priorities)
    for pa, pb in zip(a.critic.parameters(), b.critic.parameters()):
        torch.testing.assert_close(pa, pb, rtol=0, atol=0)
    with pytest.raises(ValueError):
        AGENTS['sac' if algo == 'td3' else 'td3'](
            OBS, ACT, FakeStrategy(flags, **FLAGS[flags]), AgentConfig(**SMALL), 0).load_state_dict(state)


# ---------------------------------------------------------------- NumpyPolicy
@pytest.mark.parametrize('algo', ['td3', 'sac'])
def test_numpy_policy_matches_torch(algo):
    agent = AGENTS[algo](OBS, ACT, FakeStrategy(), AgentConfig(**SMALL), seed=0)
    agent.update(make_batch(np.random.default_rng(0)))
    params = agent.policy_parameters(version=5)
    assert params.version == 5 and params.algorithm == algo and params.data.dtype == np.float32
    pol = NumpyPolicy.from_parameters(params)
    obs = np.random.default_rng(1).standard_normal((9, OBS)).astype(np.float32)
    np.testing.assert_allclose(pol.act(obs), agent.act(obs, False, None), atol=1e-5)
    np.testing.assert_allclose(pol.act(obs[0]), agent.act(obs[0], False, None), atol=1e-5)
    if algo == 'sac':   # same eps stream -> same stochastic action
        np.testing.assert_allclose(pol.act(obs, False, np.random.default_rng(4)),
                                   agent.act(obs, True, np.random.default_rng(4)), atol=1e-5)
        # ... and the same behaviour log-probability (what a sim sends for entropy_rpe)
        a_np, logp_np = pol.act(obs, False, np.random.default_rng(4), with_log_prob=True)
        a_t, logp_t = agent.act(obs, True, np.random.default_rng(4), with_log_prob=True)
        np.testing.assert_allclose(a_np, a_t, atol=1e-5)
        np.testing.assert_allclose(logp_np, logp_t, rtol=1e-4, atol=1e-3)
        assert np.isfinite(logp_np).all()
    else:
        assert np.isnan(pol.act(obs, with_log_prob=True)[1]).all()


def _td3_params():
    agent = TD3Agent(OBS, ACT, FakeStrategy(), AgentConfig(**SMALL), seed=0)
    return agent.policy_parameters(1)


@pytest.mark.parametrize('corrupt, message', [
    (lambda p: setattr(p, 'data', p.data[:-1]), 'data has'),
    (lambda p: p.data.__setitem__(0, np.nan), 'NaN'),
    (lambda p: setattr(p, 'obs_dim', OBS + 1), 'input of width'),
    (lambda p: setattr(p, 'act_dim', ACT + 1), 'act_dim'),
    (lambda p: setattr(p, 'algorithm', 'ppo'), 'algorithm'),
    (lambda p: setattr(p, 'names', p.names[:-1]), 'names but'),
    (lambda p: setattr(p, 'data', p.data.astype(np.float64)), 'float32'),
    (lambda p: setattr(p, 'algorithm', 'sac'), 'expected names'),
])
def test_policy_parameters_validation(corrupt, message):
    p = _td3_params()
    corrupt(p)
    with pytest.raises(ValueError, match=message):
        NumpyPolicy.from_parameters(p)


def test_numpy_policy_rejects_bad_obs():
    pol = NumpyPolicy.from_parameters(_td3_params())
    with pytest.raises(ValueError, match='obs must have shape'):
        pol.act(np.zeros((2, OBS + 1)))


# ---------------------------------------------------------------- configs
def test_train_config_round_trip(tmp_path):
    cfg = TrainConfig(algo='sac', buffer='la3p', steps=5000, replay={'alpha': 0.4},
                      agent=AgentConfig(hidden=(64, 64), xi_mode='fixed', xi=(1, 2, 3)))
    assert TrainConfig.from_dict(cfg.to_dict()) == cfg
    path = tmp_path / 'c.yaml'
    cfg.dump_yaml(path)
    back = TrainConfig.load_yaml(path)
    assert back == cfg and back.agent.hidden == (64, 64) and back.agent.xi == (1.0, 2.0, 3.0)
    assert TrainConfig.from_dict({}) == TrainConfig()


@pytest.mark.parametrize('d, message', [
    ({'algo': 'ddpg'}, 'algo must be one of'),
    ({'buffer': 'her'}, 'buffer must be one of'),
    ({'stepz': 10}, 'unknown key'),
    ({'agent': {'lr': 1e-3}}, 'unknown key'),
    ({'agent': {'gamma': 1.5}}, 'gamma'),
    ({'agent': {'xi_mode': 'auto'}}, 'xi_mode'),
    ({'agent': {'xi': [1, 2]}}, 'xi must be'),
    ({'agent': {'log_std_min': 3.0}}, 'log_std_min'),
    ({'steps': 0}, 'steps must be'),
    ({'agent': {'device': 'tpu'}}, 'device'),
    ({'preset': 'mine'}, 'preset must be one of'),
    ({'buffer': 'entropy_rpe', 'algo': 'td3'}, 'stochastic policy'),
])
def test_config_validation(d, message):
    with pytest.raises(ValueError, match=message):
        TrainConfig.from_dict(d)


# ---------------------------------------------------------------- with the real strategies
@pytest.mark.parametrize('algo', ['td3', 'sac'])
@pytest.mark.parametrize('name', ['uniform', 'per', 'lap', 'la3p', 'maper', 'rpe', 'signed_rpe',
                                  'entropy_rpe'])
def test_real_strategies_end_to_end(algo, name):
    buffer_mod = pytest.importorskip('rpe_core.replay.buffer')
    buf = buffer_mod.ReplayBuffer(500, OBS, ACT, name)
    rng = np.random.default_rng(0)
    n = 200
    buf.add(rng.standard_normal((n, OBS)).astype(np.float32),
            rng.uniform(-1, 1, (n, ACT)).astype(np.float32),
            rng.standard_normal(n).astype(np.float32),
            rng.standard_normal((n, OBS)).astype(np.float32),
            np.zeros(n, np.float32), np.zeros(n, np.float32))
    agent = AGENTS[algo](OBS, ACT, buf.strategy, AgentConfig(**SMALL), seed=0)
    assert agent.critic.model_heads == (name in ('maper', 'rpe', 'signed_rpe', 'entropy_rpe'))
    for _ in range(3):
        batch = buf.sample(B, rng)
        res = agent.update(batch)
        assert math.isfinite(res.stats['critic_loss'])
        if res.priorities is not None:
            assert res.priorities.shape == res.indices.shape
            buf.update_priorities(res.indices, res.priorities, res.generation)
        else:
            assert name == 'uniform'


def test_score_on_insert_uses_the_reward_head_rpe():
    """Algorithm 1's score-at-insert: priorities from R(s,a) - r of the current critic,
    equal to what the strategy computes from those errors by hand."""
    import torch as _torch

    from rpe_core.agents import TD3Agent
    from rpe_core.config import AgentConfig
    from rpe_core.replay.api import TransitionBatch
    from rpe_core.replay.strategies import make_strategy

    _torch.manual_seed(0)
    strategy = make_strategy('rpe', 10, score_on_insert=True)
    agent = TD3Agent(3, 2, strategy, AgentConfig(hidden=(16, 16)), seed=0)
    rng = np.random.default_rng(0)
    data = TransitionBatch(obs=rng.normal(size=(4, 3)).astype(np.float32),
                           action=rng.uniform(-1, 1, (4, 2)).astype(np.float32),
                           reward=rng.normal(size=4).astype(np.float32),
                           next_obs=rng.normal(size=(4, 3)).astype(np.float32),
                           terminated=np.zeros(4, np.float32), truncated=np.zeros(4, np.float32))
    pri = agent.score(data)
    with _torch.no_grad():
        _, r_hat, _ = agent.critic(_torch.as_tensor(data.obs), _torch.as_tensor(data.action))
    rpe = np.abs(r_hat.numpy() - data.reward).max(0)
    np.testing.assert_allclose(pri, (rpe + strategy.eps) ** strategy.alpha, rtol=1e-5)
    plain = TD3Agent(3, 2, make_strategy('per', 10), AgentConfig(hidden=(16, 16)), seed=0)
    with pytest.raises(ValueError, match='reward head'):
        plain.score(data)


def test_emcn_uniform_trains_the_model_heads_and_samples_uniformly():
    """The ablation: the EMCN loss (reward and state heads, calibrated xi) with uniform
    draws and unit weights, and no priorities sent back."""
    from rpe_core.replay.buffer import ReplayBuffer
    buf = ReplayBuffer(64, 3, 2, 'emcn_uniform')
    rng = np.random.default_rng(0)
    for _ in range(40):
        buf.add(rng.normal(size=3), rng.uniform(-1, 1, 2), float(rng.normal()),
                rng.normal(size=3), False, False)
    agent = TD3Agent(3, 2, buf.strategy, AgentConfig(hidden=(16, 16)), seed=0)
    assert agent.model_heads and not agent.xi_calibrated      # calibrate is the default
    batch = buf.sample(16, rng)
    np.testing.assert_array_equal(batch.weights, 1.0)
    res = agent.update(batch)
    assert res.priorities is None
    assert np.isfinite(res.stats['reward_loss']) and np.isfinite(res.stats['state_loss'])
    assert agent.xi_calibrated and agent.xi[1] != 1.0      # calibrated after update 1
