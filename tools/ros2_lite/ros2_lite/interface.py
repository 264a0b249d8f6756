"""``ros2 interface show|list|package|packages`` (ros2interface), from the ament index.

``show`` prints the .msg/.srv/.action text and expands nested types one tab deeper
without their comments, like Jazzy's ros2interface.
"""
from __future__ import annotations

import os
import re
import sys

from ros2_lite._parser import dispatch, verb_parser
from ros2_lite.common import CliError

PRIMITIVES = {'bool', 'byte', 'char', 'float32', 'float64', 'int8', 'uint8', 'int16', 'uint16',
              'int32', 'uint32', 'int64', 'uint64', 'string', 'wstring', 'time', 'duration'}
SEPARATORS = ('---',)


def interfaces_of(package: str) -> list[str]:
    """'msg/X', 'srv/Y', ... of a package (the rosidl_interfaces resource)."""
    from ament_index_python import get_resource
    try:
        content, _ = get_resource('rosidl_interfaces', package)
    except LookupError:
        return []
    names = set()
    for line in content.splitlines():
        stem, _ = os.path.splitext(line.strip())
        if stem.count('/') == 1:
            names.add(stem)
    return sorted(names)


def interface_packages() -> list[str]:
    from ament_index_python import get_resources
    return sorted(get_resources('rosidl_interfaces'))


def get_interface_path(identifier: str) -> str:
    from ament_index_python import PackageNotFoundError, get_package_share_directory
    parts = identifier.split('/')
    if len(parts) != 3 or not all(parts):
        raise ValueError(f"Invalid name '{identifier}'. Expected three parts separated by '/'")
    pkg, kind, name = parts
    try:
        share = get_package_share_directory(pkg)
    except PackageNotFoundError:
        raise LookupError(f"Unknown package '{pkg}'")
    for ext in (kind, 'idl'):
        path = os.path.join(share, kind, f'{name}.{ext}')
        if os.path.isfile(path):
            return path
    raise LookupError(f"Could not find the interface '{os.path.join(share, kind, name + '.' + kind)}'")


_FIELD = re.compile(r'^\s*([A-Za-z][\w/]*)(<=\d+)?(\[[^\]]*\])?\s+([A-Za-z]\w*)')


def _nested_type(line: str, pkg: str) -> str | None:
    """'pkg/msg/Type' of a field line whose type is a message, else None."""
    code = _strip_comment(line)
    m = _FIELD.match(code)
    if not m:
        return None
    rest = code[m.end():].strip()
    if rest.startswith('='):  # a constant
        return None
    base = m.group(1)
    if base in PRIMITIVES:
        return None
    if '/' in base:
        parts = base.split('/')
        return f'{parts[0]}/msg/{parts[-1]}'
    if base == 'Header':
        return 'std_msgs/msg/Header'
    return f'{pkg}/msg/{base}'


def _strip_comment(line: str) -> str:
    if line.lstrip().startswith('#'):
        return ''
    # a '#' inside a quoted string constant is not a comment
    in_quote = None
    for i, ch in enumerate(line):
        if ch in '"\'' and in_quote in (None, ch):
            in_quote = None if in_quote else ch
        elif ch == '#' and in_quote is None:
            return line[:i].rstrip()
    return line.rstrip()


def render(identifier: str, show_comments: bool = True, nested_comments: bool = False,
           indent: int = 0, out: list[str] | None = None) -> list[str]:
    out = [] if out is None else out
    pkg = identifier.split('/')[0]
    with open(get_interface_path(identifier), encoding='utf-8') as f:
        lines = [line.rstrip() for line in f]
    for text in lines:
        if not show_comments:
            text = _strip_comment(text)
            if not text:
                continue
        out.append(('\t' * indent + text) if text else '')
        nested = None if text.strip() in SEPARATORS else _nested_type(text, pkg)
        if nested:
            render(nested, nested_comments, nested_comments, indent + 1, out)
    return out


def do_show(args) -> int:
    identifier = args.type
    if identifier == '-':
        identifier = sys.stdin.readline().strip()
    try:
        lines = render(identifier, show_comments=not args.no_comments,
                       nested_comments=args.all_comments)
    except (ValueError, LookupError) as e:
        raise CliError(str(e))
    print('\n'.join(lines))
    return 0


def do_list(args) -> int:
    kinds = [k for k, on in (('msg', args.only_msgs), ('srv', args.only_srvs),
                             ('action', args.only_actions)) if on] or ['msg', 'srv', 'action']
    titles = {'msg': 'Messages', 'srv': 'Services', 'action': 'Actions'}
    everything = [(pkg, name) for pkg in interface_packages() for name in interfaces_of(pkg)]
    for kind in kinds:
        print(f'{titles[kind]}:')
        for pkg, name in everything:
            if name.startswith(kind + '/'):
                print(f'    {pkg}/{name}')
    return 0


def do_package(args) -> int:
    names = interfaces_of(args.package_name)
    if not names:
        raise CliError(f"Unknown package '{args.package_name}'")
    for name in names:
        print(f'{args.package_name}/{name}')
    return 0


def do_packages(args) -> int:
    for pkg in interface_packages():
        print(pkg)
    return 0


def main(argv: list[str]) -> int:
    parser, sub = verb_parser('interface', 'Show information about ROS interfaces', {
        'show': 'Output the interface definition',
        'list': 'List all interface types available',
        'package': 'Output a list of available interface types within one package',
        'packages': 'Output a list of packages that provide interfaces',
    })
    p = sub['show']
    p.add_argument('type', help="Show an interface definition (e.g. 'std_msgs/msg/String'). "
                               "Passing '-' reads the argument from stdin.")
    group = p.add_mutually_exclusive_group()
    group.add_argument('--all-comments', action='store_true',
                       help='Show all comments, including for nested interface definitions')
    group.add_argument('--no-comments', action='store_true',
                       help='Show no comments or whitespace')
    p = sub['list']
    p.add_argument('-m', '--only-msgs', action='store_true', help='Print out only the messages')
    p.add_argument('-s', '--only-srvs', action='store_true', help='Print out only the services')
    p.add_argument('-a', '--only-actions', action='store_true', help='Print out only the actions')
    sub['package'].add_argument('package_name', help='Name of the ROS package')
    return dispatch(parser, argv, {'show': do_show, 'list': do_list, 'package': do_package,
                                   'packages': do_packages}, 'interface')
