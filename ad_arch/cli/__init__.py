"""The ``ad`` command line: inspect, drive and run a system of skills.

    ad list                         live skills with level, kind, state and keys
    ad get SKILL/OBJECT | KEY       the latest value, decoded
    ad sub SKILL/OBJECT | KEY       follow a data object, sensor or any key
    ad activate SKILL k=v ...       activate and follow to the final report (--detach: leave it running)
    ad deactivate SKILL             deactivate; prints the final report
    ad status SKILL                 the skill's full status
    ad events SKILL                 follow the skill's events (registers as a listener)
    ad router                       an embedded zenoh router
    ad ping                         exit 0 once a router answers (a healthcheck)
    ad alive skills/NAME | sim      exit 0 if that process is live (a healthcheck)
    ad memory --dir DIR             the long-term memory, persisted in DIR
    ad run NAME | --list            serve a registered skill in this process
    ad schemas export DIR           one JSON Schema per message
    ad up / down / ps / logs        run a compose.yaml's services as local processes
    ad certs DIR                    development CA, certificates and configs of the secure profile
    ad completion bash|zsh|tcsh     the shell's completion script

Those are ad_arch's own; every other command comes from a plugin: an entry point of the
``ad_arch.commands`` group naming a :class:`Command` (see :mod:`ad_arch.cli.command`). This
distribution's simulator and experiments add theirs that way (``ad sim``, ``ad sim-snapshot``,
``ad train``, ``ad figures``, ``ad approach-demo``, ``ad teach``, ``ad refinement-figures``,
``ad demo``); ``ad --help`` lists them all.
"""

from .command import (
    COMMANDS_GROUP,
    Command,
    CommandSlot,
    add_json_argument,
    add_standard_arguments,
    registering,
    whole_number,
)
from .output import print_json, print_report, progress, show
from .program import build_parser, command_name, main

__all__ = [
    "COMMANDS_GROUP",
    "Command",
    "CommandSlot",
    "add_json_argument",
    "add_standard_arguments",
    "build_parser",
    "command_name",
    "main",
    "print_json",
    "print_report",
    "progress",
    "registering",
    "show",
    "whole_number",
]
