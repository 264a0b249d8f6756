"""``ros2 node list|info`` (ros2node)."""
from __future__ import annotations

from ros2_lite._parser import dispatch, verb_parser
from ros2_lite.common import (CliError, absolute_name, add_spin_time, full_node_name,
                              graph_node, is_hidden, list_wait, named_wait, wait_for_discovery)


def _nodes(node, include_hidden: bool) -> list[tuple[str, str, str]]:
    found = [(full_node_name(n, ns), n, ns) for n, ns in node.get_node_names_and_namespaces()]
    return sorted(f for f in found if include_hidden or not is_hidden(f[0]))


def do_list(args) -> int:
    with graph_node(args) as node:
        wait_for_discovery(node, list_wait(args), settle=lambda: node.get_node_names_and_namespaces())
        nodes = _nodes(node, args.all)
    if args.count_nodes:
        print(len(nodes))
        return 0
    names = [full for full, _, _ in nodes]
    if len(set(names)) != len(names):
        print('WARNING: Be aware that there are nodes in the graph that share an exact name, '
              'which can have unintended side effects.', file=__import__('sys').stderr)
    for full in names:
        print(full)
    return 0


def do_info(args) -> int:
    with graph_node(args) as node:
        target = absolute_name(args.node_name)
        wait_for_discovery(node, named_wait(args),
                           until=lambda: any(f == target for f, _, _ in _nodes(node, True)))
        matches = [(n, ns) for f, n, ns in _nodes(node, True) if f == target]
        if not matches:
            raise CliError(f'Unable to find node \'{args.node_name}\'')
        name, ns = matches[0]

        def show(title, items):
            print(f'  {title}:')
            shown = [f"    {topic}: {', '.join(types)}" for topic, types in sorted(items)
                     if args.include_hidden or not is_hidden(topic)]
            print(*shown, sep='\n')  # an empty section prints an empty line, like ros2node

        print(target)
        show('Subscribers', node.get_subscriber_names_and_types_by_node(name, ns))
        show('Publishers', node.get_publisher_names_and_types_by_node(name, ns))
        show('Service Servers', node.get_service_names_and_types_by_node(name, ns))
        show('Service Clients', node.get_client_names_and_types_by_node(name, ns))
        print('  Action Servers:\n')
        print('  Action Clients:\n')
    return 0


def main(argv: list[str]) -> int:
    parser, sub = verb_parser('node', 'Various node related sub-commands', {
        'list': 'Output a list of available nodes',
        'info': 'Output information about a node',
    })
    p = sub['list']
    add_spin_time(p)
    p.add_argument('-a', '--all', action='store_true',
                   help='Display all nodes even hidden ones')
    p.add_argument('-c', '--count-nodes', action='store_true',
                   help='Only display the number of nodes discovered')
    p = sub['info']
    add_spin_time(p)
    p.add_argument('node_name', help='Node name to request information')
    p.add_argument('--include-hidden', action='store_true',
                   help='Display hidden topics, services, and actions as well')
    return dispatch(parser, argv, {'list': do_list, 'info': do_info}, 'node')
