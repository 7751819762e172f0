"""``check_skill``: the public conformance check of a skill's declarations.

Run over every registered skill by the test suite, and by the server before it starts.
"""

from __future__ import annotations

import inspect
import math

from schemas import Message
from schemas.control import Level, SkillKind

from .composition import ComplexSkill
from .contract import BUILTIN_EVENTS, BUILTIN_OBJECTS
from .errors import SkillContractError
from .keys import check_name
from .skill import Input, Params, Skill

RESERVED_EVENTS: tuple[str, ...] = tuple(BUILTIN_EVENTS)


def skill_problems(skill_cls: type[Skill]) -> list[str]:
    problems: list[str] = []
    name = getattr(skill_cls, "name", "")
    where = f"skill {skill_cls.__qualname__} ({name or 'no name'})"

    def bad(msg: str) -> None:
        problems.append(f"{where}: {msg}")

    if not isinstance(skill_cls, type) or not issubclass(skill_cls, Skill):
        return [f"{skill_cls!r} is not a subclass of ad_arch.Skill"]
    try:
        check_name(name, "skill name")
    except ValueError as exc:
        bad(f"set `name` to a valid name ({exc})")
    if not isinstance(skill_cls.level, Level):
        bad(f"`level` must be a Level, got {skill_cls.level!r}")
    if not isinstance(skill_cls.kind, SkillKind):
        bad(f"`kind` must be a SkillKind, got {skill_cls.kind!r}")
    elif (skill_cls.level is Level.DELIBERATIVE) != (skill_cls.kind is SkillKind.DELIBERATIVE):
        bad("deliberative skills have level DELIBERATIVE and kind DELIBERATIVE; automatic skills are "
            "PERCEPTIVE or SENSORIMOTOR")
    if not (isinstance(skill_cls.params, type) and issubclass(skill_cls.params, Params)):
        bad("`params` must be a subclass of ad_arch.Params")
    elif skill_cls.always_active:
        try:
            skill_cls.params()
        except Exception as exc:
            bad(f"always-active skills start with default parameters, but {skill_cls.params.__name__}() "
                f"fails: {exc}")
    for input_name, spec in skill_cls.inputs.items():
        if not isinstance(spec, Input):
            bad(f"input {input_name!r} must be declared with from_skill(...) or from_sensor(...)")
            continue
        if not (isinstance(spec.schema, type) and issubclass(spec.schema, Message)):
            bad(f"input {input_name!r} schema must be a Message subclass")
        if not input_name.isidentifier():
            bad(f"input name {input_name!r} must be a Python identifier (it is a step() argument)")
    for reserved in BUILTIN_OBJECTS:
        if reserved in skill_cls.outputs or reserved in skill_cls.actuators:
            bad(f"data object name {reserved!r} is reserved by the framework (its server publishes it); "
                "rename the output")
    for out, schema in skill_cls.outputs.items():
        try:
            check_name(out, "output name")
        except ValueError as exc:
            bad(str(exc))
        if not (isinstance(schema, type) and issubclass(schema, Message)):
            bad(f"output {out!r} must map to a Message subclass, got {schema!r}")
    for actuator, schema in skill_cls.actuators.items():
        try:
            check_name(actuator, "actuator name")
        except ValueError as exc:
            bad(str(exc))
        if actuator in skill_cls.outputs:
            bad(f"{actuator!r} is both an output and an actuator; an actuator is already a data object")
        if not (isinstance(schema, type) and issubclass(schema, Message)) or "sender" not in schema.model_fields:
            bad(f"actuator {actuator!r} must map to a command Message with a `sender` field")
    for event, payload in skill_cls.events.items():
        if event in RESERVED_EVENTS:
            bad(f"event name {event!r} is reserved by the framework")
        try:
            check_name(event, "event name")
        except ValueError as exc:
            bad(str(exc))
        if payload is not None and not (isinstance(payload, type) and issubclass(payload, Message)):
            bad(f"event {event!r} payload must be a Message subclass or None")
    rate, trigger = skill_cls.rate_hz, skill_cls.trigger
    if (rate is None) == (trigger is None):
        bad("declare exactly one of `rate_hz` (step at a rate) or `trigger` (step on each new sample of an input)")
    if rate is not None and not (isinstance(rate, (int, float)) and math.isfinite(rate) and rate > 0):
        bad(f"`rate_hz` must be a positive finite number, got {rate!r}")
    if trigger is not None and trigger not in skill_cls.inputs:
        bad(f"`trigger` {trigger!r} is not one of the inputs {sorted(skill_cls.inputs)}")
    if skill_cls.step is Skill.step:
        bad("implement step()")
    else:
        params = inspect.signature(skill_cls.step).parameters
        accepts_any = any(p.kind is p.VAR_KEYWORD for p in params.values())
        missing = [n for n in skill_cls.inputs if n not in params and not accepts_any]
        if missing:
            bad(f"step() must accept the inputs {missing} as keyword arguments")
    overrides = skill_cls.overrides
    if skill_cls.kind is SkillKind.SENSORIMOTOR and not skill_cls.actuators and not overrides:
        bad("a sensorimotor skill must declare the actuators it commands (`actuators = {...}`)")
    if issubclass(skill_cls, ComplexSkill):
        if not skill_cls.actuators:
            bad("a complex skill declares the actuators it owns (`actuators = {...}`)")
        if skill_cls.rate_hz is None:
            bad("a complex skill sends its combined commands at a rate: set `rate_hz`")
    if skill_cls.kind is SkillKind.PERCEPTIVE and skill_cls.actuators:
        bad("a perceptive skill does not command actuators; make it SENSORIMOTOR")
    return problems


def check_skill(skill_cls: type[Skill]) -> None:
    """Raise SkillContractError listing every problem with ``skill_cls``'s declarations."""
    problems = skill_problems(skill_cls)
    if problems:
        raise SkillContractError("; ".join(problems))
