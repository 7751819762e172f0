"""Skills register by name; ``ad run NAME`` starts any registered skill as a process.

Built-in skills live in the ``skills`` package (every module is imported on lookup); other
packages add theirs through the ``ad_arch.skills`` entry-point group.
"""

from __future__ import annotations

import difflib
import importlib
import pkgutil
from importlib.metadata import entry_points
from typing import TypeVar

from schemas.control import Level

from .errors import RegistryError
from .skill import Skill

S = TypeVar("S", bound=type[Skill])
_SKILLS: dict[str, type[Skill]] = {}
_loaded = False


def register(skill_cls: S) -> S:
    """Class decorator: make the skill startable by ``ad run <name>``."""
    name = skill_cls.name
    existing = _SKILLS.get(name)
    if existing is not None and existing is not skill_cls and existing.__qualname__ != skill_cls.__qualname__:
        raise RegistryError(
            f"skill name {name!r} is registered by both {existing.__module__}.{existing.__qualname__} "
            f"and {skill_cls.__module__}.{skill_cls.__qualname__}; rename one of them")
    _SKILLS[name] = skill_cls
    return skill_cls


def load_all() -> None:
    """Import every built-in skill module and every entry-point plugin, once."""
    global _loaded
    if _loaded:
        return
    import skills

    for module in pkgutil.walk_packages(skills.__path__, prefix="skills."):
        importlib.import_module(module.name)
    for entry in entry_points(group="ad_arch.skills"):
        entry.load()
    _loaded = True


def level_of_registered(name: str) -> Level | None:
    """The level of skill ``name`` if this process has registered it (``ad run`` registers them
    all); None otherwise. Loads nothing: a skill server checks requesters with it."""
    skill_cls = _SKILLS.get(name)
    return None if skill_cls is None else skill_cls.level


def registered() -> dict[str, type[Skill]]:
    load_all()
    return dict(sorted(_SKILLS.items()))


def skill_class(name: str) -> type[Skill]:
    skills = registered()
    if name in skills:
        return skills[name]
    close = difflib.get_close_matches(name, list(skills), n=3, cutoff=0.5)
    hint = f" Did you mean {', '.join(repr(c) for c in close)}?" if close else ""
    raise RegistryError(f"no registered skill {name!r}.{hint} Registered: {', '.join(skills) or 'none'} "
                        "(see `ad run --list`)")
