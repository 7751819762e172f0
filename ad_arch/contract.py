"""The skill contract at run time: the checks and rules every host of a skill applies.

The skill server (:mod:`ad_arch.server`) and the in-process harness
(:class:`ad_arch.testing.SkillHarness`) hold a running skill to its declarations with the same
functions: what ``step`` returned against the declared outputs and actuators, an emitted event
against the declared events, the activation parameters against the parameter model; and they
end an activation by the same rules (what a hook that raised, or a deactivation, comes to) and
combine a complex skill's own commands with its children's the same way. Each failure says what
was wrong in the words a skill author reads.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import TYPE_CHECKING

from pydantic import ValidationError

from schemas import Message
from schemas.codec import describe_validation_error
from schemas.composition import RequiredChildLost
from schemas.control import ChildLost, InputRejected, InputStale, SamplesLost, SkillState

from .errors import CompositionError, SkillContractError
from .skill import Outcome

if TYPE_CHECKING:
    from .composition import Combiner, Selection
    from .skill import Skill

# Every active skill's server publishes this data object (ad_arch.server.heartbeat): no skill may
# declare an output or actuator of that name (the checker keeps it free).
HEARTBEAT_OBJECT = "heartbeat"
BUILTIN_OBJECTS: tuple[str, ...] = (HEARTBEAT_OBJECT,)

# Every skill has these events besides its own (the checker keeps skills from declaring them).
BUILTIN_EVENTS: Mapping[str, type[Message]] = {"input_rejected": InputRejected, "samples_lost": SamplesLost,
                                                "input_stale": InputStale,
                                                "child_lost": ChildLost, "required_child_lost": RequiredChildLost}


def step_outputs_of(skill_cls: type[Skill]) -> dict[str, type[Message]]:
    """What a step may return, by name: the outputs, the actuator commands and the overrides."""
    return {**skill_cls.outputs, **skill_cls.actuators, **skill_cls.overrides}


def events_of(skill_cls: type[Skill]) -> dict[str, type[Message] | None]:
    """The events a skill may emit, with their payload types: its own and the built-in ones."""
    return {**BUILTIN_EVENTS, **skill_cls.events}


def validate_step_result(skill: str, declared: Mapping[str, type[Message]], result: object) -> dict[str, Message]:
    """What ``step`` returned, as ``{output: message}``; a SkillContractError if it is not that.

    A step returns one message (a skill with one output), a mapping ``{output: message}``, or None.
    """
    if result is None:
        return {}
    if isinstance(result, Message):
        if len(declared) != 1:
            raise SkillContractError(
                f"{skill}.step returned one {type(result).__name__} but the skill declares "
                f"{len(declared)} outputs {sorted(declared)}; return a mapping {{output: message}}")
        result = {next(iter(declared)): result}
    if not isinstance(result, Mapping):
        raise SkillContractError(
            f"{skill}.step returned {type(result).__name__}; return a message, a mapping "
            "{output: message}, or None")
    for out, message in result.items():
        schema = declared.get(out)
        if schema is None:
            raise SkillContractError(f"{skill}.step returned unknown output {out!r}; declared: {sorted(declared)}")
        if not isinstance(message, schema):
            raise SkillContractError(
                f"{skill}.step returned {type(message).__name__} for output {out!r}; expected {schema.__name__}")
    return dict(result)


def check_event(skill: str, declared: Mapping[str, type[Message] | None], event: str,
                payload: Message | None) -> None:
    """A SkillContractError unless ``event`` is declared and ``payload`` is of its declared type."""
    if event not in declared:
        raise SkillContractError(f"{skill} emitted undeclared event {event!r}; declared: {sorted(declared)}")
    schema = declared[event]
    if schema is not None and not isinstance(payload, schema):
        raise SkillContractError(
            f"event {event!r} of {skill} carries {schema.__name__}, got {type(payload).__name__}")


def invalid_params_reason(skill_cls: type[Skill], exc: ValidationError) -> str:
    """Why an activation with parameters that do not validate is refused, field by field."""
    return (f"invalid parameters for {skill_cls.name}: {describe_validation_error(exc)}; "
            f"see `ad status {skill_cls.name}` for the parameter schema {skill_cls.params.schema_name}")


def hook_error(hook: str, exc: BaseException) -> str:
    """What a hook that raised is reported as (the refusal reason, or the failed final report's detail)."""
    return f"{hook} raised {type(exc).__name__}: {exc}"


def deactivation_outcome(returned: object, error: str | None, requester: str, reason: str) -> Outcome:
    """How a requester's deactivation ends: what ``on_deactivate`` returned (an Outcome), or idle
    "deactivated by <requester>"; failed when the hook raised (``error``) or returned something else."""
    if error:
        return Outcome(SkillState.FAILED, detail=error)
    if returned is None:
        why = f": {reason}" if reason else ""
        return Outcome(SkillState.IDLE, detail=f"deactivated by {requester}{why}")
    if not isinstance(returned, Outcome):
        return Outcome(SkillState.FAILED, detail=(
            f"on_deactivate returned {type(returned).__name__}; it must return an Outcome or None"))
    return returned


def finish_outcome(requested: Outcome, error: str | None) -> Outcome:
    """A finish the skill asked for (or its host decided), once ``on_deactivate`` ran: failed, with
    both details, when the hook raised (``error``)."""
    if error and requested.state is not SkillState.FAILED:
        return Outcome(SkillState.FAILED, requested.error, f"{requested.detail}; {error}".strip("; "))
    return requested


def combine_own_commands(owner: str, combiners: Mapping[str, Combiner], outputs: Mapping[str, Message],
                         now: float) -> tuple[dict[str, Message], list[tuple[Combiner, Selection]]]:
    """A complex skill's step: its own commands join its children's in the combiners, and each
    actuator gets the combination (the FusionDecisions are built from the selections once the
    commands are out). A CompositionError when it commands an actuator its rule has no entry for."""
    combined = dict(outputs)
    selections = []
    for actuator, combiner in combiners.items():
        own = outputs.get(actuator)
        if own is not None:
            if not combiner.allows(owner):
                raise CompositionError(
                    f"{owner} commanded {actuator!r} itself but its combination rule has no entry for "
                    f"{owner!r}; add one (weight or priority) or stop returning {actuator!r}")
            combiner.offer(owner, own, now)
        selection = combiner.select(now)
        combined[actuator] = selection.command
        selections.append((combiner, selection))
    return combined, selections


def child_not_combinable(owner: str, child: str, actuator: str) -> CompositionError:
    """A complex skill activated a child that commands one of its actuators, which its rule does not name."""
    return CompositionError(
        f"{owner} activated {child!r}, which commands {actuator!r}, but the combination "
        f"rule for {actuator!r} has no weight or priority for {child!r}; add one")
