"""``ros2 param list|get|set|describe|dump`` (ros2param) over a node's rcl_interfaces
parameter services, with ros2param's (Jazzy) arguments and output formats."""
from __future__ import annotations

import re
import sys
import time

from ros2_lite._parser import dispatch, verb_parser
from ros2_lite.common import (CliError, absolute_name, add_spin_time, full_node_name,
                              graph_node, is_hidden, list_wait, named_wait, wait_for_discovery)

# How long one parameter request may take, retries included. There is no daemon, and on a
# loaded machine a server may not have matched our response reader yet.
SERVICE_TIMEOUT = 10.0
RETRY_EVERY = 2.0

TYPE_NAMES = {   # ros2param.api.get_parameter_type_string, by rcl_interfaces ParameterType
    1: 'boolean', 2: 'integer', 3: 'double', 4: 'string', 5: 'byte array',
    6: 'boolean array', 7: 'integer array', 8: 'double array', 9: 'string array',
    0: 'not set',
}

VALUE_LABELS = {   # ros2 param get's label, by ParameterType
    1: 'Boolean value is:', 2: 'Integer value is:', 3: 'Double value is:',
    4: 'String value is:', 5: 'Byte values are:', 6: 'Boolean values are:',
    7: 'Integer values are:', 8: 'Double values are:', 9: 'String values are:',
}


def node_names(node, include_hidden: bool) -> list[str]:
    names = {full_node_name(n, ns) for n, ns in node.get_node_names_and_namespaces()}
    return sorted(n for n in names if include_hidden or not is_hidden(n))


def wait_for_node(node, name: str, args) -> None:
    """Return once ``name`` is on the graph; 'Node not found' (exit 1) after the wait."""
    wait = args.timeout if args.timeout is not None else named_wait(args)
    if not wait_for_discovery(node, wait, until=lambda: name in node_names(node, True)):
        raise CliError('Node not found')


def call(node, srv_type, node_name: str, service: str, request, timeout=SERVICE_TIMEOUT):
    """Call ``<node_name>/<service>``, repeating the request until an answer or ``timeout``
    (Fast DDS drops a response whose reader the server has not matched yet)."""
    from rclpy.executors import SingleThreadedExecutor
    client = node.create_client(srv_type, f'{node_name}/{service}')
    executor = SingleThreadedExecutor(context=node.context)    # the node's own context
    executor.add_node(node)
    try:
        deadline = time.monotonic() + timeout
        if not client.wait_for_service(timeout_sec=timeout):
            raise CliError('Wait for service timed out waiting for parameter services for '
                           f'node {node_name}')
        while time.monotonic() < deadline:
            future = client.call_async(request)
            executor.spin_until_future_complete(
                future, timeout_sec=min(RETRY_EVERY, max(0.0, deadline - time.monotonic())))
            if future.done():
                if future.exception() is not None:
                    raise CliError(f'Exception while calling service of node '
                                   f"'{node_name}': {future.exception()}")
                return future.result()
            client.remove_pending_request(future)
        raise CliError(f"Exception while calling service of node '{node_name}': "
                       f'no response in {timeout:g} s')
    finally:
        executor.remove_node(node)
        executor.shutdown()
        node.destroy_client(client)


def list_parameters(node, node_name: str, prefixes=()) -> list[str]:
    from rcl_interfaces.srv import ListParameters
    response = call(node, ListParameters, node_name, 'list_parameters',
                    ListParameters.Request(prefixes=list(prefixes)))
    return sorted(response.result.names)


def get_parameters(node, node_name: str, names: list[str]) -> list:
    from rcl_interfaces.srv import GetParameters
    return list(call(node, GetParameters, node_name, 'get_parameters',
                     GetParameters.Request(names=names)).values)


def describe_parameters(node, node_name: str, names: list[str]) -> list:
    from rcl_interfaces.srv import DescribeParameters
    return list(call(node, DescribeParameters, node_name, 'describe_parameters',
                     DescribeParameters.Request(names=names)).descriptors)


# ------------------------------------------------------------------------------ verbs
def do_list(args) -> int:
    regex = re.compile(args.filter[0]) if args.filter else None
    with graph_node(args) as node:
        wanted = absolute_name(args.node_name) if args.node_name else None
        if wanted:
            wait_for_node(node, wanted, args)
            names = [wanted]
        else:
            wait_for_discovery(node, list_wait(args),
                               settle=lambda: node_names(node, args.include_hidden_nodes))
            names = node_names(node, args.include_hidden_nodes)
        for name in names:
            try:
                params = list_parameters(node, name, args.param_prefixes)
            except CliError as e:
                if wanted:
                    raise
                print(e, file=sys.stderr)
                continue
            if regex is not None:
                params = [p for p in params if regex.match(p)]
            if not wanted and params:
                print(f'{name}:')
            types = {}
            if args.param_type and params:
                types = {d.name: TYPE_NAMES.get(d.type, str(d.type))
                         for d in describe_parameters(node, name, params)}
            for p in params:
                print(f'  {p} (type: {types.get(p, "not set")})' if args.param_type
                      else f'  {p}')
    return 0


