"""Replay strategies: priorities, losses and IS weights on hand-computed cases; sampling
distributions (chi-square at significance 1e-3); LA3P's inverse tree; checkpoints."""
import numpy as np
import pytest
import torch

from rpe_core.replay.api import (ROLE_ACTOR, ROLE_CRITIC_AND_ACTOR, ROLE_CRITIC_PRIORITISED,
                                 ROLE_CRITIC_UNIFORM, CriticErrors)
from rpe_core.replay.strategies import (STRATEGY_NAMES, LA3PStrategy, MaPERStrategy,
                                        PERStrategy, RPEPERStrategy, make_strategy)
from rpe_core.replay.sum_tree import SumTree

torch.set_num_threads(1)

TD = np.array([[0.5, -2.0, 0.0], [-1.5, 1.0, 0.2]])
RERR = np.array([[0.1, -3.0, 0.0], [0.3, 1.0, -2.0]])
SERR = np.array([[0.2, 0.0, 1.0], [0.4, 2.0, 0.0]])
ERRORS = CriticErrors(td=TD, reward_err=RERR, state_err=SERR)


def filled(name, n=20, **options):
    s = make_strategy(name, n, **options)
    s.on_insert(np.arange(n))
    return s


# ---------------------------------------------------------------------- factory, flags
def test_factory_names_and_flags():
    assert STRATEGY_NAMES == ('uniform', 'per', 'lap', 'la3p', 'maper', 'rpe', 'signed_rpe',
                              'entropy_rpe', 'emcn_uniform')
    flags = {n: (make_strategy(n, 8).uses_model_heads,
                 make_strategy(n, 8).q_target_uses_predicted_reward) for n in STRATEGY_NAMES}
    assert flags == {'uniform': (False, False), 'per': (False, False), 'lap': (False, False),
                     'la3p': (False, False), 'maper': (True, True), 'rpe': (True, False),
                     'signed_rpe': (True, False), 'entropy_rpe': (True, False),
                     'emcn_uniform': (True, False)}
    assert not make_strategy('uniform', 8).prioritised
    assert not make_strategy('emcn_uniform', 8).prioritised
    for n in STRATEGY_NAMES:
        assert make_strategy(n, 8).name == n
    with pytest.raises(ValueError, match='unknown replay strategy'):
        make_strategy('nope', 8)
    with pytest.raises(ValueError, match='unknown options'):
        make_strategy('per', 8, alpah=0.5)
    with pytest.raises(ValueError, match='unknown options'):
        PERStrategy(8, priority_form='paper')          # direct construction is strict


def test_shared_options_and_overrides():
    # one replay config for every strategy: options a strategy does not use are ignored
    opts = dict(alpha=0.5, eps=0.01, beta0=0.5, priority_form='reference')
    for name in STRATEGY_NAMES:
        make_strategy(name, 8, **opts)
    per = make_strategy('per', 8, **opts)
    assert (per.alpha, per.eps, per.beta) == (0.5, 0.01, 0.5)
    p = per.compute_priorities(CriticErrors(td=np.array([[3.0], [-1.0]])))
    assert p[0] == pytest.approx(3.01 ** 0.5)
    assert make_strategy('rpe', 8, **opts).priority_form == 'reference'


# ---------------------------------------------------------------------- priorities
def test_per_priority():
    expected = (np.array([1.5, 2.0, 0.2]) + 1e-6) ** 0.6
    np.testing.assert_allclose(make_strategy('per', 4).compute_priorities(ERRORS), expected, rtol=1e-6)


@pytest.mark.parametrize('name', ['lap', 'la3p'])
def test_lap_priority_floor_of_one(name):
    expected = np.array([1.5, 2.0, 1.0]) ** 0.4
    np.testing.assert_allclose(make_strategy(name, 4).compute_priorities(ERRORS), expected, rtol=1e-6)


def test_maper_priority_default_and_xi():
    # mean over twins of td^2 + xi3 * state_err + xi2 * reward_err^2
    score = ((TD ** 2 + SERR + RERR ** 2).mean(axis=0))
    np.testing.assert_allclose(make_strategy('maper', 4).compute_priorities(ERRORS),
                               (score + 1e-6) ** 0.7, rtol=1e-6)
    errors = CriticErrors(td=TD, reward_err=RERR, state_err=SERR, xi=(1.0, 2.0, 0.5))
    score = ((TD ** 2 + 0.5 * SERR + 2.0 * RERR ** 2).mean(axis=0))
    np.testing.assert_allclose(make_strategy('maper', 4).compute_priorities(errors),
                               (score + 1e-6) ** 0.7, rtol=1e-6)
    # by hand, sample 0: (0.25 + 0.2 + 0.01 + 2.25 + 0.4 + 0.09) / 2 = 1.6
    assert make_strategy('maper', 4).compute_priorities(ERRORS)[0] == pytest.approx(1.6 ** 0.7, rel=1e-5)


