"""The ROS side of a robot YAML: :class:`TopicRobot` observes, acts, rewards and resets
over the robot's own topics and services, without Gymnasium (``policy_runner`` uses it
directly; :mod:`rpe_topic_env.env` wraps it)."""
from __future__ import annotations

import sys
import threading
import time

import numpy as np

from .actions import make_writer
from .clock import SimClock, WallClock
from .config import BOOL, FLOAT64, RobotConfig, ServiceSpec, msg_class
from .errors import TopicError
from .services import check_answer
from .stepping import STEPPERS
from .safety import (ActionDeltaLimiter, CommandGate, LastCommandGuard, ObservationLimits,
                     SafeActionKeeper, SafetyConfig, WarmupBand)


def topic_remap_args(argv=None, node_name: str = 'topic_env') -> list[str]:
    """The ``--ros-args`` topic remaps of the process (``-r /a:=/b``, ``-r
    node:/a:=/b`` for this node) as rclpy arguments: they rename the robot's topics as
    they rename the host node's. Parameters and the node's own name and namespace
    (``__node``, ``__ns``) stay the host node's."""
    argv = sys.argv if argv is None else argv
    out, inside, i = [], False, 0
    while i < len(argv):
        arg = argv[i]
        if arg == '--ros-args':
            inside = True
        elif arg == '--':
            inside = False
        elif inside and arg in ('-r', '--remap') and i + 1 < len(argv):
            rule = argv[i + 1]
            i += 1
            target, _, rest = rule.partition(':') if ':' in rule.split(':=')[0] else \
                ('', '', rule)
            if target and target != node_name:
                pass                            # a remap for another node of the process
            elif not rest.startswith('__'):
                out += ['-r', rest]
        i += 1
    return ['--ros-args', *out] if out else []


def _take_all(subs) -> None:
    """Hand every message the subscriptions hold now to their callbacks, without the
    executor (a step waits on its own wait set, or not at all)."""
    for sub in subs:
        with sub.handle:
            while (taken := sub.handle.take_message(sub.msg_type, sub.raw)) is not None:
                sub.callback(taken[0])


