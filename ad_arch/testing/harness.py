"""SkillHarness: one skill's hooks run in this process, as the skill server runs them, with the
inputs given by the caller and everything the skill does captured.

The harness is a :class:`~ad_arch.host.SkillHost`: it binds the skill (:func:`ad_arch.host.bind`)
and serves its hooks' services, with the server's rules and the framework's own checks
(:mod:`ad_arch.contract`), so that what passes here passes in a process:

- ``activate(params)``: a dict or the params model, validated by the params model as the server
  validates a request's (a refusal raises :class:`~ad_arch.errors.ActivationRefused` with the
  server's reason, as the client does: :class:`~ad_arch.errors.InvalidParameters` when the
  skill's class is registered in this process, :func:`ad_arch.client.activation_values`);
  ``on_activate`` runs; a complex skill gets a combiner per actuator;
- ``step(**inputs)``: the given inputs become the latest values (an input not given keeps its
  last value: None until one arrives, and across activations, as a source's data object keeps
  its value), ``step`` runs on all of them, and what it returns is checked against the declared
  outputs and actuators and sent: captured in ``outputs`` (per data object, in order) and
  ``actuator_commands``; a complex skill's commands are combined first, and its
  ``fusion_<actuator>`` decisions are outputs too;
- ``report``, ``emit`` (checked against the declared events), ``succeed`` and ``fail``: captured as
  ``reports`` (:class:`~schemas.control.SkillReport`), ``events`` (:class:`~schemas.control.Event`)
  and ``finish``; as in the server, a requested finish ends the activation once the hook that
  asked returns (``on_deactivate`` runs, the final report is ``final_report``);
- ``deactivate()``: the requester's deactivation; it returns the final report;
- ``activate``/``deactivate`` of other skills: recorded in ``children`` (and ``activations``); with
  ``children=`` a :data:`ChildRunner` runs them in process too (e.g. a simulator-backed pipeline);
  a child's parameters are checked first by :func:`ad_arch.client.activation_values`, as the
  server's client checks them (a dict refused by a child class loaded here raises
  :class:`~ad_arch.errors.InvalidParameters` in the hook that activated it);
- ``memory``: an :class:`~ad_arch.testing.memory.InProcessMemory`, or the one given;
- ``now``: :attr:`clock`, a :class:`ManualClock` that stands still until advanced or set.

    with SkillHarness(Watch) as h:
        h.activate(WatchParams(colour="red"))
        h.step(target=ObjectCenter(...))
        assert h.actuator_commands["turret"][-1].pan_rate < 0

A step that raises ends the activation as failed (the server's "step raised ..." detail) and the
exception goes on to the caller, so that a test sees where. ``skill_status`` is refused: it needs
the skills as processes (:class:`ad_arch.testing.System`).
"""

from __future__ import annotations

import logging
import math
import traceback
from collections.abc import Callable, Mapping
from types import TracebackType
from typing import Any, TypeAlias

from pydantic import ValidationError

from schemas import Message
from schemas.control import ActivationReply, ChildLost, Event, SkillReport, SkillState, SkillStatus

from ..checker import check_skill
from ..client import ActivationHandle, activation_values
from ..composition import Combiner, ComplexSkill
from ..contract import (
    check_event,
    child_not_combinable,
    combine_own_commands,
    deactivation_outcome,
    events_of,
    finish_outcome,
    hook_error,
    invalid_params_reason,
    step_outputs_of,
    validate_step_result,
)
from ..errors import ActivationRefused, ADError, CompositionError, HarnessError, RequestTimeout, SkillContractError
from ..host import bind, release
from ..memory import LongTermMemory
from ..skill import Outcome, Params, Skill
from .memory import InProcessMemory

log = logging.getLogger("ad.harness")

