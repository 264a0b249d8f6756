"""argparse with ros2cli-like prog names and sub-commands."""
from __future__ import annotations

import argparse


class Parser(argparse.ArgumentParser):
    pass


def verb_parser(verb: str, description: str, subcommands: dict[str, str]):
    parser = Parser(prog=f'ros2 {verb}', description=description)
    sub = parser.add_subparsers(dest='subcommand', metavar='Commands', title='Commands')
    parsers = {name: sub.add_parser(name, help=text, description=text,
                                    prog=f'ros2 {verb} {name}')
               for name, text in subcommands.items()}
    return parser, parsers


def dispatch(parser, argv, handlers, verb):
    from ros2_lite.cli import not_available
    if argv and not argv[0].startswith('-') and argv[0] not in handlers:
        return not_available(f'ros2 {verb} {argv[0]}')
    args = parser.parse_args(argv)
    if args.subcommand is None:
        parser.print_help()
        return 0
    return handlers[args.subcommand](args)
