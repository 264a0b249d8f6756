"""The ROS parameters of the rpe-ros nodes: one table per node, declared with descriptors.

A parameter is named as ``rpe-train``'s flag or config key for the same thing (``env``,
``buffer``, ``buffer_size``, ``start_steps``, ``updates_per_step``, ``exploration_noise``,
``checkpoint_every``, ``threads``, ``out``, ...), and its default is read from
``rpe_core.config`` (``TrainConfig()``, ``AgentConfig()``) or from the core class that
owns it, never restated. ``ros2 run rpe_learner_node train`` passes its flags through
these names, and docs/graph.md's parameter tables list them (a test checks the defaults).

``declare(node, table)`` declares each one with a ``ParameterDescriptor``: a description,
an ``IntegerRange``/``FloatingPointRange`` where a range exists, the allowed values of a
string in ``additional_constraints``, and ``read_only`` unless the node reads the value
again while it runs (``live``); a change from outside of anything else, rclpy's
``use_sim_time`` included, is refused and logged (``ChangeGuard``), and of a live one too
without ``allow_param_changes``. A bad value raises ValueError with one line that names
the parameter; ``graph.run_node`` turns that into exit 2. An integer given for a float
parameter (``-p updates_per_step:=1``) is taken as that float.
"""
from __future__ import annotations

import inspect
import sys
from dataclasses import dataclass

import yaml

from rpe_core.transport import wire
from rpe_core.config import ALGORITHMS, BUFFERS, AgentConfig, TrainConfig
from rpe_core.envs import parse_wrapper
from rpe_core.replay import defaults as replay_defaults

from . import graph

INT_MAX = 2**63 - 1
FLOAT_MAX = sys.float_info.max
_TRAIN, _AGENT = TrainConfig(), AgentConfig()


@dataclass(frozen=True)
class Param:
    name: str
    default: object
    description: str
    low: float | None = None          # inclusive range, numbers only
    high: float | None = None
    choices: tuple | None = None      # allowed values of a string
    live: bool = False                # the node reads it again when it changes

    def descriptor(self):
        from rcl_interfaces.msg import (FloatingPointRange, IntegerRange,
                                        ParameterDescriptor)
        d = ParameterDescriptor(name=self.name, description=self.description,
                                read_only=not self.live)
        if self.choices:
            d.additional_constraints = 'one of: ' + ', '.join(self.choices)
        if self.low is not None:
            if isinstance(self.default, bool):
                pass
            elif isinstance(self.default, int):
                d.integer_range = [IntegerRange(from_value=int(self.low),
                                                to_value=int(self.high), step=0)]
            elif isinstance(self.default, float):
                d.floating_point_range = [FloatingPointRange(
                    from_value=float(self.low), to_value=float(self.high), step=0.0)]
        return d

    def range_text(self) -> str:
        hi = 'inf' if self.high in (INT_MAX, FLOAT_MAX) else f'{self.high:g}'
        return f'[{self.low:g}, {hi}]'


def _seconds(name, default, what, low=0.001, live=False):
    return Param(name, float(default), f's {what}', low, 86_400.0, live=live)


def _yaml_text(value) -> str:
    return yaml.safe_dump(list(value) if isinstance(value, tuple) else value,
                          default_flow_style=True).strip()


# How the env is made, as YAML text (a parameter cannot hold a mapping): rpe_core.envs.
ENV_OPTIONS = (
    Param('env_kwargs', _yaml_text(_TRAIN.env_kwargs), 'YAML mapping of the env\'s keyword '
          'arguments, e.g. \'{reset_noise_scale: 0.01}\' (config: env_kwargs)'),
    Param('gym_packages', _yaml_text(_TRAIN.gym_packages), 'YAML list of modules to import '
          'before making the env (config: gym_packages)'),
    Param('wrappers', _yaml_text(_TRAIN.wrappers), 'YAML list of wrappers, e.g. '
          '\'[flatten_observation, time_limit:200]\' (config: wrappers)'),
)


def env_options(values: dict) -> dict:
    """make_env's env_kwargs, gym_packages and wrappers from the ENV_OPTIONS parameters;
    ValueError naming the parameter."""
    out = {}
    for name, want in (('env_kwargs', dict), ('gym_packages', list), ('wrappers', list)):
        try:
            v = yaml.safe_load(values[name])
        except yaml.YAMLError as exc:
            raise ValueError(f'parameter {name}: not YAML ({str(exc).splitlines()[0]})') \
                from None
        v = want() if v is None else v
        if not isinstance(v, want):
            raise ValueError(f'parameter {name}: expected a YAML {want.__name__}, got {v!r}')
        out[name] = tuple(str(x) for x in v) if want is list else v
    for spec in out['wrappers']:
        try:
            parse_wrapper(spec)
        except ValueError as exc:
            raise ValueError(f'parameter wrappers: {exc}') from None
    return out


