"""Messages of the skill protocol: activation, deactivation, status, reports, events, errors."""

from __future__ import annotations

import enum
from typing import Any

from pydantic import Field, SerializeAsAny, field_validator, model_validator

from .base import Message, resolve_typed_payload


class Level(str, enum.Enum):
    """The two levels of the AD architecture; a skill is activated only from its level or above."""

    AUTOMATIC = "automatic"
    DELIBERATIVE = "deliberative"

    @property
    def rank(self) -> int:
        return 1 if self is Level.DELIBERATIVE else 0


class SkillKind(str, enum.Enum):
    PERCEPTIVE = "perceptive"
    SENSORIMOTOR = "sensorimotor"
    DELIBERATIVE = "deliberative"


class SkillState(str, enum.Enum):
    IDLE = "idle"
    ACTIVE = "active"
    SUCCEEDED = "succeeded"
    FAILED = "failed"

    @property
    def is_final(self) -> bool:
        return self is not SkillState.ACTIVE


class Requester(Message):
    """Who asks: a skill (with its level) or a user/client (level None, allowed everywhere)."""

    name: str = Field(min_length=1)
    level: Level | None = None

    @property
    def is_user(self) -> bool:
        return self.level is None


class ActivationRequest(Message):
    requester: Requester
    activation_id: str = Field(min_length=1)
    # Validated by the skill against its own parameter model; see the skill's status for it.
    params: dict[str, Any] = Field(default_factory=dict)
    # The activators above the requester, root first: a skill whose actuator is held by one of
    # them sends its commands through its data objects instead of claiming the actuator.
    chain: list[str] = Field(default_factory=list)
    # A user's activation that outlives the requester: not ended when the requester's liveliness
    # token goes away, only by a deactivation (or by the skill's own watchdogs). A skill may not
    # detach what it activates: its children end with it.
    detached: bool = False


class ActivationReply(Message):
    skill: str
    activation_id: str
    accepted: bool
    reason: str = ""
    reparameterised: bool = False
    # s without a Heartbeat after which the activator may take the skill as not responding;
    # None from a server that sends no heartbeat.
    heartbeat_timeout: float | None = Field(default=None, gt=0.0)


class Heartbeat(Message):
    """Sent every ``period`` s by an active skill's server while its active object is not stuck
    (no step running for longer than its stall limit). The activator's handle takes the skill as
    not responding after ``timeout`` s without one."""

    skill: str
    activation_id: str | None = None
    seq: int = Field(ge=0)
    stamp: float
    period: float = Field(gt=0.0)
    timeout: float = Field(gt=0.0)


class DeactivationRequest(Message):
    requester: Requester
    reason: str = ""


class SkillReport(Message):
    """A skill's state while active, and its final word when it stops (``final=True``)."""

    skill: str
    activation_id: str | None = None
    seq: int = Field(ge=0)
    stamp: float
    state: SkillState
    final: bool = False
    progress: float | None = Field(default=None, ge=0.0, le=1.0)
    # The skill's own measure of how far it is from its goal (e.g. metres, pixels).
    error: float | None = None
    detail: str = ""


class IOInfo(Message):
    name: str
    key: str
    schema_ref: str


class InputInfo(IOInfo):
    # Samples missing from the numbered sequences of this input's publishers since the server started.
    lost: int = Field(default=0, ge=0)


class ActuatorMode(str, enum.Enum):
    """How an active sensorimotor skill's commands reach an actuator."""

    DIRECT = "direct"          # it holds the claim and puts on the actuator's cmd key
    VIA_PARENT = "via_parent"  # a complex skill above it holds the claim and reads its data object


class ActuatorUse(Message):
    actuator: str
    data_key: str
    schema_ref: str
    mode: ActuatorMode | None = None
    holder: str | None = None


class SkillStatus(Message):
    skill: str
    robot: str
    level: Level
    kind: SkillKind
    always_active: bool
    state: SkillState
    activated_by: str | None = None
    # The activation was requested detached: it survives its activator, `ad deactivate` ends it.
    detached: bool = False
    activation_id: str | None = None
    params_schema: str
    params: dict[str, Any] | None = None
    inputs: list[InputInfo] = Field(default_factory=list)
    outputs: list[IOInfo] = Field(default_factory=list)
    actuators: list[ActuatorUse] = Field(default_factory=list)
    events: list[IOInfo] = Field(default_factory=list)
    listeners: list[str] = Field(default_factory=list)
    children: list[str] = Field(default_factory=list)
    # A complex skill's children's command streams (``child/actuator``) it has combined since its
    # server started, with the samples missing from their numbered sequences.
    child_commands: list[InputInfo] = Field(default_factory=list)
    last_report: SkillReport | None = None
    pid: int
    host: str
    steps: int = 0


class EventRegistration(Message):
    listener: str = Field(min_length=1)
    subscribe: bool = True


class Ack(Message):
    ok: bool = True
    detail: str = ""


class ErrorReply(Message):
    """Sent with ``reply_err``: what was wrong and what to do."""

    code: str
    message: str


class Event(Message):
    """An event from a skill's event manager, with a typed payload.

    On the wire the payload is a nested map and ``payload_schema`` names its model, so the
    receiver validates it into that class (a receiver that does not know it keeps the map).
    """

    name: str
    source: str
    seq: int = Field(ge=0)
    stamp: float
    payload_schema: str | None = None
    payload: SerializeAsAny[Message] | dict[str, Any] | None = None

    @model_validator(mode="before")
    @classmethod
    def _typed_payload(cls, data: Any) -> Any:
        return resolve_typed_payload(data, "payload", "payload_schema")

    @field_validator("payload_schema")
    @classmethod
    def _known_name(cls, value: str | None) -> str | None:
        if value is not None and not value:
            raise ValueError("payload_schema must be a schema name or absent")
        return value


class InputRejected(Message):
    """A sample on one of a skill's inputs that did not decode; it was not used."""

    input: str
    key: str
    reason: str


class SamplesLost(Message):
    """Samples missing from the numbered sequence of one of a skill's inputs, or of a child's
    command stream a complex skill combines (``input`` is then ``child/actuator``): the step or the
    combination used the last value that arrived. Told at most once a second per input; ``count`` is what was lost
    since the last such event, ``total`` since the skill's server started."""

    input: str
    key: str
    count: int = Field(ge=1)
    total: int = Field(ge=1)
    sources: list[str] = Field(description="the publishers (zenoh entity ids) whose sequences had the gaps")


class InputStale(Message):
    """An input that declares ``stale_after`` got no sample for longer than that while the skill was
    active (its source stopped: a hung sensor server, a lost link); the activation ends failed."""

    input: str
    source: str  # sensors/<name> or <skill>/<object>
    silent_for: float  # s on the skill's clock since its last sample (or since the activation began)
    stale_after: float


class ChildLost(Message):
    """A skill this skill activated has stopped (failed, crashed or finished)."""

    child: str
    state: SkillState
    detail: str = ""