class _Slot:
    """The newest message of one topic, how many have arrived and when the last did."""

    __slots__ = ('topic', 'type', 'clock', 'msg', 'count', 'time', 'stamp')

    def __init__(self, topic, type_name, clock):
        self.topic, self.type, self.clock = topic, type_name, clock
        self.msg, self.count, self.time, self.stamp = None, 0, 0.0, None

    def __call__(self, msg):
        self.msg = msg
        self.count += 1
        now = self.clock.now()        # the env's clock; sim time before the first /clock:
        self.time = float('-inf') if now is None else now   # unknown, so stale if kept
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
        # Only the process's topic remaps: its `-r __node:=sim` and -p values are the host
        # node's; applied here they would name this node after it.
        rclpy.init(args=topic_remap_args(node_name=node_name), context=self.context,
                   **kwargs)
        # No parameter services or rosout: fewer entities in every wait of a step.
        self.node = rclpy.create_node(node_name, context=self.context,
                                      start_parameter_services=False, enable_rosout=False)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        reliable = QoSProfile(depth=10)
        self.clock = SimClock(self.node) if c.clock == 'sim' else WallClock()
        self.obs_slots, self._subs = [], []
        for s in c.observation:
            slot = _Slot(s.topic, s.type, self.clock)
            qos = qos_profile_sensor_data if s.qos == 'sensor_data' else reliable
            self._subs.append(self.node.create_subscription(msg_class(s.type), s.topic,
                                                            slot, qos))
            self.obs_slots.append(slot)
        self.extra_slots = []
        for topic, type_name in ((c.reward_topic, FLOAT64), (c.termination_topic, BOOL)):
            slot = None
            if topic:
                slot = _Slot(topic, type_name, self.clock)
                self._subs.append(self.node.create_subscription(msg_class(type_name), topic,
                                                                slot, reliable))
                self.extra_slots.append(slot)
            setattr(self, '_reward_slot' if type_name == FLOAT64 else '_term_slot', slot)
        self._init_safety(c.safety or SafetyConfig(np.clip(np.zeros(c.act_dim),
                                                          c.action_low, c.action_high)))
        self._action_cls = msg_class(c.action_type)
        self.writer = make_writer(c.action_type, self._action_cls, c.action_fields,
                                  c.control_period)
        self.publisher = self.node.create_publisher(self._action_cls, c.action_topic, reliable)
        self.reset_spec = ServiceSpec(c.reset_service, c.reset_type, c.reset_request) \
            if c.reset_service else None
        self.reset_client, self.step_client, self.pause_client = (
            self.node.create_client(msg_class(spec.type), spec.name) if spec else None
            for spec in (self.reset_spec, c.step_service, c.pause_service))
        self._answered = set()             # the clients whose service has answered once
        self.stepper = STEPPERS[c.mode]()
        # A step's answer is awaited on the topics alone, in a wait set of their own: the
        # executor's general wait (every entity, guard conditions, callback tasks) costs
        # more per step than the MuJoCo step of a fast simulator.
        from rclpy.impl.implementation_singleton import rclpy_implementation
        with self.context.handle:
            self._wait_set = rclpy_implementation.WaitSet(len(self._subs), 0, 0, 0, 0, 0,
                                                          self.context.handle)
        self.seq = 0
        self._connected = False
        self.last_step = None              # the env's clock at the end of the last step
        self._obs = None                   # the last observation (the reward's obs)
        self.overruns = 0                  # period mode: steps that started a period late
        self._guard = LastCommandGuard(self.send_safe)
        self._keeper = None                # period mode: started once the robot is there

    def _init_safety(self, safety: SafetyConfig) -> None:
        """The safety layer's parts; the enable and e-stop subscriptions."""
        c = self.config
        self.safety = safety
        self.delta_limiter = ActionDeltaLimiter(safety.max_action_delta)
        self.warmup_band = WarmupBand(safety.safe_action, safety.warmup_action_scale,
                                      c.action_low, c.action_high)
        self.gate = CommandGate(safety.enable_topic, safety.enable_timeout,
                                safety.estop_topic, on_stop=self.send_safe)
        self.obs_limits = ObservationLimits(safety.obs_low, safety.obs_high)
        self.safety_holds = 0              # steps that waited for enable or the e-stop
        self._publish_lock = threading.RLock()   # the keeper thread publishes too
        self.last_sent = safety.safe_action.copy()   # what the robot was sent last
        self._last_publish = (time.monotonic(), True)
        self.last_changed = False          # the last step sent other than it was given
        self.held = False                  # the last step waited (enable, e-stop)
        self.limit_violation = ''          # the last step left the observation limits
        self.holding_stopped = threading.Event()   # set: no hold waits (the process stops)
        self.on_hold = None                # on_hold(why) about once a second while held
        from rclpy.qos import QoSProfile
        self._gate_subs = [self.node.create_subscription(msg_class(BOOL), topic, callback,
                                                         QoSProfile(depth=10))
                           for topic, callback in ((safety.enable_topic, self.gate.on_enable),
                                                   (safety.estop_topic, self.gate.on_estop))
                           if topic]

    def _poll_gate(self) -> None:
        """Take the enable and e-stop messages that arrived (a lockstep step waits on the
        observation topics alone, so the executor may not have run their callbacks)."""
        _take_all(self._gate_subs)

    def safety_counters(self) -> dict:
        """The safety layer's counts so far."""
        return {'safety_holds': self.safety_holds, 'estops': self.gate.estops,
                'limit_terminations': self.obs_limits.terminations,
                'delta_clamps': self.delta_limiter.clamps}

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
            _take_all(subs)
        return True

    def _connect(self) -> None:
        """Wait (up to connect_timeout in all) until the reset service, the action's
        subscriber and every topic's publisher are there: the first action then reaches
        the robot."""
        c = self.config
        deadline = time.monotonic() + c.connect_timeout

        def left():
            return max(0.0, deadline - time.monotonic())
        for what, spec, client in (('reset', self.reset_spec, self.reset_client),
                                   ('step', c.step_service, self.step_client),
                                   ('pause', c.pause_service, self.pause_client)):
            if client is not None and not self.spin_until(client.service_is_ready, left()):
                raise TopicError(f'{what} service {spec.name} ({spec.type}) is not available '
                                 f'within {c.connect_timeout:g} s: is the robot running?')
        # period mode paces itself by the clock, so it needs one now; a paused, stepped
        # simulator publishes its clock only when stepped
        if self.clock.sim and c.mode == 'period' and not self.spin_until(
                lambda: self.clock.now() is not None, left()):
            raise TopicError(f'no {self.clock.topic} (rosgraph_msgs/msg/Clock) within '
                             f'{c.connect_timeout:g} s: clock: sim needs the simulator\'s '
                             f'clock')
        if not self.spin_until(lambda: self.publisher.get_subscription_count() > 0, left()):
            raise TopicError(f'no subscriber on the action topic {c.action_topic} within '
                             f'{c.connect_timeout:g} s: is the robot running?')
        for sub, slot in zip(self._subs, self.obs_slots + self.extra_slots):
            if not self.spin_until(lambda sub=sub: sub.get_publisher_count() > 0, left()):
                raise TopicError(f'no publisher on {slot.topic} ({slot.type}) within '
                                 f'{c.connect_timeout:g} s')
        if self.pause_client is not None:  # the simulator moves only when stepped
            check_answer(c.pause_service, self.call(self.pause_client, c.pause_service,
                                                    'pause'), 'pause')
            self._settle()
        self._connected = True
        if c.mode == 'period':     # a lockstep simulator steps on every command: no keeper
            self._keeper = SafeActionKeeper(c.control_period, self.send_safe,
                                            lambda: self._last_publish)
            self._keeper.start()

    def take_pending(self) -> None:
        """Take every message the topics hold now. A period whose end has already passed
        (the step comes after a hold: the replay's limiter, a pause) spins no more, and its
        age check must see what arrived meanwhile, not the last message taken before."""
        _take_all(self._subs)

    def _settle(self, quiet: float = 0.1) -> None:
        """Take the messages a simulator sent while it was still playing (in flight when
        the pause was answered: topics and service answers are not ordered), so that the
        first reset's answer is not one of them: spin until no message has arrived for
        ``quiet`` s, within ``timeout``."""
        slots = self.obs_slots + self.extra_slots
        deadline = time.monotonic() + self.config.timeout
        while time.monotonic() < deadline:
            before = sum(s.count for s in slots)
            self.spin_until(lambda: False, quiet)
            if sum(s.count for s in slots) == before:
                return

    def wait_fresh(self, slots, marks, what: str, answered=None, spin=None) -> None:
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
                age = (self.clock.now() or 0.0) - s.time
                raise TopicError(f'stale topic {s.topic}: no answer within {c.timeout:g} s '
                                 f'{what} (last message {age:.1f} s ago): did the robot stop?')

    def check_age(self, slots) -> None:
        """TopicError for a slot whose newest message is older than ``max_age`` on the
        env's clock."""
        now = self.clock.now()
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
        if c.mode == 'period':
            self.send_safe()               # the policy is not in control while resetting
        marks = [s.count for s in self.obs_slots]
        if self.reset_client is not None:
            check_answer(self.reset_spec, self.call(self.reset_client, self.reset_spec,
                                                    'reset'), 'reset')
        else:
            c.reset_function(self.node)
        self.wait_fresh(self.obs_slots, marks, 'after the reset')
        with self._publish_lock:           # a reset robot is at rest: the next command
            self.last_sent = self.safety.safe_action.copy()   # moves from the safe action
        self.last_step = self.clock.now()
        self._obs = self.observation()
        return self._obs

    def call(self, client, spec: ServiceSpec, what: str):
        """One request of ``spec`` and its answer. Until a service has answered this client
        once, an unanswered request is sent again, within ``connect_timeout``: a DDS service
        that takes a request before it has matched the client's reply reader drops its
        answer (seen with Fast DDS right after discovery, on a loaded machine)."""
        c = self.config
        deadline = time.monotonic() + c.connect_timeout
        while True:
            future = client.call_async(spec.build_request(client.srv_type))
            if self.spin_until(future.done, c.timeout):
                self._answered.add(id(client))
                return future.result()
            client.remove_pending_request(future)
            if id(client) in self._answered or time.monotonic() + c.timeout > deadline:
                raise TopicError(f'{what} service {spec.name} did not answer within '
                                 f'{c.timeout:g} s: did the robot stop?')
            print(f'topic env: {what} service {spec.name} has not answered its first '
                  f'request within {c.timeout:g} s; asking again (a service can drop its '
                  f'first answer right after discovery)', file=sys.stderr, flush=True)

    def period_wait(self, next_at: float) -> float:
        """Wall seconds to spin for the env's clock to reach ``next_at``: the rest of the
        period on the wall's clock; with sim time at most ``timeout`` (a stopped simulator
        stops its clock)."""
        if self.clock.sim:
            return self.config.timeout
        return max(0.0, next_at - self.clock.now())

    def _action_message(self, action: np.ndarray):
        if self.clock.sim:
            from builtin_interfaces.msg import Time
            t = self.clock.now() or 0.0
            stamp = Time(sec=int(t), nanosec=int((t - int(t)) * 1e9) % 1_000_000_000)
        else:
            stamp = self.node.get_clock().now().to_msg()
        return self.writer.message(action, self.seq, stamp)

    def send(self, action) -> np.ndarray:
        """Publish ``action`` (the robot's units, clipped to the bounds and to
        ``max_action_delta`` from the last command); the action sent."""
        c = self.config
        a = np.clip(np.asarray(action, dtype=np.float64).ravel(), c.action_low, c.action_high)
        if a.shape != c.action_low.shape:
            raise TopicError(f'{c.action_topic}: action has {a.size} values, the robot takes '
                             f'{c.action_low.size}')
        with self._publish_lock:     # the limit is from the command the robot got last
            sent = self.delta_limiter.limit(a, self.last_sent)
            self._publish(sent, by_keeper=False)
        self.last_changed = not np.array_equal(sent, a)
        return sent

    def keep_safe(self, on: bool) -> None:
        """Whether the period-mode keeper republishes the safe action while nothing else is
        sent (on by default; a deactivated lifecycle runner turns it off: its last command
        was the safe action, and an inactive node commands nothing)."""
        if self._keeper is None:
            return
        if on:
            self._keeper.enabled.set()
        else:
            self._keeper.enabled.clear()

    def send_safe(self, by_keeper: bool = False) -> None:
        """Publish the safe action (never delta-limited: a stop is always allowed)."""
        with self._publish_lock:
            self._publish(self.safety.safe_action, by_keeper=by_keeper)

    def _publish(self, action: np.ndarray, by_keeper: bool) -> None:
        self.seq += 1
        self.publisher.publish(self._action_message(action))
        self.last_sent = np.array(action, dtype=np.float64)
        self._last_publish = (time.monotonic(), by_keeper)

    def _hold(self, why: str) -> None:
        """Send the safe action and wait until the gate opens (said once, counted)."""
        self.send_safe()
        self.safety_holds += 1
        if self.holding_stopped.is_set():   # the process stops: said once already
            return
        t0 = time.monotonic()
        print(f'topic env: holding the safe action {self.safety.safe_action.tolist()}: '
              f'waiting for {why}', file=sys.stderr, flush=True)
        def over():
            return self.holding_stopped.is_set() or not self.gate.blocked(time.monotonic())
        while not over():
            if self.on_hold is not None:   # the sim node's heartbeat: held, not hung
                self.on_hold(why)
            self.spin_until(over, 1.0)
        done = 'stopped holding (the process stops)' if self.holding_stopped.is_set() \
            else 'resumed'
        print(f'topic env: {done} after {time.monotonic() - t0:.1f} s', file=sys.stderr,
              flush=True)
        self.last_step = self.clock.now()

    def stop_holding(self) -> None:
        """End the hold in progress now and let no later one wait: the process is
        stopping (a sim node's SIGTERM). The step that held still sends the safe action
        and ends its episode (truncated). Safe to call from a signal handler."""
        self.holding_stopped.set()

    def step(self, action) -> tuple[np.ndarray, float, bool]:
        """Send ``action`` (the robot's units, through the safety layer); the answering
        (lockstep) or the newest after one control period (period) observation, the reward
        and the termination (from their topics or the task's callable).

        The safety layer: while enable is off or the e-stop is on, the step sends the safe
        action and waits (``held``), then sends the safe action once more in place of
        ``action`` (the policy chose it before the pause); an observation outside
        ``observation_limits`` terminates and sends the safe action. ``last_sent`` is what
        the robot was sent, ``last_changed`` whether it differs from ``action``."""
        c = self.config
        obs = self._obs
        if obs is None:
            raise TopicError('step before reset')
        if self.gate.active:
            self._poll_gate()
        why = self.gate.blocked(time.monotonic()) if self.gate.active else ''
        self.held = bool(why)
        if why:
            self._hold(why)
        sent = self._exchange(self.safety.safe_action if why else action)
        if why:
            self.last_changed = True
        next_obs = self._obs = self.observation()
        if c.reward_function is not None:
            reward, terminated = c.reward_function(obs, sent, next_obs)
        else:
            reward = self._reward_slot.msg.data
            terminated = self._term_slot is not None and self._term_slot.msg.data
        self.limit_violation = self.obs_limits.violation(next_obs)
        if self.limit_violation:
            self.obs_limits.terminations += 1
            self.send_safe()
            terminated = True
        return next_obs, float(reward), bool(terminated)

    def _exchange(self, action) -> np.ndarray:
        """Send ``action`` and wait for its answer, as the mode does (:mod:`.stepping`);
        the action sent."""
        sent = self.stepper.exchange(self, action)
        self.last_step = self.clock.now()
        return sent

    def close(self) -> None:
        """The safe action as the last command (delivered, within ``timeout``), then the
        node and its context go."""
        if self._keeper is not None:
            self._keeper.stop()
        self._guard.release()
        try:
            if self._connected and self.context.ok():
                from rclpy.duration import Duration
                self.send_safe()
                self.publisher.wait_for_all_acked(Duration(seconds=self.config.timeout))
            self.executor.shutdown()
            self.node.destroy_node()
        finally:
            self.context.try_shutdown()
