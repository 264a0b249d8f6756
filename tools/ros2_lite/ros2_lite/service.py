"""``ros2 service list|type`` (ros2service)."""
from __future__ import annotations

from ros2_lite._parser import dispatch, verb_parser
from ros2_lite.common import (CliError, add_spin_time, graph_node, is_hidden, list_wait,
                              named_wait, wait_for_discovery)


def _services(node, include_hidden: bool):
    return sorted((name, list(types)) for name, types in node.get_service_names_and_types()
                  if include_hidden or not is_hidden(name))


def do_list(args) -> int:
    with graph_node(args) as node:
        wait_for_discovery(node, list_wait(args), settle=lambda: node.get_service_names_and_types())
        services = _services(node, args.include_hidden_services)
    if args.count_services:
        print(len(services))
        return 0
    for name, types in services:
        print(f"{name} [{', '.join(types)}]" if args.show_types else name)
    return 0


def do_type(args) -> int:
    with graph_node(args) as node:
        def types():
            return [t for n, ts in _services(node, True) if n == args.service_name for t in ts]
        wait_for_discovery(node, named_wait(args), until=types)
        found = types()
    if not found:
        raise CliError(f"Unknown service '{args.service_name}'")
    for t in found:
        print(t)
    return 0


def main(argv: list[str]) -> int:
    parser, sub = verb_parser('service', 'Various service related sub-commands', {
        'list': 'Output a list of available services',
        'type': 'Output a service\'s type',
    })
    p = sub['list']
    add_spin_time(p)
    p.add_argument('-t', '--show-types', action='store_true',
                   help='Additionally show the service type')
    p.add_argument('-c', '--count-services', action='store_true',
                   help='Only display the number of services discovered')
    p.add_argument('--include-hidden-services', action='store_true',
                   help='Consider hidden services as well')
    p = sub['type']
    add_spin_time(p)
    p.add_argument('service_name', help="Name of the ROS service to get type (e.g. '/talker/list_parameters')")
    return dispatch(parser, argv, {'list': do_list, 'type': do_type}, 'service')
