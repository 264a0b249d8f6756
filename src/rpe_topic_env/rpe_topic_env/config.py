"""A ROS robot or simulator as a Gymnasium environment, configured by one YAML file.

``rpe-train --env ros:robot.yaml`` (``rpe_core.envs.make_env``) builds :class:`TopicEnv`;
``policy_runner`` drives the same topics through :class:`TopicRobot` without Gymnasium.
The robot needs to know nothing of rpe-ros: it publishes standard messages and takes
commands as ros2_control's forward command controllers do. The YAML::

    observation:                      # concatenated in this order
      - topic: /joint_states
        type: sensor_msgs/msg/JointState
        joints: [slider, hinge]       # JointState: the joints, in this order
        fields: [position, velocity]  # field-major: all positions, then all velocities
      - topic: /imu                   # Odometry, Imu, Twist: dotted fields (defaults: all)
        type: sensor_msgs/msg/Imu
        fields: [angular_velocity.x, angular_velocity.y]
      - topic: /features
        type: std_msgs/msg/Float64MultiArray    # or Float32MultiArray
        size: 3
    action:
      topic: /effort_controller/commands
      type: std_msgs/msg/Float64MultiArray      # or geometry_msgs/msg/Twist (with fields)
      low: [-3.0]
      high: [3.0]
    reward: {function: pendulum_task:reward}    # module:function(obs, action, next_obs)
                                                #   -> (reward, terminated); or
                                                # {topic: /reward} (std_msgs/msg/Float64)
    termination: {topic: /terminated}           # std_msgs/msg/Bool (with a reward topic)
    reset: {service: /reset_simulation, type: std_srvs/srv/Empty}   # or Trigger, or
                                                # {function: module:function(node)}
    max_episode_steps: 1000                     # then truncated
    mode: lockstep                              # or period
    control_period: 0.04                        # s, period mode: publish, wait, read
    match: stamp                                # lockstep: stamp or sequence
    timeout: 2.0                                # s to wait for an answer or a service
    connect_timeout: 30.0                       # s to wait for the robot at the start
    max_age: 0.5                                # s, period mode: older is a stale topic
    safety: {...}                               # see rpe_topic_env.safety

A callable's module is looked up next to the YAML file first. Modes:

- ``period``: a step publishes the action, waits until one ``control_period`` after the
  previous step, and reads the newest message of every topic; one older than ``max_age``
  is a stale topic (an error). What the caller does between steps (rpe-train's updates)
  runs inside the period; a step that starts after its period is over is counted in
  ``TopicRobot.overruns`` (the robot then runs slower than its rate).
- ``lockstep`` (simulators): a step publishes the action and waits for the messages that
  answer it. ``match: stamp``: a message that arrives after the action and whose header
  stamp differs from the one before (topics without a header: any arrival after the
  action). ``match: sequence``: the action's ``layout.data_offset`` carries the step number
  (mod 2^32) and a MultiArray observation answers with the same number in its own
  ``layout.data_offset``. After a reset the robot publishes its state once (in both modes
  the reset waits for messages that arrived after the reset call).

Every failure -- no message within ``timeout``, a stale topic, wrong sizes, a missing joint,
a missing service or action subscriber -- raises :class:`TopicError`, one line naming the
topic. Nothing waits longer than ``timeout``.
"""
from __future__ import annotations

import importlib
import math
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import yaml

from rpe_graph.messages import msg_class

# the type names and ObservationSource are re-exported: robot.py and users name them here
from .actions import (ACTION_TYPES, FLOAT64_ARRAY, JOINT_TRAJECTORY, TWIST,  # noqa: F401
                      TWIST_STAMPED, check_action_names)
from .clock import CLOCKS
from .observation import (DEFAULT_FIELDS, FLOAT32_ARRAY, IMU, JOINT_STATE,  # noqa: F401
                          MULTI_ARRAYS, ODOMETRY, ObservationSource, parse_observation)
from .safety import SafetyConfig, parse_safety
from .services import ServiceSpec, parse_service

FLOAT64 = 'std_msgs/msg/Float64'
BOOL = 'std_msgs/msg/Bool'
EMPTY_SRV = 'std_srvs/srv/Empty'
TRIGGER_SRV = 'std_srvs/srv/Trigger'
MODES = ('lockstep', 'period', 'step_service')
MATCHES = ('stamp', 'sequence')
DEFAULTS = {'mode': 'lockstep', 'match': 'stamp', 'control_period': 0.05, 'timeout': 2.0,
            'connect_timeout': 30.0, 'max_age': 0.5, 'max_episode_steps': None,
            'clock': 'wall'}


