"""Configuration of the agents (``AgentConfig``) and of one training run (``TrainConfig``).

Every default carries its source in the comment beside it:
  [paper]   the RPE-PER paper (Yamani et al., arXiv:2501.18093), section Experiments
  [TD3]     Fujimoto et al. 2018 and the authors' TD3 code
  [SAC]     Haarnoja et al. 2018 ("SAC: algorithms and applications", automatic entropy)
  [ref]     the RPE-PER authors' reference code (UoA-CARES/RPE-PER)
  [MaPER]   the MaPER authors' code (Oh et al. 2022)
  [choice]  our choice where the sources disagree or are silent (reason given)

The rule for defaults: where the paper states a formula or value, the paper's; where it
is silent, the reference code's; every departure is a named option. ``preset: reference``
(``rpe-train --preset reference``) switches every reference-code behaviour at once (the
table ``PRESET_CHOICES``). The preset fills the keys a config leaves open (replay options it
leaves out, agent fields at their paper default); any other value is kept. ``sources()``
maps every effective choice to its value and source (config_text.py) for config.yaml.

``TrainConfig.to_dict()`` / ``from_dict()`` round-trip through plain dicts (and YAML via
``yaml.safe_dump`` / ``yaml.safe_load``); unknown keys are rejected with a clear error.

``load_config(path, overrides)`` is the one way a configuration is loaded (rpe-train, the
stack, the learner node, offline training): a YAML file (rpe-train's config.yaml works;
its ``meta`` is ignored) and then flat overrides by dotted key (``agent.batch_size``).
``config_fields()``: every settable field, its help (``FIELD_HELP``) and default, from
which rpe-train's flags are derived.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, NamedTuple

from .config_text import FIELD_HELP, FIELD_SOURCES
from .usage import did_you_mean

ALGORITHMS = ('td3', 'sac')
BUFFERS = ('uniform', 'per', 'lap', 'la3p', 'maper', 'rpe', 'signed_rpe', 'entropy_rpe',
           'emcn_uniform')
# Buffers that --seeds trains in one batched update, with TD3 and SAC (agents/batched.py):
# all of them; LA3P's two-step plan and the actor rows of la3p and signed_rpe batch too.
SEED_BATCHED_BUFFERS = BUFFERS
XI_MODES = ('calibrate', 'fixed')
ACTOR_QS = ('q1', 'min')          # agent.actor_q: the Q that TD3's actor maximises
PRECISIONS = ('fp32', 'bf16', 'auto')     # agent.precision (precision.py)
PRESETS = ('paper', 'reference')
RPE_BUFFERS = ('rpe', 'signed_rpe', 'entropy_rpe')      # RPE-PER and its two variants
MODEL_HEAD_BUFFERS = ('maper', 'emcn_uniform') + RPE_BUFFERS   # critics with reward/state heads
STOCHASTIC_POLICY_BUFFERS = ('entropy_rpe',)            # need log pi(a|s): SAC only

# Every behaviour in which the reference code departs from what the paper states:
# key -> (buffers it applies to (None: all), algorithms (None: both),
#         (paper value, source), (reference value, source)).
PRESET_CHOICES = {
    'replay.priority_form': (('rpe', 'entropy_rpe'), None,
                             ('paper', '[paper] eq. 13-14: p = (RPE + eps)^alpha'),
                             ('reference', '[ref] p = max(max_k 0.5 (R_k - r)^2, 1)^alpha')),
    'replay.beta_schedule': (RPE_BUFFERS, None,
                             ('constant', '[paper] section Experiments: beta set to 0.4'),
                             ('reference', '[ref] beta0 + 2e-7 per sample call, capped at 1 '
                                           '(PrioritizedReplayBuffer.sample)')),
    'replay.score_on_insert': (RPE_BUFFERS, None,
                               (True, '[paper] Algorithm 1: RPE of a transition computed '
                                      'when it is stored'),
                               (False, '[ref] new transitions get the running max priority '
                                       '(PrioritizedReplayBuffer.add)')),
    'agent.actor_q': (None, ('td3',),
                      ('q1', '[paper][TD3] the actor maximises Q1 (Fujimoto et al. 2018, '
                             'Algorithm 1), the TD3 the paper cites'),
                      ('min', '[ref] the actor maximises min(Q1, Q2) (rpe_per_td3.py)')),
    'replay.beta0': (('maper',), None,
                     (0.4, '[paper] section Experiments: beta 0.4 "as described in" MaPER'),
                     (1.0, '[MaPER] the MaPER authors\' code: beta 1.0')),
}
# Where the paper is silent both presets take the reference code's value (the xi
# calibration, the max over the twin critics' RPE, SAC's temperature and its lr); the
# departures are named options (agent.xi_mode fixed, replay.twin_reduce mean, ...), not
# preset choices.


def _check(condition: bool, message: str) -> None:
    if not condition:
        raise ValueError(message)


def _is_int(x: Any) -> bool:
    return isinstance(x, int) and not isinstance(x, bool)


def _is_number(x: Any) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool)


@dataclass
class AgentConfig:
    """Hyperparameters of TD3 / SAC and of the EMCN critic."""

    # --- shared by TD3 and SAC -----------------------------------------------------
    batch_size: int = 256                 # [paper] mini-batch of 256
    actor_lr: float = 3e-4                # [paper] Adam, actor lr 3e-4
    critic_lr: float = 3e-4               # [paper] Adam, critic lr 3e-4
    hidden: tuple[int, ...] = (256, 256)  # [paper] two hidden layers of 256 (actor and critic)
    gamma: float = 0.99                   # [paper][TD3] discount
    tau: float = 0.005                    # [paper][TD3] Polyak rate of the target networks

    # --- TD3 -------------------------------------------------------------------------
    policy_noise: float = 0.2             # [paper][TD3] target policy smoothing std
    noise_clip: float = 0.5               # [paper][TD3] smoothing noise clipped to +-0.5
    policy_delay: int = 2                 # [paper][TD3] actor + target update every 2 critic updates
    exploration_noise: float = 0.1        # [paper][TD3] N(0, 0.1) added to actions when exploring
    # [paper][TD3] 'q1': the actor maximises Q1, as TD3's Algorithm 1 (the paper's TD3);
    # 'min' [ref]: min(Q1, Q2), the reference code's (the reference preset's value).
    actor_q: str = 'q1'

    # --- SAC -------------------------------------------------------------------------
    autotune_alpha: bool = True           # [paper][SAC] automatic entropy tuning
    target_entropy: float | None = None   # [paper][SAC] None = -|A| (minus the action dimension)
    alpha_init: float = 0.01              # [ref] init_temperature 0.01 (paper: silent)
    alpha_lr: float = 1e-3                # [ref] log_alpha Adam lr 1e-3 (paper: silent)
    log_std_min: float = -20.0            # [paper][SAC] log-std clamped to [-20, 2]
    log_std_max: float = 2.0              # [paper][SAC]

    # --- EMCN / MaCN critics with model heads -----------------------------------------
    # 'calibrate' [ref] (the paper names xi1-xi3 but gives no values): the first update
    # uses ``xi``; right after it xi2, xi3 are set once to xi1 mean(TD^2)/mean(reward err)
    # and xi1 mean(TD^2)/mean(state err) and then fixed. 'fixed': ``xi`` is used as given
    # throughout (the paper notes a larger xi2 helps).
    xi_mode: str = 'calibrate'
    xi: tuple[float, float, float] = (1.0, 1.0, 1.0)  # [ref] initial scales 1.0 (paper: silent)

    # --- runtime -----------------------------------------------------------------------
    device: str = 'cpu'                   # 'cpu', 'cuda', 'cuda:N' or 'auto' (cuda if available)
    # [choice] 'fp32' | 'bf16' (autocast matmuls, fp32 weights/optimiser/targets; see
    # precision.py). fp32 until a same-science benchmark shows bf16 learns the same.
    precision: str = 'fp32'

    def __post_init__(self) -> None:
        self.hidden = tuple(self.hidden)
        self.xi = tuple(float(x) for x in self.xi) if _is_iterable(self.xi) else self.xi
        self.validate()

    def validate(self) -> None:
        _check(_is_int(self.batch_size) and self.batch_size > 0,
               f'agent.batch_size must be a positive int, got {self.batch_size!r}')
        for name in ('actor_lr', 'critic_lr', 'alpha_lr'):
            v = getattr(self, name)
            _check(_is_number(v) and v > 0 and math.isfinite(v),
                   f'agent.{name} must be a positive finite number, got {v!r}')
        _check(len(self.hidden) >= 1 and all(_is_int(h) and h > 0 for h in self.hidden),
               f'agent.hidden must be a non-empty list of positive ints, got {self.hidden!r}')
        _check(_is_number(self.gamma) and 0.0 <= self.gamma <= 1.0,
               f'agent.gamma must be in [0, 1], got {self.gamma!r}')
        _check(_is_number(self.tau) and 0.0 < self.tau <= 1.0,
               f'agent.tau must be in (0, 1], got {self.tau!r}')
        for name in ('policy_noise', 'noise_clip', 'exploration_noise'):
            v = getattr(self, name)
            _check(_is_number(v) and v >= 0 and math.isfinite(v),
                   f'agent.{name} must be a finite number >= 0, got {v!r}')
        _check(_is_int(self.policy_delay) and self.policy_delay >= 1,
               f'agent.policy_delay must be an int >= 1, got {self.policy_delay!r}')
        _check(isinstance(self.autotune_alpha, bool),
               f'agent.autotune_alpha must be true or false, got {self.autotune_alpha!r}')
        _check(self.target_entropy is None
               or (_is_number(self.target_entropy) and math.isfinite(self.target_entropy)),
               f'agent.target_entropy must be null or a finite number, got {self.target_entropy!r}')
        _check(_is_number(self.alpha_init) and self.alpha_init > 0,
               f'agent.alpha_init must be > 0, got {self.alpha_init!r}')
        _check(_is_number(self.log_std_min) and _is_number(self.log_std_max)
               and self.log_std_min < self.log_std_max,
               f'agent.log_std_min must be < log_std_max, got '
               f'{self.log_std_min!r}, {self.log_std_max!r}')
        _check(self.actor_q in ACTOR_QS,
               f'agent.actor_q must be one of {ACTOR_QS}, got {self.actor_q!r}')
        _check(self.xi_mode in XI_MODES,
               f'agent.xi_mode must be one of {XI_MODES}, got {self.xi_mode!r}')
        _check(isinstance(self.xi, tuple) and len(self.xi) == 3
               and all(math.isfinite(x) and x >= 0 for x in self.xi),
               f'agent.xi must be three finite numbers >= 0, got {self.xi!r}')
        _check(isinstance(self.device, str)
               and (self.device in ('cpu', 'cuda', 'auto') or self.device.startswith('cuda:')),
               f"agent.device must be 'cpu', 'cuda', 'cuda:N' or 'auto', got {self.device!r}")
        _check(self.precision in PRECISIONS,
               f'agent.precision must be one of {PRECISIONS}, got {self.precision!r}')

    def to_dict(self) -> dict:
        d = dataclasses.asdict(self)
        d['hidden'] = list(self.hidden)
        d['xi'] = list(self.xi)
        return d

    @classmethod
    def from_dict(cls, d: dict) -> 'AgentConfig':
        _reject_unknown(cls, d, 'agent')
        return cls(**d)


def _is_iterable(x: Any) -> bool:
    try:
        iter(x)
    except TypeError:
        return False
    return not isinstance(x, (str, bytes))


def _reject_unknown(cls, d: Any, where: str) -> None:
    if not isinstance(d, dict):
        raise ValueError(f'{where}: expected a mapping, got {type(d).__name__}')
    known = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(d) - known)
    if unknown:
        raise ValueError(f'{where}: unknown key(s) {unknown}{did_you_mean(unknown[0], known)}')


@dataclass
class TrainConfig:
    """One training run: algorithm, replay strategy, environment, schedule, agent."""

    algo: str = 'td3'                     # 'td3' | 'sac'
    buffer: str = 'rpe'                   # one of BUFFERS
    preset: str = 'paper'                 # paper | reference: see PRESET_CHOICES
    env: str = 'Hopper-v5'                # [paper] used gym -v4; gymnasium -v5 is its successor
    # How the env is made (rpe_core.envs.make_env): keyword arguments of the env, modules
    # imported first (they register envs), wrappers applied in order (envs.WRAPPERS).
    env_kwargs: dict = field(default_factory=dict)
    gym_packages: tuple[str, ...] = ()
    wrappers: tuple[str, ...] = ()
    steps: int = 1_000_000                # [paper] 1M environment steps
    seed: int = 0
    # [ref] random warm-up steps, one value for every method: the paper is silent, the
    # reference code uses 1,000 (TD3's code 25,000). The 200k study runs 10,000, passed
    # explicitly (docs/results/td3-200k/command.sh).
    start_steps: int = 1_000
    eval_every: int = 10_000              # [paper] evaluate every 10,000 env steps
    eval_episodes: int = 10               # [paper] 10 deterministic episodes per evaluation
    buffer_size: int = 1_000_000          # [paper][TD3] 1M transitions
    updates_per_step: int = 1             # [paper] one gradient update per env step
    checkpoint_every: int = 100_000       # [choice] env steps between checkpoints (0 = never)
    normalize_observation: bool = False   # off: the paper's raw observations
    # Options for ``make_strategy(buffer, capacity, **replay)``: alpha, beta0,
    # beta_schedule, priority_form, eps, ... (defaults live in the strategies; the
    # reference preset adds its values here).
    replay: dict = field(default_factory=dict)
    agent: AgentConfig = field(default_factory=AgentConfig)

    def __post_init__(self) -> None:
        if isinstance(self.agent, dict):
            self.agent = AgentConfig.from_dict(self.agent)
        for name in ('gym_packages', 'wrappers'):
            value = getattr(self, name)
            if value is None:
                setattr(self, name, ())
            elif isinstance(value, str):
                setattr(self, name, (value,))
            elif _is_iterable(value):
                setattr(self, name, tuple(value))
        if self.env_kwargs is None:
            self.env_kwargs = {}
        self.validate()
        self.apply_preset()

    def validate(self) -> None:
        _check(self.algo in ALGORITHMS, f'algo must be one of {ALGORITHMS}, got {self.algo!r}')
        _check(self.buffer in BUFFERS, f'buffer must be one of {BUFFERS}, got {self.buffer!r}')
        _check(self.preset in PRESETS, f'preset must be one of {PRESETS}, got {self.preset!r}')
        _check(self.buffer not in STOCHASTIC_POLICY_BUFFERS or self.algo == 'sac',
               f'buffer {self.buffer!r} prioritises by the policy\'s entropy and needs a '
               f'stochastic policy: use algo sac, not {self.algo!r}')
        _check(isinstance(self.env, str) and self.env != '',
               f'env must be a non-empty string, got {self.env!r}')
        for name in ('steps', 'buffer_size', 'updates_per_step', 'eval_every', 'eval_episodes'):
            v = getattr(self, name)
            _check(_is_int(v) and v > 0, f'{name} must be a positive int, got {v!r}')
        for name in ('seed', 'start_steps', 'checkpoint_every'):
            v = getattr(self, name)
            _check(_is_int(v) and v >= 0, f'{name} must be an int >= 0, got {v!r}')
        _check(isinstance(self.normalize_observation, bool), 'normalize_observation: a bool')
        _check(isinstance(self.env_kwargs, dict)
               and all(isinstance(k, str) for k in self.env_kwargs),
               f'env_kwargs must be a mapping of keyword names to values, got '
               f'{self.env_kwargs!r}')
        _check(isinstance(self.gym_packages, tuple)
               and all(isinstance(p, str) and p for p in self.gym_packages),
               f'gym_packages must be a list of module names, got {self.gym_packages!r}')
        # (their names are checked where the env is made: envs.parse_wrapper)
        _check(isinstance(self.wrappers, tuple) and all(isinstance(w, str) for w in self.wrappers),
               f'wrappers must be a list of names, got {self.wrappers!r}')
        _check(isinstance(self.replay, dict) and all(isinstance(k, str) for k in self.replay),
               f'replay must be a mapping of option names to values, got {self.replay!r}')
        _check(isinstance(self.agent, AgentConfig),
               f'agent must be an AgentConfig, got {type(self.agent).__name__}')
        self.agent.validate()

    # ---- presets and sources ------------------------------------------------------------
    def _choices(self):
        """(key, paper, reference) of the PRESET_CHOICES that apply to algo and buffer."""
        for key, (buffers, algos, paper, reference) in PRESET_CHOICES.items():
            if (buffers is None or self.buffer in buffers) and (algos is None or self.algo in algos):
                yield key, paper, reference

    def apply_preset(self) -> None:
        """``reference``: set each reference-code choice the config leaves open: an agent
        field at the paper's value (its default), a replay option left out. ``paper`` is
        the defaults: no change."""
        if self.preset != 'reference':
            return
        agent_changes, replay = {}, dict(self.replay)   # copies: the caller's stay as given
        for key, (paper_value, _), (ref_value, _) in self._choices():
            where, name = key.split('.', 1)
            if where == 'agent' and getattr(self.agent, name) == paper_value:
                agent_changes[name] = ref_value
            elif where == 'replay' and name not in replay:
                replay[name] = ref_value
        self.replay = replay
        self.agent = dataclasses.replace(self.agent, **agent_changes)

    def sources(self) -> dict:
        """Every effective choice: {key: {'value': v, 'source': s}}, for config.yaml.

        The preset-controlled keys, every agent and schedule field, and the effective
        options of the replay strategy (read from a strategy built with them)."""
        from .replay.strategies import make_strategy, option_sources
        out = {}
        for key, (paper_value, paper_src), (ref_value, ref_src) in self._choices():
            out[key] = None   # keep the preset keys first
        for f in dataclasses.fields(AgentConfig):
            key = f'agent.{f.name}'
            v = getattr(self.agent, f.name)
            default = f.default
            out[key] = {'value': list(v) if isinstance(v, tuple) else v,
                        'source': FIELD_SOURCES.get(key, '[choice]') if v == default
                        else '[set] in this configuration'}
        for name in ('env', 'steps', 'start_steps', 'eval_every', 'eval_episodes',
                     'buffer_size', 'updates_per_step', 'normalize_observation'):
            v = getattr(self, name)
            default = TrainConfig.__dataclass_fields__[name].default
            out[name] = {'value': v, 'source': FIELD_SOURCES.get(name, '[choice]')
                         if v == default else '[set] in this configuration'}
        strategy = make_strategy(self.buffer, 2, **self.strategy_options())
        for name, (value, src) in option_sources(strategy).items():
            key = f'replay.{name}'
            out[key] = {'value': value, 'source': src if name not in self.replay
                        else '[set] in this configuration'}
        for key, (paper_value, paper_src), (ref_value, ref_src) in self._choices():
            where, name = key.split('.', 1)
            v = getattr(self.agent, name) if where == 'agent' else getattr(strategy, name)
            src = paper_src if v == paper_value else ref_src if v == ref_value \
                else '[set] in this configuration'
            out[key] = {'value': v, 'source': src + (f' (preset {self.preset})'
                                                     if not src.startswith('[set]') else '')}
        return out

    @property
    def run_updates(self) -> int:
        """Gradient updates (sample calls) the whole run makes: (steps - start_steps) x
        updates_per_step; PER's beta anneals to 1 over them."""
        return max(1, (self.steps - self.start_steps) * self.updates_per_step)

    def strategy_options(self) -> dict:
        """``replay`` with the options derived from the run: ``beta_anneal_samples``
        defaults to the run's updates (PER's beta reaches 1 at the end of training)."""
        return {'beta_anneal_samples': self.run_updates, **self.replay}

    def to_dict(self) -> dict:
        d = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        d['replay'] = dict(self.replay)
        d['env_kwargs'] = dict(self.env_kwargs)
        d['gym_packages'], d['wrappers'] = list(self.gym_packages), list(self.wrappers)
        d['agent'] = self.agent.to_dict()
        return d

    @classmethod
    def from_dict(cls, d: dict) -> 'TrainConfig':
        d = {k: v for k, v in d.items() if k != 'sources'} if isinstance(d, dict) else d
        _reject_unknown(cls, d, 'train config')
        d = dict(d)
        if 'agent' in d:
            d['agent'] = AgentConfig.from_dict(d['agent'] if d['agent'] is not None else {})
        if d.get('replay') is None:
            d.pop('replay', None)
        return cls(**d)

    @classmethod
    def load_yaml(cls, path) -> 'TrainConfig':
        import yaml
        with open(path, encoding='utf-8') as f:
            d = yaml.safe_load(f)
        return cls.from_dict(d if d is not None else {})

    def dump_yaml(self, path) -> None:
        import yaml
        with open(path, 'w', encoding='utf-8') as f:
            yaml.safe_dump(self.to_dict(), f, sort_keys=False)


