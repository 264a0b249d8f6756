"""The safety layer of a robot YAML (its ``safety:`` section), one class per concern.

    safety:
      safe_action: [0.0]            # sent whenever the policy is not in control
      max_action_delta: [0.5]       # the largest change of each component per command
      warmup_action_scale: 0.2      # warm-up actions: safe_action +- s (high - low) / 2
      enable: {topic: /enable, timeout: 0.5}    # std_msgs/msg/Bool deadman
      estop: {topic: /estop}                    # std_msgs/msg/Bool, true = stop
      observation_limits:                       # leaving them ends the episode
        - {index: 0, low: -0.9, high: 0.9}      # an observation component
        - {joint: hinge, field: position, low: -0.5, high: 0.5}
      restart: false                # may `train` restart this robot's sim after a crash

- :class:`ActionDeltaLimiter`: clamps a command to ``max_action_delta`` from the last one;
- :class:`WarmupBand`: the bounds warm-up actions are drawn within;
- :class:`CommandGate`: the enable and e-stop inputs, and why the policy may not command;
- :class:`ObservationLimits`: whether an observation left its limits.

Every check is strict: a NaN never passes as a limit (a comparison with NaN is False, so a
NaN limit would switch a clamp off); :func:`parse_safety` refuses it with one line.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from .observation import JOINT_STATE

SAFETY_KEYS = ('safe_action', 'max_action_delta', 'warmup_action_scale', 'enable', 'estop',
               'observation_limits', 'restart')
DEFAULT_ENABLE_TIMEOUT = 0.5        # s: an enable message older than this is off


@dataclass
class SafetyConfig:
    """The parsed ``safety:`` section (the defaults: no clamp, no inputs, no limits)."""

    safe_action: np.ndarray
    max_action_delta: np.ndarray | None = None
    warmup_action_scale: float = 1.0
    enable_topic: str | None = None
    enable_timeout: float = DEFAULT_ENABLE_TIMEOUT
    estop_topic: str | None = None
    obs_low: np.ndarray | None = None        # per observation component; -inf: none
    obs_high: np.ndarray | None = None
    restart: bool | None = None              # None: the mode decides (lockstep restarts)

    def warmup_band(self, low: np.ndarray, high: np.ndarray) -> tuple:
        """(low, high) of the warm-up actions, in the robot's units."""
        band = WarmupBand(self.safe_action, self.warmup_action_scale, low, high)
        return band.low, band.high


def _vector(value, n: int, key: str, where: str) -> np.ndarray:
    try:
        v = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f'{where}: safety.{key} must be a list of {n} numbers, got '
                         f'{value!r}') from None
    if v.ndim != 1 or v.size != n:
        raise ValueError(f'{where}: safety.{key} needs {n} values (one per action), got '
                         f'{value!r}')
    if not np.all(np.isfinite(v)):
        raise ValueError(f'{where}: safety.{key} must be finite, got {v.tolist()}')
    return v


def _number(value, key: str, where: str) -> float:
    if not isinstance(value, (int, float)) or isinstance(value, bool) or \
            not math.isfinite(value):
        raise ValueError(f'{where}: safety.{key} must be a finite number, got {value!r}')
    return float(value)


def _topic(section, key: str, where: str) -> dict:
    if not isinstance(section, dict) or not isinstance(section.get('topic'), str) or \
            not section['topic']:
        raise ValueError(f'{where}: safety.{key} needs topic (a std_msgs/msg/Bool topic)')
    extra = sorted(set(section) - ({'topic', 'timeout'} if key == 'enable' else {'topic'}))
    if extra:
        raise ValueError(f'{where}: safety.{key}: unknown key(s) {extra}')
    return section


def _component(entry: dict, i: int, sources, where: str) -> int:
    """The observation index an ``observation_limits`` entry names."""
    dim = sum(s.dim for s in sources)
    if 'index' in entry:
        index = entry['index']
        if not isinstance(index, int) or isinstance(index, bool) or not 0 <= index < dim:
            raise ValueError(f'{where}: safety.observation_limits[{i}]: index must be an int '
                             f'in [0, {dim}), got {index!r}')
        return index
    joint, fld = entry.get('joint'), entry.get('field')
    if joint is None or fld is None:
        raise ValueError(f'{where}: safety.observation_limits[{i}] needs index, or joint '
                         f'and field')
    offset = 0
    for s in sources:
        if s.type == JOINT_STATE and joint in s.joints and fld in s.fields:
            return offset + s.fields.index(fld) * len(s.joints) + s.joints.index(joint)
        offset += s.dim
    raise ValueError(f'{where}: safety.observation_limits[{i}]: no observed {fld} of joint '
                     f'{joint!r}')


