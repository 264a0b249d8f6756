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
import operator
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import yaml

try:                      # the core's error class, when the core is installed
    from rpe_core.envs import EnvError as _Base
except ImportError:       # policy_runner on a robot with only torch and rclpy
    _Base = RuntimeError

JOINT_STATE = 'sensor_msgs/msg/JointState'
FLOAT64_ARRAY = 'std_msgs/msg/Float64MultiArray'
FLOAT32_ARRAY = 'std_msgs/msg/Float32MultiArray'
ODOMETRY = 'nav_msgs/msg/Odometry'
IMU = 'sensor_msgs/msg/Imu'
TWIST = 'geometry_msgs/msg/Twist'
FLOAT64 = 'std_msgs/msg/Float64'
BOOL = 'std_msgs/msg/Bool'
EMPTY_SRV = 'std_srvs/srv/Empty'
TRIGGER_SRV = 'std_srvs/srv/Trigger'

_XYZ = ('x', 'y', 'z')
_VEC = {name: tuple(f'{name}.{a}' for a in _XYZ) for name in
        ('linear', 'angular', 'angular_velocity', 'linear_acceleration')}
# Observation types -> the dotted fields read when the YAML names none.
OBSERVATION_FIELDS = {
    JOINT_STATE: ('position', 'velocity'),
    FLOAT64_ARRAY: ('data',),
    FLOAT32_ARRAY: ('data',),
    ODOMETRY: tuple(f'pose.pose.position.{a}' for a in _XYZ)
    + tuple(f'pose.pose.orientation.{a}' for a in 'xyzw')
    + tuple(f'twist.twist.{v}' for v in _VEC['linear'] + _VEC['angular']),
    IMU: tuple(f'orientation.{a}' for a in 'xyzw') + _VEC['angular_velocity']
    + _VEC['linear_acceleration'],
    TWIST: _VEC['linear'] + _VEC['angular'],
}
ACTION_TYPES = (FLOAT64_ARRAY, TWIST)
MODES = ('lockstep', 'period')
MATCHES = ('stamp', 'sequence')
DEFAULTS = {'mode': 'lockstep', 'match': 'stamp', 'control_period': 0.05, 'timeout': 2.0,
            'connect_timeout': 30.0, 'max_age': 0.5, 'max_episode_steps': None}


class TopicError(_Base):
    """A robot's topic or service failed: one line that names it."""


def _msg_class(type_name: str):
    pkg, kind, name = type_name.split('/')
    return getattr(importlib.import_module(f'{pkg}.{kind}'), name)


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
class ObservationSource:
    topic: str
    type: str
    fields: tuple
    joints: tuple = ()
    size: int | None = None          # MultiArray: the number of values
    qos: str = 'reliable'            # or sensor_data (best effort)

    @property
    def dim(self) -> int:
        if self.type == JOINT_STATE:
            return len(self.fields) * len(self.joints)
        if self.type in (FLOAT64_ARRAY, FLOAT32_ARRAY):
            return int(self.size)
        return len(self.fields)

    def read(self, msg) -> np.ndarray:
        """The values of ``msg``; TopicError on a missing joint or a wrong size."""
        if self.type == JOINT_STATE:
            names = list(msg.name)
            out = []
            for f in self.fields:
                values = getattr(msg, f)
                for j in self.joints:
                    try:
                        i = names.index(j)
                    except ValueError:
                        raise TopicError(f'{self.topic}: joint {j!r} is not in the message '
                                         f'(joints: {names})') from None
                    if i >= len(values):
                        raise TopicError(f'{self.topic}: no {f} for joint {j!r} ({len(values)} '
                                         f'{f} values for {len(names)} joints)')
                    out.append(values[i])
            return np.asarray(out, dtype=np.float64)
        if self.type in (FLOAT64_ARRAY, FLOAT32_ARRAY):
            data = np.asarray(msg.data, dtype=np.float64)
            if data.shape != (self.size,):
                raise TopicError(f'{self.topic}: expected {self.size} values, got {data.size}')
            return data
        return np.asarray([operator.attrgetter(f)(msg) for f in self.fields], dtype=np.float64)


