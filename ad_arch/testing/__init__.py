"""Test support that ships with the package: skills in this process, and systems of real processes.

- :class:`SkillHarness` (:mod:`ad_arch.testing.harness`) runs one skill's hooks in this process:
  a controllable clock, inputs given by name, outputs, actuator commands, events, reports and
  the finish captured; :class:`InProcessMemory` is the long-term memory it gives the skill.
- :class:`System` and :class:`ComposeSystem` (:mod:`ad_arch.testing.system`) run a router and
  skill processes on free ports, waited on by readiness, with fault injection;
  ``pytest_plugins = ["ad_arch.testing"]`` in a conftest gives the fixtures ``ad_system`` and
  ``compose_system``.
- :class:`HostPair` (:mod:`ad_arch.testing.hosts`) makes two hosts of one machine (network
  namespaces on a veth link) for multi-host drills; :mod:`ad_arch.testing.delay_proxy` slows the
  link between two routers.
"""

from __future__ import annotations

import contextlib

from .harness import ChildRunner, InProcessActivation, ManualClock, SkillHarness
from .hosts import Host, HostPair, HostsUnavailable
from .memory import InProcessMemory
from .system import ComposeSystem, ComposeSystemError, NotReady, System, ad_command, free_port, wait_for

with contextlib.suppress(ImportError):  # without pytest there are no fixtures
    from .system import ad_system as ad_system
    from .system import compose_system as compose_system

__all__ = [
    "ChildRunner",
    "ComposeSystem",
    "ComposeSystemError",
    "Host",
    "HostPair",
    "HostsUnavailable",
    "InProcessActivation",
    "InProcessMemory",
    "ManualClock",
    "NotReady",
    "SkillHarness",
    "System",
    "ad_command",
    "free_port",
    "wait_for",
]