def env_option_values(config) -> dict:
    """The ENV_OPTIONS parameters of a TrainConfig (for launchers)."""
    return {p.name: _yaml_text(getattr(config, p.name)) for p in ENV_OPTIONS}


# ---------------------------------------------------------------------------- shared
# The run's key (rpe_core.transport.auth): a path, never the key itself, so no argv holds it.
KEY_FILE = Param('key_file', '', 'file with the run\'s key (OUT/run.key, mode 0600): sign '
                 'what this node sends, refuse what is not signed with it; \'\' = '
                 '$RPE_RUN_KEY_FILE, else unkeyed; \'none\' = unkeyed, whatever '
                 '$RPE_RUN_KEY_FILE says')
ALLOW_PARAM_CHANGES = Param('allow_param_changes', False, 'accept live changes of the '
                            'parameters marked changeable at run time (train: '
                            '--allow-param-changes)')

# Sizing from the sims' announced env spec (rpe_graph.env_spec), for a node given no sizes.
SPEC_WAIT = (
    _seconds('spec_wait', 2.0, 'to wait for a sim\'s announced env spec before making the '
             'env in this process', low=0.0),
    _seconds('spec_timeout', 0.0, 'more to wait for an announced spec when this process '
             'cannot make the env; 0 = for ever', low=0.0),
)


# ---------------------------------------------------------------------------- sim
SIM = (
    Param('env', _TRAIN.env, 'Gymnasium id with a Box action space (config: env)'),
    *ENV_OPTIONS,
    Param('seed', _TRAIN.seed, 'seed of the training env and the exploration noise; the '
          'evaluation env uses seed + 100 (config: seed)', 0, INT_MAX),
    Param('exploration_noise', _AGENT.exploration_noise, 'TD3: std of the Gaussian noise added '
          'to actions in [-1, 1] (config: agent.exploration_noise)', 0.0, FLOAT_MAX, live=True),
    Param('start_steps', _TRAIN.start_steps, 'random warm-up steps before acting with the '
          'policy (config: start_steps)', 0, INT_MAX),
    Param('eval_every', _TRAIN.eval_every, 'env steps between evaluations, 0 = never '
          '(config: eval_every)', 0, INT_MAX),
    Param('eval_episodes', _TRAIN.eval_episodes, 'deterministic episodes per evaluation '
          '(config: eval_episodes)', 1, INT_MAX),
    Param('steps', _TRAIN.steps, 'env steps this sim takes, then it stops stepping and stays '
          'on the graph; 0 = never stops (config: steps)', 0, INT_MAX),
    Param('transitions_per_message', 1, 'K: env steps per transitions message', 1, 100_000),
    Param('initial_steps', 0, 'steps already taken (a resumed run); the replay\'s receipts, '
          'when it has some, take precedence', 0, INT_MAX),
    Param('wait_for_replay', True, 'step only once a replay node listens and sends flow'),
    Param('min_subscribers', 1, 'transitions subscribers to wait for (2 with a recorder: the '
          'bag then holds every transition)', 0, 1000),
    _seconds('stats_period', 1.0, 'between sim/stats messages'),
    _seconds('policy_wait_timeout', 30.0, 'to wait for a first policy before an evaluation',
             low=0.0),
    Param('run_id', '', 'accept policies and flow of this run only (\'\' = of every run)'),
    Param('require_recorder', False, 'also pace by, and retain for, the recorder\'s receipts'),
    Param('max_in_flight_messages', graph.MAX_IN_FLIGHT_MESSAGES, 'messages unreceived by a '
          'consumer at most, shared out among the sims it lists (the credit window; the '
          'transitions QoS depth '
          f'{graph.TRANSITIONS_DEPTH} must hold them all)', 1, graph.MAX_IN_FLIGHT_MESSAGES),
    Param('retain_limit', 100_000, 'steps kept for resending, at most', 1, INT_MAX),
    _seconds('resend_after', 5.0, 'a live consumer\'s receipts may stall before a resend'),
    Param('max_abs_value', float(wire.MAX_ABS_VALUE), 'larger |x| in a transition: not sent '
          '(the replay would reject it)', 1.0, FLOAT_MAX),
    KEY_FILE,
    ALLOW_PARAM_CHANGES,
)

