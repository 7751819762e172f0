"""The skills a skill activates for its activation, and, for a complex skill, the combination of
their commands on the actuators it owns (Fig. 8 of the AD paper).

A complex skill combines and sends at its rate (each step); with a rule whose ``timing`` is
``child_command`` it also combines and sends on each child command, on that command's delivery
thread (:meth:`Children.send_combined`). Every send of its actuator commands holds the send lock,
so that they leave in the order they were combined.

When a combiner finds a required child lost (:mod:`ad_arch.composition`), the complex skill halts
there and then, on whichever thread found it: the stop command goes out on every actuator it
owns, each ``fusion_<actuator>`` says why, the event ``required_child_lost`` names the child and
the cause, and the activation is asked to end failed with the reason as its detail. From then on
only stop commands leave until the activation ends. A rule with a ``fallback`` goes on with that
child alone instead.
"""

from __future__ import annotations

import logging
import threading
import traceback
from collections.abc import Callable, Mapping
from typing import Any

import zenoh

from schemas import Message
from schemas.codec import DecodeError
from schemas.composition import ChannelValue, ChildLossCause, FusionDecision, RequiredChildLost
from schemas.control import InputInfo, InputRejected, SkillReport, SkillState
from schemas.provenance import Provenance

from ..actuation import zero_command
from ..client import ActivationHandle, Client
from ..clock import Clock
from ..composition import ChildLoss, Combiner, ComplexSkill, Selection
from ..contract import combine_own_commands
from ..errors import ADError, CompositionError, SkillContractError
from ..skill import Outcome, Params
from .activation import Activation, Undeclarable
from .events import EventManager
from .heartbeat import HeartbeatSender
from .inputs import Inputs
from .local_bus import LocalBus, subscribe_data
from .losses import LostSamples
from .outputs import DataObjects

log = logging.getLogger("ad.server")

# How long the deactivation of a child taken as not responding waits for its answer (on its own
# thread): a child stopped for longer than zenoh's lease has lost its session, and ends its
# activation itself when it runs again.
DEACTIVATE_UNRESPONSIVE_S = 2.0


