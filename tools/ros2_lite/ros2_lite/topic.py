"""``ros2 topic list|info|type|echo|hz|pub`` (ros2topic), for any type on the graph."""
from __future__ import annotations

import math
import sys
import time

from ros2_lite._parser import dispatch, verb_parser
from ros2_lite.common import (CliError, add_qos_arguments, add_spin_time, expand_topic,
                              get_interface_class, graph_node, is_hidden, list_wait, named_wait,
                              qos_from_args,
                              spin_until, subscription_qos, topic_types, wait_for_discovery)

DEFAULT_TRUNCATE_LENGTH = 128
DEFAULT_WINDOW_SIZE = 10000
# rmw's node name for an endpoint whose participant's node list has not arrived yet
UNKNOWN_NODE_NAME = '_NODE_NAME_UNKNOWN_'


def _non_negative_int(text: str) -> int:
    import argparse
    try:
        value = int(text)
    except ValueError:
        value = -1
    if value < 0:
        raise argparse.ArgumentTypeError('value must be non-negative integer')
    return value


def _positive_float(text: str) -> float:
    import argparse
    try:
        value = float(text)
    except ValueError:
        value = -1.0
    if value <= 0:
        raise argparse.ArgumentTypeError('value must be a positive float')
    return value


def _names_and_types(node, include_hidden: bool):
    return sorted((name, list(types)) for name, types in node.get_topic_names_and_types()
                  if include_hidden or not is_hidden(name))


def _resolve_type(node, topic: str, type_name: str | None, wait: float):
    """The message class of ``topic``: given, or the graph's type once discovered."""
    if type_name is not None:
        return get_interface_class(type_name)
    wait_for_discovery(node, wait, until=lambda: topic_types(node, topic))
    types = topic_types(node, topic)
    if not types:
        return None
    if len(types) > 1:
        raise CliError(f"Cannot echo topic '{topic}', as it contains more than one type: "
                       f"[{', '.join(types)}]")
    return get_interface_class(types[0])


# --- list / info / type -------------------------------------------------------------

def do_list(args) -> int:
    with graph_node(args) as node:
        wait_for_discovery(node, list_wait(args), settle=lambda: node.get_topic_names_and_types())
        topics = _names_and_types(node, args.include_hidden_topics)
        counts = {name: (node.count_publishers(name), node.count_subscribers(name))
                  for name, _ in topics}
    if args.count_topics:
        print(len(topics))
        return 0
    if args.verbose:
        for is_pub in (True, False):
            print('\n' + ('Published' if is_pub else 'Subscribed') + ' topics:')
            for name, types in topics:
                cnt = counts[name][0 if is_pub else 1]
                if cnt:
                    kind = 'publisher' if is_pub else 'subscriber'
                    print(f" * {name} [{', '.join(types)}] {cnt} {kind}{'s' if cnt > 1 else ''}")
        return 0
    for name, types in topics:
        print(f"{name} [{', '.join(types)}]" if args.show_types else name)
    return 0


def do_info(args) -> int:
    with graph_node(args) as node:
        topic = expand_topic(node, args.topic_name)
        wait_for_discovery(node, named_wait(args), until=lambda: topic_types(node, topic))
        # endpoints can show up one after the other: settle briefly once the topic is known
        wait_for_discovery(node, min(0.3, named_wait(args)))
        types = topic_types(node, topic)
        if not types:
            raise CliError(f"Unknown topic '{args.topic_name}'")
        if args.verbose:
            # DDS can report an endpoint before its participant's node names arrive
            # (rmw then says _NODE_NAME_UNKNOWN_): wait for the names too.
            wait_for_discovery(node, named_wait(args),
                               until=lambda: _endpoint_names_known(node, topic))
        end = '\n\n' if args.verbose else '\n'
        print('Type: %s' % (types[0] if len(types) == 1 else types), end=end)
        print('Publisher count: %d' % node.count_publishers(topic), end=end)
        if args.verbose:
            for info in node.get_publishers_info_by_topic(topic):
                print(info, end=end)
        print('Subscription count: %d' % node.count_subscribers(topic), end=end)
        if args.verbose:
            for info in node.get_subscriptions_info_by_topic(topic):
                print(info, end=end)
    return 0


def _endpoint_names_known(node, topic: str) -> bool:
    infos = (node.get_publishers_info_by_topic(topic)
             + node.get_subscriptions_info_by_topic(topic))
    return all(i.node_name != UNKNOWN_NODE_NAME for i in infos)


def do_type(args) -> int:
    with graph_node(args) as node:
        topic = expand_topic(node, args.topic_name)
        wait_for_discovery(node, named_wait(args), until=lambda: topic_types(node, topic))
        types = topic_types(node, topic)
    if not types:
        raise CliError(f"Unknown topic '{args.topic_name}'")
    for t in types:
        print(t)
    return 0