def test_rpe_priority_paper_and_reference():
    paper = make_strategy('rpe', 4).compute_priorities(ERRORS)         # max_k |err|
    np.testing.assert_allclose(paper, (np.array([0.3, 3.0, 2.0]) + 1e-6) ** 0.7, rtol=1e-6)
    mean = make_strategy('rpe', 4, twin_reduce='mean').compute_priorities(ERRORS)
    np.testing.assert_allclose(mean, (np.array([0.2, 2.0, 1.0]) + 1e-6) ** 0.7, rtol=1e-6)
    ref = make_strategy('rpe', 4, priority_form='reference').compute_priorities(ERRORS)
    # max_k 0.5 err^2 = [0.045, 4.5, 2.0], floored at 1
    np.testing.assert_allclose(ref, np.array([1.0, 4.5, 2.0]) ** 0.7, rtol=1e-6)
    assert make_strategy('rpe', 4, score_on_insert=True).score_on_insert
    with pytest.raises(ValueError, match='priority_form'):
        make_strategy('rpe', 4, priority_form='x')
    with pytest.raises(ValueError, match='reward_err'):
        make_strategy('rpe', 4).compute_priorities(CriticErrors(td=TD))


def test_priorities_are_float32():
    for name in STRATEGY_NAMES:
        assert make_strategy(name, 4).compute_priorities(ERRORS).dtype == np.float32


# ---------------------------------------------------------------------- losses
# twin critics' TD errors (2, B): critic 1 on the first row, critic 2 on the second
TD_T = torch.tensor([[0.5, -2.0, 0.0, 3.0],
                     [0.2, 0.5, -3.0, 0.1]], dtype=torch.float64)


@pytest.mark.parametrize('name', ['uniform', 'per', 'maper', 'rpe', 'signed_rpe', 'entropy_rpe'])
def test_mse_strategies_return_squared_td(name):
    loss = make_strategy(name, 4).td_loss(TD_T, np.zeros(4, np.uint8))
    np.testing.assert_allclose(loss.numpy(), [[0.25, 4.0, 0.0, 9.0], [0.04, 0.25, 9.0, 0.01]])


def test_lap_loss():
    loss = make_strategy('lap', 4).td_loss(TD_T, np.zeros(4, np.uint8))
    np.testing.assert_allclose(loss.numpy(), [[0.125, 2.0, 0.0, 3.0], [0.02, 0.125, 3.0, 0.005]])


def test_la3p_loss_pal_on_uniform_rows_lap_on_prioritised():
    roles = np.array([ROLE_CRITIC_UNIFORM, ROLE_CRITIC_UNIFORM,
                      ROLE_CRITIC_PRIORITISED, ROLE_CRITIC_PRIORITISED], dtype=np.uint8)
    td = TD_T.clone().requires_grad_(True)
    loss = make_strategy('la3p', 4).td_loss(td, torch.as_tensor(roles))
    # PAL rows 0, 1: per critic 0.5 td^2 below 1, |td|^1.4 / 1.4 above; one normaliser for
    # both critics, the mean over the uniform rows of max(|td1|, |td2|, 1)^0.4 (the official
    # code's max over the twin): rows 0, 1 -> max(0.5, 0.2, 1) = 1, max(2, 0.5, 1) = 2
    norm = (1.0 + 2 ** 0.4) / 2
    expected = [[0.125 / norm, 2 ** 1.4 / 1.4 / norm, 0.0, 3.0],
                [0.02 / norm, 0.125 / norm, 3.0, 0.005]]
    np.testing.assert_allclose(loss.detach().numpy(), expected, rtol=1e-12)
    loss.sum().backward()   # the normaliser is detached: d/dtd of row 1 = -2^0.4 / norm
    assert td.grad[0, 1].item() == pytest.approx(-(2 ** 0.4) / norm)
    assert np.isfinite(td.grad.numpy()).all()
    # a per-critic normaliser would differ: critic 2 alone gives mean(1, 1) = 1 on rows 0, 1
    assert norm != pytest.approx(1.0)
    # all-uniform rows (the official structure's step 1): PAL everywhere, same normaliser
    all_uniform = make_strategy('la3p', 4).td_loss(TD_T[:, :2], np.full(2, ROLE_CRITIC_UNIFORM))
    np.testing.assert_allclose(all_uniform.numpy(), np.array(expected)[:, :2], rtol=1e-12)


