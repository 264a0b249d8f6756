"""Shared helpers: a short-lived graph node, discovery wait, type import, QoS options."""
from __future__ import annotations

import argparse
import importlib
import os
import time
from contextlib import contextmanager

DEFAULT_SPIN_TIME = float(os.environ.get('ROS2_LITE_SPIN_TIME', '1.5'))
NAMED_WAIT = 5.0


class CliError(Exception):
    """An error reported as ``message`` on stderr with exit status 1 (like ros2cli)."""


def add_spin_time(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        '--spin-time', type=float, default=None, metavar='S',
        help='Seconds to wait for discovery (there is no daemon): lists wait this long '
             f'(default: {DEFAULT_SPIN_TIME}); commands on one named topic, node or service '
             'wait at most this long for it to appear (default: 5)')
    # Accepted for compatibility with ros2cli; there is never a daemon here.
    parser.add_argument('--no-daemon', action='store_true', help=argparse.SUPPRESS)
    parser.add_argument('--use-sim-time', action='store_true', help=argparse.SUPPRESS)


@contextmanager
def graph_node(args=None):
    """An rclpy node on its own context, hidden from `node list` (like ros2cli's _ros2cli_*)."""
    import rclpy
    from rclpy.context import Context

    context = Context()
    rclpy.init(context=context)
    node = None
    try:
        node = rclpy.create_node(
            f'_ros2cli_lite_{os.getpid()}', context=context,
            start_parameter_services=False, enable_rosout=False,
            parameter_overrides=[], automatically_declare_parameters_from_overrides=False)
        if args is not None and getattr(args, 'use_sim_time', False):
            node.set_parameters([rclpy.parameter.Parameter('use_sim_time', value=True)])
        yield node
    finally:
        if node is not None:
            node.destroy_node()
        context.try_shutdown()


def list_wait(args) -> float:
    return DEFAULT_SPIN_TIME if args.spin_time is None else args.spin_time


def named_wait(args) -> float:
    """How long to wait for one named topic/node/service; returns as soon as it is seen.

    Endpoint discovery of a busy process can take a few seconds on a loaded machine."""
    return NAMED_WAIT if args.spin_time is None else args.spin_time


def wait_for_discovery(node, spin_time: float, until=None, settle=None) -> bool:
    """Give discovery ``spin_time`` seconds; stop early once ``until()`` holds.

    ``settle()`` (lists): a snapshot of what is discovered; after ``spin_time`` keep
    waiting while it still changes (up to 3x longer), since a busy machine can need more
    than the nominal time to discover every endpoint (there is no daemon to ask).
    """
    start = time.monotonic()
    deadline = start + spin_time
    last, last_change = None, start
    while True:
        if until is not None and until():
            return True
        now = time.monotonic()
        if settle is not None:
            snap = settle()
            if snap != last:
                last, last_change = snap, now
        if now >= deadline:
            if settle is None or now >= start + 3 * spin_time:
                return until is None
            if last and now - last_change >= min(0.5, spin_time / 2):
                return True
        time.sleep(0.05)


def is_hidden(name: str) -> bool:
    return any(part.startswith('_') for part in name.split('/') if part)


def full_node_name(name: str, namespace: str) -> str:
    return namespace + name if namespace.endswith('/') else f'{namespace}/{name}'


def absolute_name(name: str) -> str:
    """'talker' -> '/talker' (ros2node's get_absolute_node_name)."""
    return name if name.startswith('/') else '/' + name


def split_type(type_name: str, default_kind: str = 'msg') -> tuple[str, str, str]:
    """'pkg/msg/Name' or 'pkg/Name' -> (pkg, kind, Name)."""
    parts = type_name.split('/')
    if len(parts) == 2 and all(parts):
        return parts[0], default_kind, parts[1]
    if len(parts) == 3 and all(parts):
        return parts[0], parts[1], parts[2]
    raise ValueError(type_name)


def get_interface_class(type_name: str, default_kind: str = 'msg'):
    """Import the Python class of e.g. 'rpe_interfaces/msg/Transitions' (importlib, like ros2cli)."""
    try:
        pkg, kind, name = split_type(type_name, default_kind)
        module = importlib.import_module(f'{pkg}.{kind}')
        return getattr(module, name)
    except (ValueError, ImportError, AttributeError):
        raise CliError(f"The passed {'service' if default_kind == 'srv' else 'message'} "
                       'type is invalid')


def topic_types(node, topic: str) -> list[str]:
    for name, types in node.get_topic_names_and_types():
        if name == topic:
            return list(types)
    return []