# Fields whose value is one of a fixed set (argparse choices).
FIELD_CHOICES = {'algo': ALGORITHMS, 'buffer': BUFFERS, 'preset': PRESETS,
                 'agent.xi_mode': XI_MODES, 'agent.precision': PRECISIONS, 'agent.actor_q': ACTOR_QS}


class ConfigField(NamedTuple):
    """One settable scalar (or tuple) field of TrainConfig or its AgentConfig."""
    key: str            # dotted key: 'steps', 'agent.batch_size'
    name: str           # the dataclass field name: 'steps', 'batch_size'
    type: Any           # the annotation, as a string (``from __future__ import annotations``)
    default: Any
    help: str
    choices: tuple | None


def config_fields() -> list[ConfigField]:
    """Every field a flag can set: TrainConfig's own (not the ``replay`` mapping, set with
    ``--set replay.NAME=V``), then AgentConfig's as ``agent.NAME``."""
    out = []
    for prefix, cls in (('', TrainConfig), ('agent.', AgentConfig)):
        for f in dataclasses.fields(cls):
            if f.name in ('replay', 'agent'):
                continue
            key = prefix + f.name
            default = f.default if f.default is not dataclasses.MISSING else f.default_factory()
            out.append(ConfigField(key, f.name, str(f.type), default,
                                   FIELD_HELP.get(key, f'config key {key}'),
                                   FIELD_CHOICES.get(key)))
    return out


