"""Skills by name: ``ad run NAME`` serves the skill that the ``ad_arch.skills`` entry points name.

Each entry point of the group is one skill: its name is the skill's name and its value the class
(``module:Class``). A package declares its skills in its ``pyproject.toml``::

    [project.entry-points."ad_arch.skills"]
    ticker = "skills.ticker:Ticker"

Classes load on demand, one at a time: ``ad run ticker`` imports only the ticker's module. The
``register`` decorator adds a class defined in this process (a script's or a test's); loading a
class through its entry point registers it as well.
"""

from __future__ import annotations

import difflib
import functools
import logging
import sys
import threading
from collections.abc import Mapping
from dataclasses import dataclass
from importlib.metadata import EntryPoint, entry_points
from typing import TypeVar

from schemas.control import Level

from .errors import MissingExtra, RegistryError
from .skill import Skill

SKILLS_GROUP = "ad_arch.skills"

S = TypeVar("S", bound=type[Skill])
_SKILLS: dict[str, type[Skill]] = {}
# Entry points that could not be loaded, by name, so that a server checking requesters does not
# import a failing module again on every request.
_FAILED: dict[str, Exception] = {}
_lock = threading.Lock()
log = logging.getLogger("ad.registry")


@dataclass(frozen=True)
class SkillEntry:
    """One skill of ``ad run --list``: its class, or why it cannot be loaded here."""

    name: str
    target: str
    skill_cls: type[Skill] | None = None
    missing: MissingExtra | None = None

    @property
    def summary(self) -> str:
        """The first line of the skill module's docstring."""
        if self.skill_cls is None:
            return ""
        module = sys.modules.get(self.skill_cls.__module__)
        lines = ((module.__doc__ if module is not None else None) or "").strip().splitlines()
        return lines[0] if lines else ""


def register(skill_cls: S) -> S:
    """Class decorator: make the skill startable by ``ad run <name>`` in this process."""
    name = skill_cls.name
    with _lock:
        existing = _SKILLS.get(name)
        if existing is not None and existing is not skill_cls and existing.__qualname__ != skill_cls.__qualname__:
            raise RegistryError(
                f"skill name {name!r} is registered by both {existing.__module__}.{existing.__qualname__} "
                f"and {skill_cls.__module__}.{skill_cls.__qualname__}; rename one of them")
        _SKILLS[name] = skill_cls
    return skill_cls


@functools.cache
def skill_entry_points() -> Mapping[str, EntryPoint]:
    """Every declared skill by name (read once per process; nothing is imported)."""
    found: dict[str, EntryPoint] = {}
    for entry in entry_points(group=SKILLS_GROUP):
        other = found.get(entry.name)
        if other is not None and other.value != entry.value:
            raise RegistryError(
                f"skill name {entry.name!r} is declared twice in the {SKILLS_GROUP!r} entry points, as "
                f"{other.value} and as {entry.value}; uninstall or rename one of them")
        found[entry.name] = entry
    return found


def _load(entry: EntryPoint) -> type[Skill]:
    loaded = entry.load()
    if not (isinstance(loaded, type) and issubclass(loaded, Skill)):
        raise RegistryError(f"entry point {entry.name} = {entry.value!r} of {SKILLS_GROUP!r} is not a Skill class; "
                            "point it at one (module:Class)")
    if loaded.name != entry.name:
        raise RegistryError(f"entry point {entry.name} = {entry.value!r} of {SKILLS_GROUP!r} names a skill called "
                            f"{loaded.name!r}; the entry point's name must be the skill's name")
    return register(loaded)


def skill_class(name: str) -> type[Skill]:
    """The class of skill ``name``, its module imported if need be.

    Raises RegistryError for a name nobody declares (with the close ones), MissingExtra when the
    skill needs an extra that is not installed."""
    # No lock is held while a module imports: its @register takes the lock.
    with _lock:
        known = _SKILLS.get(name)
        failure = _FAILED.get(name)
    if known is not None:
        return known
    if failure is not None:
        raise failure.with_traceback(None)
    entry = skill_entry_points().get(name)
    if entry is None:
        with _lock:
            names = sorted({*skill_entry_points(), *_SKILLS})
        close = difflib.get_close_matches(name, names, n=3, cutoff=0.5)
        hint = f" Did you mean {', '.join(repr(c) for c in close)}?" if close else ""
        raise RegistryError(f"no registered skill {name!r}.{hint} Registered: {', '.join(names) or 'none'} "
                            "(see `ad run --list`)")
    try:
        return _load(entry)
    except Exception as exc:
        with _lock:
            _FAILED[name] = exc
        raise


def skill_entries() -> list[SkillEntry]:
    """Every skill, by name, each loaded or with the extra it lacks (``ad run --list``).

    Any other failure to load a skill is raised: a broken skill is no skill to list quietly."""
    entries = {name: entry.value for name, entry in skill_entry_points().items()}
    listed: dict[str, SkillEntry] = {}
    for name, target in sorted(entries.items()):
        try:
            listed[name] = SkillEntry(name, target, skill_class(name))
        except MissingExtra as exc:
            listed[name] = SkillEntry(name, target, missing=exc)
    with _lock:
        extra = {name: cls for name, cls in _SKILLS.items() if name not in listed}
    for name, cls in extra.items():
        listed[name] = SkillEntry(name, f"{cls.__module__}:{cls.__qualname__}", cls)
    return [listed[name] for name in sorted(listed)]


def registered() -> dict[str, type[Skill]]:
    """Every skill class, each loaded; MissingExtra if one needs an extra that is not installed."""
    for name in skill_entry_points():
        skill_class(name)
    with _lock:
        return dict(sorted(_SKILLS.items()))


def level_of_registered(name: str) -> Level | None:
    """The level of skill ``name`` if it is a registered skill, None if no skill has that name.

    A skill server checks a requester's declared level with it, so a name that only an entry
    point declares has its class loaded here (once). A registered skill whose class cannot be
    loaded in this process (an extra missing, a broken module) raises RegistryError: its level
    cannot be checked, and the server refuses the request with that message."""
    with _lock:
        known = _SKILLS.get(name)
        failure = _FAILED.get(name)
    if known is not None:
        return known.level
    if name not in skill_entry_points():
        return None
    if failure is None:
        try:
            return skill_class(name).level
        except Exception as exc:
            failure = exc
            log.warning("requesters named %r cannot have their level checked: %s", name, exc)
    raise RegistryError(
        f"requester {name!r} names a registered skill whose class cannot be loaded in this process "
        f"({failure}), so its level cannot be checked; install what it needs where this skill runs") from None


def loaded_class(name: str) -> type[Skill] | None:
    """The class of skill ``name`` if this process has it already (registered or loaded); None
    otherwise. Loads nothing: a client validates activation parameters with it when it can."""
    return _SKILLS.get(name)