def _load_callable(spec: str, where: Path):
    module, _, name = str(spec).partition(':')
    if not module or not name:
        raise ValueError(f'expected module:function, got {spec!r}')
    if str(where) not in sys.path:
        sys.path.insert(0, str(where))     # the task's module may live next to the YAML
    try:
        fn = getattr(importlib.import_module(module), name)
    except (ImportError, AttributeError) as exc:
        raise ValueError(f'cannot load {spec!r}: {exc}') from None
    if not callable(fn):
        raise ValueError(f'{spec!r} is not callable')
    return fn


# ------------------------------------------------------------------ the configuration
@dataclass
class RobotConfig:
    observation: list
    action_topic: str
    action_type: str
    action_low: np.ndarray
    action_high: np.ndarray
    action_fields: tuple = ()          # Twist(Stamped): dotted fields; JointTrajectory: joints
    reward_topic: str | None = None
    termination_topic: str | None = None
    reward_function: object = None
    reset_service: str | None = None
    reset_type: str = EMPTY_SRV
    reset_request: dict = field(default_factory=dict)
    reset_function: object = None
    step_service: ServiceSpec | None = None    # mode step_service: advances the simulator
    pause_service: ServiceSpec | None = None   # called once at connect (pause the simulator)
    clock: str = DEFAULTS['clock']             # wall | sim (/clock)
    max_episode_steps: int | None = None
    mode: str = DEFAULTS['mode']
    match: str = DEFAULTS['match']
    control_period: float = DEFAULTS['control_period']
    timeout: float = DEFAULTS['timeout']
    connect_timeout: float = DEFAULTS['connect_timeout']
    max_age: float = DEFAULTS['max_age']
    safety: SafetyConfig | None = None    # the safety: section (parse_robot_config sets it)
    path: str = ''
    extra: dict = field(default_factory=dict)

    @property
    def obs_dim(self) -> int:
        return sum(s.dim for s in self.observation)

    @property
    def act_dim(self) -> int:
        return int(self.action_low.size)

    @property
    def restart_allowed(self) -> bool:
        """Whether ``train`` may restart this robot's sim after a crash: ``safety.restart``
        when given; else a lockstep or stepped simulator yes, a period-mode robot (real
        hardware: a restart is motion nobody asked for) no."""
        if self.safety is not None and self.safety.restart is not None:
            return bool(self.safety.restart)
        return self.mode != 'period'


def _positive(d, key, where, allow_none=False):
    v = d.get(key, DEFAULTS.get(key))
    if v is None and allow_none:
        return None
    if not isinstance(v, (int, float)) or isinstance(v, bool) or not (v > 0) \
            or not math.isfinite(v):
        raise ValueError(f'{where}: {key} must be a positive number, got {v!r}')
    return v


def _source_or_function(d, key, source_key, needs, path, where):
    """(the mapping under ``key``, its loaded ``function`` or None): a section that takes
    either ``source_key`` (a topic, a service) or a callable."""
    section = d.get(key)
    if not isinstance(section, dict) or not (section.get(source_key) or section.get('function')):
        raise ValueError(f'{path}: {key} needs {needs}')
    if not section.get('function'):
        return section, None
    try:
        return section, _load_callable(section['function'], where)
    except ValueError as exc:
        raise ValueError(f'{path}: {key}: {exc}') from None