def _observation_limits(entries, sources, where: str):
    if not isinstance(entries, list) or not entries:
        raise ValueError(f'{where}: safety.observation_limits must be a non-empty list')
    dim = sum(s.dim for s in sources)
    low, high = np.full(dim, -np.inf), np.full(dim, np.inf)
    for i, e in enumerate(entries):
        w = f'{where}: safety.observation_limits[{i}]'
        if not isinstance(e, dict):
            raise ValueError(f'{w} must be a mapping')
        extra = sorted(set(e) - {'index', 'joint', 'field', 'low', 'high'})
        if extra:
            raise ValueError(f'{w}: unknown key(s) {extra}')
        if 'low' not in e and 'high' not in e:
            raise ValueError(f'{w} needs low, high or both')
        k = _component(e, i, sources, where)
        lo = _number(e['low'], f'observation_limits[{i}].low', where) if 'low' in e \
            else -np.inf
        hi = _number(e['high'], f'observation_limits[{i}].high', where) if 'high' in e \
            else np.inf
        if not lo < hi:
            raise ValueError(f'{w}: low must be below high, got {lo:g} / {hi:g}')
        low[k], high[k] = max(low[k], lo), min(high[k], hi)
    return low, high


def parse_safety(section, action_low: np.ndarray, action_high: np.ndarray, sources,
                 where: str) -> SafetyConfig:
    """The SafetyConfig of a ``safety:`` mapping (None: the defaults); ValueError, one
    line naming the key, for a NaN, an inverted limit, a wrong size or a safe action
    outside the action bounds."""
    n = action_low.size
    default_safe = np.clip(np.zeros(n), action_low, action_high)
    if section is None:
        return SafetyConfig(default_safe)
    if not isinstance(section, dict):
        raise ValueError(f'{where}: safety must be a mapping of {list(SAFETY_KEYS)}')
    unknown = sorted(set(section) - set(SAFETY_KEYS))
    if unknown:
        raise ValueError(f'{where}: safety: unknown key(s) {unknown}; known: '
                         f'{list(SAFETY_KEYS)}')
    cfg = SafetyConfig(default_safe)
    if 'safe_action' in section:
        safe = _vector(section['safe_action'], n, 'safe_action', where)
        if np.any(safe < action_low) or np.any(safe > action_high):
            raise ValueError(f'{where}: safety.safe_action {safe.tolist()} is outside the '
                             f'action bounds {action_low.tolist()} .. {action_high.tolist()}')
        cfg.safe_action = safe
    if 'max_action_delta' in section:
        delta = _vector(section['max_action_delta'], n, 'max_action_delta', where)
        if not np.all(delta > 0):
            raise ValueError(f'{where}: safety.max_action_delta must be positive, got '
                             f'{delta.tolist()}')
        cfg.max_action_delta = delta
    if 'warmup_action_scale' in section:
        s = _number(section['warmup_action_scale'], 'warmup_action_scale', where)
        if not 0 < s <= 1:
            raise ValueError(f'{where}: safety.warmup_action_scale must be in (0, 1], got {s:g}')
        cfg.warmup_action_scale = s
    if 'enable' in section:
        e = _topic(section['enable'], 'enable', where)
        cfg.enable_topic = e['topic']
        t = _number(e.get('timeout', DEFAULT_ENABLE_TIMEOUT), 'enable.timeout', where)
        if not t > 0:
            raise ValueError(f'{where}: safety.enable.timeout must be positive, got {t:g}')
        cfg.enable_timeout = t
    if 'estop' in section:
        cfg.estop_topic = _topic(section['estop'], 'estop', where)['topic']
    if 'observation_limits' in section:
        cfg.obs_low, cfg.obs_high = _observation_limits(section['observation_limits'],
                                                        sources, where)
    if 'restart' in section:
        if not isinstance(section['restart'], bool):
            raise ValueError(f'{where}: safety.restart must be true or false, got '
                             f'{section["restart"]!r}')
        cfg.restart = section['restart']
    return cfg


# ------------------------------------------------------------------ the concerns
class ActionDeltaLimiter:
    """Clamps each command to ``max_action_delta`` from the previous one (no limit when
    None); counts the commands it changed (``clamps``)."""

    def __init__(self, max_delta: np.ndarray | None):
        self.max_delta = max_delta
        self.clamps = 0

    def limit(self, action: np.ndarray, previous: np.ndarray) -> np.ndarray:
        if self.max_delta is None:
            return action
        out = np.clip(action, previous - self.max_delta, previous + self.max_delta)
        if not np.array_equal(out, action):
            self.clamps += 1
        return out


class WarmupBand:
    """Warm-up actions lie within ``safe ± scale (high - low) / 2``, clipped to the
    bounds (scale 1 around the middle of the bounds: the whole range)."""

    def __init__(self, safe: np.ndarray, scale: float, low: np.ndarray, high: np.ndarray):
        half = scale * (high - low) / 2.0
        self.low = np.maximum(low, safe - half)
        self.high = np.minimum(high, safe + half)


