"""ad_arch: the AD architecture (Boada, Barber, Salichs 2002) as zenoh skill servers."""

from schemas.control import Level, SkillKind, SkillState

from .checker import check_skill
from .client import Client
from .registry import register
from .skill import Input, NoParams, Outcome, Params, Skill, from_sensor, from_skill
from .zenoh_config import ZenohOptions

__all__ = [
    "Client",
    "Input",
    "Level",
    "NoParams",
    "Outcome",
    "Params",
    "Skill",
    "SkillKind",
    "SkillState",
    "ZenohOptions",
    "check_skill",
    "from_sensor",
    "from_skill",
    "register",
]