# ---------------------------------------------------------------------- IS weights, beta
def test_is_weights_match_formula():
    rng = np.random.default_rng(0)
    s = PERStrategy(6, beta_schedule='constant', beta0=0.4)
    p = np.array([1.0, 2.0, 3.0, 4.0, 5.0, 6.0])
    s.update_priorities(np.arange(6), p)
    idx, w, roles = s.sample(6, 64, 0, rng)
    prob = p[idx] / p.sum()
    expected = (6 * prob) ** -0.4
    np.testing.assert_allclose(w, expected / expected.max(), rtol=1e-6)
    assert w.dtype == np.float32 and (roles == ROLE_CRITIC_AND_ACTOR).all()


@pytest.mark.parametrize('beta0', [None, 1.0])
def test_maper_beta_paper_and_reference(beta0):
    # default: 0.4, the RPE-PER paper's value "as described in" MaPER; 1.0: MaPER's code
    s = MaPERStrategy(4) if beta0 is None else MaPERStrategy(4, beta0=beta0)
    beta = 0.4 if beta0 is None else 1.0
    s.update_priorities(np.arange(4), [1.0, 2.0, 4.0, 8.0])
    for _ in range(3):   # constant: no annealing
        idx, w, _ = s.sample(4, 32, 0, np.random.default_rng(1))
    p = np.array([1.0, 2.0, 4.0, 8.0])[idx]
    np.testing.assert_allclose(w, (p.min() / p) ** beta, rtol=1e-6)     # (N P)^-beta normalised
    assert s.beta == beta and s.beta_schedule == 'constant'


@pytest.mark.parametrize('name', ['uniform', 'lap', 'la3p'])
def test_unweighted_strategies_return_ones(name):
    s = filled(name)
    s.update_priorities(np.arange(20), np.linspace(1, 3, 20))
    _, w, _ = s.sample(20, 16, 8, np.random.default_rng(0))
    np.testing.assert_array_equal(w, 1.0)


def test_beta_schedules():
    rng = np.random.default_rng(0)
    assert make_strategy('rpe', 4).beta_schedule == 'constant'        # [paper] beta 0.4
    assert make_strategy('per', 4).beta_schedule == 'linear'          # [PER] Schaul's anneal
    lin = filled('per', beta_anneal_samples=10)
    assert lin.beta == pytest.approx(0.4)
    for _ in range(5):
        lin.sample(20, 4, 0, rng)
    assert lin.beta == pytest.approx(0.7)
    for _ in range(20):
        lin.sample(20, 4, 0, rng)
    assert lin.beta == 1.0
    const = filled('per', beta_schedule='constant')
    const.sample(20, 4, 0, rng)
    assert const.beta == 0.4
    ref = filled('rpe', beta_schedule='reference')
    for _ in range(3):   # the reference code adds 2e-7 per sample call, whatever its size
        ref.sample(20, 256, 0, rng)
    assert ref.beta == pytest.approx(0.4 + 3 * 2e-7)
    with pytest.raises(ValueError, match='beta_schedule'):
        make_strategy('per', 4, beta_schedule='cosine')


# ---------------------------------------------------------------------- sampling
def test_new_transitions_get_running_max_priority():
    s = make_strategy('per', 10)
    s.on_insert(np.arange(3))
    np.testing.assert_array_equal(s.get_priorities(np.arange(3)), 1.0)   # initial max 1
    s.update_priorities([0], [5.0])
    s.on_insert([7])
    assert s.get_priorities([7])[0] == 5.0


def test_prioritised_frequencies_match_p_alpha(chi2_test):
    rng = np.random.default_rng(5)
    s = make_strategy('per', 12)
    td = rng.uniform(0.1, 3.0, size=(2, 12))
    p = s.compute_priorities(CriticErrors(td=td))
    s.update_priorities(np.arange(12), p)
    counts = np.zeros(12)
    for _ in range(200):
        idx, _, _ = s.sample(12, 500, 0, rng)
        counts += np.bincount(idx, minlength=12)
    expected = (np.abs(td).max(axis=0) + 1e-6) ** 0.6
    chi2_test(counts, expected / expected.sum())


def test_uniform_frequencies(chi2_test):
    rng = np.random.default_rng(6)
    s = make_strategy('uniform', 50)
    idx, _, roles = s.sample(10, 100_000, 0, rng)
    assert idx.max() < 10 and (roles == ROLE_CRITIC_AND_ACTOR).all()
    chi2_test(np.bincount(idx, minlength=10), np.full(10, 0.1))