@dataclass
class RobotConfig:
    observation: list
    action_topic: str
    action_type: str
    action_low: np.ndarray
    action_high: np.ndarray
    action_fields: tuple = ()          # Twist: the dotted fields, one per action value
    reward_topic: str | None = None
    termination_topic: str | None = None
    reward_function: object = None
    reset_service: str | None = None
    reset_type: str = EMPTY_SRV
    reset_function: object = None
    max_episode_steps: int | None = None
    mode: str = DEFAULTS['mode']
    match: str = DEFAULTS['match']
    control_period: float = DEFAULTS['control_period']
    timeout: float = DEFAULTS['timeout']
    connect_timeout: float = DEFAULTS['connect_timeout']
    max_age: float = DEFAULTS['max_age']
    path: str = ''
    extra: dict = field(default_factory=dict)

    @property
    def obs_dim(self) -> int:
        return sum(s.dim for s in self.observation)

    @property
    def act_dim(self) -> int:
        return int(self.action_low.size)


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
             'name'}
    unknown = sorted(set(d) - known)
    if unknown:
        raise ValueError(f'{path}: unknown key(s) {unknown}; known: {sorted(known)}')
    sources = []
    obs = d.get('observation')
    if not isinstance(obs, list) or not obs:
        raise ValueError(f'{path}: observation must be a non-empty list of topics')
    for i, o in enumerate(obs):
        w = f'{path}: observation[{i}]'
        if not isinstance(o, dict) or not o.get('topic') or not o.get('type'):
            raise ValueError(f'{w}: needs topic and type')
        t = o['type']
        if t not in OBSERVATION_FIELDS:
            raise ValueError(f'{w}: type {t!r} is not one of {sorted(OBSERVATION_FIELDS)}')
        fields = tuple(o.get('fields') or OBSERVATION_FIELDS[t])
        joints = tuple(o.get('joints') or ())
        size = o.get('size')
        if t == JOINT_STATE:
            if not joints:
                raise ValueError(f'{w}: a JointState source needs joints')
            bad = [f for f in fields if f not in ('position', 'velocity', 'effort')]
            if bad:
                raise ValueError(f'{w}: JointState fields are position, velocity, effort; '
                                 f'got {bad}')
        elif t in (FLOAT64_ARRAY, FLOAT32_ARRAY):
            if not isinstance(size, int) or isinstance(size, bool) or size < 1:
                raise ValueError(f'{w}: a MultiArray source needs size (a positive int)')
        else:
            probe = _msg_class(t)()
            for f in fields:
                try:
                    v = operator.attrgetter(f)(probe)
                except AttributeError:
                    raise ValueError(f'{w}: {t} has no field {f!r}') from None
                if not isinstance(v, (int, float)):
                    raise ValueError(f'{w}: {t} field {f!r} is not a number')
        qos = o.get('qos', 'reliable')
        if qos not in ('reliable', 'sensor_data'):
            raise ValueError(f'{w}: qos must be reliable or sensor_data, got {qos!r}')
        sources.append(ObservationSource(str(o['topic']), t, fields, joints, size, qos))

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
    a_fields = tuple(a.get('fields') or ())
    if a_type == TWIST:
        if len(a_fields) != low.size:
            raise ValueError(f'{path}: a Twist action needs fields, one per bound '
                             f'(e.g. [linear.x, angular.z])')
        bad = [f for f in a_fields if f not in _VEC['linear'] + _VEC['angular']]
        if bad:
            raise ValueError(f'{path}: Twist action fields are linear.x .. angular.z, got {bad}')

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
        cfg.reset_service = str(rs['service'])
        cfg.reset_type = rs.get('type', EMPTY_SRV)
        if cfg.reset_type not in (EMPTY_SRV, TRIGGER_SRV):
            raise ValueError(f'{path}: reset type must be {EMPTY_SRV} or {TRIGGER_SRV}, got '
                             f'{cfg.reset_type!r}')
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
    return cfg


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


# ------------------------------------------------------------------ the ROS side
class _Slot:
    """The newest message of one topic, how many have arrived and when the last did."""

    __slots__ = ('topic', 'type', 'msg', 'count', 'time', 'stamp')

    def __init__(self, topic, type_name):
        self.topic, self.type = topic, type_name
        self.msg, self.count, self.time, self.stamp = None, 0, 0.0, None

    def __call__(self, msg):
        self.msg = msg
        self.count += 1
        self.time = time.monotonic()
        header = getattr(msg, 'header', None)
        self.stamp = (header.stamp.sec, header.stamp.nanosec) if header is not None else None