# ---------------------------------------------------------------------------- replay
REPLAY = (
    Param('env', '', 'Gymnasium id the transitions must come from (config: env); \'\' = any, '
          'dimensions from obs_dim/act_dim or the first message'),
    Param('obs_dim', 0, 'observation size; 0 = from env (a sim\'s announced spec, else the '
          'env made here), else from the first message', 0, 1_000_000),
    Param('act_dim', 0, 'action size; 0 = as obs_dim', 0, 1_000_000),
    Param('buffer', _TRAIN.buffer, 'replay strategy (config: buffer)', choices=BUFFERS),
    Param('buffer_size', _TRAIN.buffer_size, 'capacity in transitions (config: buffer_size)',
          1, INT_MAX),
    Param('replay', '{}', 'YAML mapping of strategy options, e.g. \'{alpha: 0.7}\' '
          '(config: replay)'),
    Param('seed', _TRAIN.seed, 'seed of the sampling generator (config: seed)', 0, INT_MAX),
    Param('start_steps', _TRAIN.start_steps, 'inserts before sampling starts: the random '
          'warm-up (config: start_steps)', 1, INT_MAX),
    Param('updates_per_step', float(_TRAIN.updates_per_step), 'batches served per insert after '
          'the warm-up (the rate limiter\'s samples per insert); 0 = no limit '
          '(config: updates_per_step)', 0.0, FLOAT_MAX),
    Param('error_buffer', float(replay_defaults.ERROR_BUFFER), 'the rate limiter\'s tolerance, in '
          'batches: how far inserts may run ahead of sampling; >= max(1, updates_per_step)',
          1.0, FLOAT_MAX),
    Param('max_batch_size', int(replay_defaults.MAX_BATCH_SIZE), 'largest batch a request may ask '
          'for', 1, INT_MAX),
    Param('max_abs_value', float(wire.MAX_ABS_VALUE), 'larger |x| in a transition: rejected',
          1.0, FLOAT_MAX),
    Param('run_id', '', 'accept messages of this run only (\'\' = of every run)'),
    _seconds('stats_period', 1.0, 'between replay/stats messages'),
    _seconds('flow_period', 0.5, 'between flow heartbeats (sims detect restarts by them)'),
    _seconds('snapshot_period', 30.0, 'between snapshots to buffer_file; 0 = only at exit',
             low=0.0),
    Param('preload_bag', '', 'rosbag2 directory to load before serving (\'\' = none)'),
    Param('buffer_file', '', '.npz snapshot: restored at start, saved every snapshot_period '
          'and at exit (\'\' = none)'),
    Param('rebuild_bag', '', 'the run\'s bag (its parts BAG-1, ... too): with no intact '
          'buffer_file snapshot, the buffer is rebuilt from it (\'\' = none)'),
    KEY_FILE,
    *SPEC_WAIT,
)

# ---------------------------------------------------------------------------- learner
# Defaults of the config-backed parameters come from ``config`` (a TrainConfig YAML) when
# given, else from TrainConfig(): the parameters then show the effective values.
LEARNER_CONFIG = Param('config', '', 'TrainConfig YAML (rpe-train\'s --config; a run\'s '
                       'config.yaml works); the parameters below override it')
