"""ad_arch: the AD architecture (Boada, Barber, Salichs 2002) as zenoh skill servers."""

from importlib.metadata import PackageNotFoundError, version

from schemas.control import Level, SkillKind, SkillState

from .checker import check_skill
from .client import Client
from .registry import register
from .skill import Input, NoParams, Outcome, Params, Skill, from_sensor, from_skill
from .zenoh_config import ZenohOptions

try:
    __version__ = version("ad_arch")  # one place: the version in pyproject.toml
except PackageNotFoundError:  # run from a checkout that is not installed
    __version__ = "0+unknown"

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