def parse_robot_config(d: dict, path: str = '<robot.yaml>') -> RobotConfig:
    """The RobotConfig of a YAML mapping; ValueError (one line, naming the key) if bad."""
    where = Path(path).resolve().parent if path and not path.startswith('<') else Path.cwd()
    if not isinstance(d, dict):
        raise ValueError(f'{path}: expected a YAML mapping, got {type(d).__name__}')
    known = {'observation', 'action', 'reward', 'termination', 'reset', 'max_episode_steps',
             'mode', 'match', 'control_period', 'timeout', 'connect_timeout', 'max_age',
             'name', 'step', 'pause', 'clock', 'safety'}
    unknown = sorted(set(d) - known)
    if unknown:
        raise ValueError(f'{path}: unknown key(s) {unknown}; known: {sorted(known)}')
    sources = []
    obs = d.get('observation')
    if not isinstance(obs, list) or not obs:
        raise ValueError(f'{path}: observation must be a non-empty list of topics')
    sources = [parse_observation(o, msg_class, f'{path}: observation[{i}]')
               for i, o in enumerate(obs)]

    a = d.get('action')
    if not isinstance(a, dict) or not a.get('topic'):
        raise ValueError(f'{path}: action needs topic, low and high')
    a_type = a.get('type', FLOAT64_ARRAY)
    if a_type not in ACTION_TYPES:
        raise ValueError(f'{path}: action type {a_type!r} is not one of {list(ACTION_TYPES)}')
    try:
        low = np.asarray(a['low'], dtype=np.float64).ravel()
        high = np.asarray(a['high'], dtype=np.float64).ravel()
    except (KeyError, TypeError, ValueError):
        raise ValueError(f'{path}: action needs low and high, lists of numbers') from None
    if low.shape != high.shape or low.size == 0 or not np.all(np.isfinite(low)) \
            or not np.all(np.isfinite(high)) or not np.all(low < high):
        raise ValueError(f'{path}: action low and high must be finite lists of one length '
                         f'with low < high, got {low.tolist()} / {high.tolist()}')
    a_fields = tuple(a.get('joints') if a_type == JOINT_TRAJECTORY else a.get('fields') or ())
    check_action_names(a_type, a_fields, low.size, path)

    cfg = RobotConfig(sources, str(a['topic']), a_type, low, high, a_fields, path=str(path))
    r, cfg.reward_function = _source_or_function(
        d, 'reward', 'topic', 'topic (std_msgs/msg/Float64) or function (module:function)',
        path, where)
    if cfg.reward_function is None:
        cfg.reward_topic = str(r['topic'])
        term = d.get('termination') or {}
        cfg.termination_topic = str(term['topic']) if term.get('topic') else None
    rs, cfg.reset_function = _source_or_function(
        d, 'reset', 'service', 'service (std_srvs Empty or Trigger) or function '
        '(module:function(node))', path, where)
    if cfg.reset_function is None:
        spec = parse_service(rs, 'reset', EMPTY_SRV, path)
        cfg.reset_service, cfg.reset_type, cfg.reset_request = spec.name, spec.type, spec.request
    limit = d.get('max_episode_steps')
    if limit is not None and (not isinstance(limit, int) or isinstance(limit, bool) or limit < 1):
        raise ValueError(f'{path}: max_episode_steps must be a positive int, got {limit!r}')
    cfg.max_episode_steps = limit
    cfg.mode = d.get('mode', DEFAULTS['mode'])
    if cfg.mode not in MODES:
        raise ValueError(f'{path}: mode must be one of {MODES}, got {cfg.mode!r}')
    cfg.match = d.get('match', DEFAULTS['match'])
    if cfg.match not in MATCHES:
        raise ValueError(f'{path}: match must be one of {MATCHES}, got {cfg.match!r}')
    if cfg.match == 'sequence' and (a_type != FLOAT64_ARRAY or not any(
            s.type in (FLOAT64_ARRAY, FLOAT32_ARRAY) for s in sources)):
        raise ValueError(f'{path}: match sequence needs a Float64MultiArray action and a '
                         f'MultiArray observation that echoes its layout.data_offset')
    for key in ('control_period', 'timeout', 'connect_timeout', 'max_age'):
        setattr(cfg, key, float(_positive(d, key, path)))
    _stepping(cfg, d, path)
    cfg.safety = parse_safety(d.get('safety'), low, high, sources, path)
    return cfg


def _stepping(cfg: RobotConfig, d: dict, path: str) -> None:
    """mode step_service's ``step`` service, the optional ``pause`` service and ``clock``."""
    if cfg.mode == 'step_service':
        cfg.step_service = parse_service(d.get('step'), 'step', None, path)
    elif d.get('step') is not None:
        raise ValueError(f'{path}: step is for mode step_service (mode is {cfg.mode})')
    if d.get('pause') is not None:
        cfg.pause_service = parse_service(d['pause'], 'pause', None, path)
    cfg.clock = d.get('clock', DEFAULTS['clock'])
    if cfg.clock not in CLOCKS:
        raise ValueError(f'{path}: clock must be one of {CLOCKS}, got {cfg.clock!r}')


def load_robot_config(path, overrides: dict | None = None) -> RobotConfig:
    """The RobotConfig of the YAML file ``path``, top-level keys replaced by ``overrides``
    (``--env-kwargs '{"mode": "period"}'``)."""
    try:
        with open(path, encoding='utf-8') as fh:
            d = yaml.safe_load(fh)
    except OSError as exc:
        raise ValueError(f'{path}: cannot read the robot YAML: {exc.strerror}') from None
    except yaml.YAMLError as exc:
        raise ValueError(f'{path}: not valid YAML: {exc}') from None
    if isinstance(d, dict):
        d.update(overrides or {})
    return parse_robot_config(d, str(path))
