"""rpe_core.envs: continuous envs with [-1, 1] actions, clear errors, the evaluation protocol."""
from __future__ import annotations

import numpy as np
import pytest

from rpe_core import envs


def test_make_env_rescales_actions_to_bounds():
    env = envs.make_env('Pendulum-v1', seed=0)   # bounds [-2, 2]
    spec = envs.env_spec(env)
    assert (spec.obs_dim, spec.act_dim) == (3, 1)
    assert spec.action_low == (-2.0,) and spec.action_high == (2.0,)
    assert spec.max_episode_steps == 200
    assert env.action_space.low.tolist() == [-1.0] and env.action_space.high.tolist() == [1.0]
    assert env.action(np.array([1.0])).tolist() == [2.0]
    assert env.action(np.array([-1.0])).tolist() == [-2.0]
    assert env.action(np.array([0.5])).tolist() == [1.0]
    assert env.action(np.array([7.0])).tolist() == [2.0]        # clipped first
    np.testing.assert_allclose(env.reverse_action(np.array([1.0])), [0.5])
    env.close()


def test_asymmetric_bounds_mujoco():
    spec = envs.get_env_spec('Hopper-v5')
    assert (spec.obs_dim, spec.act_dim) == (11, 3)
    env = envs.make_env('InvertedPendulum-v5', seed=1)          # bounds [-3, 3]
    assert envs.env_spec(env).action_high == (3.0,)
    assert env.action(np.array([-1.0], dtype=np.float32)).tolist() == [-3.0]
    env.close()


def test_discrete_and_unknown_ids_fail_clearly():
    with pytest.raises(ValueError, match='Discrete action space.*continuous'):
        envs.make_env('CartPole-v1')
    with pytest.raises(ValueError, match='unknown or unavailable'):
        envs.make_env('NoSuchEnv-v9')


def test_evaluate_is_deterministic_and_separately_seeded():
    def policy(obs):
        return np.array([np.clip(-obs[2], -1, 1)], dtype=np.float32)

    m1, s1, r1 = envs.evaluate(policy, 'Pendulum-v1', seed=3, episodes=3)
    m2, s2, r2 = envs.evaluate(policy, 'Pendulum-v1', seed=3, episodes=3)
    assert r1.shape == (3,) and np.array_equal(r1, r2) and m1 == m2 and s1 == s2
    assert m1 == pytest.approx(r1.mean()) and s1 == pytest.approx(r1.std())
    assert len(set(r1.tolist())) == 3                   # episodes differ (RNG continues)
    _, _, r3 = envs.evaluate(policy, 'Pendulum-v1', seed=4, episodes=3)
    assert not np.array_equal(r1, r3)
    # the evaluation env is seeded with seed + 100, never with the training seed
    env = envs.make_env('Pendulum-v1')
    _, _, r4 = envs.evaluate(policy, 'Pendulum-v1', seed=3, episodes=3, env=env)
    assert np.array_equal(r1, r4)
    r5 = envs.run_episodes(policy, env, 3, seed=103)
    assert np.array_equal(r1, r5)
    env.close()


def test_env_rng_state_roundtrip_reproduces_reset():
    env = envs.make_env('Hopper-v5', seed=0)
    env.reset(seed=0)
    state = envs.get_env_rng_state(env)
    o1, _ = env.reset()
    other = envs.make_env('Hopper-v5')
    other.reset(seed=123)
    envs.set_env_rng_state(other, state)
    o2, _ = other.reset()
    assert np.array_equal(o1, o2)
    env.close()
    other.close()
