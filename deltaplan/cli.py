"""The ``deltaplan`` command line.

Each subcommand lives in its own module under ``deltaplan/commands/`` and exposes
``register(subparsers)``, which adds a parser whose ``func(args) -> int`` runs it; the one line
``deltaplan --help`` shows for it is in :data:`deltaplan.commands.COMMANDS`.  Only the module
of the command being run is imported (none for ``deltaplan --help``): start-up is the cost of
that command's own imports, not of every command's (docs/design-decisions.md).  Errors of
deltaplan (:class:`shared.errors.DeltaplanError`) become one line on stderr and their exit
code; nothing a user can cause ends in a traceback.
"""
from __future__ import annotations

import argparse
import importlib
import re
import sys
from collections.abc import Sequence

from shared.errors import DeltaplanError

from deltaplan.commands import COMMANDS


def chosen_command(argv: Sequence[str]) -> str | None:
    """The subcommand ``argv`` names (its first word that is not an option), None if none does.
    The top-level parser has no option taking a value, so that word is the command."""
    for word in argv:
        if not word.startswith("-"):
            return word if word in COMMANDS else None
    return None


#: the markup of docstrings (rst literals and roles, markdown code and bold) that --help drops
_MARKUP = re.compile(r":[a-z]+:`([^`]*)`|``([^`]*)``|`([^`]*)`|\*\*([^*]*)\*\*")


def plain(text: str | None) -> str | None:
    """``text`` without markup: a command's description may be its module's docstring, which
    is written for the reader of the code (``x``, :func:`f`), and --help shows plain text."""
    if text is None:
        return None
    return _MARKUP.sub(lambda m: next(g for g in m.groups() if g is not None), text)


class _Commands(argparse._SubParsersAction):
    """The subparsers: a command's line of help (and, unless it has its own, the description
    its --help starts with) from :data:`COMMANDS`, both as plain text."""

    def add_parser(self, name: str, **kwargs):
        kwargs.setdefault("help", COMMANDS.get(name))
        kwargs.setdefault("description", kwargs["help"])
        kwargs["help"], kwargs["description"] = plain(kwargs["help"]), plain(kwargs["description"])
        return super().add_parser(name, **kwargs)


class _Version(argparse.Action):
    """``--version`` / ``-V``: print ``deltaplan <version>`` and exit 0; the version is looked up
    only then (:func:`shared.version.package_version`)."""

    def __init__(self, option_strings: Sequence[str], dest: str, **kwargs) -> None:
        super().__init__(option_strings, dest, nargs=0, default=argparse.SUPPRESS,
                         help="print the version of deltaplan and exit")

    def __call__(self, parser, namespace, values, option_string=None) -> None:
        from shared.version import package_version
        print(f"deltaplan {package_version()}")
        parser.exit()


def module_name(command: str) -> str:
    """The module of ``command`` under ``deltaplan/commands/`` (``plc-check``: ``plc_check``)."""
    return command.replace("-", "_")


def build_parser(command: str | None = None, *, every: bool = False) -> argparse.ArgumentParser:
    """The parser: the options of ``command`` (its module imported; ``every=True``: of every
    command), every other command a name with its line of help."""
    parser = argparse.ArgumentParser(
        prog="deltaplan",
        description="Trajectory planner for the 5-axis hybrid Delta robot RL5-1450.")
    parser.add_argument("-V", "--version", action=_Version)
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", action=_Commands)
    for name in COMMANDS:
        if every or name == command:
            importlib.import_module(f"deltaplan.commands.{module_name(name)}").register(sub)
        else:
            sub.add_parser(name, add_help=False)
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    parser = build_parser(chosen_command(argv))
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        return int(args.func(args) or 0)
    except DeltaplanError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return exc.exit_code
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
