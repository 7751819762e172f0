"""The skill server: a skill served over zenoh (``ad run <skill>``), one per process or several
in one skill host (``ad run <skill> <skill> ...``).

:class:`SkillServer` (in :mod:`.core`) composes the parts, one module each: the active object,
the inputs, the data objects, the event manager, the children and their combination, the control
protocol and the reports. :class:`SkillHostProcess` (in :mod:`.skill_host`) serves several
servers over one session, handing data objects between them in process (:mod:`.local_bus`).
"""

from ..contract import BUILTIN_EVENTS
from .core import SkillServer, run_skill
from .skill_host import SkillHostProcess, run_skills

__all__ = ["BUILTIN_EVENTS", "SkillHostProcess", "SkillServer", "run_skill", "run_skills"]