class TopicRobot:
    """The ROS I/O of a RobotConfig: observe, act, reward, reset. No Gymnasium.

    It owns its rclpy context, node and executor and spins only while it waits, so a step
    costs one publish and the callbacks of its answers."""

    def __init__(self, config: RobotConfig, node_name: str = 'topic_env',
                 domain_id: int | None = None):
        import rclpy
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.qos import QoSProfile, qos_profile_sensor_data

        self.config = c = config
        self.context = Context()
        kwargs = {} if domain_id is None else {'domain_id': int(domain_id)}
        # args=[]: the process's --ros-args (a sim node's `-r __node:=sim`, its -p values)
        # are the host node's; applied here they would name this node after it.
        rclpy.init(args=[], context=self.context, **kwargs)
        # No parameter services or rosout: fewer entities in every wait of a step.
        self.node = rclpy.create_node(node_name, context=self.context,
                                      start_parameter_services=False, enable_rosout=False)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        reliable = QoSProfile(depth=10)
        self.obs_slots, self._subs = [], []
        for s in c.observation:
            slot = _Slot(s.topic, s.type)
            qos = qos_profile_sensor_data if s.qos == 'sensor_data' else reliable
            self._subs.append(self.node.create_subscription(_msg_class(s.type), s.topic,
                                                            slot, qos))
            self.obs_slots.append(slot)
        self.extra_slots = []
        for topic, type_name in ((c.reward_topic, FLOAT64), (c.termination_topic, BOOL)):
            slot = None
            if topic:
                slot = _Slot(topic, type_name)
                self._subs.append(self.node.create_subscription(_msg_class(type_name), topic,
                                                                slot, reliable))
                self.extra_slots.append(slot)
            setattr(self, '_reward_slot' if type_name == FLOAT64 else '_term_slot', slot)
        self._action_cls = _msg_class(c.action_type)
        self.publisher = self.node.create_publisher(self._action_cls, c.action_topic, reliable)
        self.reset_client = None
        if c.reset_service:
            self.reset_client = self.node.create_client(_msg_class(c.reset_type),
                                                        c.reset_service)
        # A step's answer is awaited on the topics alone, in a wait set of their own: the
        # executor's general wait (every entity, guard conditions, callback tasks) costs
        # more per step than the MuJoCo step of a fast simulator.
        from rclpy.impl.implementation_singleton import rclpy_implementation
        with self.context.handle:
            self._wait_set = rclpy_implementation.WaitSet(len(self._subs), 0, 0, 0, 0, 0,
                                                          self.context.handle)
        self.seq = 0
        self._connected = False
        self._reset_answered = False       # the reset service has answered this client once
        self._last_step = None
        self._obs = None                   # the last observation (the reward's obs)
        self.overruns = 0                  # period mode: steps that started a period late

    # --- waiting ---------------------------------------------------------------------
    def spin_until(self, done, timeout: float) -> bool:
        deadline = time.monotonic() + timeout
        while not done():
            left = deadline - time.monotonic()
            if left <= 0:
                return done()
            self.executor.spin_once(timeout_sec=min(left, 0.1))
        return True

    def spin_topics_until(self, done, timeout: float) -> bool:
        """``spin_until`` for the topics' messages only (a step's answer): one wait on
        the subscriptions, then every message they hold goes to its slot."""
        deadline = time.monotonic() + timeout
        ws, subs = self._wait_set, self._subs
        while not done():
            left = deadline - time.monotonic()
            if left <= 0:
                return done()
            ws.clear_entities()
            for sub in subs:
                with sub.handle:
                    ws.add_subscription(sub.handle)
            ws.wait(int(min(left, 0.1) * 1e9))
            for sub in subs:
                with sub.handle:
                    while (taken := sub.handle.take_message(sub.msg_type, sub.raw)) is not None:
                        sub.callback(taken[0])
        return True

    def _connect(self) -> None:
        """Wait (up to connect_timeout in all) until the reset service, the action's
        subscriber and every topic's publisher are there: the first action then reaches
        the robot."""
        c = self.config
        deadline = time.monotonic() + c.connect_timeout

        def left():
            return max(0.0, deadline - time.monotonic())
        if self.reset_client is not None and not self.spin_until(
                self.reset_client.service_is_ready, left()):
            raise TopicError(f'reset service {c.reset_service} ({c.reset_type}) is not '
                             f'available within {c.connect_timeout:g} s: is the robot running?')
        if not self.spin_until(lambda: self.publisher.get_subscription_count() > 0, left()):
            raise TopicError(f'no subscriber on the action topic {c.action_topic} within '
                             f'{c.connect_timeout:g} s: is the robot running?')
        for sub, slot in zip(self._subs, self.obs_slots + self.extra_slots):
            if not self.spin_until(lambda sub=sub: sub.get_publisher_count() > 0, left()):
                raise TopicError(f'no publisher on {slot.topic} ({slot.type}) within '
                                 f'{c.connect_timeout:g} s')
        self._connected = True

    def _wait_fresh(self, slots, marks, what: str, answered=None, spin=None) -> None:
        """Wait until every slot has a message after its mark (and ``answered`` holds)."""
        c = self.config

        def ok(slot, mark):
            return slot.count > mark and (answered is None or answered(slot))
        if (spin or self.spin_until)(lambda: all(ok(s, m) for s, m in zip(slots, marks)),
                                     c.timeout):
            return
        for s, m in zip(slots, marks):
            if not ok(s, m):
                if s.count == 0:
                    raise TopicError(f'no message on {s.topic} ({s.type}) within '
                                     f'{c.timeout:g} s {what}: is the robot running?')
                age = time.monotonic() - s.time
                raise TopicError(f'stale topic {s.topic}: no answer within {c.timeout:g} s '
                                 f'{what} (last message {age:.1f} s ago): did the robot stop?')

    def _check_age(self, slots) -> None:
        now = time.monotonic()
        for s in slots:
            if s.count == 0:
                raise TopicError(f'no message on {s.topic} ({s.type}) yet')
            age = now - s.time
            if age > self.config.max_age:
                raise TopicError(f'stale topic {s.topic}: newest message is {age:.2f} s old '
                                 f'(max_age {self.config.max_age:g} s)')

    # --- the robot ---------------------------------------------------------------------
    def observation(self) -> np.ndarray:
        return np.concatenate([src.read(slot.msg) for src, slot in
                               zip(self.config.observation, self.obs_slots)])

    def reset(self) -> np.ndarray:
        """Reset the robot (service or callable); the first observation after it."""
        c = self.config
        if not self._connected:
            self._connect()
        marks = [s.count for s in self.obs_slots]
        if self.reset_client is not None:
            response = self._call_reset()
            if c.reset_type == TRIGGER_SRV and not response.success:
                raise TopicError(f'reset service {c.reset_service} failed: {response.message}')
        else:
            c.reset_function(self.node)
        self._wait_fresh(self.obs_slots, marks, 'after the reset')
        self._last_step = time.monotonic()
        self._obs = self.observation()
        return self._obs

    def _call_reset(self):
        """One reset request and its answer. Until the service has answered this client
        once, an unanswered request is sent again, within ``connect_timeout``: a DDS service
        that takes a request before it has matched the client's reply reader drops its
        answer (seen with Fast DDS right after discovery, on a loaded machine)."""
        c = self.config
        deadline = time.monotonic() + c.connect_timeout
        while True:
            future = self.reset_client.call_async(self.reset_client.srv_type.Request())
            if self.spin_until(future.done, c.timeout):
                self._reset_answered = True
                return future.result()
            self.reset_client.remove_pending_request(future)
            if self._reset_answered or time.monotonic() + c.timeout > deadline:
                raise TopicError(f'reset service {c.reset_service} did not answer within '
                                 f'{c.timeout:g} s: did the robot stop?')
            print(f'topic env: reset service {c.reset_service} has not answered its first '
                  f'request within {c.timeout:g} s; asking again (a service can drop its '
                  f'first answer right after discovery)', file=sys.stderr, flush=True)

    def _action_message(self, action: np.ndarray):
        msg = self._action_cls()
        if self.config.action_type == TWIST:
            for name, value in zip(self.config.action_fields, action):
                part, axis = name.split('.')
                setattr(getattr(msg, part), axis, float(value))
        else:
            msg.data = [float(x) for x in action]
            msg.layout.data_offset = self.seq % 2**32
        return msg

    def send(self, action) -> None:
        """Publish ``action`` (the robot's units, clipped to the bounds)."""
        c = self.config
        a = np.clip(np.asarray(action, dtype=np.float64).ravel(), c.action_low, c.action_high)
        if a.shape != c.action_low.shape:
            raise TopicError(f'{c.action_topic}: action has {a.size} values, the robot takes '
                             f'{c.action_low.size}')
        self.seq += 1
        self.publisher.publish(self._action_message(a))

    def step(self, action) -> tuple[np.ndarray, float, bool]:
        """Send ``action`` (the robot's units); the answering (lockstep) or the newest after
        one control period (period) observation, the reward and the termination (from
        their topics or the task's callable)."""
        c = self.config
        obs = self._obs
        if obs is None:
            raise TopicError('step before reset')
        slots = self.obs_slots + self.extra_slots
        marks = [s.count for s in slots]
        if c.mode == 'lockstep':
            stamps = [s.stamp for s in slots]
            seq = (self.seq + 1) % 2**32
            if c.match == 'stamp':
                before = dict(zip(map(id, slots), stamps))

                def answered(slot):
                    return slot.stamp is None or slot.stamp != before[id(slot)]
            else:
                def answered(slot):
                    layout = getattr(slot.msg, 'layout', None)
                    return layout is None or layout.data_offset == seq
            self.send(action)
            self._wait_fresh(slots, marks, 'after the action', answered,
                             spin=self.spin_topics_until)
        else:
            next_at = (self._last_step or time.monotonic()) + c.control_period
            # the caller's work since the last step (learner updates) took the whole period
            self.overruns += time.monotonic() > next_at
            self.send(action)
            self.spin_until(lambda: time.monotonic() >= next_at,
                             max(0.0, next_at - time.monotonic()))
            self._check_age(slots)
        self._last_step = time.monotonic()
        next_obs = self._obs = self.observation()
        if c.reward_function is not None:
            reward, terminated = c.reward_function(obs, np.asarray(action, dtype=np.float64),
                                                   next_obs)
        else:
            reward = self._reward_slot.msg.data
            terminated = self._term_slot is not None and self._term_slot.msg.data
        return next_obs, float(reward), bool(terminated)

    def close(self) -> None:
        try:
            self.executor.shutdown()
            self.node.destroy_node()
        finally:
            self.context.try_shutdown()