def _check_dotted(keys: list[str]) -> None:
    """ValueError naming the first part of a dotted key that is no config key (with the
    closest one), or that reaches into a value that is not a mapping."""
    cls = TrainConfig
    for i, k in enumerate(keys):
        fields = {f.name: f for f in dataclasses.fields(cls)}
        if k not in fields:
            where = '.'.join(keys[:i]) or 'train config'
            raise ValueError(f'{where}: unknown key(s) {[k]}{did_you_mean(k, fields)}')
        if i == len(keys) - 1:
            return
        f = fields[k]
        if f.default_factory is dict:       # a free mapping (replay options): any name
            return
        if f.default_factory is dataclasses.MISSING or \
                not dataclasses.is_dataclass(f.default_factory):
            raise ValueError(f'cannot set {".".join(keys)}: {".".join(keys[:i + 1])} is not '
                             'a mapping')
        cls = f.default_factory


def _set_dotted(d: dict, dotted: str, value) -> None:
    keys = dotted.replace('-', '_').split('.')
    _check_dotted(keys)
    cur = d
    for i, k in enumerate(keys[:-1]):
        if cur.get(k) is None:
            cur[k] = {}
        cur = cur[k]
        if not isinstance(cur, dict):
            raise ValueError(f'cannot set {dotted}: {".".join(keys[:i + 1])} is not a mapping')
    cur[keys[-1]] = value


