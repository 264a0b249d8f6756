"""``ros2 run [--prefix P] PKG EXE [ARGS...]`` (ros2run): exec ``<prefix>/lib/PKG/EXE``."""
from __future__ import annotations

import argparse
import os
import shlex
import sys

from ros2_lite.common import CliError
from ros2_lite.pkg import get_executable_paths


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog='ros2 run', description='Run a package specific '
                                     'executable')
    parser.add_argument('--prefix', metavar='PREFIX',
                        help='Prefix command, which should go before the executable. Command '
                             'must be wrapped in quotes if it contains spaces (e.g. --prefix '
                             "'gdb -ex run --args').")
    parser.add_argument('package_name', help='Name of the ROS package')
    parser.add_argument('executable_name', help='Name of the executable')
    parser.add_argument('argv', nargs=argparse.REMAINDER,
                        help='Pass arbitrary arguments to the executable')
    args = parser.parse_args(argv)
    try:
        paths = get_executable_paths(args.package_name)
    except LookupError:
        raise CliError(f"Package '{args.package_name}' not found")
    matches = [p for p in paths if os.path.basename(p) == args.executable_name]
    if not matches:
        raise CliError('No executable found')
    if len(matches) > 1:
        raise CliError('Multiple executables found:' + ''.join(f'\n- {p}' for p in matches))
    cmd = [matches[0]] + list(args.argv)
    if args.prefix is not None:
        cmd = shlex.split(args.prefix) + cmd
    sys.stdout.flush()
    sys.stderr.flush()
    try:
        os.execvp(cmd[0], cmd)
    except OSError as e:
        raise CliError(f"Failed to run '{' '.join(cmd)}': {e}")
    return 1  # not reached
