"""The skill server: one OS process serving one skill over zenoh (``ad run <skill>``).

:class:`SkillServer` (in :mod:`.core`) composes the parts, one module each: the active object,
the inputs, the data objects, the event manager, the children and their combination, the control
protocol and the reports.
"""

from ..contract import BUILTIN_EVENTS
from .core import SkillServer, run_skill

__all__ = ["BUILTIN_EVENTS", "SkillServer", "run_skill"]