def do_get(args) -> int:
    from rclpy.parameter import parameter_value_to_python
    name = absolute_name(args.node_name)
    with graph_node(args) as node:
        wait_for_node(node, name, args)
        values = get_parameters(node, name, [args.parameter_name])
    if not values:
        raise CliError('Parameter not set')
    pvalue = values[0]
    if pvalue.type == 0:
        label, value = 'Parameter not set.', None
    elif pvalue.type in VALUE_LABELS:
        label, value = VALUE_LABELS[pvalue.type], parameter_value_to_python(pvalue)
    else:
        raise CliError(f"Unknown parameter type '{pvalue.type}'")
    if args.hide_type:
        print(value)
    else:
        print(label if value is None else f'{label} {value}')
    return 0


def do_set(args) -> int:
    from rcl_interfaces.msg import Parameter
    from rcl_interfaces.srv import SetParameters
    from rclpy.parameter import get_parameter_value
    name = absolute_name(args.node_name)
    with graph_node(args) as node:
        wait_for_node(node, name, args)
        parameter = Parameter(name=args.parameter_name,
                              value=get_parameter_value(string_value=args.value))
        results = call(node, SetParameters, name, 'set_parameters',
                       SetParameters.Request(parameters=[parameter])).results
    result = results[0]
    if result.successful:
        print('Set parameter successful' + (f': {result.reason}' if result.reason else ''))
    else:      # ros2param reports a refused value on stderr and still exits 0
        print('Setting parameter failed' + (f': {result.reason}' if result.reason else ''),
              file=sys.stderr)
    return 0


def format_descriptor(d) -> list[str]:
    """ros2param describe's block for one ParameterDescriptor."""
    lines = [f'Parameter name: {d.name}', f'  Type: {TYPE_NAMES.get(d.type, str(d.type))}']
    if d.description:
        lines.append(f'  Description: {d.description}')
    lines.append('  Constraints:')
    if d.read_only:
        lines.append('    Read only: true')
    ranges = list(d.floating_point_range) + list(d.integer_range)
    if ranges:
        r = ranges[0]
        lines += [f'    Min value: {r.from_value}', f'    Max value: {r.to_value}']
        if r.step:
            lines.append(f'    Step: {r.step}')
    if d.additional_constraints:
        lines.append(f'    Additional constraints: {d.additional_constraints}')
    return lines


def do_describe(args) -> int:
    name = absolute_name(args.node_name)
    with graph_node(args) as node:
        wait_for_node(node, name, args)
        descriptors = describe_parameters(node, name, args.parameter_names)
    for d in descriptors:
        print('\n'.join(format_descriptor(d)))
    return 0


def nest(flat: dict) -> dict:
    """{'a.b.c': v} -> {'a': {'b': {'c': v}}}, as ros2param dump writes dotted names."""
    out: dict = {}
    for key, value in flat.items():
        *parents, leaf = key.split('.')
        d = out
        for p in parents:
            d = d.setdefault(p, {})
        d[leaf] = value
    return out


def do_dump(args) -> int:
    import yaml
    from rclpy.parameter import parameter_value_to_python
    name = absolute_name(args.node_name)
    with graph_node(args) as node:
        wait_for_node(node, name, args)
        names = list_parameters(node, name)
        values = get_parameters(node, name, names) if names else []
    params = {pname: parameter_value_to_python(v) for pname, v in zip(names, values)}
    print(yaml.dump({name: {'ros__parameters': nest(params)}}, default_flow_style=False))
    return 0


def add_node_arguments(p, parameter_help: str | None = None, nargs=None) -> None:
    add_spin_time(p)
    p.add_argument('node_name', help='Name of the ROS node')
    p.add_argument('--include-hidden-nodes', action='store_true',
                   help='Consider hidden nodes as well')
    if parameter_help:
        dest = 'parameter_names' if nargs else 'parameter_name'
        p.add_argument(dest, nargs=nargs, help=parameter_help)
    p.add_argument('--timeout', metavar='N', type=float, default=None,
                   help='Wait for N seconds until node becomes available (default: the '
                        '--spin-time of commands on one named node, 5 s)')


def main(argv: list[str]) -> int:
    parser, sub = verb_parser('param', 'Various param related sub-commands', {
        'describe': 'Show descriptive information about declared parameters',
        'dump': 'Show all of the parameters of a node in a YAML file format',
        'get': 'Get parameter',
        'list': 'Output a list of available parameters',
        'set': 'Set parameter',
    })
    p = sub['list']
    add_spin_time(p)
    p.add_argument('node_name', nargs='?', help='Name of the ROS node')
    p.add_argument('--filter', nargs=1, help='Only parameters matching the regex expression '
                   'will be showed. Supports `re` regex syntax.')
    p.add_argument('--include-hidden-nodes', action='store_true',
                   help='Consider hidden nodes as well')
    p.add_argument('--param-prefixes', nargs='+', default=[],
                   help='Only list parameters with the provided prefixes')
    p.add_argument('--param-type', action='store_true',
                   help='Print parameter types with parameter names')
    p.add_argument('--timeout', metavar='N', type=float, default=None,
                   help='With NODE_NAME: wait for N seconds until it becomes available')
    add_node_arguments(sub['get'], 'Name of the parameter')
    sub['get'].add_argument('--hide-type', action='store_true', help='Hide the type information')
    add_node_arguments(sub['set'], 'Name of the parameter')
    sub['set'].add_argument('value', help='Value of the parameter')
    add_node_arguments(sub['describe'], 'Names of the parameters', nargs='+')
    add_node_arguments(sub['dump'])
    return dispatch(parser, argv, {'list': do_list, 'get': do_get, 'set': do_set,
                                   'describe': do_describe, 'dump': do_dump}, 'param')