class Children:
    """Child activations (released with the parent's activation) and the combiners of a complex skill."""

    def __init__(self, session: zenoh.Session, client: Client, skill: str, activation: Activation, clock: Clock, *,
                 inputs: Inputs, outputs: DataObjects, events: EventManager,
                 on_stopped: Callable[[str, SkillReport], None], request_finish: Callable[[Outcome], None],
                 heartbeat: HeartbeatSender, bus: LocalBus | None = None) -> None:
        self._session = session
        self._bus = bus
        self._client = client
        self._skill = skill
        self._activation = activation
        self._clock = clock
        self._inputs = inputs
        self._outputs = outputs
        self._events = events
        self._on_stopped = on_stopped
        self._request_finish = request_finish
        self._heartbeat = heartbeat
        self._handles: dict[str, ActivationHandle] = {}
        self._combiners: dict[str, Combiner] = {}
        self._command_subs: dict[str, list[Undeclarable]] = {}
        # The children's command streams it has combined (``child/actuator``: key, schema), and
        # the samples missing from their numbered sequences, as a skill's inputs count theirs.
        self._command_streams: dict[str, tuple[str, str]] = {}
        self.losses = LostSamples(events)
        # Combining and sending the actuator commands (steps and child commands).
        self._send_lock = threading.Lock()
        # Why the complex skill only sends stop commands now (a required child is lost), or None.
        self._halted: str | None = None
        # Children found lost while their activation went on (silent): released without waiting.
        self._silent: set[str] = set()

    def names(self) -> list[str]:
        return sorted(self._handles)

    # ------------------------------------------------------------------ activations
    def activate(self, skill: str, params: Message | Mapping[str, Any] | None, *, timeout: float) -> ActivationHandle:
        activation = self._activation
        generation = activation.generation

        def on_stopped(report: SkillReport) -> None:
            # A zenoh callback: drop the child's commands now, tell the skill on its own thread.
            if activation.generation != generation or self._handles.get(skill) is not handle:
                return
            self._handles.pop(skill, None)
            # Its handle is closed (each of its subscriptions holds a thread) off this callback's
            # thread, which may be one of them; one taken as hung here may still be running its
            # activation (its heartbeats lost on the way), and is told to end it first.
            threading.Thread(target=self._settle, args=(skill, handle),
                             name=f"{self._skill}-settle-{skill}", daemon=True).start()
            if report.state is SkillState.SUCCEEDED:
                for combiner in list(self._combiners.values()):
                    combiner.forget(skill)
            else:
                self._child_ended(skill, f"{skill} {report.state.value}: {report.detail}".strip())
            self._on_stopped(skill, report)

        self._inputs.forget_from(skill)
        handle = self._client.activate(skill, params, timeout=timeout, on_final=on_stopped, chain=activation.chain)
        with activation.lock:
            self._handles[skill] = handle
        if self._combiners:
            try:
                self._route_commands(skill, handle, timeout)
            except (CompositionError, ADError):
                with activation.lock:
                    self._handles.pop(skill, None)
                handle.deactivate(reason=f"{self._skill} cannot combine its commands")
                handle.close()
                raise
        return handle

    def deactivate(self, skill: str) -> None:
        with self._activation.lock:
            handle = self._handles.pop(skill, None)
        if handle is None:
            raise SkillContractError(f"{self._skill} has not activated {skill!r}; children: {self.names()}")
        handle.deactivate(reason=f"released by {self._skill}")
        handle.close()

    def stop_routing(self) -> None:
        """No more child commands into the combiners (the activation is ending)."""
        for subs in self._command_subs.values():
            for sub in subs:
                sub.undeclare()
        self._command_subs = {}
        self.losses.flush()

    def command_streams(self) -> list[InputInfo]:
        """Every child command stream combined since the server started, with its samples lost."""
        return [InputInfo(name=stream, key=key, schema_ref=schema, lost=self.losses.total(stream))
                for stream, (key, schema) in sorted(self._command_streams.items())]

    def deactivate_all(self) -> None:
        handles, self._handles = self._handles, {}
        silent, self._silent = self._silent, set()
        for child in silent & set(handles):
            # It may be hung: its answer is not waited for (the parent's final report would be late).
            threading.Thread(target=self._release_silent, args=(child, handles.pop(child)),
                             name=f"{self._skill}-release-{child}", daemon=True).start()
        for child, handle in handles.items():
            try:
                handle.deactivate(reason=f"parent {self._skill} stopped")
            except ADError as exc:
                log.warning("could not deactivate child %s: %s", child, exc)
            handle.close()

    def _release_silent(self, child: str, handle: ActivationHandle) -> None:
        try:
            handle.deactivate(reason=f"parent {self._skill} stopped: {child} was lost")
        except ADError as exc:
            log.warning("could not deactivate lost child %s: %s", child, exc)
        handle.close()

    def _settle(self, child: str, handle: ActivationHandle) -> None:
        """A child's activation ended on its own: release what its handle holds."""
        if handle.unresponsive:
            try:
                self._client.deactivate(child, timeout=DEACTIVATE_UNRESPONSIVE_S,
                                        reason=f"{self._skill} took {child} as not responding")
            except ADError as exc:
                log.info("%s: the deactivation of %s, not responding, had no answer: %s", self._skill, child, exc)
        handle.close()

    # ------------------------------------------------------------------ required children
    def _child_ended(self, child: str, reason: str) -> None:
        """A child's activation ended otherwise than succeeding (a callback): a loss if a rule needs it."""
        with self._send_lock:
            for combiner in list(self._combiners.values()):
                loss = combiner.child_stopped(child, reason)
                if loss is not None:
                    self._lost(combiner, loss)

    def _lost(self, combiner: Combiner, loss: ChildLoss) -> None:
        """Send lock held: stop, say so, end (or go on with the fallback)."""
        actuators = sorted(a for a, c in self._combiners.items() if c.feeds(loss.child))
        fallback = None if combiner.halted else combiner.rule.fallback
        log.error("%s: required child lost: %s", self._skill, loss.reason)
        self._events.emit("required_child_lost", RequiredChildLost(
            child=loss.child, cause=loss.cause, reason=loss.reason, actuators=actuators, fallback=fallback))
        if loss.cause is ChildLossCause.SILENT:
            self._silent.add(loss.child)
        if fallback is not None or self._halted is not None:
            return
        self._halted = loss.reason
        now = self._clock.now()
        for other in self._combiners.values():
            selection = other.select(now)
            self._outputs.send({other.actuator: zero_command(other.schema, self._skill)})
            self._outputs.send({f"fusion_{other.actuator}": other.decision(selection)})
        self._request_finish(Outcome(SkillState.FAILED, detail=loss.reason))

    def _check(self, selections: list[tuple[Combiner, Selection]]) -> None:
        for combiner, selection in selections:
            for loss in selection.losses:
                self._lost(combiner, loss)

    # ------------------------------------------------------------------ combining
    def set_rules(self, skill: ComplexSkill, actuators: Mapping[str, type[Message]], params: Params) -> None:
        """The combiner of each actuator, by the rule the complex skill gives for these parameters."""
        self._combiners = {a: Combiner(a, schema, skill.combination(a, params), self._skill)
                           for a, schema in actuators.items()}
        self._halted = None
        self._silent = set()

    def drop_rules(self) -> None:
        with self._send_lock:
            self._combiners = {}

    def _route_commands(self, child: str, handle: ActivationHandle, timeout: float) -> None:
        """Feed the child's commands for our actuators into their combiners."""
        status = self._client.status(child, timeout=timeout)
        subs: list[Undeclarable] = []
        for use in status.actuators:
            combiner = self._combiners.get(use.actuator)
            if combiner is None:
                continue
            if not combiner.allows(child):
                raise CompositionError(
                    f"{self._skill} activated {child!r}, which commands {use.actuator!r}, but the combination "
                    f"rule for {use.actuator!r} has no weight or priority for {child!r}; add one")

            def on_command(sample_key: str, command: Message, provenance: Provenance | None,
                           combiner: Combiner = combiner) -> None:
                # A command still in flight when the child stopped is not its contribution any more.
                if self._handles.get(child) is not handle:
                    return
                combiner.offer(child, command, self._clock.now())
                if combiner.on_child_command and not (self._bus is not None and self._bus.publishing(self._skill)):
                    self.send_combined(combiner, provenance)

            def on_bad_command(sample_key: str, exc: DecodeError) -> None:
                if self._handles.get(child) is handle:
                    self._events.emit("input_rejected", InputRejected(input=child, key=sample_key, reason=str(exc)))
            stream = f"{child}/{use.actuator}"
            self._command_streams[stream] = (use.data_key, combiner.schema.schema_name)
            subs.append(subscribe_data(self._session, self._bus, use.data_key, combiner.schema, on_command,
                                       node=self._skill, on_error=on_bad_command,
                                       on_miss=self.losses.counter(stream, use.data_key)))
        for sub in self._command_subs.pop(child, []):  # from an earlier activation of this child
            sub.undeclare()
        self._command_subs[child] = subs

    def send_combined(self, combiner: Combiner, provenance: Provenance | None = None) -> None:
        """A child's command goes out at once, combined with the latest of the others (a zenoh
        callback), carrying that command's provenance."""
        with self._send_lock:
            if not self._activation.ready or self._combiners.get(combiner.actuator) is not combiner:
                return
            if self._halted is not None or self._heartbeat.expired():
                return
            try:
                selection = combiner.select(self._clock.now())
            except CompositionError as exc:
                log.error("%s: %s", self._skill, exc)
                self._request_finish(Outcome(SkillState.FAILED, detail=str(exc)))
                return
            if selection.losses:
                self._check([(combiner, selection)])
                if self._halted is not None:
                    return
            late = self._late(selection.stamp)
            command = selection.command if late is None else zero_command(combiner.schema, self._skill)
            self._outputs.send({combiner.actuator: command}, provenance)
            self._outputs.send({f"fusion_{combiner.actuator}": self._described(combiner, selection, late)})

    def send_step(self, outputs: Mapping[str, Message], provenance: Provenance | None = None) -> Outcome | None:
        """A step's outputs (descending from ``provenance``), its actuator commands combined with
        the children's; the failure, if combining failed."""
        with self._send_lock:
            try:
                combined, selections = self._combine(outputs)
            except Exception as exc:
                log.error("%s combining failed:\n%s", self._skill, traceback.format_exc())
                return Outcome(SkillState.FAILED, detail=f"combining raised {type(exc).__name__}: {exc}")
            if any(selection.losses for _, selection in selections):
                self._check(selections)
            late = None
            if self._halted is not None or (late := self._late(self._clock.now())) is not None:
                # Only the stop leaves on the actuators: until the activation ends, or the late child catches up.
                combined.update({c.actuator: zero_command(c.schema, self._skill) for c, _ in selections})
            self._outputs.send(combined, provenance)
            self._outputs.send({f"fusion_{combiner.actuator}": self._described(combiner, selection, late)
                                for combiner, selection in selections})
        return None

    def _late(self, now: float) -> str | None:
        """A required child of any rule running late: then every actuator is held at the stop."""
        for combiner in self._combiners.values():
            late = combiner.late(now)
            if late is not None:
                return late
        return None

    @staticmethod
    def _described(combiner: Combiner, selection: Selection, late: str | None) -> FusionDecision:
        decision = combiner.decision(selection)
        if late is None or selection.halted:
            return decision
        return decision.model_copy(update={"result": [ChannelValue(channel=c.channel, value=0.0)
                                                      for c in decision.result],
                                           "detail": f"holding at stop: {late}"})

    def _combine(self, outputs: Mapping[str, Message]) -> tuple[dict[str, Message], list[tuple[Combiner, Selection]]]:
        """The complex skill's own commands join its children's; each actuator gets the combination
        (the FusionDecisions are built from the selections once the commands are out)."""
        return combine_own_commands(self._skill, self._combiners, outputs, self._clock.now())
