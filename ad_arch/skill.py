"""What a skill author writes: declarations as class attributes, and small hooks.

    class Watch(Skill):
        name = "watch"
        level = Level.AUTOMATIC
        kind = SkillKind.SENSORIMOTOR
        params = WatchParams
        inputs = {"target": from_skill("object_center", "center", ObjectCenter, trigger=True)}
        outputs = {"turret": TurretVelocityCommand}

        def on_activate(self, params: WatchParams) -> None: ...
        def step(self, target: ObjectCenter | None) -> TurretVelocityCommand | None: ...

Lifecycle (the framework owns the loop, see ``ad_arch.server``):

- ``__init__``: configuration only, no I/O; it takes no arguments.
- ``on_activate(params)``: just-in-time set-up when a requester activates the skill, with its
  validated parameters. Inputs are already connected. It may activate other skills
  (``self.activate``) for data flow. Raising refuses the activation with the message.
- ``step(**inputs)``: called by the active object, at ``rate_hz`` or on each new sample of
  the ``trigger`` input, with the latest value of every input (None until one arrives). It
  must not block. It returns the outputs: the message itself when the skill has one output,
  a mapping ``{output_name: message}`` for several, or None for nothing this step.
- ``on_deactivate()``: release what ``on_activate`` took. When a requester deactivates the
  skill it may return an :class:`Outcome` for the final report (gotogoal: reached or not, and
  the final error); otherwise the final state is ``idle``.

Inside hooks a skill may call ``report``, ``emit``, ``succeed``, ``fail``, ``activate``,
``deactivate``, ``skill_status``, ``listen``, ``now`` and use ``memory`` (long-term memory). They
are served by the skill's host (:mod:`ad_arch.host`): the skill server, or the in-process
harness of :mod:`ad_arch.testing`.
"""

from __future__ import annotations

import logging
from collections.abc import Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, ClassVar

from schemas import Message
from schemas.control import Level, SkillKind, SkillState

from .errors import SkillContractError

if TYPE_CHECKING:
    from collections.abc import Callable

    from schemas.control import Event, SkillStatus

    from .client import ActivationHandle
    from .host import SkillHost
    from .memory import LongTermMemory


class Params(Message):
    """Base of a skill's parameter model (unknown fields, NaN and inf are refused)."""


class NoParams(Params):
    pass


@dataclass(frozen=True)
class Input:
    """Where an input comes from: ``skill``/``obj`` for a data object, or a sensor."""

    schema: type[Message]
    skill: str | None = None
    obj: str | None = None
    sensor: str | None = None
    trigger: bool = False
    # s without a sample, while active, after which the input is stale: the activation then ends
    # failed (event ``input_stale``) instead of stepping on an old value. None: never stale.
    stale_after: float | None = None

    def __post_init__(self) -> None:
        if self.stale_after is not None and not (isinstance(self.stale_after, (int, float)) and self.stale_after > 0):
            raise SkillContractError(f"input from {self.source}: stale_after={self.stale_after!r}; give a number "
                                     "of seconds > 0, or None to never take it as stale")

    @property
    def source(self) -> str:
        return f"sensors/{self.sensor}" if self.sensor else f"{self.skill}/{self.obj}"


def from_skill(skill: str, obj: str, schema: type[Message], *, trigger: bool = False,
               stale_after: float | None = None) -> Input:
    """An input read from another skill's data object."""
    return Input(schema=schema, skill=skill, obj=obj, trigger=trigger, stale_after=stale_after)


def from_sensor(sensor: str, schema: type[Message], *, trigger: bool = False,
                stale_after: float | None = None) -> Input:
    """An input read from a sensor server; ``stale_after``: see :class:`Input`."""
    return Input(schema=schema, sensor=sensor, trigger=trigger, stale_after=stale_after)


@dataclass(frozen=True)
class Outcome:
    """How an activation ended, for the final report."""

    state: SkillState
    error: float | None = None
    detail: str = ""

    def __post_init__(self) -> None:
        if self.state is SkillState.ACTIVE:
            raise SkillContractError("an Outcome is final: use idle, succeeded or failed, not active")


