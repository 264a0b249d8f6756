"""``ros2 pkg list|prefix|executables`` (ros2pkg), from the ament index."""
from __future__ import annotations

import os

from ros2_lite._parser import dispatch, verb_parser
from ros2_lite.common import CliError


def get_prefix_path(package: str) -> str | None:
    from ament_index_python import PackageNotFoundError, get_package_prefix
    try:
        return get_package_prefix(package)
    except (PackageNotFoundError, ValueError):
        return None


def get_executable_paths(package: str) -> list[str]:
    """Executable files under ``<prefix>/lib/<package>/`` (ros2pkg.api)."""
    prefix = get_prefix_path(package)
    if prefix is None:
        raise LookupError(package)
    base = os.path.join(prefix, 'lib', package)
    paths = []
    for dirpath, dirnames, filenames in os.walk(base):
        dirnames[:] = sorted(d for d in dirnames if not d.startswith('.'))
        for filename in sorted(filenames):
            path = os.path.join(dirpath, filename)
            if os.access(path, os.X_OK):
                paths.append(path)
    return paths


def package_names() -> list[str]:
    from ament_index_python import get_resources
    return sorted(get_resources('packages'))


def main(argv: list[str]) -> int:
    parser, sub = verb_parser('pkg', 'Various package related sub-commands', {
        'list': 'Output a list of available packages',
        'prefix': 'Output the prefix path of a package',
        'executables': 'Output a list of package specific executables',
    })
    sub['prefix'].add_argument('package_name')
    sub['prefix'].add_argument('--share', action='store_true',
                               help='Show share directory for the package')
    sub['executables'].add_argument('package_name', nargs='?')
    sub['executables'].add_argument('--full-path', action='store_true',
                                    help='Show the full path of each executable')

    def do_list(args):
        for name in package_names():
            print(name)
        return 0

    def do_prefix(args):
        prefix = get_prefix_path(args.package_name)
        if prefix is None:
            raise CliError('Package not found')
        if args.share:
            from ament_index_python import get_package_share_directory
            print(get_package_share_directory(args.package_name))
        else:
            print(prefix)
        return 0

    def do_executables(args):
        packages = [args.package_name] if args.package_name else package_names()
        for package in packages:
            try:
                paths = get_executable_paths(package)
            except LookupError:
                raise CliError('Package not found')
            base = os.path.join(get_prefix_path(package), 'lib', package)
            for path in paths:
                print(path if args.full_path else f'{package} {os.path.relpath(path, base)}')
        return 0

    return dispatch(parser, argv, {'list': do_list, 'prefix': do_prefix,
                                   'executables': do_executables}, 'pkg')