# --- echo ---------------------------------------------------------------------------

def do_echo(args) -> int:
    from ros2_lite.convert import is_message, message_to_csv, message_to_yaml

    fields = None
    if args.field is not None:
        fields = [f for f in args.field.split('.') if f]
        if not fields:
            raise CliError(f"Invalid field value '{args.field}'")
    truncate_length = None if args.full_length else args.truncate_length
    filter_fn = None
    if args.filter_expr:
        code = compile(args.filter_expr, '<filter>', 'eval')
        filter_fn = lambda m: eval(code, {}, {'m': m})  # noqa: E731  (ros2cli semantics)
    state = {'received': 0, 'done': False}

    def callback(msg):
        sub = msg
        if fields is not None:
            for f in fields:
                try:
                    sub = getattr(sub, f)
                except AttributeError as ex:
                    raise CliError(f"Invalid field '{'.'.join(fields)}': {ex}")
        if filter_fn is not None and not filter_fn(sub):
            return
        state['received'] += 1
        if args.once or (args.count is not None and state['received'] >= args.count):
            state['done'] = True
        if args.raw or not is_message(sub):
            print(sub, end='\n---\n')
        elif args.csv:
            print(message_to_csv(sub, truncate_length=truncate_length, no_arr=args.no_arr,
                                 no_str=args.no_str))
        else:
            print(message_to_yaml(sub, truncate_length=truncate_length, no_arr=args.no_arr,
                                  no_str=args.no_str, flow_style=args.flow_style), end='---\n')
        sys.stdout.flush()

    with graph_node(args) as node:
        topic = expand_topic(node, args.topic_name)
        msg_class = _resolve_type(node, topic, args.message_type, named_wait(args))
        if msg_class is None:
            raise CliError('Could not determine the type for the passed topic')
        qos = subscription_qos(node, topic, args)
        node.create_subscription(msg_class, topic, callback, qos, raw=args.raw)
        spin_until(node, lambda: state['done'], timeout=args.timeout)
    return 0


# --- hz -----------------------------------------------------------------------------

class _Hz:
    """ros2topic's ROSTopicHz for one topic: intervals between arrivals, in nanoseconds."""

    def __init__(self, node, window_size: int, use_wtime: bool):
        self.clock = node.get_clock()
        self.use_wtime = use_wtime
        self.window_size = window_size
        self.msg_t0 = -1
        self.msg_tn = 0
        self.times: list[int] = []
        self.last_printed_tn = 0

    def now_ns(self) -> int:
        return time.time_ns() if self.use_wtime else self.clock.now().nanoseconds

    def callback(self, _msg):
        curr = self.now_ns()
        if curr == 0:
            if self.times:
                print('time has reset, resetting counters')
                self.times = []
            return
        if self.msg_t0 < 0 or self.msg_t0 > curr:
            self.msg_t0 = self.msg_tn = curr
            self.times = []
        else:
            self.times.append(curr - self.msg_tn)
            self.msg_tn = curr
        if len(self.times) > self.window_size:
            self.times.pop(0)

    def get_hz(self):
        if not self.times:
            return None
        if self.last_printed_tn == 0:
            self.last_printed_tn = self.msg_tn
            return None
        if self.msg_tn < self.last_printed_tn + 1e9:
            return None
        n = len(self.times)
        mean = sum(self.times) / n
        rate = 1.0 / mean if mean > 0.0 else 0
        std_dev = math.sqrt(sum((x - mean) ** 2 for x in self.times) / n)
        self.last_printed_tn = self.msg_tn
        return rate, min(self.times), max(self.times), std_dev, n

    def print_hz(self) -> bool:
        ret = self.get_hz()
        if ret is None:
            return False
        rate, min_delta, max_delta, std_dev, window = ret
        print('average rate: %.3f\n\tmin: %.3fs max: %.3fs std dev: %.5fs window: %s'
              % (rate * 1e9, min_delta * 1e-9, max_delta * 1e-9, std_dev * 1e-9, window))
        sys.stdout.flush()
        return True


def do_hz(args) -> int:
    filter_fn = None
    if args.filter_expr:
        code = compile(args.filter_expr, '<filter>', 'eval')
        filter_fn = lambda m: eval(code, {}, {'m': m})  # noqa: E731
    deadline = None if args.timeout is None else time.monotonic() + args.timeout
    with graph_node(args) as node:
        topic = expand_topic(node, args.topic_name)
        msg_class = None
        warned = False
        while msg_class is None:  # like ros2cli: wait until the topic is published
            wait = named_wait(args)
            if deadline is not None:
                wait = min(wait, max(0.0, deadline - time.monotonic()))
            msg_class = _resolve_type(node, topic, None, wait)
            if msg_class is None:
                if not warned:
                    print(f'WARNING: topic [{topic}] does not appear to be published yet')
                    sys.stdout.flush()
                    warned = True
                if deadline is not None and time.monotonic() >= deadline:
                    return 0
        hz = _Hz(node, args.window_size, args.use_wtime)

        def callback(msg):
            if filter_fn is None or filter_fn(msg):
                hz.callback(msg)

        node.create_subscription(msg_class, topic, callback, subscription_qos(node, topic, args))
        printed = 0

        def done():
            nonlocal printed
            printed += hz.print_hz()
            return args.count is not None and printed >= args.count

        remaining = None if deadline is None else max(0.0, deadline - time.monotonic())
        spin_until(node, done, timeout=remaining)
    return 0


