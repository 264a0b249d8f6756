"""Configuration of the agents (``AgentConfig``) and of one training run (``TrainConfig``).

Every default carries its source in the comment beside it:
  [paper]   the RPE-PER paper (shared/seed/000_*.txt), section Experiments
  [TD3]     Fujimoto et al. 2018 and the authors' TD3 code
  [SAC]     Haarnoja et al. 2018 ("SAC: algorithms and applications", automatic entropy)
  [ref]     the RPE-PER authors' reference code (UoA-CARES/RPE-PER)
  [choice]  our choice where the sources disagree or are silent (reason given)

``TrainConfig.to_dict()`` / ``from_dict()`` round-trip through plain dicts (and YAML via
``yaml.safe_dump`` / ``yaml.safe_load``); unknown keys are rejected with a clear error.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any

ALGORITHMS = ('td3', 'sac')
BUFFERS = ('uniform', 'per', 'lap', 'la3p', 'maper', 'rpe')
XI_MODES = ('calibrate', 'fixed')
PRECISIONS = ('fp32', 'bf16')     # agent.precision (precision.py)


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

    # --- SAC -------------------------------------------------------------------------
    autotune_alpha: bool = True           # [paper][SAC] automatic entropy tuning
    target_entropy: float | None = None   # [paper][SAC] None = -|A| (minus the action dimension)
    alpha_init: float = 1.0               # [SAC] log_alpha starts at 0 (softlearning, CleanRL)
    alpha_lr: float = 3e-4                # [SAC] Adam lr of log_alpha (same as the networks)
    log_std_min: float = -20.0            # [paper][SAC] log-std clamped to [-20, 2]
    log_std_max: float = 2.0              # [paper][SAC]

    # --- EMCN / MaCN critics with model heads -----------------------------------------
    # 'calibrate' [ref]: xi1 = 1 and the first update uses ``xi``; right after it xi2, xi3 are
    # set once to mean(TD^2)/mean(reward err) and mean(TD^2)/mean(state err) and then fixed.
    # 'fixed' [paper]: ``xi`` is used as given (the paper notes a larger xi2 helps).
    xi_mode: str = 'calibrate'
    xi: tuple[float, float, float] = (1.0, 1.0, 1.0)  # [ref] initial scales 1.0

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
        raise ValueError(f'{where}: unknown key(s) {unknown}; known keys: {sorted(known)}')


@dataclass
class TrainConfig:
    """One training run: algorithm, replay strategy, environment, schedule, agent."""

    algo: str = 'td3'                     # 'td3' | 'sac'
    buffer: str = 'rpe'                   # uniform | per | lap | la3p | maper | rpe
    env: str = 'Hopper-v5'                # [paper] used gym -v4; gymnasium -v5 is its successor
    steps: int = 1_000_000                # [paper] 1M environment steps
    seed: int = 0
    # [choice] random warm-up steps, one value for every method: the reference code used
    # 1,000 and TD3's code 25,000. 10,000 (= one evaluation interval) fills the buffer with
    # enough diverse data for the reward/state heads and the priorities to be meaningful
    # before learning starts, without spending 2.5% of the budget on random actions.
    start_steps: int = 10_000
    eval_every: int = 10_000              # [paper] evaluate every 10,000 env steps
    eval_episodes: int = 10               # [paper] 10 deterministic episodes per evaluation
    buffer_size: int = 1_000_000          # [paper][TD3] 1M transitions
    updates_per_step: int = 1             # [paper] one gradient update per env step
    checkpoint_every: int = 100_000       # [choice] env steps between checkpoints (0 = never)
    # Options for ``make_strategy(buffer, capacity, **replay)``: alpha, beta0,
    # beta_schedule, priority_form, eps, ... (defaults live in the strategies).
    replay: dict = field(default_factory=dict)
    agent: AgentConfig = field(default_factory=AgentConfig)

    def __post_init__(self) -> None:
        if isinstance(self.agent, dict):
            self.agent = AgentConfig.from_dict(self.agent)
        self.validate()

    def validate(self) -> None:
        _check(self.algo in ALGORITHMS, f'algo must be one of {ALGORITHMS}, got {self.algo!r}')
        _check(self.buffer in BUFFERS, f'buffer must be one of {BUFFERS}, got {self.buffer!r}')
        _check(isinstance(self.env, str) and self.env != '',
               f'env must be a non-empty string, got {self.env!r}')
        for name in ('steps', 'buffer_size', 'updates_per_step', 'eval_every', 'eval_episodes'):
            v = getattr(self, name)
            _check(_is_int(v) and v > 0, f'{name} must be a positive int, got {v!r}')
        for name in ('seed', 'start_steps', 'checkpoint_every'):
            v = getattr(self, name)
            _check(_is_int(v) and v >= 0, f'{name} must be an int >= 0, got {v!r}')
        _check(isinstance(self.replay, dict) and all(isinstance(k, str) for k in self.replay),
               f'replay must be a mapping of option names to values, got {self.replay!r}')
        _check(isinstance(self.agent, AgentConfig),
               f'agent must be an AgentConfig, got {type(self.agent).__name__}')
        self.agent.validate()

    def to_dict(self) -> dict:
        d = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        d['replay'] = dict(self.replay)
        d['agent'] = self.agent.to_dict()
        return d

    @classmethod
    def from_dict(cls, d: dict) -> 'TrainConfig':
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
