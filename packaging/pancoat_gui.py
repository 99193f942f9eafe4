"""Entry script of the desktop bundle (packaging/pancoat.spec): starts ``pancoat gui``.

With no arguments, or a scene file, the bundle opens the GUI; a first argument that
names a subcommand (``run``, ``info``, ...) runs that instead, so the bundle is also a
working ``pancoat`` command.
"""
import argparse
import sys

from pancoat.cli import build_parser, main


def _subcommands() -> set:
    for action in build_parser()._actions:
        if isinstance(action, argparse._SubParsersAction):
            return set(action.choices)
    return set()


if __name__ == "__main__":
    argv = sys.argv[1:]
    if not argv or (argv[0] not in _subcommands() and argv[0] not in ("-h", "--help", "--version")):
        argv = ["gui", *argv]
    sys.exit(main(argv))
