"""The local compose launcher: run a compose project's services as supervised local processes.

Where no container engine runs, ``ad up`` reads the project's
``compose.yaml`` (validated against the Compose specification), starts each
service's ``command`` as a local process in dependency order, waits for
healthchecks, applies restart policies, and records state under
``.ad/<project>/``. ``ad down``, ``ad ps`` and ``ad logs`` act on that state.

Names are imported on first use: ``ad_arch.processes`` imports this package's
``errors`` module, and must not pull in the whole launcher (nor a cycle) by
doing so.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

_EXPORTS = {
    "add_arguments": "commands",
    "add_down_arguments": "commands",
    "add_logs_arguments": "commands",
    "add_ps_arguments": "commands",
    "add_up_arguments": "commands",
    "down_command": "commands",
    "logs_command": "commands",
    "ps_command": "commands",
    "up_command": "commands",
    "LoadedCompose": "compose",
    "load_compose": "compose",
    "select_services": "compose",
    "ComposeProject": "model",
    "LaunchPlan": "model",
    "ServiceConfig": "model",
    "ProjectState": "state",
    "ProjectStateDir": "state",
    "ServiceState": "state",
    "ServiceStatus": "state",
    "Supervisor": "supervisor",
}

__all__ = [
    "ComposeProject",
    "LaunchPlan",
    "LoadedCompose",
    "ProjectState",
    "ProjectStateDir",
    "ServiceConfig",
    "ServiceState",
    "ServiceStatus",
    "Supervisor",
    "add_arguments",
    "add_down_arguments",
    "add_logs_arguments",
    "add_ps_arguments",
    "add_up_arguments",
    "down_command",
    "load_compose",
    "logs_command",
    "ps_command",
    "select_services",
    "up_command",
]

if TYPE_CHECKING:
    from ad_arch.launcher.commands import (
        add_arguments,
        add_down_arguments,
        add_logs_arguments,
        add_ps_arguments,
        add_up_arguments,
        down_command,
        logs_command,
        ps_command,
        up_command,
    )
    from ad_arch.launcher.compose import LoadedCompose, load_compose, select_services
    from ad_arch.launcher.model import ComposeProject, LaunchPlan, ServiceConfig
    from ad_arch.launcher.state import ProjectState, ProjectStateDir, ServiceState, ServiceStatus
    from ad_arch.launcher.supervisor import Supervisor


def __getattr__(name: str) -> Any:
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'ad_arch.launcher' has no attribute {name!r}")
    value = getattr(importlib.import_module(f"ad_arch.launcher.{module}"), name)
    globals()[name] = value
    return value
