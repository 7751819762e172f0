"""Sequencing (Fig. 5 of the AD paper): activate and deactivate skills over time.

A sequence is declarative and arrives as the activation's parameters, so any client can run
one (``ad activate sequencer --params-json '{"steps": [...]}'``):

    steps:
      - name: turn
        skills: [{skill: turn_to_goal, params: {x: 2.0, y: 1.0}}]
        on_success: go              # when every skill of the step reports succeeded
        on_failure: fallback        # when one fails, or is lost
      - name: go
        skills: [{skill: goto_goal, params: {x: 2.0, y: 1.0}}]
        on_success: succeed
        on_event: [{skill: goto_goal, event: blocked, goto: fallback}]
      - name: fallback
        skills: [{skill: back_off}]
        on_success: fail

Before entering a step the sequencer reads each skill's status and refuses to run two skills
that command the same actuator at once, naming both. The deliberative sequencer runs one
deliberative skill at a time and nothing else.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from typing import Any

from pydantic import Field, model_validator

from schemas.composition import SequenceProgress, SequenceStep
from schemas.control import Event, Level, SkillKind, SkillState

from .client import ActivationHandle
from .errors import ADError, CompositionError
from .skill import Params, Skill

TERMINALS = ("next", "succeed", "fail")


class SequenceParams(Params):
    steps: list[SequenceStep] = Field(min_length=1)
    start: str | None = None

    @model_validator(mode="after")
    def _targets_exist(self) -> SequenceParams:
        names = [s.name for s in self.steps]
        duplicates = sorted({n for n in names if names.count(n) > 1})
        if duplicates:
            raise ValueError(f"step names must be unique; repeated: {duplicates}")
        known = set(names) | set(TERMINALS)
        for step in self.steps:
            targets = [step.on_success, step.on_failure, step.on_timeout, *(e.goto for e in step.on_event)]
            unknown = [t for t in targets if t not in known]
            if unknown:
                raise ValueError(f"step {step.name!r} goes to unknown {unknown}; use a step name or {TERMINALS}")
            if step == self.steps[-1] and "next" in targets:
                raise ValueError(f"last step {step.name!r} cannot go to 'next'; use 'succeed' or 'fail'")
        if self.start is not None and self.start not in names:
            raise ValueError(f"start {self.start!r} is not a step; steps: {names}")
        return self


class Sequencer(Skill):
    """The framework's sequencing skill; register a subclass with a name and a level."""

    kind = SkillKind.PERCEPTIVE
    params = SequenceParams
    events = {"step_entered": SequenceProgress}
    rate_hz = 20.0
    one_deliberative_at_a_time = False

    def on_activate(self, params: SequenceParams) -> None:
        self.sequence = params
        self.fired: list[str] = []
        self.lock = threading.Lock()
        self.enter(params.start or params.steps[0].name, "start")

    # one step
    def enter(self, name: str, reason: str) -> None:
        index = [s.name for s in self.sequence.steps].index(name)
        step = self.sequence.steps[index]
        self.check_step(step)
        self.current, self.index = step, index
        self.entered = self.now()
        with self.lock:
            self.fired = []
        self.handles: dict[str, ActivationHandle] = {}
        for activation in step.skills:
            self.handles[activation.skill] = self.activate(activation.skill, activation.params)
        for transition in step.on_event:
            self.listen(transition.skill, transition.event, self._firer(transition.goto))
        self.emit("step_entered", SequenceProgress(step=name, index=index, entered=self.entered, reason=reason))
        self.report(progress=index / len(self.sequence.steps), detail=f"step {name!r} ({reason})")

    def _firer(self, goto: str) -> Callable[[Event], None]:
        """An event listener that takes the transition to ``goto`` (at the next step)."""
        def fire(event: Event) -> None:
            with self.lock:
                self.fired.append(goto)
        return fire

    def check_step(self, step: SequenceStep) -> None:
        users: dict[str, str] = {}
        for activation in step.skills:
            status = self.skill_status(activation.skill)
            if self.one_deliberative_at_a_time and (status.level is not Level.DELIBERATIVE or len(step.skills) > 1):
                raise CompositionError(
                    f"step {step.name!r}: the deliberative sequencer runs exactly one deliberative skill per step; "
                    f"{activation.skill!r} is {status.level.value} and the step has {len(step.skills)} skills")
            for use in status.actuators:
                if use.actuator in users:
                    raise CompositionError(
                        f"step {step.name!r} would run {users[use.actuator]!r} and {activation.skill!r} at once, "
                        f"both on actuator {use.actuator!r}; sequence them, or fuse them in a complex skill")
                users[use.actuator] = activation.skill

    def step(self, **inputs: Any) -> None:
        with self.lock:
            fired = self.fired[:1]
        if fired:
            self.leave(fired[0], "event")
            return
        finals = {name: h.final for name, h in self.handles.items()}
        failed = {n: f for n, f in finals.items() if f is not None and f.state is not SkillState.SUCCEEDED}
        if failed:
            detail = "; ".join(f"{n}: {f.state.value} {f.detail}" for n, f in failed.items())
            self.leave(self.current.on_failure, f"failure of {detail}")
        elif all(f is not None for f in finals.values()):
            self.leave(self.current.on_success, "its skills succeeded")
        elif self.current.timeout is not None and self.now() - self.entered > self.current.timeout:
            self.leave(self.current.on_timeout, f"timeout after {self.current.timeout:g}s")

    def leave(self, target: str, reason: str) -> None:
        for name, handle in self.handles.items():
            if handle.final is None:
                self.deactivate(name)
        self.unlisten()
        if target == "next":
            target = self.sequence.steps[self.index + 1].name
        if target == "succeed":
            self.succeed(detail=f"sequence done after step {self.current.name!r} ({reason})")
        elif target == "fail":
            self.fail(f"sequence failed in step {self.current.name!r}: {reason}")
        else:
            try:
                self.enter(target, f"after {self.current.name!r}: {reason}")
            except ADError as exc:
                self.fail(f"cannot enter step {target!r}: {exc}")