LEARNER = (
    LEARNER_CONFIG,
    Param('algo', _TRAIN.algo, 'td3 or sac (config: algo)', choices=ALGORITHMS),
    Param('buffer', _TRAIN.buffer, 'replay strategy: the learning half, priorities and '
          'losses (config: buffer)', choices=BUFFERS),
    Param('env', _TRAIN.env, 'Gymnasium id: the dimensions of the networks (config: env)'),
    Param('seed', _TRAIN.seed, 'seed of the networks\' initial weights (config: seed)',
          0, INT_MAX),
    Param('device', _AGENT.device, 'cpu, cuda, cuda:N or auto (config: agent.device)'),
    Param('checkpoint_every', _TRAIN.checkpoint_every, 'env steps between checkpoints, counted '
          'by the replay inserts the learner\'s batches were drawn at; 0 = only at exit '
          '(config: checkpoint_every)', 0, INT_MAX, live=True),
    Param('out', '', 'run directory: checkpoints go to OUT/checkpoints/step_<N>/ as rpe-train '
          'writes them (\'\' = no checkpoints)'),
    Param('resume', False, 'continue from the latest checkpoint in out'),
    Param('threads', 1, 'torch CPU threads, pinned; 0 = adaptive (one thread or max_threads, '
          'whichever updates faster now; rpe_core.training.threads)', 0, 1024),
    Param('max_threads', 0, 'the adaptive count\'s ceiling; 0 = the cores this process may '
          'run on', 0, 1024),
    Param('requests_in_flight', 4, 'SampleBatch requests kept outstanding', 1, 256),
    Param('policy_period', 10, 'updates between policy publications', 1, INT_MAX, live=True),
    _seconds('stats_period', 1.0, 'between learner/stats messages'),
    Param('max_updates', 0, 'stop after this many updates (0 = never)', 0, INT_MAX),
    Param('run_id', '', 'stamped on policies and priority updates'),
    _seconds('request_timeout', 60.0, 'before an unanswered sample request is dropped'),
    Param('on_divergence', 'exit', 'a non-finite loss or weight: exit (code 4, train stops '
          'the run) or restore the last good checkpoint (at most max_restores times)',
          choices=('exit', 'restore')),
    Param('max_restores', 3, 'restores after a divergence before the learner exits', 0,
          INT_MAX),
    Param('debug_poison_update', 0, 'testing only: make the actor\'s weights NaN after this '
          'update (0 = never)', 0, INT_MAX),
    KEY_FILE,
    ALLOW_PARAM_CHANGES,
    *SPEC_WAIT,
)


# ---------------------------------------------------------------------------- recorder
def _recorder_table() -> tuple:
    from rpe_core.bags import BagWriter

    writer = {k: v.default for k, v in inspect.signature(BagWriter).parameters.items()}
    return (
        Param('output', '', 'bag directory (\'\' = bags/<YYYYmmdd-HHMMSS> under $RPE_ROS_ROOT, '
              'else under .)'),
        Param('topics', [''], 'topics to record ([] or [\'\']: every rpe_interfaces/* topic and '
              '/diagnostics in this namespace, rediscovered every discovery_period)'),
        Param('max_bag_size', int(writer['max_bag_size']), 'bytes per .mcap file before a split; '
              '0 = no split', 0, INT_MAX),
        Param('compression', writer['compression'], 'MCAP chunk compression',
              choices=('zstd', 'none')),
        Param('chunk_size', int(writer['chunk_size']), 'uncompressed bytes per MCAP chunk',
              1, INT_MAX),
        _seconds('flush_period', 1.0, 'a chunk may stay open before it is flushed (what a '
                 'kill -9 loses at most)'),
        _seconds('discovery_period', 0.25, 'between looks for new topics'),
        Param('queue_depth', 10_000, 'subscription history depth per topic', 1, INT_MAX),
        # The actor is ~290 KB a message and published every few updates: unthrottled, a
        # 1M-step run would record ~30 GB of policies.
        Param('throttle', ['policy:10.0'], 'NAME:SECONDS entries: at most one message per '
              'SECONDS on topics whose last name is NAME, plus the last one at close; '
              'SECONDS <= 0 records every message'),
        Param('run_id', '', 'record only this run\'s transitions (\'\' = of every run)'),
        _seconds('flow_period', 0.25, 'between receipts on recorder/flow'),
        Param('ledger_file', '', 'ledger of this run\'s previous recorder process (its bag '
              'part): this one expects exactly the steps that part lacks (\'\' = none)'),
        KEY_FILE,
    )


def __getattr__(name: str):
    """``RECORDER``, built on first use: it reads the bag writer's defaults, and only the
    recorder needs to import the bag code."""
    if name == 'RECORDER':
        globals()['RECORDER'] = table = _recorder_table()
        return table
    raise AttributeError(f'module {__name__!r} has no attribute {name!r}')


def param(table, name: str) -> Param:
    """Parameter ``name`` of ``table`` (for launchers such as ``train``)."""
    return next(p for p in table if p.name == name)


def default(table, name: str):
    """The default of parameter ``name`` in ``table`` (for launchers such as ``train``)."""
    return param(table, name).default


def _type_name(value) -> str:
    return {bool: 'a boolean', int: 'an integer', float: 'a number', str: 'a string',
            list: 'a list'}.get(type(value), type(value).__name__)