# --- pub ----------------------------------------------------------------------------

def _set_fields(msg, values: dict) -> None:
    """Set message fields from a dict (rosidl_runtime_py.set_message_fields, simplified)."""
    for name, value in values.items():
        if name not in msg.get_fields_and_field_types():
            raise CliError(f"Failed to populate field: '{type(msg).__name__}' object has no "
                           f"attribute '{name}'")
        current = getattr(msg, name)
        if isinstance(value, dict) and hasattr(current, 'get_fields_and_field_types'):
            _set_fields(current, value)
            continue
        field_type = msg.get_fields_and_field_types()[name]
        if isinstance(value, list) and '/' in field_type:
            item_type = field_type.split('<', 1)[-1].rstrip('>').split('[')[0]
            item_class = get_interface_class(item_type)
            items = []
            for v in value:
                item = item_class()
                _set_fields(item, v)
                items.append(item)
            value = items
        try:
            setattr(msg, name, value)
        except (AssertionError, TypeError, ValueError) as e:
            raise CliError(f"Failed to populate field '{name}': {e}")


def do_pub(args) -> int:
    import yaml
    msg_class = get_interface_class(args.message_type)
    msg = msg_class()
    values = yaml.safe_load(args.values) if args.values else {}
    if values is None:
        values = {}
    if not isinstance(values, dict):
        raise CliError('The passed value needs to be a dictionary in YAML format')
    _set_fields(msg, values)
    times = 1 if args.once else args.times
    with graph_node(args) as node:
        topic = expand_topic(node, args.topic_name)
        qos = qos_from_args(args)
        publisher = node.create_publisher(msg_class, topic, qos)
        # like ros2cli: wait for N matching subscriptions (default 1 with --once/--times)
        wanted = args.wait_matching_subscriptions
        if wanted is None:
            wanted = 1 if times else 0
        if wanted and publisher.get_subscription_count() < wanted:
            print(f'Waiting for at least {wanted} matching subscription(s)...')
            sys.stdout.flush()
            while node.context.ok() and publisher.get_subscription_count() < wanted:
                time.sleep(0.05)
        print('publisher: beginning loop')
        sent = 0
        period = 1.0 / args.rate
        next_t = time.monotonic()
        try:
            while node.context.ok() and (times == 0 or sent < times):
                if hasattr(msg, 'header') and args.auto_stamp:
                    msg.header.stamp = node.get_clock().now().to_msg()
                publisher.publish(msg)
                sent += 1
                print(f'publishing #{sent}: {msg}\n')
                sys.stdout.flush()
                next_t += period
                if times == 0 or sent < times:
                    time.sleep(max(0.0, next_t - time.monotonic()))
            if args.keep_alive:
                time.sleep(args.keep_alive)
        except KeyboardInterrupt:
            pass
    return 0