def load_config(path=None, overrides: dict | None = None) -> TrainConfig:
    """The TrainConfig of a YAML file (None: the defaults) with ``overrides`` applied.

    ``path``: a TrainConfig YAML mapping; rpe-train's config.yaml works (its ``meta`` and
    ``sources`` are ignored). ``overrides``: a flat {dotted key: value} dict, applied in
    order, e.g. {'agent.batch_size': 64, 'replay.alpha': 0.6}; a value may be a mapping
    ('agent': {...} replaces the whole agent section). Raises ValueError (unknown key,
    bad value, not a mapping) or OSError (unreadable file), naming the problem.
    """
    import yaml
    base: Any = {}
    if path is not None and str(path) != '':
        try:
            with open(path, encoding='utf-8') as fh:
                base = yaml.safe_load(fh)
        except yaml.YAMLError as exc:
            raise ValueError(f'{path}: not valid YAML: {exc}') from None
        if base is None:
            base = {}
        if not isinstance(base, dict):
            raise ValueError(f'{path}: expected a YAML mapping, got {type(base).__name__}')
        base.pop('meta', None)
    for key, value in (overrides or {}).items():
        _set_dotted(base, str(key), value)
    try:
        config = TrainConfig.from_dict(base)
    except TypeError as exc:             # e.g. a mapping where a section was expected
        raise ValueError(str(exc)) from None
    from .replay.strategies import KNOWN_OPTIONS
    unknown = sorted(set(config.replay) - KNOWN_OPTIONS)
    if unknown:                          # found here, before a run starts
        raise ValueError(f'replay: unknown key(s) {unknown}'
                         f'{did_you_mean(unknown[0], KNOWN_OPTIONS)}')
    return config


def config_from_run_dir(path) -> TrainConfig:
    """The TrainConfig of a run directory (its config.yaml)."""
    from .layout import CONFIG_FILE
    return load_config(Path(path) / CONFIG_FILE)
