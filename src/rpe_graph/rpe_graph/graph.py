"""Names and QoS of the rpe-ros graph, shared by all nodes.

Topic names are relative, so a whole stack can live in a namespace
(``--ros-args -r __ns:=/robot1``); ``/diagnostics`` is absolute, as ROS tools expect.
"""
import difflib

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

TRANSITIONS = 'transitions'            # rpe_interfaces/msg/Transitions      sim -> replay
POLICY = 'policy'                      # rpe_interfaces/msg/PolicyParameters learner -> sim
PRIORITY_UPDATES = 'priority_updates'  # rpe_interfaces/msg/PriorityUpdate   learner -> replay
SAMPLE_BATCH = 'sample_batch'          # rpe_interfaces/srv/SampleBatch      replay service
FLOW = 'replay/flow'                   # rpe_interfaces/msg/FlowControl      replay -> sims, learner
RECORDER_FLOW = 'recorder/flow'        # rpe_interfaces/msg/FlowControl      recorder -> sims
REPLAY_STATS = 'replay/stats'          # rpe_interfaces/msg/ReplayStats
LEARNER_STATS = 'learner/stats'        # rpe_interfaces/msg/TrainingStats
SIM_STATS = 'sim/stats'                # rpe_interfaces/msg/SimStats
EPISODES = 'episodes'                  # rpe_interfaces/msg/EpisodeStats
EVALUATION = 'evaluation'              # rpe_interfaces/msg/EvaluationResult
DIAGNOSTICS = '/diagnostics'           # diagnostic_msgs/msg/DiagnosticArray
# SimStats.waiting_for of a sim whose robot is held by its safety layer (enable, e-stop):
# a pause the operator chose, which train's watchdog counts as progress, not a stall
SAFETY_HOLD = 'safety hold: '
RECORDER_STATUS = 'recorder/status'    # diagnostic_msgs/msg/DiagnosticArray (1 Hz)
ENV_SPEC = 'env_spec'                  # std_msgs/msg/String (JSON, latched)  sim -> replay, learner

# Experience must not be dropped: reliable, deep queue. KEEP_LAST overwrites the oldest
# sample once ``depth`` are unacknowledged, so the sims never have more than
# MAX_IN_FLIGHT_MESSAGES messages together unreceived by any consumer (their credit
# windows, counted from the consumers' receipts and shared out among the sims, since one
# history holds every sim's messages): the history can always hold everything in flight.
TRANSITIONS_DEPTH = 1000
MAX_IN_FLIGHT_MESSAGES = TRANSITIONS_DEPTH // 2
TRANSITIONS_QOS = QoSProfile(depth=TRANSITIONS_DEPTH, reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.VOLATILE,
                             history=HistoryPolicy.KEEP_LAST)
PRIORITY_QOS = QoSProfile(depth=200, reliability=ReliabilityPolicy.RELIABLE,
                          durability=DurabilityPolicy.VOLATILE)
# Latest value matters, and a late-joining sim must get it at once: latched.
LATCHED_QOS = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
STATS_QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE,
                       durability=DurabilityPolicy.VOLATILE)
# The env's spec (rpe_graph.env_spec): announced once by each sim, latched, so a replay or
# learner started later sizes itself from it without making the env.
ENV_SPEC_QOS = LATCHED_QOS
# Evaluations are rare and must reach the run-directory writer even if it joins late.
EVALUATION_QOS = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE,
                            durability=DurabilityPolicy.TRANSIENT_LOCAL)


# A learner whose loss or weights became non-finite stops with this code (``train``
# stops the run instead of restarting it).
EXIT_DIVERGED = 4


def unknown_name(given, declared, what: str = 'parameter') -> str | None:
    """'unknown parameter env_id (did you mean env?)' for the first name of ``given``
    not in ``declared``, else None."""
    declared = sorted(declared)
    for name in sorted(set(given) - set(declared)):
        # env_id -> env, max_steps -> steps: a declared name the given one extends, else
        # the closest spelling
        close = sorted((d for d in declared if name.startswith(d + '_')
                        or name.endswith('_' + d)), key=len)[-1:] or \
            difflib.get_close_matches(name, declared, n=1, cutoff=0.5)
        hint = f' (did you mean {close[0]}?)' if close else ''
        return f'unknown {what} {name}{hint}'
    return None