def main(argv: list[str]) -> int:
    parser, sub = verb_parser('topic', 'Various topic related sub-commands', {
        'list': 'Output a list of available topics',
        'info': 'Print information about a topic',
        'type': 'Print a topic\'s type',
        'echo': 'Output messages from a topic',
        'hz': 'Print the average publishing rate to screen',
        'pub': 'Publish a message to a topic',
    })
    p = sub['list']
    add_spin_time(p)
    p.add_argument('-t', '--show-types', action='store_true',
                   help='Additionally show the topic type')
    p.add_argument('-c', '--count-topics', action='store_true',
                   help='Only display the number of topics discovered')
    p.add_argument('--include-hidden-topics', action='store_true',
                   help='Consider hidden topics as well')
    p.add_argument('-v', '--verbose', action='store_true',
                   help='List full details about each topic')

    p = sub['info']
    add_spin_time(p)
    p.add_argument('topic_name', help="Name of the ROS topic to get info (e.g. '/chatter')")
    p.add_argument('-v', '--verbose', action='store_true',
                   help='Prints detailed information like the node name, node namespace, '
                        'topic type, GUID and QoS Profile of the publishers and subscribers '
                        'to this topic')

    p = sub['type']
    add_spin_time(p)
    p.add_argument('topic_name', help="Name of the ROS topic to get type (e.g. '/chatter')")

    p = sub['echo']
    add_spin_time(p)
    p.add_argument('topic_name', help="Name of the ROS topic to listen to (e.g. '/chatter')")
    p.add_argument('message_type', nargs='?',
                   help="Type of the ROS message (e.g. 'std_msgs/msg/String')")
    add_qos_arguments(p, 'subscribe', 'sensor_data')
    p.add_argument('--csv', action='store_true',
                   help='Output all recursive fields separated by commas (e.g. for plotting)')
    p.add_argument('--field', type=str, default=None,
                   help="Echo a selected field of a message. Use '.' to select sub-fields.")
    p.add_argument('--full-length', '-f', action='store_true',
                   help="Output all elements for arrays, bytes, and string with a length > "
                        "'--truncate-length', by default they are truncated after "
                        "'--truncate-length' elements with '...'")
    p.add_argument('--truncate-length', '-l', type=_non_negative_int,
                   default=DEFAULT_TRUNCATE_LENGTH,
                   help='The length to truncate arrays, bytes, and string to (default: %d)'
                        % DEFAULT_TRUNCATE_LENGTH)
    p.add_argument('--no-arr', action='store_true', help="Don't print array fields of messages")
    p.add_argument('--no-str', action='store_true', help="Don't print string fields of messages")
    p.add_argument('--flow-style', action='store_true',
                   help='Print collections in the block style (not available with csv format)')
    p.add_argument('--no-lost-messages', action='store_true', help=argparse_suppress())
    p.add_argument('--raw', action='store_true', help='Echo the raw binary representation')
    p.add_argument('--filter', dest='filter_expr',
                   help='Python expression to filter messages that are printed. Expression '
                        'can use Python builtins as well as m (the message).')
    p.add_argument('--once', action='store_true',
                   help='Print the first message received and then exit.')
    p.add_argument('--count', metavar='N', type=int, default=None,
                   help='(ros2_lite) Exit after printing N messages.')
    p.add_argument('--timeout', metavar='N', type=_positive_float, default=None,
                   help='Set a timeout in seconds for waiting')

    p = sub['hz']
    add_spin_time(p)
    p.add_argument('topic_name', help="Name of the ROS topic to listen to (e.g. '/chatter')")
    p.add_argument('--window', '-w', dest='window_size', type=_non_negative_int,
                   default=DEFAULT_WINDOW_SIZE, metavar='WINDOW',
                   help='window size, in # of messages, for calculating rate '
                        '(default: %d)' % DEFAULT_WINDOW_SIZE)
    p.add_argument('--filter', dest='filter_expr', default=None, metavar='EXPR',
                   help='only measure messages matching the specified Python expression')
    p.add_argument('--wall-time', dest='use_wtime', default=False, action='store_true',
                   help='calculates rate using wall time which can be helpful when clock is '
                        'not published during simulation')
    add_qos_arguments(p, 'subscribe', 'sensor_data')
    p.add_argument('--count', '-n', metavar='N', type=int, default=None,
                   help='(ros2_lite) Exit after printing N rate reports.')
    p.add_argument('--timeout', metavar='S', type=_positive_float, default=None,
                   help='(ros2_lite) Exit after S seconds.')

    p = sub['pub']
    add_spin_time(p)
    p.add_argument('topic_name', help="Name of the ROS topic to publish to (e.g. '/chatter')")
    p.add_argument('message_type', help="Type of the ROS message (e.g. 'std_msgs/String')")
    p.add_argument('values', nargs='?', default='{}',
                   help='Values to fill the message with in YAML format (e.g. '
                        '\'data: Hello World\'), otherwise the message will be published with '
                        'default values')
    p.add_argument('-r', '--rate', metavar='N', type=_positive_float, default=1.0,
                   help='Publishing rate in Hz (default: 1)')
    p.add_argument('-1', '--once', action='store_true', help='Publish one message and exit')
    p.add_argument('-t', '--times', type=_non_negative_int, default=0,
                   help='Publish this number of times and then exit')
    p.add_argument('-w', '--wait-matching-subscriptions', type=_non_negative_int, default=None,
                   help='Wait until finding the specified number of matching subscriptions. '
                        'Defaults to 1 when using "-1"/"--once"/"--times", otherwise 0')
    p.add_argument('--keep-alive', metavar='N', type=_positive_float, default=0.1,
                   help='Keep publishing node alive for N seconds after the last msg')
    p.add_argument('--auto-stamp', action='store_true',
                   help="(ros2_lite) Set header.stamp to now before each publication")
    add_qos_arguments(p, 'publish', 'default')

    return dispatch(parser, argv, {'list': do_list, 'info': do_info, 'type': do_type,
                                   'echo': do_echo, 'hz': do_hz, 'pub': do_pub}, 'topic')


def argparse_suppress():
    import argparse
    return argparse.SUPPRESS