# ------------------------------------------------------------------ Gymnasium
def make_topic_env(path, **overrides):
    """The TopicEnv of the robot YAML ``path`` (``--env ros:path``)."""
    import gymnasium as gym

    config = load_robot_config(path, overrides)

    class TopicEnv(gym.Env):
        """One robot over its topics: Box observations, Box actions in the robot's units."""

        metadata = {'render_modes': []}
        single_instance = True          # one robot: evaluation shares this instance

        def __init__(self):
            self.config = config
            self.env_id = f'ros:{path}'
            self.max_episode_steps = config.max_episode_steps
            self.observation_space = gym.spaces.Box(-np.inf, np.inf, (config.obs_dim,),
                                                    dtype=np.float32)
            self.action_space = gym.spaces.Box(config.action_low.astype(np.float32),
                                               config.action_high.astype(np.float32),
                                               dtype=np.float32)
            self.robot = None              # connected at the first reset
            self._steps = 0

        def reset(self, *, seed=None, options=None):
            super().reset(seed=seed)
            if self.robot is None:
                self.robot = TopicRobot(config)
            self._steps = 0
            return self.robot.reset().astype(np.float32), {}

        def step(self, action):
            if self.robot is None:
                raise TopicError('step before reset')
            next_obs, reward, terminated = self.robot.step(action)
            self._steps += 1
            truncated = config.max_episode_steps is not None and \
                self._steps >= config.max_episode_steps
            return next_obs.astype(np.float32), reward, terminated, truncated, {}

        def close(self):
            if self.robot is not None:
                self.robot.close()
                self.robot = None

    return TopicEnv()