def test_la3p_batch_layout():
    # official (LA3P's update_parameters, fraction 0.5): int(B/2) uniform, int(B/2)
    # prioritised, int(B_actor/2) inverse-priority rows
    s = filled('la3p', 20)
    idx, w, roles = s.sample(20, 256, 256, np.random.default_rng(0))
    assert roles.tolist() == [ROLE_CRITIC_UNIFORM] * 128 + [ROLE_CRITIC_PRIORITISED] * 128 \
        + [ROLE_ACTOR] * 128
    idx, w, roles = s.sample(20, 7, 5, np.random.default_rng(0))
    assert idx.shape == (8,) and idx.dtype == np.int64
    assert roles.tolist() == [ROLE_CRITIC_UNIFORM] * 3 + [ROLE_CRITIC_PRIORITISED] * 3 + [ROLE_ACTOR] * 2
    # fused: the B critic rows split, B_actor actor rows
    f = filled('la3p', 20, la3p_structure='fused')
    idx, w, roles = f.sample(20, 7, 5, np.random.default_rng(0))
    assert idx.shape == (12,) and idx.dtype == np.int64
    assert roles.tolist() == [ROLE_CRITIC_UNIFORM] * 3 + [ROLE_CRITIC_PRIORITISED] * 4 + [ROLE_ACTOR] * 5
    idx, _, roles = f.sample(20, 4, 0, np.random.default_rng(0))
    assert roles.tolist() == [ROLE_CRITIC_UNIFORM] * 2 + [ROLE_CRITIC_PRIORITISED] * 2
    with pytest.raises(ValueError, match='la3p_structure'):
        make_strategy('la3p', 4, la3p_structure='both')
    with pytest.raises(ValueError, match='prioritized_fraction'):
        make_strategy('la3p', 4, prioritized_fraction=0.0)


def test_la3p_update_plan():
    roles = np.array([ROLE_CRITIC_UNIFORM] * 2 + [ROLE_CRITIC_PRIORITISED] * 3
                     + [ROLE_ACTOR] * 4, np.uint8)
    plan = make_strategy('la3p', 4).update_plan(roles)
    # step 1: critic and actor on the uniform rows; step 2: critic on the prioritised rows,
    # actor on the inverse-priority rows
    assert [(c.tolist(), a.tolist()) for c, a in plan] == [([0, 1], [0, 1]),
                                                          ([2, 3, 4], [5, 6, 7, 8])]
    fused = make_strategy('la3p', 4, la3p_structure='fused').update_plan(roles)
    assert [(c.tolist(), a.tolist()) for c, a in fused] == [([0, 1, 2, 3, 4], [5, 6, 7, 8])]


def test_la3p_sampling_distributions(chi2_test):
    rng = np.random.default_rng(7)
    n = 10
    s = filled('la3p', n, la3p_structure='fused')
    p = np.linspace(1.0, 4.0, n)
    s.update_priorities(np.arange(n), p)
    counts = {r: np.zeros(n) for r in (ROLE_CRITIC_UNIFORM, ROLE_CRITIC_PRIORITISED, ROLE_ACTOR)}
    for _ in range(100):
        idx, _, roles = s.sample(n, 1000, 1000, rng)
        for r in counts:
            counts[r] += np.bincount(idx[roles == r], minlength=n)
    chi2_test(counts[ROLE_CRITIC_UNIFORM], np.full(n, 1 / n))
    chi2_test(counts[ROLE_CRITIC_PRIORITISED], p / p.sum())
    inv = 1 / p
    chi2_test(counts[ROLE_ACTOR], inv / inv.sum())


def test_la3p_incremental_inverse_tree_equals_rebuilt():
    rng = np.random.default_rng(8)
    n = 3000
    s = LA3PStrategy(n)
    s.on_insert(np.arange(1000))
    for step in range(200):
        s.update_priorities(rng.integers(0, 1000 + 10 * step, 64), rng.uniform(1, 5, 64))
        s.on_insert(np.arange(1000 + 10 * step, 1000 + 10 * (step + 1)))
    leaves = np.asarray(s.tree.leaves)
    ref = SumTree(n)
    ref.update(np.arange(n), np.where(leaves > 0, 1.0 / np.where(leaves > 0, leaves, 1.0), 0.0))
    np.testing.assert_allclose(s.inverse_tree.leaves, ref.leaves, rtol=1e-12)
    for mine, theirs in zip(s.inverse_tree._levels, ref._levels):
        np.testing.assert_allclose(mine, theirs, rtol=1e-10)


# ---------------------------------------------------------------------- checkpoints
@pytest.mark.parametrize('name', STRATEGY_NAMES)
def test_strategy_state_dict_round_trip(name):
    rng = np.random.default_rng(9)
    s = filled(name, 30)
    s.update_priorities(np.arange(10), rng.uniform(1, 3, 10))
    s.sample(30, 8, 4, rng)
    state = s.state_dict()
    assert all(isinstance(v, (np.ndarray, np.generic)) for v in state.values())
    other = make_strategy(name, 30)
    other.load_state_dict(state)
    a = s.sample(30, 16, 8, np.random.default_rng(1))
    b = other.sample(30, 16, 8, np.random.default_rng(1))
    for x, y in zip(a, b):
        np.testing.assert_array_equal(x, y)
    if hasattr(s, 'beta'):
        assert other.beta == s.beta
