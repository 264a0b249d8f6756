"""Gymnasium environments for rpe-train: continuous-action envs, normalised actions, evaluation.

The agents act in the normalised action space [-1, 1]^act_dim (the paper: "actions in
[-1, 1] scaled to the env's bounds"); :class:`NormalizedActions` maps them affinely onto
the env's Box bounds, ``a_env = low + (a + 1) / 2 * (high - low)``, after clipping to
[-1, 1]. The replay buffer therefore stores normalised actions.

Evaluation protocol (paper, section Experiments, as in Fujimoto's TD3 code): the
deterministic policy, on a SEPARATE environment instance seeded with
``seed + EVAL_SEED_OFFSET`` at each evaluation (so every evaluation sees the same
sequence of start states and does not depend on the training history), 10 episodes.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

EVAL_SEED_OFFSET = 100
DEFAULT_EVAL_EPISODES = 10


@dataclass(frozen=True)
class EnvSpec:
    """What the trainer needs to know about an environment."""

    env_id: str
    obs_dim: int
    act_dim: int
    action_low: tuple          # the env's own bounds, per dimension
    action_high: tuple
    max_episode_steps: int | None

    def to_dict(self) -> dict:
        return {'env_id': self.env_id, 'obs_dim': self.obs_dim, 'act_dim': self.act_dim,
                'action_low': list(self.action_low), 'action_high': list(self.action_high),
                'max_episode_steps': self.max_episode_steps}


def action_to_env(action, low, high) -> np.ndarray:
    """A normalised action in [-1, 1] (clipped) -> the env's own units (float64)."""
    a = np.clip(np.asarray(action, dtype=np.float64), -1.0, 1.0)
    low, high = np.asarray(low, dtype=np.float64), np.asarray(high, dtype=np.float64)
    return low + (a + 1.0) * 0.5 * (high - low)


def _gym():
    import gymnasium
    return gymnasium


def _make_normalized_wrapper_class():
    gym = _gym()

    class NormalizedActions(gym.ActionWrapper):
        """Expose a Box(-1, 1) action space; rescale actions onto the wrapped env's bounds."""

        def __init__(self, env):
            super().__init__(env)
            space = env.action_space
            self._low = np.asarray(space.low, dtype=np.float64)
            self._high = np.asarray(space.high, dtype=np.float64)
            self._env_dtype = space.dtype
            self.action_space = gym.spaces.Box(-1.0, 1.0, shape=space.shape, dtype=np.float32)

        def action(self, action):
            out = action_to_env(action, self._low, self._high)
            return out.astype(self._env_dtype, copy=False)

        def reverse_action(self, action):
            a = np.asarray(action, dtype=np.float64)
            return (2.0 * (a - self._low) / (self._high - self._low) - 1.0).astype(np.float32)

    return NormalizedActions


_WRAPPER = None


def _wrapper_class():
    global _WRAPPER
    if _WRAPPER is None:
        _WRAPPER = _make_normalized_wrapper_class()
    return _WRAPPER


def make_env(env_id: str, seed: int | None = None, **kwargs):
    """Create ``env_id`` with a [-1, 1] action space (see :class:`NormalizedActions`).

    Raises ``ValueError`` with a clear message for unknown ids, non-Box action spaces
    (e.g. discrete) or Box spaces with infinite bounds. When ``seed`` is given, the
    action space is seeded with it; the env's own RNG is seeded by the first
    ``env.reset(seed=seed)`` (gymnasium's convention), which the caller does.
    """
    gym = _gym()
    try:
        env = gym.make(env_id, **kwargs)
    except gym.error.Error as exc:  # NameNotFound, VersionNotFound, NamespaceNotFound, ...
        raise ValueError(f'unknown or unavailable Gymnasium environment id {env_id!r}: {exc}') \
            from exc
    space = env.action_space
    if not isinstance(space, gym.spaces.Box):
        env.close()
        raise ValueError(
            f'environment {env_id!r} has a {type(space).__name__} action space; rpe-train '
            f'supports continuous (Box) action spaces only (TD3/SAC)')
    if not (np.all(np.isfinite(space.low)) and np.all(np.isfinite(space.high))):
        env.close()
        raise ValueError(f'environment {env_id!r} has unbounded action bounds; cannot rescale '
                         f'[-1, 1] onto them')
    if len(space.shape) != 1 or len(env.observation_space.shape or ()) != 1:
        env.close()
        raise ValueError(f'environment {env_id!r}: only flat (1-D) observation and action '
                         f'spaces are supported, got {env.observation_space.shape} / '
                         f'{space.shape}')
    wrapped = _wrapper_class()(env)
    if seed is not None:
        wrapped.action_space.seed(int(seed))
    return wrapped


