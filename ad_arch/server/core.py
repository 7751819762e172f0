"""The skill server: one OS process serving one skill over zenoh, made of the parts of this package.

It owns everything of Fig. 4 of the AD paper that is not the skill's own logic, each part in its
module:

- :mod:`.active_object`: the thread that calls ``step`` at the skill's rate or on each new sample
  of its trigger input (on the delivery thread when it can), while the skill is active;
- :mod:`.inputs`: a typed subscription per input, and its latest value;
- :mod:`.outputs`: the data objects, a publication per output, each also answering ``get`` with
  its latest value, and the actuator links the commands go to;
- :mod:`.events`: the event manager (typed events, the skills registered for them), and the
  skill's own registrations with other skills;
- :mod:`.children`: the skills it activates, and a complex skill's combination of their commands;
- :mod:`.protocol`: the ``ctl/...`` queryables, the caller and level rules, parameter validation;
- :mod:`.reports`: the report stream.

The :class:`SkillServer` composes them, runs the lifecycle (start, activation, finish, stop) and
is the skill's :class:`ad_arch.host.SkillHost`: the skill's services reach it through ``Skill``.

Threads. Activation and deactivation run on one control thread (they may block on other
skills); status, data and listener queries are answered at once from zenoh's callbacks. A zenoh
callback runs on the session's receive path, so it never waits for the lifecycle lock (held
across network calls): it stores, counts and notifies, under small locks only.
"""

from __future__ import annotations

import contextlib
import logging
import os
import socket
import threading
from collections.abc import Callable, Mapping
from typing import Any, Protocol

import zenoh

from schemas import Message
from schemas.composition import FusionDecision
from schemas.control import (
    ActuatorUse,
    ChildLost,
    Event,
    InputInfo,
    IOInfo,
    Requester,
    SkillReport,
    SkillState,
    SkillStatus,
)

from ..actuation import ActuatorLink
from ..checker import check_skill
from ..client import ActivationHandle, Client
from ..clock import Clock, clock_from_env
from ..composition import ComplexSkill
from ..contract import BUILTIN_EVENTS, deactivation_outcome, finish_outcome
from ..errors import ActuatorUnavailable, CompositionError, RemoteError, SkillAlreadyRunning, SkillContractError
from ..host import bind, release
from ..keys import KeyLayout
from ..memory import MemoryClient
from ..skill import Outcome, Skill
from ..stop_signal import wait_for_stop_signal
from ..zenoh_config import ZenohOptions, open_session
from .activation import Activation, Undeclarable, WakeUp, run_hook
from .active_object import ActiveObject
from .children import Children
from .events import EventManager, ListenedEvents
from .heartbeat import HeartbeatSender
from .inputs import Inputs, input_key
from .local_bus import LocalBus
from .outputs import DataObjects
from .protocol import ControlProtocol
from .reports import Reports

log = logging.getLogger("ad.server")


