"""The commands of ``ad`` itself, in the order ``ad --help`` lists them (plugins come after).

The launcher's (``up``, ``down``, ``ps``, ``logs``, ``init``) and ``certs`` import their modules only when
they are the command run.
"""

from __future__ import annotations

import argparse

from .command import Command, registering
from .completion import COMPLETION
from .services import SERVICE_COMMANDS
from .skills import SKILL_COMMANDS
from .topics import TOPIC_COMMANDS


def _launcher_arguments(name: str) -> Command:
    helps = {
        "up": "start the compose project's services as local processes",
        "down": "stop every process of the compose project",
        "ps": "show the state of the compose project's services",
        "logs": "show the output of the compose project's services",
    }

    def add_arguments(parser: argparse.ArgumentParser) -> None:
        from ..launcher import commands

        adders = {"up": commands.add_up_arguments, "down": commands.add_down_arguments,
                  "ps": commands.add_ps_arguments, "logs": commands.add_logs_arguments}
        handlers = {"up": commands.up_command, "down": commands.down_command,
                    "ps": commands.ps_command, "logs": commands.logs_command}
        adders[name](parser)
        parser.set_defaults(handler=handlers[name])

    return Command(name, helps[name], add_arguments)


def _init_arguments(parser: argparse.ArgumentParser) -> None:
    from ..launcher.project_files import add_init_arguments

    add_init_arguments(parser)


def _certs_arguments(parser: argparse.ArgumentParser) -> None:
    from ..security.cli import add_certs_arguments

    registering(add_certs_arguments, "certs")(parser)


CORE_COMMANDS: tuple[Command, ...] = (
    *SKILL_COMMANDS,
    *TOPIC_COMMANDS,
    *SERVICE_COMMANDS,
    *(_launcher_arguments(name) for name in ("up", "down", "ps", "logs")),
    Command("init", "write compose.yaml and compose.secure.yaml into a directory, for `ad up`", _init_arguments),
    Command("certs", "make a development CA, per-service certificates and secure zenoh configs", _certs_arguments),
    COMPLETION,
)
CORE_NAMES = frozenset(command.name for command in CORE_COMMANDS)