def env_spec(env) -> EnvSpec:
    """EnvSpec of an env made by :func:`make_env` (bounds are the underlying env's)."""
    inner_space = env.env.action_space if hasattr(env, '_low') else env.action_space
    spec = getattr(env, 'spec', None)
    return EnvSpec(
        env_id=spec.id if spec is not None else str(env),
        obs_dim=int(np.prod(env.observation_space.shape)),
        act_dim=int(np.prod(env.action_space.shape)),
        action_low=tuple(float(x) for x in np.asarray(inner_space.low).ravel()),
        action_high=tuple(float(x) for x in np.asarray(inner_space.high).ravel()),
        max_episode_steps=getattr(spec, 'max_episode_steps', None) if spec is not None else None,
    )


def get_env_spec(env_id: str) -> EnvSpec:
    env = make_env(env_id)
    try:
        return env_spec(env)
    finally:
        env.close()


# --- env RNG state (for exact resume at episode boundaries) -----------------------------

def get_env_rng_state(env) -> dict:
    """The bit-generator state of the env's ``np_random`` (JSON-serialisable dict)."""
    return env.unwrapped.np_random.bit_generator.state


def set_env_rng_state(env, state: dict) -> None:
    env.unwrapped.np_random.bit_generator.state = state


# --- evaluation ------------------------------------------------------------------------

def evaluate_episodes(policy_fn: Callable[[np.ndarray], np.ndarray], env, episodes: int,
                      seed: int | None) -> tuple[np.ndarray, np.ndarray]:
    """(returns, lengths) of ``episodes`` episodes of ``policy_fn`` on ``env``; the first
    reset uses ``seed``."""
    returns = np.zeros(episodes, dtype=np.float64)
    lengths = np.zeros(episodes, dtype=np.int64)
    for ep in range(episodes):
        obs, _ = env.reset(seed=seed if ep == 0 else None)
        total, n, done = 0.0, 0, False
        while not done:
            action = policy_fn(np.asarray(obs, dtype=np.float32))
            obs, reward, terminated, truncated, _ = env.step(action)
            total += float(reward)
            n += 1
            done = terminated or truncated
        returns[ep], lengths[ep] = total, n
    return returns, lengths


def run_episodes(policy_fn: Callable[[np.ndarray], np.ndarray], env, episodes: int,
                 seed: int | None) -> np.ndarray:
    """Returns of ``episodes`` episodes of ``policy_fn`` on ``env`` (see evaluate_episodes)."""
    return evaluate_episodes(policy_fn, env, episodes, seed)[0]


def evaluate(policy_fn: Callable[[np.ndarray], np.ndarray], env_id: str, seed: int,
             episodes: int = DEFAULT_EVAL_EPISODES, seed_offset: int = EVAL_SEED_OFFSET,
             env=None):
    """Paper protocol: ``episodes`` episodes of the deterministic ``policy_fn``.

    ``policy_fn(obs float32 (obs_dim,)) -> action in [-1, 1]``. The evaluation env is a
    separate instance (``env`` may pass one made by :func:`make_env` to reuse it) reset
    with ``seed + seed_offset`` for the first episode of every evaluation.
    Returns ``(mean, std, returns)``; std is the population std (ddof=0).
    """
    returns, _ = evaluate_with_lengths(policy_fn, env_id, seed, episodes, seed_offset, env)
    return float(np.mean(returns)), float(np.std(returns)), returns


def evaluate_with_lengths(policy_fn: Callable[[np.ndarray], np.ndarray], env_id: str,
                          seed: int, episodes: int = DEFAULT_EVAL_EPISODES,
                          seed_offset: int = EVAL_SEED_OFFSET, env=None):
    """:func:`evaluate`'s protocol; returns every episode's ``(returns, lengths)``."""
    if episodes < 1:
        raise ValueError('episodes must be >= 1')
    own = env is None
    if own:
        env = make_env(env_id, seed=seed + seed_offset)
    try:
        returns, lengths = evaluate_episodes(policy_fn, env, episodes, seed + seed_offset)
    finally:
        if own:
            env.close()
    if not np.all(np.isfinite(returns)):
        raise FloatingPointError(f'non-finite evaluation return on {env_id}: {returns}')
    return returns, lengths