class CommandGate:
    """The enable (deadman) and e-stop inputs: ``blocked(now)`` says why the policy may
    not command ('' = it may). Fed by the Bool callbacks ``on_enable`` and ``on_estop``;
    counts the e-stops (each change to true) in ``estops``."""

    def __init__(self, enable_topic: str | None, enable_timeout: float,
                 estop_topic: str | None, on_stop=None):
        self.enable_topic, self.enable_timeout = enable_topic, enable_timeout
        self.estop_topic = estop_topic
        self.on_stop = on_stop            # called when the e-stop becomes true
        self.enabled_at: float | None = None
        self.estopped = False
        self.estops = 0

    @property
    def active(self) -> bool:
        return bool(self.enable_topic or self.estop_topic)

    def on_enable(self, msg) -> None:
        self.enabled_at = time.monotonic() if msg.data else None

    def on_estop(self, msg) -> None:
        stop = bool(msg.data)
        if stop and not self.estopped:
            self.estops += 1
            self.estopped = True
            if self.on_stop is not None:
                self.on_stop()
        self.estopped = stop

    def blocked(self, now: float) -> str:
        if self.estopped:
            return f'e-stop {self.estop_topic} to be false'
        if self.enable_topic and (self.enabled_at is None or
                                  now - self.enabled_at > self.enable_timeout):
            return (f'enable {self.enable_topic} to be true (younger than '
                    f'{self.enable_timeout:g} s)')
        return ''


class ObservationLimits:
    """``violation(obs)``: the first component outside its limits, as one phrase ('' =
    none); a NaN component is outside. None limits: never violated."""

    def __init__(self, low: np.ndarray | None, high: np.ndarray | None):
        self.low, self.high = low, high
        self.terminations = 0

    def violation(self, obs: np.ndarray) -> str:
        if self.low is None:
            return ''
        inside = (obs >= self.low) & (obs <= self.high)      # NaN: False, so outside
        if inside.all():
            return ''
        k = int(np.argmin(inside))
        return (f'observation[{k}] = {obs[k]:g} left its limits [{self.low[k]:g}, '
                f'{self.high[k]:g}]')


class SafeActionKeeper:
    """Period mode: while the env is not stepping (held by a limiter, between episodes,
    resetting, paused), a thread republishes the safe action at the control rate.

    It publishes when no command went out for ``1.5 x period`` (a normal step sends one
    every period; the half period is the slack of the caller's work), then every period
    while it keeps control. ``last_command()`` -> (monotonic time, sent by the keeper)."""

    def __init__(self, period: float, publish_safe, last_command):
        import threading
        self.period = float(period)
        self.publish_safe, self.last_command = publish_safe, last_command
        self.republished = 0
        self.enabled = threading.Event()   # cleared: a deactivated runner sends nothing
        self.enabled.set()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name='safe-action-keeper',
                                        daemon=True)

    def start(self) -> None:
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.wait(self.period / 5.0):
            at, by_keeper = self.last_command()
            if self.enabled.is_set() and \
                    time.monotonic() - at >= self.period * (1.0 if by_keeper else 1.5):
                self.publish_safe(by_keeper=True)
                self.republished += 1

    def stop(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=2 * self.period + 1.0)


class LastCommandGuard:
    """Makes the safe action the last command of the process: at exit (a normal or an
    error exit, an uncaught exception) and on SIGTERM where nothing else handles it (the
    default action would end the process without exit handlers: the safe action is sent,
    then the default action runs). ``release()`` undoes both (after a close that sent it)."""

    def __init__(self, send_safe):
        import atexit
        import signal
        import threading
        self.send_safe = send_safe
        atexit.register(self._at_exit)
        self._sigterm_installed = False
        if threading.current_thread() is threading.main_thread() and \
                signal.getsignal(signal.SIGTERM) == signal.SIG_DFL:
            signal.signal(signal.SIGTERM, self._on_sigterm)
            self._sigterm_installed = True

    def _at_exit(self) -> None:
        try:
            self.send_safe()
        except Exception as exc:   # noqa: BLE001 - e.g. the context is gone already
            # the robot was not closed (a close releases this guard), so it may still hold
            # the last policy action: never silent
            import logging
            logging.getLogger(__name__).error(
                'the safe action could not be sent at exit, the robot may still hold the '
                'last command: %s: %s', type(exc).__name__, exc)

    def _on_sigterm(self, signum, frame) -> None:
        import os
        import signal
        self._at_exit()
        signal.signal(signal.SIGTERM, signal.SIG_DFL)
        os.kill(os.getpid(), signal.SIGTERM)

    def release(self) -> None:
        import atexit
        import signal
        atexit.unregister(self._at_exit)
        if self._sigterm_installed and signal.getsignal(signal.SIGTERM) == self._on_sigterm:
            signal.signal(signal.SIGTERM, signal.SIG_DFL)
