"""The ``ad`` program: its parser, built from the core commands and the plugins', and ``main``.

Every command has its line in ``ad --help``, but only the command on the command line gets its
arguments (and imports its code). A core command's command line reads no entry points at all,
so ``ad ping`` and ``ad alive`` start as fast as a zenoh session allows.
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
from collections.abc import Sequence
from typing import NoReturn

from ..errors import ADError, MissingExtra
from ..extras import EXTRAS
from .command import Command, plugin_commands
from .core import CORE_COMMANDS, CORE_NAMES
from .failure import EXIT_CODES, INTERRUPTED, USAGE, report_error
from .skills import cmd_activate


class _CommandLines(argparse.HelpFormatter):
    """One line per command however long its help: ``ad --help`` is a list to scan."""

    def __init__(self, prog: str) -> None:
        super().__init__(prog)
        self._max_help_position = 32  # however narrow the terminal: lines may run past it, not wrap

    def add_argument(self, action: argparse.Action) -> None:
        super().add_argument(action)
        # argparse measures the commands at their parent's indent, one step short of where
        # they are printed, and so would put the help of the longest one on a line of its own.
        if isinstance(action, argparse._SubParsersAction):
            longest = max((len(name) for name in action.choices), default=0)
            self._action_max_length = max(self._action_max_length,
                                          longest + self._current_indent + self._indent_increment)

    def _split_lines(self, text: str, width: int) -> list[str]:
        return text.splitlines() or [""]


class _Parser(argparse.ArgumentParser):
    """The top-level parser, whose usage (printed on every error) lists every command."""

    commands: tuple[Command, ...] = ()

    def error(self, message: str) -> NoReturn:
        if "--json" in sys.argv[1:]:  # a script asked for JSON: a usage error is one JSON object too
            print(json.dumps({"error": f"{self.prog}: {message}", "hint": f"see `{self.prog} --help`",
                              "exit": USAGE}), file=sys.stderr)
            sys.exit(USAGE)
        super().error(message)

    def format_usage(self) -> str:
        width = max((len(c.name) for c in self.commands), default=0)
        listing = "".join(f"  {c.name:<{width}}  {c.help}\n" for c in self.commands)
        return super().format_usage() + (f"commands (`ad COMMAND --help` for one):\n{listing}" if listing else "")


def command_name(argv: Sequence[str]) -> str | None:
    """The subcommand named on a command line (the first word that is not an option)."""
    return next((a for a in argv if not a.startswith("-")), None)


def all_commands(*, plugins: bool = True) -> tuple[Command, ...]:
    """The core commands, then the installed plugins' (problems with those go to stderr)."""
    if not plugins:
        return CORE_COMMANDS
    found = plugin_commands(CORE_NAMES)
    for problem in found.problems:
        print(f"ad: {problem}", file=sys.stderr)
    return (*CORE_COMMANDS, *found.commands)


def build_parser(command: str | None = None, *, plugins: bool = True,
                 every: bool = False) -> argparse.ArgumentParser:
    """The ``ad`` parser with a line for every command, and the arguments of ``command`` only
    (with ``every``, of every command: what shell completion is made from).

    Without ``plugins``, the core commands alone (no entry point is read)."""
    from .. import __version__

    parser = _Parser(prog="ad", description="AD architecture skill servers over zenoh", formatter_class=_CommandLines,
                     epilog=EXIT_CODES + "; with --json an error is one JSON object {error, hint, exit} on stderr, "
                     "and a long command (demo, train, figures, teach) ends with one JSON object on stdout, "
                     "its progress lines on stderr only on a terminal")
    parser.add_argument("-v", "--verbose", action="store_true", help="debug logging")
    parser.add_argument("--version", action="version", version=f"ad {__version__}")
    # What a command that describes the program itself (shell completion) builds on; passed down
    # rather than imported, so that the commands never import the program.
    parser.set_defaults(every_command_parser=lambda: build_parser(every=True))
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND", title="commands")
    parser.commands = all_commands(plugins=plugins)
    for each in parser.commands:
        command_parser = sub.add_parser(each.name, help=each.help, description=each.help)
        if each.name == command:
            each.add_arguments(command_parser)
        elif every:
            try:
                each.add_arguments(command_parser)
            except (ADError, ModuleNotFoundError) as exc:  # its name completes, its options cannot
                print(f"ad: the options of `ad {each.name}` are left out: {exc}", file=sys.stderr)
    return parser


def _missing_extra(exc: ModuleNotFoundError, command: str | None) -> MissingExtra | None:
    """The error to print for an optional module that something imported without ``require``."""
    top = (exc.name or "").split(".")[0]
    return MissingExtra(EXTRAS[top], top, f"`ad {command}`") if exc.name == top and top in EXTRAS else None


def parser_for(argv: Sequence[str]) -> argparse.ArgumentParser:
    """The parser for this command line; a core command's reads no entry points."""
    command = command_name(argv)
    return build_parser(command, plugins=command not in CORE_NAMES)


def parse_command_line(argv: Sequence[str]) -> argparse.Namespace:
    """The parsed command line (exits with the usage, as argparse does, if it is wrong)."""
    parser = parser_for(argv)
    args, extra = parser.parse_known_args(argv)
    if extra:
        # key=value parameters may come before or after `ad activate`'s options.
        if getattr(args, "handler", None) is cmd_activate and all("=" in e and not e.startswith("-") for e in extra):
            args.params = [*args.params, *extra]
        else:
            # The usage lists every command, the plugins' too.
            full = parser if command_name(argv) not in CORE_NAMES else build_parser()
            full.error(f"unrecognized arguments: {' '.join(extra)}")
    return args


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    as_json = "--json" in argv
    try:
        args = parse_command_line(argv)
        # With --json, a script reads stderr for errors: the info lines are for a terminal only.
        quiet = as_json and not sys.stderr.isatty()
        logging.basicConfig(level=logging.DEBUG if args.verbose else logging.WARNING if quiet else logging.INFO,
                            format="%(asctime)s %(name)s %(levelname)s %(message)s")
        return int(args.handler(args))
    except ADError as exc:
        return report_error(exc, as_json=as_json)
    except ModuleNotFoundError as exc:
        missing = _missing_extra(exc, command_name(argv))
        if missing is None:
            raise
        return report_error(missing, as_json=as_json)
    except BrokenPipeError:
        # The reader went away (`ad status ticker | head -1`): nothing more to say, and nowhere to.
        _silence_stdout()
        return 0
    except KeyboardInterrupt:
        return INTERRUPTED


def _silence_stdout() -> None:
    """Point stdout at /dev/null, so that flushing it at exit raises no second BrokenPipeError."""
    import os

    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, sys.stdout.fileno())
    os.close(devnull)