class ChangeGuard:
    """What a running node takes from outside: a change of a ``live`` parameter, and only
    with allow_param_changes. Any other change is refused with a reason: a table's
    read-only parameters (rclpy refuses those first), and rclpy's own ``use_sim_time``,
    which anyone may set and which would stop every timer (flow heartbeats, snapshots,
    statistics, the recorder's flush) until a /clock that never comes. Each refused name is
    logged once, so a flood of requests cannot flood the log; ``refused`` counts them all.
    One per node (``guard_changes``), installed when its first table is declared."""

    def __init__(self, node):
        self.node = node
        self.live: set[str] = set()
        self.allow = False
        self.refused: dict[str, int] = {}
        # pre-set runs before rclpy's own checks (read-only, undeclared): every attempt is
        # seen; on-set runs first among the on-set callbacks (they are kept newest first),
        # so rclpy's TimeSource never sees a refused use_sim_time.
        node.add_pre_set_parameters_callback(self._note)
        node.add_on_set_parameters_callback(self._check)

    def why_refused(self, name: str) -> str | None:
        if name in self.live:
            return None if self.allow else ('live changes are refused (start with '
                                            'allow_param_changes, train --allow-param-changes)')
        if name == 'use_sim_time':
            return 'refused: the node runs on the wall clock, and its timers with it'
        return 'refused: not changeable while the node runs'

    def _note(self, changed):
        for q in changed:
            why = self.why_refused(q.name)
            if why is None:
                continue
            self.refused[q.name] = self.refused.get(q.name, 0) + 1
            if self.refused[q.name] == 1:
                self.node.get_logger().warning(
                    f'refused a change of parameter {q.name} from outside: {why} (further '
                    'refusals of it are not logged)')
        return changed

    def _check(self, changed):
        from rcl_interfaces.msg import SetParametersResult

        # a name the node does not have yet is being declared, not changed
        refused = [(q.name, why) for q in changed if self.node.has_parameter(q.name)
                   and (why := self.why_refused(q.name)) is not None]
        if refused:
            return SetParametersResult(successful=False, reason='; '.join(
                f'{name}: {why}' for name, why in refused))
        return SetParametersResult(successful=True)


def guard_changes(node) -> ChangeGuard:
    """The node's ChangeGuard, installed on first use (every rpe-ros node, through
    ``declare``; a node that declares no table, such as train's monitor, calls it)."""
    guard = getattr(node, '_rpe_change_guard', None)
    if guard is None:
        guard = node._rpe_change_guard = ChangeGuard(node)
    return guard


def declare(node, table, defaults: dict | None = None, complete: bool = True) -> dict:
    """Declare every parameter of ``table`` on ``node``; returns {name: value}, a dict that
    follows later changes of the ``live`` ones. ``defaults`` replaces table defaults.
    ``complete``: these are all of the node's parameters, so an override of any other
    name is refused (``graph.check_overrides``); False for a first part declared on its own."""
    from rclpy.exceptions import ParameterException
    from rclpy.parameter import Parameter

    values = {}
    # Parameter overrides (-p, params files) as rclpy parsed them; an integer for a float
    # parameter is taken as the float (rcl types `1` as INTEGER).
    overrides = node._parameter_overrides
    for p in table:
        value = (defaults or {}).get(p.name, p.default)
        given = overrides.get(p.name)
        if given is not None and isinstance(value, float) and \
                given.type_ == Parameter.Type.INTEGER:
            overrides[p.name] = Parameter(p.name, value=float(given.value))
            given = overrides[p.name]
        try:
            value = node.declare_parameter(p.name, value, p.descriptor()).value
        except ParameterException:
            got = given.value if given is not None else value
            if given is not None and type(got) is not type(value):
                raise ValueError(f'parameter {p.name}: expected {_type_name(value)}, got '
                                 f'{got!r}') from None
            raise ValueError(f'parameter {p.name}: {got!r} is out of range '
                             f'{p.range_text()}') from None
        if p.choices and value not in p.choices:
            raise ValueError(f'parameter {p.name}: {value!r} is not one of '
                             f'{", ".join(p.choices)}')
        values[p.name] = value

    live = {p.name for p in table if p.live}
    guard = guard_changes(node)
    guard.live |= live
    if ALLOW_PARAM_CHANGES.name in values:
        guard.allow = bool(values[ALLOW_PARAM_CHANGES.name])

    def follow(changed):
        for q in changed:
            if q.name in live:
                values[q.name] = q.value
    if live:
        node.add_post_set_parameters_callback(follow)
    if complete:
        graph.check_overrides(node)
    return values