def expand_topic(node, topic: str) -> str:
    from rclpy.expand_topic_name import expand_topic_name
    try:
        return expand_topic_name(topic, node.get_name(), node.get_namespace())
    except ValueError as e:
        raise CliError(str(e))


# --- QoS options (ros2topic.api.add_qos_arguments / qos_profile_from_short_keys) ---------

def add_qos_arguments(parser: argparse.ArgumentParser, verb: str, default_profile: str) -> None:
    from rclpy.qos import (QoSDurabilityPolicy, QoSHistoryPolicy, QoSPresetProfiles,
                           QoSReliabilityPolicy)
    parser.add_argument(
        '--qos-profile', choices=QoSPresetProfiles.short_keys(), default=default_profile,
        help=f'Quality of service preset profile to {verb} with (default: {default_profile})')
    parser.add_argument(
        '--qos-depth', metavar='N', type=int, default=None,
        help=f'Queue size setting to {verb} with (overrides depth value of --qos-profile option)')
    parser.add_argument(
        '--qos-history', choices=QoSHistoryPolicy.short_keys(), default=None,
        help=f'History of samples setting to {verb} with (overrides history value of '
             '--qos-profile option)')
    parser.add_argument(
        '--qos-reliability', choices=QoSReliabilityPolicy.short_keys(), default=None,
        help=f'Quality of service reliability setting to {verb} with (overrides reliability '
             'value of --qos-profile option, default: compatible profile with running '
             'endpoints)')
    parser.add_argument(
        '--qos-durability', choices=QoSDurabilityPolicy.short_keys(), default=None,
        help=f'Quality of service durability setting to {verb} with (overrides durability '
             'value of --qos-profile option, default: compatible profile with running '
             'endpoints)')


def qos_from_args(args):
    from rclpy.qos import (QoSDurabilityPolicy, QoSHistoryPolicy, QoSPresetProfiles,
                           QoSReliabilityPolicy)
    profile = QoSPresetProfiles.get_from_short_key(args.qos_profile)
    if args.qos_reliability is not None:
        profile.reliability = QoSReliabilityPolicy.get_from_short_key(args.qos_reliability)
    if args.qos_durability is not None:
        profile.durability = QoSDurabilityPolicy.get_from_short_key(args.qos_durability)
    if args.qos_history is not None:
        profile.history = QoSHistoryPolicy.get_from_short_key(args.qos_history)
    if args.qos_depth is not None:
        profile.depth = args.qos_depth
    return profile


def explicit_qos(args) -> bool:
    return any(getattr(args, k) is not None for k in
               ('qos_reliability', 'qos_durability', 'qos_depth', 'qos_history'))


def subscription_qos(node, topic: str, args):
    """ros2cli's echo/hz choice: the given profile, adapted to what the publishers offer."""
    from rclpy.qos import QoSDurabilityPolicy, QoSReliabilityPolicy
    profile = qos_from_args(args)
    if explicit_qos(args):
        return profile
    pubs = node.get_publishers_info_by_topic(topic)
    if not pubs:
        return profile
    reliable = sum(p.qos_profile.reliability == QoSReliabilityPolicy.RELIABLE for p in pubs)
    transient = sum(p.qos_profile.durability == QoSDurabilityPolicy.TRANSIENT_LOCAL for p in pubs)
    if reliable == len(pubs):
        profile.reliability = QoSReliabilityPolicy.RELIABLE
    else:
        if reliable:
            print('Some, but not all, publishers are offering QoSReliabilityPolicy.RELIABLE. '
                  'Falling back to QoSReliabilityPolicy.BEST_EFFORT as it will connect to all '
                  'publishers')
        profile.reliability = QoSReliabilityPolicy.BEST_EFFORT
    if transient == len(pubs):
        profile.durability = QoSDurabilityPolicy.TRANSIENT_LOCAL
    else:
        if transient:
            print('Some, but not all, publishers are offering '
                  'QoSDurabilityPolicy.TRANSIENT_LOCAL. Falling back to '
                  'QoSDurabilityPolicy.VOLATILE as it will connect to all publishers')
        profile.durability = QoSDurabilityPolicy.VOLATILE
    return profile


def spin_until(node, done, timeout: float | None = None) -> None:
    """Spin ``node`` until ``done()`` or ``timeout`` seconds; Ctrl-C ends it quietly."""
    from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor

    executor = SingleThreadedExecutor(context=node.context)
    executor.add_node(node)
    deadline = None if timeout is None else time.monotonic() + timeout
    try:
        while node.context.ok() and not done():
            if deadline is not None and time.monotonic() >= deadline:
                break
            executor.spin_once(timeout_sec=0.1)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        executor.remove_node(node)