def unknown_parameter(node) -> str | None:
    """The line for the first override (``-p NAME:=VALUE``, a parameters file) that
    ``node`` does not declare, else None. rclpy ignores such an override silently, so a
    misspelt name would run with the default."""
    return unknown_name(node._parameter_overrides, node._parameters)


def check_overrides(node) -> None:
    """Refuse overrides ``node`` does not declare: ValueError (exit 2 in graph.run_node)."""
    problem = unknown_parameter(node)
    if problem:
        raise ValueError(problem)


def run_node(label: str, node_class, run=None, on_exit=None, args=None,
             graceful: bool = False) -> int:
    """The lifecycle every rpe-ros node shares; returns the process exit code.

    Builds ``node_class()`` (a ValueError there is a bad parameter: one clear line that
    names it, exit 2; so is an argument rcl cannot parse, and an override of a parameter
    the node does not declare), then ``run(node, executor)`` or spins, until
    SIGINT/SIGTERM (rclpy's handlers shut the context down; a publish that a signal interrupts is not an error), and always
    calls ``on_exit(node)`` (checkpoints, buffer files) before destroying the node.
    A disk error (``rpe_core.disk``) in either is one ERROR line naming the file and what
    is durable, and exit ``EXIT_DISK_ERROR`` (``train`` stops the run, never restarts).

    ``graceful``: SIGINT/SIGTERM call ``node.request_stop()`` instead, with the context
    still up, so ``run`` can finish what it must over the graph before it returns (a sim
    delivers the steps it has in flight); a second signal stops at once. Once stopping,
    signals are ignored: ``on_exit`` runs to its end (the launcher's kill deadline bounds
    it).
    """
    import sys

    from rpe_core.disk import EXIT_DISK_ERROR, DiskError, is_disk_error

    code = 0

    def disk_failed(exc) -> int:
        print(f'{label}: ERROR: {DiskError.of(exc).line()}', file=sys.stderr, flush=True)
        return EXIT_DISK_ERROR

    import rclpy
    from rclpy._rclpy_pybind11 import RCLError
    from rclpy.exceptions import ParameterException
    from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor

    holder = {}
    try:
        if graceful:
            import signal

            from rclpy.signals import SignalHandlerOptions

            rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)

            def request_stop(signum, frame):
                built = holder.get('node')
                if built is None or holder.get('stopping'):
                    raise KeyboardInterrupt
                holder['stopping'] = True
                built.request_stop()
            for sig in (signal.SIGINT, signal.SIGTERM):
                signal.signal(sig, request_stop)
        else:
            rclpy.init(args=args)
    except RCLError as exc:   # e.g. a -p value rcl cannot parse: one line
        print(f'{label}: {exc}', file=sys.stderr)
        return 2
    node = None
    try:
        try:
            built = node_class()
            # Every node refuses an override it does not declare (a misspelt name would
            # run with the default); this catches a node that did not check itself.
            try:
                check_overrides(built)
            except ValueError:
                built.destroy_node()   # built with a default in place of the value given
                raise
            node = holder['node'] = built
        except (ValueError, ParameterException) as exc:   # a bad parameter: one line
            print(f'{label}: {exc}', file=sys.stderr)
            return 2
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        if run is None:
            executor.spin()
        else:
            run(node, executor)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except OSError as exc:
        if not is_disk_error(exc):
            raise
        code = disk_failed(exc)
    except (RCLError, RuntimeError, SystemError) as exc:
        # A signal that lands inside rclpy's C++ (converting a taken message, taking a
        # service response) comes out as pybind11's RuntimeError, or as a SystemError
        # caused by the KeyboardInterrupt; once the signal has shut the context down,
        # neither is an error.
        if rclpy.ok() and not caused_by_interrupt(exc):
            raise
    finally:
        # The final save runs to its end: a SIGINT still pending from the stop (rclpy's
        # handler shuts the context down first, Python's KeyboardInterrupt can land later)
        # or a second signal must not cut it; the launcher's kill deadline bounds it.
        held = hold_signals()
        if node is not None:
            try:
                if on_exit is not None:
                    on_exit(node)
            except OSError as exc:
                if not is_disk_error(exc):
                    raise
                if code != EXIT_DISK_ERROR:   # the same disk error is said once
                    code = disk_failed(exc)
            finally:
                try:
                    node.destroy_node()
                except (RCLError, RuntimeError):
                    # losing the race with the signal's shutdown of the context is no error
                    if rclpy.ok():
                        raise
        rclpy.try_shutdown()
        release_signals(held)
    return code