ChildParams: TypeAlias = "Message | Mapping[str, Any] | None"
# Runs a child in process: given the parent's harness, the child's name and its parameters, it
# returns the child's harness, activated (or raises ActivationRefused).
ChildRunner: TypeAlias = "Callable[[SkillHarness, str, ChildParams], SkillHarness]"
OutputSink: TypeAlias = "Callable[[str, Message], None]"
FinalSink: TypeAlias = "Callable[[SkillReport], None]"


class ManualClock:
    """The clock of in-process runs: it stands still until advanced or set.

    One clock may serve several harnesses (a pipeline of skills shares one); a simulator-backed run
    sets it to the world's time after every physics step.
    """

    def __init__(self, start: float = 0.0) -> None:
        self._time = _finite("start", start)

    def now(self) -> float:
        return self._time

    def set(self, t: float) -> None:
        """Time is ``t`` from now on (it may go back: a reset episode starts again at 0)."""
        self._time = _finite("t", t)

    def advance(self, dt: float) -> float:
        """Let ``dt`` seconds pass; returns the new time."""
        if not (_finite("dt", dt) >= 0.0):
            raise HarnessError(f"dt={dt!r}: the clock advances by a duration >= 0; use set() to go back")
        self._time += dt
        return self._time


def _finite(name: str, value: float) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise HarnessError(f"{name}={value!r}: a time is a finite number of seconds")
    return float(value)


class InProcessActivation(ActivationHandle):
    """A child activation in this process: what ``Skill.activate`` returns under the harness.

    ``harness`` is the child's own harness when a :data:`ChildRunner` runs it, None when the
    activation is only recorded. Nothing arrives while a caller waits, so ``wait`` and
    ``next_report`` answer at once: with what is there, or RequestTimeout.
    """

    def __init__(self, skill: str, activation_id: str, params: ChildParams,
                 end: Callable[[str], SkillReport], harness: SkillHarness | None = None) -> None:
        # No zenoh: the transport of ActivationHandle is replaced, its interface kept.
        self.skill = skill
        self.activation_id = activation_id
        self.params = params
        self.harness = harness
        self.reparameterised = False
        self.final: SkillReport | None = None
        self._end = end
        self._received: list[SkillReport] = []
        self._read = 0
        self._on_final_calls: list[FinalSink] = []

    def _deliver(self, report: SkillReport) -> None:
        if self.final is not None:
            return
        self._received.append(report)
        if report.final:
            self.final = report
            for call in self._on_final_calls:
                call(report)

    def next_report(self, timeout: float | None) -> SkillReport:
        if self._read >= len(self._received):
            raise RequestTimeout(f"no report from {self.skill!r}: in process nothing arrives while waiting; "
                                 "step the harness first")
        self._read += 1
        return self._received[self._read - 1]

    def wait(self, timeout: float) -> SkillReport:
        if self.final is None:
            raise RequestTimeout(f"{self.skill!r} has not finished: in process nothing ends while waiting; "
                                 "step the harness first")
        return self.final

    def deactivate(self, *, timeout: float = 2.0, reason: str = "") -> SkillReport:
        if self.final is not None:
            return self.final
        report = self._end(reason)
        self._deliver(report)
        return report

    def close(self) -> None:
        pass