class Skill:
    """Base class of every skill; see the module docstring for the contract."""

    name: ClassVar[str] = ""
    level: ClassVar[Level] = Level.AUTOMATIC
    kind: ClassVar[SkillKind] = SkillKind.PERCEPTIVE
    always_active: ClassVar[bool] = False
    params: ClassVar[type[Params]] = NoParams
    inputs: ClassVar[Mapping[str, Input]] = {}
    outputs: ClassVar[Mapping[str, type[Message]]] = {}
    # Movement commands, by actuator name. Each is also a data object of the same name. On
    # activation the framework claims the actuator, or, when a complex skill above this one
    # holds it, leaves the commands in the data object for that skill to combine.
    actuators: ClassVar[Mapping[str, type[Message]]] = {}
    events: ClassVar[Mapping[str, type[Message] | None]] = {}
    # Actuators this skill overrides while its stimulus lasts (a Reflex's commands go to
    # actuators/<a>/reflex, not through a claim); empty for every other skill.
    overrides: ClassVar[Mapping[str, type[Message]]] = {}
    rate_hz: ClassVar[float | None] = None
    trigger: ClassVar[str | None] = None
    # Input-driven skills step on their trigger's delivery thread when free (no hand-off);
    # a step that makes blocking calls (activate, status, listen) must set this False.
    step_on_delivery: ClassVar[bool] = True

    _host: SkillHost | None = None

    # hooks
    def on_activate(self, params: Any) -> None:
        """Set up for this activation; raising refuses it."""

    def step(self, **inputs: Any) -> Message | Mapping[str, Message] | None:
        raise NotImplementedError(f"skill {self.name!r} must implement step()")

    def on_deactivate(self) -> Outcome | None:
        """Release what on_activate took; may return the Outcome of a requested deactivation."""
        return None

    def on_child_stopped(self, child: str, state: SkillState, detail: str) -> None:
        """A skill this one activated has stopped on its own (finished, failed or crashed)."""
        self.log.warning("child skill %s stopped: %s %s", child, state.value, detail)

    # services the framework provides to hooks
    @property
    def log(self) -> logging.Logger:
        return logging.getLogger(f"ad.skill.{self.name}")

    def _bind(self, host: SkillHost | None) -> None:
        # Called by ad_arch.host only: the one place a skill is bound to what runs it.
        if host is not None and self._host is not None and self._host is not host:
            raise SkillContractError(f"skill {self.name!r} is already run by another host; release it first")
        self._host = host

    def _running(self) -> SkillHost:
        if self._host is None:
            raise SkillContractError(
                f"skill {self.name!r} used a framework service outside a running server; "
                "run it with `ad run` (or ad_arch.testing.SkillHarness for unit tests)"
            )
        return self._host

    @property
    def running(self) -> bool:
        """Whether a host runs this skill (its services are usable)."""
        return self._host is not None

    @property
    def activation_id(self) -> str | None:
        """The id of the current activation (None when not active)."""
        return self._running().activation_id

    @property
    def memory(self) -> LongTermMemory:
        """The long-term memory (``ad memory``): ``load``, ``store`` and list records."""
        return self._running().memory_for(self)

    def now(self) -> float:
        return self._running().now()

    def report(self, *, progress: float | None = None, error: float | None = None, detail: str = "") -> None:
        self._running().publish_report(progress=progress, error=error, detail=detail)

    def emit(self, event: str, payload: Message | None = None) -> None:
        self._running().emit(event, payload)

    def succeed(self, *, error: float | None = None, detail: str = "") -> None:
        """End this activation as succeeded (e.g. goal reached) once the current hook returns."""
        self._running().request_finish(Outcome(SkillState.SUCCEEDED, error, detail))

    def fail(self, detail: str, *, error: float | None = None) -> None:
        """End this activation as failed, with the reason."""
        self._running().request_finish(Outcome(SkillState.FAILED, error, detail))

    def activate(self, skill: str, params: Message | Mapping[str, Any] | None = None,
                 *, timeout: float = 2.0) -> ActivationHandle:
        """Activate another skill for this activation (data flow); it is released with this one.

        Give the child's own parameter model, ``self.activate("object_center",
        ObjectCenterParams(colour=..., tag=...))``. A mapping is accepted too: if the child's class
        is loaded in this process (``ad_arch.registry`` has it; nothing is loaded for this), the
        mapping is validated against its model at once, and a field it refuses raises
        :class:`~ad_arch.errors.InvalidParameters` naming the skill and the field; otherwise it is
        sent as it is and the child validates it, refusing the activation with the same reasons
        (:class:`~ad_arch.errors.ActivationRefused`). See :func:`ad_arch.client.activation_values`.
        """
        return self._running().activate_child(skill, params, timeout=timeout)

    def deactivate(self, skill: str) -> None:
        """Deactivate a skill this one activated."""
        self._running().deactivate_child(skill)

    def skill_status(self, skill: str) -> SkillStatus:
        """Another skill's status (level, actuators, state)."""
        return self._running().status_of(skill)

    def listen(self, skill: str, event: str, callback: Callable[[Event], None]) -> None:
        """Register with ``skill``'s event manager for ``event`` until ``unlisten`` or the end of
        this activation. The callback runs on a zenoh thread: keep it to setting a flag."""
        self._running().listen_events(skill, event, callback)

    def unlisten(self) -> None:
        self._running().unlisten_all()