def caused_by_interrupt(exc: BaseException) -> bool:
    """True when a KeyboardInterrupt is in ``exc``'s chain of causes."""
    seen = set()
    while exc is not None and id(exc) not in seen:
        if isinstance(exc, KeyboardInterrupt):
            return True
        seen.add(id(exc))
        exc = exc.__cause__ or exc.__context__
    return False


def hold_signals() -> dict:
    """Ignore SIGINT and SIGTERM while the process stops; returns the handlers they had
    (for ``release_signals``: a caller that goes on after ``run_node`` gets them back)."""
    import signal
    import threading

    if threading.current_thread() is not threading.main_thread():
        return {}
    return {sig: signal.signal(sig, signal.SIG_IGN) for sig in (signal.SIGINT, signal.SIGTERM)}


def release_signals(held: dict) -> None:
    import signal

    for sig, handler in held.items():
        if handler is not None:     # None: not installed from Python; leave it ignored
            signal.signal(sig, handler)


def publish_sealed(publisher, msg, auth=None) -> None:
    """Publish ``msg`` signed by ``auth`` (an ``rpe_core.transport.auth.Authenticator``)
    when it is keyed; else sealed with its CRC-32 when its type ends with
    ``uint32 checksum`` (Transitions), so a subscriber can tell a corrupted copy from the
    real one; other types are published as they are. (Only types whose serialized size
    rmw computes exactly can be sealed: with an empty sequence of 8-byte elements, Fast
    DDS may leave unwritten bytes after the last field.)"""
    from rclpy.serialization import serialize_message
    from rpe_core.transport import wire

    keyed = auth is not None and auth.keyed
    if hasattr(msg, 'checksum'):
        msg.checksum = 0
    if keyed:
        auth.sign(msg)   # the MAC covers every field: it replaces the CRC
    if keyed or not hasattr(msg, 'checksum'):
        publisher.publish(msg)
        return
    publisher.publish(wire.seal(serialize_message(msg)))


def create_sealed_subscription(node, msg_type, topic, callback, qos, on_corrupt,
                               auth=None, sender_name=None):
    """A raw subscription that checks the checksum before deserializing: a corrupted
    message goes to ``on_corrupt(reason, detail)`` and never reaches ``callback``.
    Unsealed messages (checksum 0: hand-written tools) are passed through. With a keyed
    ``auth``, a message must also carry a valid MAC (from a node whose last name is
    ``sender_name``, when given), else it goes to ``on_corrupt('unauthenticated', ...)``
    and is counted on ``auth``; one stamped with another run's id reaches ``callback``,
    which counts it as foreign and ignores it."""
    from rclpy.serialization import deserialize_message
    from rpe_core.transport import wire

    def checked(msg) -> None:
        # another run's message goes on: the callback counts it as foreign and ignores it
        other_run = auth is not None and auth.run_id and getattr(msg, 'run_id', '') and \
            msg.run_id != auth.run_id
        why = auth.check(msg, sender_name) if auth is not None and not other_run else None
        if why is not None:
            on_corrupt('unauthenticated', why)
            return
        callback(msg)

    if 'checksum' not in msg_type.get_fields_and_field_types():
        return node.create_subscription(msg_type, topic, checked, qos)

    def on_raw(raw: bytes) -> None:
        if wire.checksum_ok(raw) is False:
            on_corrupt('bad_checksum', 'the message is corrupt (CRC-32 mismatch)')
            return
        try:
            msg = deserialize_message(raw, msg_type)
        except Exception as exc:   # noqa: BLE001 - any decode failure is a bad message
            on_corrupt('bad_cdr', f'not a {msg_type.__name__} message ({exc})'[:200])
            return
        checked(msg)
    return node.create_subscription(msg_type, topic, on_raw, qos, raw=True)


def nodes_in_namespace(node, namespace: str) -> list[str]:
    """Names of the nodes ``node`` sees on its domain in ``namespace``, but for itself."""
    own = (node.get_name(), node.get_namespace())
    return sorted(name for name, ns in node.get_node_names_and_namespaces()
                  if ns == namespace and (name, ns) != own)
