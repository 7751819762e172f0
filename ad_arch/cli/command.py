"""What an ``ad`` subcommand is, and how plugins declare theirs (the ``ad_arch.commands`` group).

A command is a light object: ``name`` and a one-line ``help`` make its line in ``ad --help``, and
``add_arguments(parser)`` adds its arguments and sets the parser's ``handler`` default (a function
of the parsed arguments returning the exit status). ``ad`` calls ``add_arguments`` only for the
command on the command line, so that is where a command imports its heavy code::

    def _hello_arguments(parser: argparse.ArgumentParser) -> None:
        from my_robot.hello import add_hello_arguments, run_hello   # heavy: imported only for `ad hello`

        add_hello_arguments(parser)
        parser.set_defaults(handler=run_hello)

    HELLO = Command("hello", "greet the robot", _hello_arguments)

and the package declares it in its ``pyproject.toml``::

    [project.entry-points."ad_arch.commands"]
    hello = "my_robot.commands:HELLO"
"""

from __future__ import annotations

import argparse
from collections.abc import Callable
from dataclasses import dataclass
from importlib.metadata import EntryPoint, entry_points
from typing import Any

from ..errors import CommandPluginError
from ..zenoh_config import add_zenoh_arguments

COMMANDS_GROUP = "ad_arch.commands"

Handler = Callable[[argparse.Namespace], int]
ArgumentAdder = Callable[[argparse.ArgumentParser], None]


@dataclass(frozen=True)
class Command:
    """One ``ad`` subcommand: its name, its line in ``ad --help``, and what adds its arguments."""

    name: str
    help: str
    add_arguments: ArgumentAdder

    def __post_init__(self) -> None:
        if not self.name or self.name.startswith("-") or any(c.isspace() for c in self.name):
            raise CommandPluginError(f"command name {self.name!r} must be one word that does not start with '-'")
        if not self.help.strip() or "\n" in self.help:
            raise CommandPluginError(f"command {self.name!r}: help must be one non-empty line, got {self.help!r}")


def add_standard_arguments(parser: argparse.ArgumentParser, *, timeout: float | None = 2.0,
                           json_flag: bool = True) -> None:
    """The options most commands share: the zenoh ones, ``--timeout`` and ``--json``."""
    add_zenoh_arguments(parser)
    if timeout is not None:
        parser.add_argument("--timeout", type=float, default=timeout, help="seconds to wait for answers")
    if json_flag:
        add_json_argument(parser)


def whole_number(minimum: int) -> Callable[[str], int]:
    """An argparse ``type``: a whole number of at least ``minimum`` (else a usage error, exit 2)."""
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not a whole number") from None
        if value < minimum:
            raise argparse.ArgumentTypeError(f"{value} is less than {minimum}; give at least {minimum}")
        return value
    parse.__name__ = f"whole number >= {minimum}"
    return parse


def add_json_argument(parser: argparse.ArgumentParser, prints: str | None = None) -> None:
    """``--json``; ``prints`` says what the one JSON object a long command ends with holds (its
    progress lines then go to stderr, on a terminal only: see :func:`ad_arch.cli.output.progress`)."""
    parser.add_argument("--json", action="store_true", help="machine-readable output" if prints is None else
                        f"one JSON object at the end: {prints} (progress lines on stderr, on a terminal only)")


class CommandSlot:
    """Stands in for ``add_subparsers()`` before a function written to register one command with
    ``subparsers.add_parser(name, help=..., description=...)``: its ``add_parser`` hands back the
    parser ``ad`` made for that command, with the description and formatter it asks for."""

    def __init__(self, parser: argparse.ArgumentParser, name: str) -> None:
        self._parser = parser
        self._name = name

    def add_parser(self, name: str, *, help: str | None = None, description: str | None = None,
                   epilog: str | None = None, formatter_class: type[argparse.HelpFormatter] | None = None,
                   ) -> argparse.ArgumentParser:
        del help  # `ad --help` shows the command's own one-line help
        if name != self._name:
            raise CommandPluginError(f"the arguments of command {self._name!r} register a command called {name!r}; "
                                     "the two names must be the same")
        if description is not None:
            self._parser.description = description
        if epilog is not None:
            self._parser.epilog = epilog
        if formatter_class is not None:
            self._parser.formatter_class = formatter_class
        return self._parser


def registering(function: Callable[[Any], object], name: str) -> ArgumentAdder:
    """``add_arguments`` from a function that takes ``subparsers`` and registers command ``name``."""
    def add_arguments(parser: argparse.ArgumentParser) -> None:
        function(CommandSlot(parser, name))
    return add_arguments


@dataclass(frozen=True)
class PluginCommands:
    """The commands the installed packages declare, and what was wrong with the others."""

    commands: tuple[Command, ...]
    problems: tuple[str, ...]


def _origin(entry: EntryPoint) -> str:
    dist = entry.dist
    package = f"package {dist.name}" if dist is not None else "an unknown package"
    return f"{entry.name} = {entry.value!r} of {package}"


def _broken(entry: EntryPoint, problem: CommandPluginError) -> Command:
    """A command that says in ``ad --help`` why it cannot be used, and fails when run."""
    def add_arguments(parser: argparse.ArgumentParser) -> None:
        raise CommandPluginError(f"{problem}; reinstall or uninstall that package")

    return Command(entry.name, f"(cannot be used: {' '.join(str(problem).split())})", add_arguments)


def _load(entry: EntryPoint) -> Command:
    try:
        loaded = entry.load()
    except Exception as exc:
        raise CommandPluginError(f"entry point {_origin(entry)} cannot be loaded: {exc}") from exc
    if not isinstance(loaded, Command):
        name, help_text, adder = (getattr(loaded, attr, None) for attr in ("name", "help", "add_arguments"))
        if not (isinstance(name, str) and isinstance(help_text, str) and callable(adder)):
            raise CommandPluginError(f"entry point {_origin(entry)} is a {type(loaded).__name__}, no command "
                                     "(a command has name, help and add_arguments(parser))")
        loaded = Command(name, help_text, adder)
    if loaded.name != entry.name:
        raise CommandPluginError(f"entry point {_origin(entry)} names its command {loaded.name!r}; "
                                 "the entry point's name must be the command's")
    return loaded


def plugin_commands(taken: frozenset[str]) -> PluginCommands:
    """Load every ``ad_arch.commands`` entry point (their light objects only).

    An entry point that cannot be used becomes a command whose help says why and which fails
    when run; one whose name is in ``taken`` or already loaded is left out, and said so."""
    commands: dict[str, Command] = {}
    origins: dict[str, str] = {}
    problems: list[str] = []
    for entry in sorted(entry_points(group=COMMANDS_GROUP), key=lambda e: e.name):
        if entry.name in taken:
            problems.append(f"left out command {_origin(entry)}: `ad {entry.name}` is a core command")
            continue
        if entry.name in commands:
            problems.append(f"left out command {_origin(entry)}: `ad {entry.name}` is already "
                            f"{origins[entry.name]}; uninstall one of the two")
            continue
        try:
            command = _load(entry)
        except CommandPluginError as exc:
            try:
                command = _broken(entry, exc)
            except CommandPluginError:  # not even its name can be a command
                problems.append(str(exc))
                continue
        commands[entry.name] = command
        origins[entry.name] = _origin(entry)
    return PluginCommands(tuple(commands.values()), tuple(problems))
