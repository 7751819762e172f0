"""Messages of complex skills: combination rules and the decisions they publish."""

from __future__ import annotations

import enum
from typing import Any

from pydantic import Field

from .base import Message


class FusionMethod(str, enum.Enum):
    WEIGHTED_SUM = "weighted_sum"
    PRIORITY = "priority"


class FusionTiming(str, enum.Enum):
    """When a complex skill sends its combination to the actuator.

    ``rate``: at the complex skill's rate only; a child's command waits for the next tick (on
    average half a period). ``child_command``: also at once whenever a child's command arrives,
    combined with the latest of the others, on the delivery thread; the rate goes on as the
    heartbeat that ages out silent children. Lower latency, more actuator traffic (the sum of the
    children's rates plus the tick).
    """

    RATE = "rate"
    CHILD_COMMAND = "child_command"


class ChildWeight(Message):
    """Weight of ``child``'s commands; ``channel=None`` applies to every channel without its own.

    ``required``: whether losing the child (it stops, stops responding, or sends nothing for
    longer than the rule's timeout once it has commanded) stops the actuators and ends the
    complex skill failed. Every child of a weighted sum is required unless one of its entries
    says ``required=False``.
    """

    child: str = Field(min_length=1)
    channel: str | None = None
    weight: float
    required: bool = True


class ChildPriority(Message):
    """``required``: as for :class:`ChildWeight`, but off by default: an arbitration goes on with
    the others, and fails only when every input is gone."""

    child: str = Field(min_length=1)
    priority: int
    required: bool = False


class InputUse(str, enum.Enum):
    USED = "used"
    STALE = "stale"          # older than the rule's timeout: left out
    MISSING = "missing"      # no command received in this activation
    OUTRANKED = "outranked"  # fresh, but a higher priority won
    LOST = "lost"            # stopped, stopped responding or silent beyond the timeout: left out for good


class ChannelValue(Message):
    channel: str
    value: float


class FusionInput(Message):
    child: str
    use: InputUse
    age: float | None = None
    command: list[ChannelValue] = Field(default_factory=list)
    weights: list[ChildWeight] = Field(default_factory=list)
    priority: int | None = None


class FusionDecision(Message):
    """What a complex skill sent to one actuator, and from which inputs."""

    actuator: str
    stamp: float
    method: FusionMethod
    inputs: list[FusionInput]
    result: list[ChannelValue]
    winner: str | None = None
    detail: str = ""


class ChildLossCause(str, enum.Enum):
    SILENT = "silent"            # no command for longer than the rule's timeout, after commanding
    STOPPED = "stopped"          # its activation ended (failed, crashed, not responding, deactivated)
    ALL_INPUTS_GONE = "all_inputs_gone"  # arbitration: every child is lost


class RequiredChildLost(Message):
    """Event ``required_child_lost``: a child a combination rule needs is gone.

    ``actuators``: those it fed (stopped at once unless the rule has a ``fallback``); ``fallback``:
    the child the rule goes on with alone, or None when the complex skill ends failed.
    """

    child: str
    cause: ChildLossCause
    reason: str
    actuators: list[str] = Field(default_factory=list)
    fallback: str | None = None


class SkillActivation(Message):
    skill: str = Field(min_length=1)
    params: dict[str, Any] = Field(default_factory=dict)


class EventTransition(Message):
    """When ``skill`` emits ``event``, leave the step for ``goto``."""

    skill: str = Field(min_length=1)
    event: str = Field(min_length=1)
    goto: str = Field(min_length=1)


class SequenceStep(Message):
    """One step: its skills run together until they all succeed, one fails, an event fires or it times out.

    Targets are a step name, ``next``, ``succeed`` or ``fail``.
    """

    name: str = Field(min_length=1)
    skills: list[SkillActivation] = Field(min_length=1)
    on_success: str = "next"
    on_failure: str = "fail"
    on_event: list[EventTransition] = Field(default_factory=list)
    timeout: float | None = Field(default=None, gt=0.0)
    on_timeout: str = "fail"


class SequenceProgress(Message):
    step: str
    index: int
    entered: float
    reason: str = ""