class SkillServer:
    """Serves one skill: ``start()``, then its protocol until ``stop()``."""

    def __init__(self, skill_cls: type[Skill], options: ZenohOptions, *,
                 duplicate_probe_timeout: float = 1.0, session: zenoh.Session | None = None,
                 bus: LocalBus | None = None) -> None:
        """``session`` and ``bus``: a skill host's, shared with the other skills it serves
        (:mod:`.skill_host`); without them the server opens its own session and closes it on stop."""
        check_skill(skill_cls)
        self.skill_cls = skill_cls
        self.skill = skill_cls()
        self.options = options
        self.keys = KeyLayout(options.robot)
        self.name = skill_cls.name
        self.requester = Requester(name=self.name, level=skill_cls.level)
        self.is_complex = issubclass(skill_cls, ComplexSkill)
        self._probe_timeout = duplicate_probe_timeout
        self.activation = Activation()
        self._wake = WakeUp()
        self._stop = threading.Event()
        self._memory: MemoryClient | None = None
        self._threads: list[threading.Thread] = []
        self._declared: list[Undeclarable] = []
        self.session: zenoh.Session | None = None
        self._shared_session = session
        self._bus = bus
        # The parts, made by start() once the session and the clock exist.
        self.clock: Clock
        self._client: Client
        self._outputs: DataObjects
        self._events: EventManager
        self._reports: Reports
        self._inputs: Inputs
        self._children: Children
        self._listened: ListenedEvents
        self._active: ActiveObject
        self._protocol: ControlProtocol
        self._heartbeat: HeartbeatSender

    # ------------------------------------------------------------------ start / stop
    def start(self) -> None:
        self.session = session = self._shared_session or open_session(self.options)
        try:
            self._refuse_duplicate(session)
            self.clock = clock_from_env(session, self.keys)
            self._client = Client(session, self.options.robot, requester=self.requester)
            self._declare(session)
        except BaseException:
            if self._shared_session is None:
                session.close()
            else:
                self._undeclare()
            raise
        bind(self.skill, self)
        for target, name in ((self._protocol.serve, "control"), (self._active.run, "active"),
                             (self._heartbeat.run, "heartbeat")):
            thread = threading.Thread(target=target, name=f"{self.name}-{name}", daemon=True)
            thread.start()
            self._threads.append(thread)
        if self.skill_cls.always_active:
            error = self.begin(self.requester, f"{self.name}-always", self.skill_cls.params(), chain=[])
            if error:
                raise SkillContractError(f"always-active skill {self.name!r} could not start: {error}")
            self._declare_alive(self.session)
        log.info("skill %s serving on %s", self.name, self.keys.skill(self.name))

    def _refuse_duplicate(self, session: zenoh.Session) -> None:
        # Token and status both: a liveliness query alone can come back empty while the token exists.
        replies = [*session.liveliness().get(self.keys.alive_skill(self.name), timeout=self._probe_timeout),
                   *session.get(self.keys.ctl(self.name, "status"), timeout=self._probe_timeout)]
        if any(r.ok is not None for r in replies):
            raise SkillAlreadyRunning(
                f"skill {self.name!r} is already running on robot {self.options.robot!r}; "
                f"stop the other process (see `ad list`) or run this one with another --robot"
            )

    def _declare(self, session: zenoh.Session) -> None:
        keys, name, cls, clock = self.keys, self.name, self.skill_cls, self.clock
        self._outputs = DataObjects(session, keys, cls, is_complex=self.is_complex, declared=self._declared,
                                    bus=self._bus)
        self._events = EventManager(session, keys, name, cls.events, clock)
        self._reports = Reports(session, keys, name, self.activation, clock)
        self._inputs = Inputs(session, keys, cls, self._wake, self._events, clock, bus=self._bus)
        self._listened = ListenedEvents(self._client)
        self._heartbeat = HeartbeatSender(session, keys, name, cls.rate_hz, self.activation, self._wake, self._stop)
        self._declared.append(self._heartbeat)
        self._children = Children(session, self._client, name, self.activation, clock, inputs=self._inputs,
                                  outputs=self._outputs, events=self._events,
                                  on_stopped=self._child_stopped, request_finish=self.request_finish,
                                  heartbeat=self._heartbeat, bus=self._bus)
        self._active = ActiveObject(self.skill, self.activation, self._wake, clock, self._stop,
                                    inputs=self._inputs, outputs=self._outputs, events=self._events,
                                    combining=self._children if self.is_complex else None,
                                    on_child_stopped=self._on_child_stopped, finish=self.finish,
                                    heartbeat=self._heartbeat, bus=self._bus)
        self._protocol = ControlProtocol(session, keys, cls, self.activation, self, events=self._events,
                                         reports=self._reports, declared=self._declared,
                                         heartbeat_timeout=self._heartbeat.timeout)
        self._declared.append(session.liveliness().declare_subscriber(keys.alive_any(), self._on_liveliness))
        if not cls.always_active:
            self._declare_alive(session)

    def _declare_alive(self, session: zenoh.Session) -> None:
        # The token is what a client waits for before it activates us or sends us data, so an
        # always-active skill declares it only once its activation has subscribed to its inputs.
        self._declared.append(session.liveliness().declare_token(self.keys.alive_skill(self.name)))

    def stop(self) -> None:
        """Deactivate (with a final report), undeclare everything and close the session."""
        if self._stop.is_set():
            return
        with self.activation.lock:
            if self.activation.active:
                self.finish(Outcome(SkillState.IDLE, detail="skill process stopping"))
        self._stop.set()
        if self.session is not None:
            self._protocol.stop()
            self._heartbeat.wake()
        self._wake.notify()
        for thread in self._threads:
            if thread is not threading.current_thread():
                thread.join(timeout=2.0)
        if self.session is not None:
            self.clock.close()
            self._undeclare()
            if self._shared_session is None:
                self.session.close()
        release(self.skill)

    def _undeclare(self) -> None:
        declared, self._declared = self._declared, []
        for entity in reversed(declared):
            with contextlib.suppress(Exception):  # already gone with the session: nothing to release
                entity.undeclare()

    def serve_forever(self) -> None:
        self._stop.wait()

    def _on_liveliness(self, sample: zenoh.Sample) -> None:
        if sample.kind != zenoh.SampleKind.DELETE:
            return
        gone = str(sample.key_expr).rsplit("/", 1)[-1]
        self._events.forget(gone)
        activation = self.activation
        if gone == activation.holder and activation.active and not self.skill_cls.always_active \
                and not activation.detached:
            # Nobody is left to deactivate us or to read our reports: stop, as a deactivation would.
            self.request_finish(Outcome(SkillState.IDLE, detail=f"activator {gone!r} was lost"))

    # ------------------------------------------------------------------ lifecycle (lock held)
    def begin(self, requester: Requester, activation_id: str, params: Message, *,
              chain: list[str], detached: bool = False) -> str | None:
        """Claim actuators, connect inputs, run on_activate; returns the refusal reason, or None."""
        refusal = self._acquire_actuators(requester, chain, params)
        if refusal:
            return refusal
        activation = self.activation
        activation.chain = [*chain, requester.name]
        activation.state = SkillState.ACTIVE
        activation.holder = requester.name
        activation.detached = detached
        activation.id = activation_id
        activation.params = params
        activation.generation += 1
        activation.pending_finish = None
        activation.expired = False
        self._inputs.reset()
        self._inputs.connect(self._active.on_trigger)
        error = run_hook(self.name, lambda: self.skill.on_activate(params), "on_activate")
        if error:
            self.finish(Outcome(SkillState.FAILED, detail=error), call_hook=False)
            return error
        self.publish_report(detail=f"activated by {requester.name}")
        activation.ready = True
        self._heartbeat.start()
        self._wake.notify()
        return None

    def reparameterise(self, params: Message) -> str | None:
        error = run_hook(self.name, lambda: self.skill.on_activate(params), "on_activate")
        if error is None:
            self.activation.params = params
        return error

    def end(self, requester: Requester, reason: str) -> SkillReport:
        outcome: Outcome | None = None

        def call() -> None:
            nonlocal outcome
            outcome = self.skill.on_deactivate()

        error = run_hook(self.name, call, "on_deactivate")
        return self.finish(deactivation_outcome(outcome, error, requester.name, reason), call_hook=False)

    def _acquire_actuators(self, requester: Requester, chain: list[str], params: Message) -> str | None:
        acquired: list[ActuatorLink] = []
        try:
            if isinstance(self.skill, ComplexSkill):
                assert isinstance(params, self.skill_cls.params)
                self._children.set_rules(self.skill, self.skill_cls.actuators, params)
            for link in self._outputs.links.values():
                link.acquire(requester, chain)
                acquired.append(link)
        except (ActuatorUnavailable, CompositionError, RemoteError) as exc:
            for link in acquired:
                link.release()
            self._children.drop_rules()
            return str(exc)
        return None

    def finish(self, outcome: Outcome, *, call_hook: bool = True) -> SkillReport:
        """End the current activation (lock held): hook, inputs, children, final report."""
        if call_hook:
            outcome = finish_outcome(outcome, run_hook(self.name, self.skill.on_deactivate, "on_deactivate"))
        self._inputs.release()
        self._children.stop_routing()
        self._listened.close_all()
        self._children.deactivate_all()
        self._children.drop_rules()
        self._outputs.release_actuators()
        activation = self.activation
        activation.ready = False
        activation.state = outcome.state
        activation.generation += 1
        activation.pending_finish = None
        report = self._reports.publish(error=outcome.error, detail=outcome.detail, final=True)
        activation.holder = None
        activation.detached = False
        self._wake.notify()
        return report

    def _child_stopped(self, child: str, report: SkillReport) -> None:
        self._active.hand_over(child, report)

    def _on_child_stopped(self, child: str, report: SkillReport) -> None:
        """On the active object's thread, lock held: a child stopped on its own."""
        self.emit("child_lost", ChildLost(child=child, state=report.state, detail=report.detail))
        run_hook(self.name, lambda: self.skill.on_child_stopped(child, report.state, report.detail),
                 "on_child_stopped")

    # ------------------------------------------------------------------ the skill's host
    @property
    def activation_id(self) -> str | None:
        return self.activation.id

    @property
    def state(self) -> SkillState:
        return self.activation.state

    @property
    def steps(self) -> int:
        return self._active.steps

    def now(self) -> float:
        return self.clock.now()

    def memory_for(self, skill: Skill) -> MemoryClient:
        if self.session is None:
            raise SkillContractError(f"skill {self.name!r} used its memory before its server started")
        if self._memory is None:
            self._memory = MemoryClient(self.session, self.keys, writer=skill.name)
        return self._memory

    def publish_report(self, *, progress: float | None = None, error: float | None = None,
                       detail: str = "") -> None:
        self._reports.publish(progress=progress, error=error, detail=detail)

    def emit(self, event: str, payload: Message | None = None) -> None:
        self._events.emit(event, payload)

    def request_finish(self, outcome: Outcome) -> None:
        activation = self.activation
        if activation.active and activation.pending_finish is None:
            activation.pending_finish = outcome
        self._wake.notify()

    def activate_child(self, skill: str, params: Message | Mapping[str, Any] | None, *,
                       timeout: float) -> ActivationHandle:
        self._active.refuse_on_delivery(f"activate({skill!r})")
        return self._children.activate(skill, params, timeout=timeout)

    def deactivate_child(self, skill: str) -> None:
        self._active.refuse_on_delivery(f"deactivate({skill!r})")
        self._children.deactivate(skill)

    def status_of(self, skill: str) -> SkillStatus:
        self._active.refuse_on_delivery(f"skill_status({skill!r})")
        return self._client.status(skill)

    def listen_events(self, skill: str, event: str, callback: Callable[[Event], None]) -> None:
        self._active.refuse_on_delivery(f"listen({skill!r}, {event!r})")
        self._listened.listen(skill, event, callback)

    def unlisten_all(self) -> None:
        self._listened.close_all()

    # ------------------------------------------------------------------ status
    def status(self) -> SkillStatus:
        cls, keys, name, activation = self.skill_cls, self.keys, self.name, self.activation
        inputs = [InputInfo(name=n, key=input_key(keys, i), schema_ref=i.schema.schema_name,
                            lost=self._inputs.losses.total(n)) for n, i in cls.inputs.items()]
        outputs = [IOInfo(name=n, key=keys.data(name, n), schema_ref=s.schema_name) for n, s in cls.outputs.items()]
        if self.is_complex:
            outputs += [IOInfo(name=f"fusion_{a}", key=keys.data(name, f"fusion_{a}"),
                               schema_ref=FusionDecision.schema_name) for a in cls.actuators]
        events = [IOInfo(name=n, key=keys.event(name, n), schema_ref=(s.schema_name if s else ""))
                  for n, s in {**cls.events, **BUILTIN_EVENTS}.items()]
        params = activation.params.model_dump(mode="json") if activation.params is not None else None
        links = self._outputs.links
        actuators = [ActuatorUse(actuator=a, data_key=keys.data(name, a), schema_ref=schema.schema_name,
                                 mode=links[a].mode if a in links else None,
                                 holder=links[a].holder if a in links else None)
                     for a, schema in cls.actuators.items()]
        return SkillStatus(
            skill=name, robot=self.options.robot, level=cls.level, kind=cls.kind,
            always_active=cls.always_active, state=activation.state, activated_by=activation.holder,
            detached=activation.detached, activation_id=activation.id, params_schema=cls.params.schema_name,
            params=params,
            inputs=inputs, outputs=outputs, actuators=actuators, events=events, listeners=self._events.listeners(),
            children=self._children.names(), child_commands=self._children.command_streams(),
            last_report=self._reports.last, pid=os.getpid(),
            host=socket.gethostname(), steps=self._active.steps)


class Served(Protocol):
    """A server or a skill host: started, then stopped."""

    def start(self) -> None: ...

    def stop(self) -> None: ...


def serve_until_signal(server: Served) -> None:
    """Start ``server``, serve until SIGTERM or SIGINT, then stop it."""
    server.start()
    try:
        wait_for_stop_signal()
    finally:
        server.stop()


def run_skill(skill_cls: type[Skill], options: ZenohOptions) -> None:
    """Serve ``skill_cls`` until SIGTERM or SIGINT; used by ``ad run``."""
    serve_until_signal(SkillServer(skill_cls, options))