class SkillHarness:
    """Runs one skill's hooks in this process; see the module docstring.

    ``skill`` is the skill class (the harness makes the instance) or an instance not run by
    another host. ``requester`` is who activates and deactivates it (its final report says
    "deactivated by <requester>").
    """

    def __init__(self, skill: Skill | type[Skill], *, clock: ManualClock | None = None,
                 memory: LongTermMemory | None = None, children: ChildRunner | None = None,
                 requester: str = "harness") -> None:
        skill_cls = skill if isinstance(skill, type) else type(skill)
        check_skill(skill_cls)
        self.skill_cls = skill_cls
        self.name = skill_cls.name
        self.clock = clock if clock is not None else ManualClock()
        self.memory: LongTermMemory = memory if memory is not None else InProcessMemory(writer=self.name)
        self.requester = requester
        self._child_runner = children
        self.state = SkillState.IDLE
        self.activation_id: str | None = None
        self.params: Params | None = None
        self.steps = 0
        self.inputs: dict[str, Message | None] = dict.fromkeys(skill_cls.inputs)
        self._step_outputs = step_outputs_of(skill_cls)
        self._events = events_of(skill_cls)
        self.is_complex = issubclass(skill_cls, ComplexSkill)
        data_objects = [*skill_cls.outputs, *skill_cls.overrides, *skill_cls.actuators]
        if self.is_complex:
            data_objects += [f"fusion_{actuator}" for actuator in skill_cls.actuators]
        self.outputs: dict[str, list[Message]] = {name: [] for name in data_objects}
        self.actuator_commands: dict[str, list[Message]] = {
            name: [] for name in (*skill_cls.actuators, *skill_cls.overrides)}
        self.events: list[Event] = []
        self.reports: list[SkillReport] = []
        # The first succeed/fail of the current (or last) activation; final_report is how it ended.
        self.finish: Outcome | None = None
        self.final_report: SkillReport | None = None
        self.children: dict[str, InProcessActivation] = {}
        self.activations: list[InProcessActivation] = []
        self.listeners: list[tuple[str, str, Callable[[Event], None]]] = []
        self._pending: Outcome | None = None
        self._combiners: dict[str, Combiner] = {}
        self._output_sinks: list[OutputSink] = []
        self._final_sinks: list[FinalSink] = []
        self._activation_count = 0
        self._report_seq = 0
        self._event_seq = 0
        self._sent_events = 0
        self.skill: Skill = skill_cls() if isinstance(skill, type) else skill
        bind(self.skill, self)

    # ------------------------------------------------------------------ context
    def __enter__(self) -> SkillHarness:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()

    def close(self) -> None:
        """End an activation still running (as a skill process that stops) and release the skill."""
        if self.active:
            self._end(Outcome(SkillState.IDLE, detail="the harness closed"))
        release(self.skill)

    @property
    def active(self) -> bool:
        return self.state is SkillState.ACTIVE

    def combines(self, actuator: str) -> bool:
        """Whether this (complex, active) skill combines its children's commands for ``actuator``."""
        return actuator in self._combiners

    def on_output(self, sink: OutputSink) -> None:
        """Call ``sink(output, message)`` with everything the skill sends, as it is sent."""
        self._output_sinks.append(sink)

    def on_final(self, sink: FinalSink) -> None:
        """Call ``sink(report)`` with the final report of every activation, as it ends."""
        self._final_sinks.append(sink)

    # ------------------------------------------------------------------ driving the skill
    def activate(self, params: Params | Mapping[str, Any] | None = None, *,
                 activation_id: str | None = None) -> ActivationReply:
        """Activate the skill (re-parameterise it when active), as a requester's activation does."""
        # As a requester's client: refused here with InvalidParameters if the class is registered.
        values = activation_values(self.name, params, self.skill_cls)
        try:
            validated = self.skill_cls.params.model_validate(values)
        except ValidationError as exc:
            raise ActivationRefused(self.name, invalid_params_reason(self.skill_cls, exc)) from None
        if self.active:
            error = self._hook("on_activate", lambda: self.skill.on_activate(validated))
            if error is not None:
                raise ActivationRefused(self.name, error)
            self.params = validated
            self._settle()
            return ActivationReply(skill=self.name, activation_id=self.activation_id or "", accepted=True,
                                   reparameterised=True)
        if self.is_complex:
            assert isinstance(self.skill, ComplexSkill)
            try:
                self._combiners = {a: Combiner(a, schema, self.skill.combination(a, validated), self.name)
                                   for a, schema in self.skill_cls.actuators.items()}
            except CompositionError as exc:
                raise ActivationRefused(self.name, str(exc)) from None
        self._activation_count += 1
        self.activation_id = activation_id or f"{self.name}-{self._activation_count}"
        self.state = SkillState.ACTIVE
        self.params = validated
        self.finish = self._pending = None
        self.final_report = None
        self.children = {}
        error = self._hook("on_activate", lambda: self.skill.on_activate(validated))
        if error is not None:
            self._end(Outcome(SkillState.FAILED, detail=error), call_hook=False)
            raise ActivationRefused(self.name, error)
        self._report(detail=f"activated by {self.requester}")
        self._settle()
        return ActivationReply(skill=self.name, activation_id=self.activation_id, accepted=True)

    def feed(self, **inputs: Message | None) -> None:
        """Make these the latest values of the named inputs, without stepping."""
        declared = self.skill_cls.inputs
        for name, value in inputs.items():
            spec = declared.get(name)
            if spec is None:
                raise HarnessError(f"{self.name} has no input {name!r}; its inputs are {sorted(declared)}")
            if value is not None and not isinstance(value, spec.schema):
                raise HarnessError(f"input {name!r} of {self.name} takes {spec.schema.__name__} "
                                   f"(from {spec.source}), not {type(value).__name__}")
            self.inputs[name] = value

    def step(self, **inputs: Message | None) -> dict[str, Message]:
        """Feed ``inputs``, step the skill on the latest value of every input, and send what it
        returns; returns what was sent (``{output: message}``, empty for a step that returned None)."""
        if not self.active:
            raise HarnessError(f"{self.name} is not active (it is {self.state.value}); activate it before stepping")
        self.feed(**inputs)
        try:
            outputs = validate_step_result(self.name, self._step_outputs, self.skill.step(**self.inputs))
        except Exception as exc:
            self._fail_now(f"step raised {type(exc).__name__}: {exc}")
            raise
        self.steps += 1
        if not self._combiners:
            self._send(outputs)
            self._settle()
            return outputs
        try:
            combined, selections = combine_own_commands(self.name, self._combiners, outputs, self.clock.now())
        except Exception as exc:
            self._fail_now(f"combining raised {type(exc).__name__}: {exc}")
            raise
        decisions = {f"fusion_{combiner.actuator}": combiner.decision(selection) for combiner, selection in selections}
        self._send(combined)
        self._send(decisions)
        self._settle()
        return {**combined, **decisions}

    def deactivate(self, reason: str = "") -> SkillReport:
        """The requester's deactivation: ``on_deactivate``, the children, the final report (returned).
        A skill that is not active answers with its last report, as the server does."""
        if not self.active:
            if self.reports:
                return self.final_report or self.reports[-1]
            return self._report(state=SkillState.IDLE, final=True, detail="was not active")
        returned: list[object] = []
        error = self._hook("on_deactivate", lambda: returned.append(self.skill.on_deactivate()))
        outcome = deactivation_outcome(returned[0] if returned else None, error, self.requester, reason)
        return self._end(outcome, call_hook=False)

    def child_command(self, child: str, actuator: str, command: Message) -> dict[str, Message]:
        """A child's command for one of this complex skill's actuators, into its combiner. With a
        rule whose timing is ``child_command`` the combination is sent at once (and returned)."""
        combiner = self._combiners.get(actuator)
        if combiner is None:
            raise HarnessError(f"{self.name} combines no commands for {actuator!r} "
                               f"(it combines {sorted(self._combiners)} while active)")
        if not combiner.allows(child):
            raise child_not_combinable(self.name, child, actuator)
        now = self.clock.now()
        combiner.offer(child, command, now)
        if not combiner.on_child_command:
            return {}
        try:
            selection = combiner.select(now)
        except CompositionError as exc:
            self.request_finish(Outcome(SkillState.FAILED, detail=str(exc)))
            self._settle()
            return {}
        sent = {actuator: selection.command, f"fusion_{actuator}": combiner.decision(selection)}
        self._send({actuator: selection.command})
        self._send({f"fusion_{actuator}": sent[f"fusion_{actuator}"]})
        return sent

    def child_stopped(self, child: str, state: SkillState, detail: str = "") -> None:
        """A recorded child ends on its own (finished, failed, crashed): its final report, then the
        ``child_lost`` event and ``on_child_stopped``, as the server tells a parent."""
        handle = self.children.get(child)
        if handle is None:
            raise HarnessError(f"{self.name} has no active child {child!r}; its children are {sorted(self.children)}")
        handle._deliver(SkillReport(skill=child, activation_id=handle.activation_id, seq=0, stamp=self.clock.now(),
                                    state=state, final=True, detail=detail))

    def send_event(self, skill: str, event: str, payload: Message | None = None) -> Event:
        """Deliver an event of ``skill`` to the callbacks this skill registered for it with ``listen``."""
        self._sent_events += 1
        message = Event(name=event, source=skill, seq=self._sent_events, stamp=self.clock.now(), payload=payload)
        for source, name, callback in list(self.listeners):
            if source == skill and name == event:
                callback(message)
        self._settle()
        return message

    # ------------------------------------------------------------------ SkillHost: the hooks' services
    def now(self) -> float:
        return self.clock.now()

    def memory_for(self, skill: Skill) -> LongTermMemory:
        return self.memory

    def publish_report(self, *, progress: float | None = None, error: float | None = None,
                       detail: str = "") -> None:
        self._report(progress=progress, error=error, detail=detail)

    def emit(self, event: str, payload: Message | None = None) -> None:
        check_event(self.name, self._events, event, payload)
        self._event_seq += 1
        self.events.append(Event(name=event, source=self.name, seq=self._event_seq, stamp=self.clock.now(),
                                 payload=payload))

    def request_finish(self, outcome: Outcome) -> None:
        if self.active and self._pending is None:
            self._pending = outcome
            if self.finish is None:
                self.finish = outcome

    def activate_child(self, skill: str, params: ChildParams, *, timeout: float) -> ActivationHandle:
        self._forget_inputs_from(skill)
        values = activation_values(skill, params)  # as the server's client, before anything is activated
        current = self.children.get(skill)
        if current is not None and current.final is None:
            if current.harness is not None:
                current.harness.activate(values)
            current.params = params
            current.reparameterised = True
            return current
        if self._child_runner is None:
            count = sum(1 for a in self.activations if a.skill == skill) + 1
            activation_id = f"{skill}-{count}"
            handle = InProcessActivation(skill, activation_id, params,
                                         end=lambda reason: self._recorded_end(skill, activation_id, reason))
        else:
            child = self._child_runner(self, skill, params)
            for actuator in child.skill_cls.actuators:
                combiner = self._combiners.get(actuator)
                if combiner is not None and not combiner.allows(skill):
                    child.deactivate(reason=f"{self.name} cannot combine its commands")
                    raise child_not_combinable(self.name, skill, actuator)
            handle = InProcessActivation(skill, child.activation_id or "", params, end=child.deactivate,
                                         harness=child)
            child.on_final(handle._deliver)
        handle._on_final_calls.append(lambda report: self._child_ended(handle, report))
        self.children[skill] = handle
        self.activations.append(handle)
        return handle

    def deactivate_child(self, skill: str) -> None:
        handle = self.children.pop(skill, None)
        if handle is None:
            raise SkillContractError(f"{self.name} has not activated {skill!r}; children: {sorted(self.children)}")
        handle.deactivate(reason=f"released by {self.name}")
        for combiner in self._combiners.values():
            combiner.forget(skill)

    def status_of(self, skill: str) -> SkillStatus:
        raise HarnessError(f"{self.name} asked for skill_status({skill!r}), which the in-process harness does "
                           "not answer; test that with the skills as processes (ad_arch.testing.System)")

    def listen_events(self, skill: str, event: str, callback: Callable[[Event], None]) -> None:
        self.listeners.append((skill, event, callback))

    def unlisten_all(self) -> None:
        self.listeners.clear()

    # ------------------------------------------------------------------ inside
    def _report(self, *, state: SkillState | None = None, final: bool = False, progress: float | None = None,
                error: float | None = None, detail: str = "") -> SkillReport:
        self._report_seq += 1
        report = SkillReport(skill=self.name, activation_id=self.activation_id, seq=self._report_seq,
                             stamp=self.clock.now(), state=state or self.state, final=final, progress=progress,
                             error=error, detail=detail)
        self.reports.append(report)
        return report

    def _hook(self, hook: str, fn: Callable[[], object]) -> str | None:
        """Run a hook as the server does: None, or what it raised as the message (logged)."""
        try:
            fn()
        except ADError as exc:
            log.info("%s.%s raised %s: %s", self.name, hook, type(exc).__name__, exc)
            return hook_error(hook, exc)
        except Exception as exc:
            log.error("%s.%s raised:\n%s", self.name, hook, traceback.format_exc())
            return hook_error(hook, exc)
        return None

    def _settle(self) -> None:
        """A finish the last hook asked for ends the activation now that the hook has returned."""
        if self._pending is not None and self.active:
            self._end(self._pending)

    def _fail_now(self, detail: str) -> None:
        self._pending = None
        self.request_finish(Outcome(SkillState.FAILED, detail=detail))
        self._settle()

    def _end(self, outcome: Outcome, *, call_hook: bool = True) -> SkillReport:
        """End the activation: ``on_deactivate``, listeners, children, combiners, the final report."""
        if call_hook:
            outcome = finish_outcome(outcome, self._hook("on_deactivate", self.skill.on_deactivate))
        self.unlisten_all()
        children, self.children = self.children, {}
        for child, handle in children.items():
            try:
                handle.deactivate(reason=f"parent {self.name} stopped")
            except ADError as exc:
                log.warning("could not deactivate child %s: %s", child, exc)
        self._combiners = {}
        self.state = outcome.state
        self._pending = None
        report = self._report(error=outcome.error, detail=outcome.detail, final=True)
        self.final_report = report
        self.activation_id = None
        for sink in list(self._final_sinks):
            sink(report)
        return report

    def _send(self, outputs: Mapping[str, Message]) -> None:
        for out, message in outputs.items():
            self.outputs[out].append(message)
            commands = self.actuator_commands.get(out)
            if commands is not None:
                commands.append(message)
            for sink in self._output_sinks:
                sink(out, message)

    def _forget_inputs_from(self, skill: str) -> None:
        """A skill activated (again) starts afresh: its data from an earlier activation is stale."""
        for name, spec in self.skill_cls.inputs.items():
            if spec.skill == skill:
                self.inputs[name] = None

    def _child_ended(self, handle: InProcessActivation, report: SkillReport) -> None:
        """A child's final report: if it ended on its own (not released by this skill), tell the skill."""
        if self.children.get(handle.skill) is not handle:
            return
        del self.children[handle.skill]
        for combiner in self._combiners.values():
            combiner.forget(handle.skill)
        if not self.active:
            return
        self.emit("child_lost", ChildLost(child=handle.skill, state=report.state, detail=report.detail))
        self._hook("on_child_stopped",
                   lambda: self.skill.on_child_stopped(handle.skill, report.state, report.detail))
        self._settle()

    def _recorded_end(self, skill: str, activation_id: str, reason: str) -> SkillReport:
        why = f": {reason}" if reason else ""
        return SkillReport(skill=skill, activation_id=activation_id, seq=0, stamp=self.clock.now(),
                           state=SkillState.IDLE, final=True, detail=f"deactivated by {self.name}{why}")


__all__ = ["ChildRunner", "InProcessActivation", "ManualClock", "SkillHarness"]
