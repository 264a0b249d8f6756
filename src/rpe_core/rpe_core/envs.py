"""Gymnasium environments for rpe-train: continuous-action envs, normalised actions, evaluation.

The agents act in the normalised action space [-1, 1]^act_dim (the paper: "actions in
[-1, 1] scaled to the env's bounds"); :class:`NormalizedActions` maps them affinely onto
the env's Box bounds, ``a_env = low + (a + 1) / 2 * (high - low)``, after clipping to
[-1, 1]. The replay buffer therefore stores normalised actions.

Evaluation protocol (paper, section Experiments, as in Fujimoto's TD3 code): the
deterministic policy, on a SEPARATE environment instance seeded with
``seed + EVAL_SEED_OFFSET`` at each evaluation (so every evaluation sees the same
sequence of start states and does not depend on the training history), 10 episodes.

Which environments. ``env_id`` is any Gymnasium id with a Box action space: a registered
one (``Hopper-v5``), one from another package by ``pkg.module:Id-v0`` (Gymnasium imports
``pkg.module``, which registers ``Id-v0``), or one registered by a module named in
``gym_packages`` (imported first). ``env_kwargs`` go to ``gymnasium.make``; ``wrappers``
(:data:`WRAPPERS`) are applied in order, before the action rescaling: e.g.
``flatten_observation`` for Dict observations (gymnasium-robotics) and ``time_limit:N``.
``PREFIX:rest`` is made by the factory a package registered for ``PREFIX`` (:data:`ENV_PREFIX_GROUP`
entry points, or :func:`register_env_prefix`): ``ros:path/robot.yaml`` is a ROS robot or
simulator spoken to over its topics (the ``rpe_topic_env`` package, loaded only then: it
needs rclpy). The core names no such package. Such an env is one
robot: it cannot be made twice, so :attr:`single_instance` envs are evaluated on the
training instance itself (the caller resets the training episode after an evaluation).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

EVAL_SEED_OFFSET = 100
# eval.csv's eval_mode: where the deterministic evaluation episodes ran
EVAL_SECOND_INSTANCE = 'second_instance'   # a separate env seeded seed + EVAL_SEED_OFFSET
EVAL_TRAINING_ENV = 'training_env'         # the one robot itself, between training episodes
DEFAULT_EVAL_EPISODES = 10
ROS_ENV_PREFIX = 'ros:'
# Packages that make environments from ``PREFIX:rest`` ids declare an entry point
# ``PREFIX = module:factory`` in this group; factory(rest, **env_kwargs) -> a Gymnasium env.
ENV_PREFIX_GROUP = 'rpe_core.env_prefixes'
_ENV_PREFIXES: dict[str, Callable] = {}


def register_env_prefix(prefix: str, factory: Callable) -> None:
    """Make ``prefix:rest`` ids with ``factory(rest, **env_kwargs)`` (entry points do this
    for installed packages; a script may register its own)."""
    _ENV_PREFIXES[prefix] = factory


def env_prefix_factory(prefix: str) -> Callable | None:
    """The factory registered for ``prefix``, loading its entry point the first time;
    None when no installed package provides it."""
    if prefix not in _ENV_PREFIXES:
        from importlib.metadata import entry_points
        found = [ep for ep in entry_points(group=ENV_PREFIX_GROUP) if ep.name == prefix]
        if not found:
            return None
        try:
            _ENV_PREFIXES[prefix] = found[0].load()
        except ImportError as exc:     # e.g. rclpy missing where the ros: package is built
            raise ValueError(f'the {prefix}: environments of {found[0].value} cannot be '
                             f'imported here: {exc}') from None
    return _ENV_PREFIXES[prefix]
# name -> (argument it takes, or None; what it does): ``name`` or ``name:ARG`` in a list
WRAPPERS = {
    'flatten_observation': (None, 'flatten a Dict/Tuple observation into one vector'),
    'time_limit': ('N', 'truncate episodes after N steps'),
}


class EnvError(RuntimeError):
    """A running environment failed (e.g. a robot's topic went stale): one line that
    names what failed. Raised instead of returning anything wrong."""


def parse_wrapper(spec) -> tuple[str, int | None]:
    """``'flatten_observation'`` -> (name, None); ``'time_limit:200'`` -> (name, 200)."""
    text = str(spec).strip()
    name, _, arg = text.partition(':')
    known = ', '.join(n + (f':{a}' if a else '') for n, (a, _) in WRAPPERS.items())
    if name not in WRAPPERS:
        raise ValueError(f'unknown wrapper {text!r}; known: {known}')
    takes = WRAPPERS[name][0]
    if takes is None:
        if arg:
            raise ValueError(f'wrapper {name} takes no argument, got {text!r}')
        return name, None
    try:
        n = int(arg)
    except ValueError:
        n = 0
    if n < 1:
        raise ValueError(f'wrapper {name} needs a positive integer: {name}:{takes}, got '
                         f'{text!r}')
    return name, n


def env_options(config) -> dict:
    """The keyword arguments of :func:`make_env` that a TrainConfig sets besides the id."""
    return {'env_kwargs': dict(config.env_kwargs), 'gym_packages': tuple(config.gym_packages),
            'wrappers': tuple(config.wrappers)}


SAFETY_COUNTERS = ('safety_holds', 'estops', 'limit_terminations', 'delta_clamps')


def has_safety_layer(env) -> bool:
    """Whether ``env`` declares a safety layer's counters (a ros: robot)."""
    return 'safety_counters' in type(env.unwrapped).__dict__


def safety_counters(env) -> dict:
    """The counts of an env's safety layer, declared by a ``safety_counters()`` method of
    its class (a ros: robot); zeros for every other env."""
    method = type(env.unwrapped).__dict__.get('safety_counters')
    counts = method(env.unwrapped) if method is not None else {}
    return {k: int(counts.get(k, 0)) for k in SAFETY_COUNTERS}


def set_hold_callback(env, callback) -> None:
    """Have an env whose safety layer may hold a step call ``callback(why)`` about once a
    second while it holds (a ros: robot; declared by a ``set_hold_callback()`` method of
    its class); nothing for every other env."""
    method = type(env.unwrapped).__dict__.get('set_hold_callback')
    if method is not None:
        method(env.unwrapped, callback)


def stop_holding(env) -> None:
    """Tell an env whose safety layer may hold a step (a ros: robot waiting for enable or
    the e-stop) that the process is stopping: the hold ends, the step returns. Declared by a
    ``stop_holding()`` method of its class; nothing for every other env."""
    method = type(env.unwrapped).__dict__.get('stop_holding')
    if method is not None:
        method(env.unwrapped)


def warmup_action_bounds(env) -> tuple[np.ndarray, np.ndarray]:
    """(low, high) that warm-up actions are drawn within, in ``env``'s action space (for
    an env made by :func:`make_env`: normalised). An env that drives hardware declares
    the band in its own units as the class attribute ``warmup_action_bounds`` (a ros:
    robot's ``safety.warmup_action_scale``); every other env: its whole action space."""
    space = env.action_space
    declared = type(env.unwrapped).__dict__.get('warmup_action_bounds')
    if declared is None:
        return (np.asarray(space.low, dtype=np.float64).ravel(),
                np.asarray(space.high, dtype=np.float64).ravel())
    low, high = (np.asarray(b, dtype=np.float64).ravel() for b in declared)
    if isinstance(env, _wrapper_class()):
        low, high = (np.asarray(env.reverse_action(b), dtype=np.float64) for b in (low, high))
    return low, high


def single_instance(env) -> bool:
    """True for an env that is one physical robot (or one external simulator): a second
    instance would drive the same robot, so evaluation shares the training instance."""
    return bool(getattr(env.unwrapped, 'single_instance', False))


def eval_mode(shared: bool) -> str:
    """eval.csv's eval_mode of an evaluation env (``shared``: the training env itself)."""
    return EVAL_TRAINING_ENV if shared else EVAL_SECOND_INSTANCE


def make_train_and_eval_envs(env_id: str, seed: int, normalize_observation: bool = False,
                             **options):
    """(training env, evaluation env, shared): the evaluation env is a second instance
    seeded seed + EVAL_SEED_OFFSET, or the training env itself for one robot
    (``single_instance``; shared is then True). ``normalize_observation``: both observe
    through the training env's running statistics (rpe_core.obs_normalization)."""
    env = make_env(env_id, seed=seed, normalize_observation=normalize_observation, **options)
    if single_instance(env):
        return env, env, True
    from .obs_normalization import observation_stats
    return env, make_env(env_id, seed=seed + EVAL_SEED_OFFSET, observation_stats=
                         observation_stats(env), **options), False


@dataclass(frozen=True)
class EnvSpec:
    """What the trainer needs to know about an environment."""

    env_id: str
    obs_dim: int
    act_dim: int
    action_low: tuple          # the env's own bounds, per dimension
    action_high: tuple
    max_episode_steps: int | None
    single_instance: bool = False   # one robot: evaluated on itself (:func:`single_instance`)

    def to_dict(self) -> dict:
        return {'env_id': self.env_id, 'obs_dim': self.obs_dim, 'act_dim': self.act_dim,
                'action_low': list(self.action_low), 'action_high': list(self.action_high),
                'max_episode_steps': self.max_episode_steps,
                'single_instance': self.single_instance}

    @classmethod
    def from_dict(cls, d: dict) -> 'EnvSpec':
        """The spec of :meth:`to_dict` (a run's ``meta.env_spec``); ValueError if bad."""
        try:
            spec = cls(str(d['env_id']), int(d['obs_dim']), int(d['act_dim']),
                       tuple(float(x) for x in d['action_low']),
                       tuple(float(x) for x in d['action_high']),
                       None if d.get('max_episode_steps') is None
                       else int(d['max_episode_steps']),
                       bool(d.get('single_instance', False)))
        except (KeyError, TypeError, ValueError) as exc:
            raise ValueError(f'not an env spec ({type(exc).__name__}: {exc}): {d!r}') from None
        if spec.obs_dim < 1 or spec.act_dim < 1 or len(spec.action_low) != spec.act_dim \
                or len(spec.action_high) != spec.act_dim:
            raise ValueError(f'not an env spec (sizes): {d!r}')
        return spec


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

        def step(self, action):
            obs, reward, terminated, truncated, info = super().step(action)
            if 'applied_action' in info:   # the env sent other than asked: in [-1, 1] too
                info = {**info, 'applied_action': self.reverse_action(info['applied_action'])}
            return obs, reward, terminated, truncated, info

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


def _import_gym_packages(packages) -> None:
    import importlib
    for name in packages:
        try:
            importlib.import_module(str(name))
        except Exception as exc:   # ImportError, or the package failing while registering
            raise ValueError(f'gym package {name!r} cannot be imported: '
                             f'{type(exc).__name__}: {exc}') from None


def _make_base_env(env_id: str, env_kwargs: dict, **kwargs):
    gym = _gym()
    prefix, sep, rest = env_id.partition(':')
    # a dotted prefix is Gymnasium's own ``pkg.module:Id``
    factory = env_prefix_factory(prefix) if sep and '.' not in prefix else None
    if factory is not None:
        return factory(rest, **env_kwargs)
    if env_id.startswith(ROS_ENV_PREFIX):
        raise ValueError(f'{env_id!r}: a ros: environment needs the rpe_topic_env package, '
                         f'which is not installed here (scripts/setup builds it)')
    try:
        return gym.make(env_id, **env_kwargs, **kwargs)
    except gym.error.Error as exc:  # NameNotFound, VersionNotFound, NamespaceNotFound, ...
        raise ValueError(f'unknown or unavailable Gymnasium environment id {env_id!r}: {exc}') \
            from exc
    except ModuleNotFoundError as exc:   # pkg.module:Id with a module that is not there
        raise ValueError(f'environment {env_id!r}: {exc}') from None
    except TypeError as exc:             # an env kwarg the env does not take
        if kwargs and not env_kwargs:
            raise
        raise ValueError(f'environment {env_id!r} does not take env_kwargs '
                         f'{env_kwargs}: {exc}') from None


def _apply_wrappers(env, wrappers):
    gym = _gym()
    for spec in wrappers:
        name, arg = parse_wrapper(spec)
        if name == 'flatten_observation':
            env = gym.wrappers.FlattenObservation(env)
        elif name == 'time_limit':
            env = gym.wrappers.TimeLimit(env, max_episode_steps=arg)
    return env


def make_env(env_id: str, seed: int | None = None, *, env_kwargs: dict | None = None,
             gym_packages=(), wrappers=(), normalize_observation: bool = False,
             observation_stats=None, **kwargs):
    """Create ``env_id`` with a [-1, 1] action space (see :class:`NormalizedActions`).

    ``gym_packages`` are imported first, ``env_kwargs`` go to the env, ``wrappers`` are
    applied in order (see the module docstring); ``kwargs`` are make's own (render_mode).
    ``normalize_observation`` (new running statistics) or ``observation_stats`` (shared
    ones): observations normalised by rpe_core.obs_normalization.
    Raises ``ValueError`` with a clear message for unknown ids, packages, kwargs or
    wrappers, non-Box action spaces (e.g. discrete) or Box spaces with infinite bounds.
    When ``seed`` is given, the action space is seeded with it; the env's own RNG is seeded
    by the first ``env.reset(seed=seed)`` (gymnasium's convention), which the caller does.
    """
    gym = _gym()
    if not isinstance(env_kwargs or {}, dict):
        raise ValueError(f'env_kwargs must be a mapping, got {env_kwargs!r}')
    for spec in wrappers:
        parse_wrapper(spec)            # a bad wrapper fails before the env is made
    _import_gym_packages(gym_packages)
    env = _apply_wrappers(_make_base_env(env_id, dict(env_kwargs or {}), **kwargs), wrappers)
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
    if not isinstance(env.observation_space, gym.spaces.Box):
        kind = type(env.observation_space).__name__
        env.close()
        raise ValueError(f'environment {env_id!r} has a {kind} observation space: add the '
                         f'wrapper flatten_observation (--wrappers flatten_observation)')
    if len(space.shape) != 1 or len(env.observation_space.shape or ()) != 1:
        env.close()
        raise ValueError(f'environment {env_id!r}: only flat (1-D) observation and action '
                         f'spaces are supported, got {env.observation_space.shape} / '
                         f'{space.shape}')
    if normalize_observation or observation_stats is not None:
        from .obs_normalization import normalize_observations
        env = normalize_observations(env, observation_stats)
    wrapped = _wrapper_class()(env)
    if seed is not None:
        wrapped.action_space.seed(int(seed))
    return wrapped


def _episode_limit(env):
    """The step limit that ends episodes first: the smallest of the TimeLimit wrappers' and
    the env's own (``max_episode_steps`` of an env that truncates by itself)."""
    limits, cur = [], env
    while cur is not None:
        if vars(cur).get('_max_episode_steps') is not None:
            limits.append(int(vars(cur)['_max_episode_steps']))
        cur = vars(cur).get('env')
    own = getattr(env.unwrapped, 'max_episode_steps', None)
    if own is not None:
        limits.append(int(own))
    return min(limits) if limits else None


def env_spec(env) -> EnvSpec:
    """EnvSpec of an env made by :func:`make_env` (bounds are the underlying env's)."""
    inner_space = env.env.action_space if isinstance(env, _wrapper_class()) else env.action_space
    spec = getattr(env, 'spec', None)
    env_id = getattr(env.unwrapped, 'env_id', None) or (spec.id if spec is not None
                                                         else str(env))
    return EnvSpec(
        env_id=env_id,
        obs_dim=int(np.prod(env.observation_space.shape)),
        act_dim=int(np.prod(env.action_space.shape)),
        action_low=tuple(float(x) for x in np.asarray(inner_space.low).ravel()),
        action_high=tuple(float(x) for x in np.asarray(inner_space.high).ravel()),
        max_episode_steps=_episode_limit(env),
        single_instance=single_instance(env),
    )


def get_env_spec(env_id: str, **options) -> EnvSpec:
    """The spec of ``env_id`` made with :func:`make_env`'s ``options`` (then closed)."""
    env = make_env(env_id, **options)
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
