"""The skill server: one OS process serving one skill over zenoh.

It owns everything of Fig. 4 of the AD paper that is not the skill's own logic:

- the **active object**: a thread that calls ``step`` at the skill's rate or on each new
  sample of its trigger input, while the skill is active;
- the **data objects**: a publication per output, each also answering ``get`` with its
  latest value;
- the **event manager**: typed events, and the list of skills registered for them;
- the **activation protocol**: ``ctl/activate/<caller>``, ``ctl/deactivate/<caller>``, ``ctl/status`` and
  ``ctl/listeners/<caller>`` queryables, the caller and level rules, parameter validation, reports;
- the **liveliness token** used for discovery and crash detection.

Threads. Activation and deactivation run on one control thread (they may block on other
skills); status, data and listener queries are answered at once from zenoh's callbacks. A
zenoh callback runs on the session's receive path, so it never waits for the lifecycle lock
(held across network calls): it stores, counts and notifies, under small locks only.

Stepping. A rate-driven skill steps on its active object's thread. An input-driven skill steps
as soon as its trigger sample is delivered, on the delivery thread, whenever the skill is not
busy (its lifecycle lock is free); otherwise its active object steps it. Skipping the thread
hand-off is what keeps a data-object hop near the raw zenoh hop (see bench/bench_hop.py). Such
a step must not make blocking calls (activate, deactivate, status, listen: do those in
on_activate); set ``step_on_delivery = False`` on a skill whose step needs them.

Complex skills send their combined commands at their rate; with a rule whose ``timing`` is
``child_command`` they also combine and send on each child command, on its delivery thread
(``_send_combined``). Every send of a complex skill's actuator commands holds the small send
lock, so that they leave in the order they were combined.
"""

from __future__ import annotations

import logging
import os
import queue
import socket
import threading
import traceback
from collections.abc import Callable, Mapping
from typing import Any

import zenoh
from pydantic import ValidationError

from schemas import Message
from schemas.codec import DecodeError, describe_validation_error
from schemas.composition import FusionDecision
from schemas.control import (
    ActivationReply,
    ActivationRequest,
    Ack,
    ActuatorUse,
    ChildLost,
    DeactivationRequest,
    Event,
    EventRegistration,
    InputRejected,
    IOInfo,
    Requester,
    SkillReport,
    SkillState,
    SkillStatus,
)

from .actuation import ActuatorLink
from .security.limits import check_control_payload
from .checker import check_skill
from .client import ActivationHandle, Client, EventSubscription
from .clock import Clock, clock_from_env
from .composition import Combiner, ComplexSkill, Selection
from .errors import ActuatorUnavailable, ADError, CompositionError, RemoteError, SkillAlreadyRunning, SkillContractError
from .host import bind, release
from .keys import KeyLayout
from .memory import MemoryClient
from .registry import level_of_registered
from .skill import Outcome, Skill
from .wire import decode_query_as, decode_sample_as, encode, encoding_of, payload_bytes, reply, reply_error
from .zenoh_config import ZenohOptions, open_session

log = logging.getLogger("ad.server")

BUILTIN_EVENTS: dict[str, type[Message]] = {"input_rejected": InputRejected, "child_lost": ChildLost}


class _Latest:
    """The latest value of an input, and a condition the active object waits on."""

    def __init__(self) -> None:
        self.value: Message | None = None
        self.count = 0


class SkillServer:
    def __init__(self, skill_cls: type[Skill], options: ZenohOptions, *,
                 duplicate_probe_timeout: float = 1.0) -> None:
        check_skill(skill_cls)
        self.skill_cls = skill_cls
        self.skill = skill_cls()
        self.options = options
        self.keys = KeyLayout(options.robot)
        self.name = skill_cls.name
        self.requester = Requester(name=self.name, level=skill_cls.level)
        self._probe_timeout = duplicate_probe_timeout

        # Lifecycle lock: activation, steps, finishing. Never taken in a zenoh callback.
        self._lock = threading.RLock()
        # Small locks, safe in callbacks: the active object's wake-ups, reports, events, listeners.
        self._wake_lock = threading.Lock()
        self._wake = threading.Condition(self._wake_lock)  # the hot paths take _wake_lock itself: C, no frames
        self._report_lock = threading.Lock()
        # Combining and sending a complex skill's actuator commands (steps and child commands).
        self._send_lock = threading.Lock()
        self._event_lock = threading.Lock()
        self._listeners_lock = threading.Lock()
        self._delivery = threading.local()
        self._notices: list[tuple[str, SkillReport]] = []
        self._stepped_count = 0
        # True between a successful on_activate and the end of the activation: only then may step run.
        self._ready = False
        self._stop = threading.Event()
        self._control: queue.Queue[tuple[str, zenoh.Query] | None] = queue.Queue()

        self.state = SkillState.IDLE
        self.holder: str | None = None
        self.activation_id: str | None = None
        self._memory: MemoryClient | None = None
        self.current_params: Message | None = None
        self._generation = 0
        self._pending_finish: Outcome | None = None
        self._latest: dict[str, _Latest] = {name: _Latest() for name in skill_cls.inputs}
        self._input_subs: list[zenoh.Subscriber] = []
        self._children: dict[str, ActivationHandle] = {}
        self._chain: list[str] = []
        self._links: dict[str, ActuatorLink] = {}
        self._reflex_pubs: dict[str, zenoh.Publisher] = {}
        self._combiners: dict[str, Combiner] = {}
        self._child_subs: dict[str, list[zenoh.Subscriber]] = {}
        self._event_subs: list[EventSubscription] = []
        self.is_complex = issubclass(skill_cls, ComplexSkill)
        self._listeners: set[str] = set()
        self._outputs_latest: dict[str, Message] = {}
        self._report_seq = 0
        self._event_seq = 0
        self._last_report: SkillReport | None = None
        self.steps = 0

        self.session: zenoh.Session | None = None
        self.clock: Clock
        self._client: Client | None = None
        self._declared: list[Any] = []
        self._publishers: dict[str, zenoh.Publisher] = {}
        self._event_publishers: dict[str, zenoh.Publisher] = {}
        self._report_pub: zenoh.Publisher | None = None
        self._threads: list[threading.Thread] = []
        self._declared_outputs: dict[str, type[Message]] = {
            **skill_cls.outputs, **skill_cls.actuators, **skill_cls.overrides}
        self._single_output, self._single_output_schema = (
            next(iter(self._declared_outputs.items())) if len(self._declared_outputs) == 1 else (None, None))

    # ------------------------------------------------------------------ start / stop
    def start(self) -> None:
        self.session = session = open_session(self.options)
        try:
            self._refuse_duplicate(session)
            self.clock = clock_from_env(session, self.keys)
            self._client = Client(session, self.options.robot, requester=self.requester)
            self._declare(session)
        except BaseException:
            session.close()
            raise
        bind(self.skill, self)
        for target, name in ((self._control_loop, "control"), (self._active_object, "active")):
            thread = threading.Thread(target=target, name=f"{self.name}-{name}", daemon=True)
            thread.start()
            self._threads.append(thread)
        if self.skill_cls.always_active:
            error = self._activate(Requester(name=self.name, level=self.skill_cls.level),
                                   f"{self.name}-always", self.skill_cls.params(), chain=[])
            if error:
                raise SkillContractError(f"always-active skill {self.name!r} could not start: {error}")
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
        keys, name = self.keys, self.name
        block = dict(congestion_control=zenoh.CongestionControl.BLOCK, reliability=zenoh.Reliability.RELIABLE)
        data_objects = dict(self.skill_cls.outputs)
        overrides = self.skill_cls.overrides
        for actuator, schema in overrides.items():
            data_objects[actuator] = schema
            self._reflex_pubs[actuator] = session.declare_publisher(
                keys.actuator(actuator, "reflex"), encoding=encoding_of(schema),
                congestion_control=zenoh.CongestionControl.DROP, express=True)
        for actuator, schema in self.skill_cls.actuators.items():
            data_objects[actuator] = schema
            self._links[actuator] = ActuatorLink(session, keys, name, actuator, schema)
            if self.is_complex:
                data_objects[f"fusion_{actuator}"] = FusionDecision
        for out, schema in data_objects.items():
            key = keys.data(name, out)
            self._publishers[out] = session.declare_publisher(key, encoding=encoding_of(schema))
            self._declared.append(session.declare_queryable(key, self._latest_replier(out, key), complete=True))
        for event in {**BUILTIN_EVENTS, **self.skill_cls.events}:
            self._event_publishers[event] = session.declare_publisher(
                keys.event(name, event), encoding=encoding_of(Event), **block)
        self._report_pub = session.declare_publisher(keys.report(name), encoding=encoding_of(SkillReport), **block)
        for op in ("activate", "deactivate"):
            self._declared.append(session.declare_queryable(
                keys.ctl_served(name, op), lambda q, op=op: check_control_payload(q) and self._control.put((op, q)),
                complete=True))
        self._declared.append(session.declare_queryable(keys.ctl(name, "status"), self._on_status, complete=True))
        self._declared.append(session.declare_queryable(keys.ctl_served(name, "listeners"), self._on_listeners,
                                                        complete=True))
        self._declared.append(session.liveliness().declare_subscriber(keys.alive_any(), self._on_liveliness))
        self._declared.append(session.liveliness().declare_token(keys.alive_skill(name)))

    def stop(self) -> None:
        """Deactivate (with a final report), undeclare everything and close the session."""
        if self._stop.is_set():
            return
        with self._lock:
            if self.state is SkillState.ACTIVE:
                self._finish(Outcome(SkillState.IDLE, detail="skill process stopping"))
        self._stop.set()
        self._control.put(None)
        self._notify()
        for thread in self._threads:
            if thread is not threading.current_thread():
                thread.join(timeout=2.0)
        if self.session is not None:
            self.clock.close()
            for entity in reversed(self._declared):
                try:
                    entity.undeclare()
                except Exception:  # already gone with the session; nothing left to release
                    pass
            self.session.close()
        release(self.skill)

    def serve_forever(self) -> None:
        self._stop.wait()

    # ------------------------------------------------------------------ queries
    def _latest_replier(self, out: str, key: str) -> Callable[[zenoh.Query], None]:
        def on_query(query: zenoh.Query) -> None:
            if _refuse_payload(query, f"data object {key}"):
                return
            value = self._outputs_latest.get(out)
            if value is None:
                reply_error(query, "no_value",
                            f"skill {self.name!r} has not published {out!r} yet; activate it "
                            f"(`ad activate {self.name}`) or subscribe to wait for the first value")
            else:
                reply(query, key, value)
        return on_query

    def _on_status(self, query: zenoh.Query) -> None:
        if _refuse_payload(query, f"status of {self.name}"):
            return
        reply(query, self.keys.ctl(self.name, "status"), self.status())

    def _on_listeners(self, query: zenoh.Query) -> None:
        if not check_control_payload(query):
            return
        try:
            reg = decode_query_as(query, EventRegistration)
        except DecodeError as exc:
            reply_error(query, "bad_request", str(exc))
            return
        key = self._caller_key(query, reg.listener, "listener")
        if key is None:
            return
        with self._listeners_lock:
            if reg.subscribe:
                self._listeners.add(reg.listener)
            else:
                self._listeners.discard(reg.listener)
        reply(query, key, Ack(detail=f"{reg.listener} {'registered' if reg.subscribe else 'unregistered'}"))

    def _on_liveliness(self, sample: zenoh.Sample) -> None:
        if sample.kind != zenoh.SampleKind.DELETE:
            return
        gone = str(sample.key_expr).rsplit("/", 1)[-1]
        with self._listeners_lock:
            self._listeners.discard(gone)
        if gone == self.holder and self.state is SkillState.ACTIVE and not self.skill_cls.always_active:
            # Nobody is left to deactivate us or to read our reports: stop, as a deactivation would.
            self.request_finish(Outcome(SkillState.IDLE, detail=f"activator {gone!r} was lost"))

    def _control_loop(self) -> None:
        while True:
            item = self._control.get()
            if item is None:
                return
            op, query = item
            try:
                if op == "activate":
                    self._on_activate_query(query)
                else:
                    self._on_deactivate_query(query)
            except Exception as exc:  # a bug here must not stop the control thread
                log.exception("control query %s failed", op)
                reply_error(query, "internal", f"{type(exc).__name__}: {exc}")
            finally:
                query.drop()

    def _caller_key(self, query: zenoh.Query, name: str, what: str) -> str | None:
        """The query's key, the one to reply on, if it names ``name`` as its caller; otherwise None
        (the request is refused with an error reply)."""
        key = str(query.key_expr)
        caller = self.keys.caller_of(key)
        if name == caller:
            return key
        reply_error(query, "bad_request", (
            f"the {what} {name!r} is not the caller {caller!r} named by the key {key}; send the request "
            f"on {self.keys.skill(self.name)}/ctl/<operation>/{name}, as the ad_arch client does"))
        return None

    def _on_activate_query(self, query: zenoh.Query) -> None:
        try:
            request = decode_query_as(query, ActivationRequest)
        except DecodeError as exc:
            reply_error(query, "bad_request", f"activation request rejected: {exc}")
            return
        key = self._caller_key(query, request.requester.name, "requester")
        if key is None:
            return
        refusal = self._level_refusal(request.requester, "activate")
        if refusal:
            reply(query, key, self._answer(request, accepted=False, reason=refusal))
            return
        try:
            params = self.skill_cls.params.model_validate(request.params)
        except ValidationError as exc:
            reply(query, key, self._answer(request, accepted=False, reason=(
                f"invalid parameters for {self.name}: {describe_validation_error(exc)}; "
                f"see `ad status {self.name}` for the parameter schema {self.skill_cls.params.schema_name}")))
            return
        with self._lock:
            if self.state is SkillState.ACTIVE:
                same = request.requester.name == self.holder or self.skill_cls.always_active
                if not same:
                    reply(query, key, self._answer(request, accepted=False, reason=(
                        f"already active, activated by {self.holder!r}; it must deactivate "
                        f"{self.name} first (or re-activate from {self.holder!r} to re-parameterise)")))
                    return
                error = self._call_hook(lambda: self.skill.on_activate(params), "on_activate")
                if error:
                    reply(query, key, self._answer(request, accepted=False, reason=error))
                    return
                self.current_params = params
                reply(query, key, ActivationReply(skill=self.name, activation_id=self.activation_id or "",
                                             accepted=True, reparameterised=True))
                return
            error = self._activate(request.requester, request.activation_id, params, chain=request.chain)
        reply(query, key, self._answer(request, accepted=error is None, reason=error or ""))

    def _answer(self, request: ActivationRequest, *, accepted: bool, reason: str = "") -> ActivationReply:
        return ActivationReply(skill=self.name, activation_id=request.activation_id,
                               accepted=accepted, reason=reason)

    def _level_refusal(self, requester: Requester, verb: str) -> str | None:
        registered = level_of_registered(requester.name)
        if registered is not None and requester.level is not registered:
            # The name is bound to the caller (its key, and under the secure profile its
            # certificate); a level that is not the named skill's is not believed.
            declared = "a user (no level)" if requester.level is None else f"level {requester.level.value}"
            return (f"requester {requester.name!r} is a registered {registered.value} skill but declared "
                    f"{declared}; a skill requests with its own level (the ad_arch client does)")
        if requester.level is None or requester.level.rank >= self.skill_cls.level.rank:
            return None
        return (f"{requester.level.value} skill {requester.name!r} may not {verb} "
                f"{self.skill_cls.level.value} skill {self.name!r}: skills are activated only by "
                "skills of the same or a higher level, or by a user")

    def _on_deactivate_query(self, query: zenoh.Query) -> None:
        try:
            request = decode_query_as(query, DeactivationRequest)
        except DecodeError as exc:
            reply_error(query, "bad_request", f"deactivation request rejected: {exc}")
            return
        key = self._caller_key(query, request.requester.name, "requester")
        if key is None:
            return
        refusal = self._level_refusal(request.requester, "deactivate")
        if refusal:
            reply_error(query, "refused", refusal)
            return
        with self._lock:
            if self.skill_cls.always_active:
                reply_error(query, "refused", f"skill {self.name!r} is always active; it cannot be deactivated")
                return
            if self.state is not SkillState.ACTIVE:
                reply(query, key, self._last_report or self._make_report(SkillState.IDLE, final=True,
                                                                      detail="was not active"))
                return
            outcome: Outcome | None = None
            hook_error: str | None = None

            def call() -> None:
                nonlocal outcome
                outcome = self.skill.on_deactivate()

            hook_error = self._call_hook(call, "on_deactivate")
            if hook_error:
                outcome = Outcome(SkillState.FAILED, detail=hook_error)
            elif outcome is None:
                why = f": {request.reason}" if request.reason else ""
                outcome = Outcome(SkillState.IDLE, detail=f"deactivated by {request.requester.name}{why}")
            elif not isinstance(outcome, Outcome):
                outcome = Outcome(SkillState.FAILED, detail=(
                    f"on_deactivate returned {type(outcome).__name__}; it must return an Outcome or None"))
            final = self._finish(outcome, call_hook=False)
        reply(query, key, final)

    # ------------------------------------------------------------------ lifecycle
    def _activate(self, requester: Requester, activation_id: str, params: Message, *,
                  chain: list[str]) -> str | None:
        """Claim actuators, connect inputs, run on_activate; returns the refusal reason, or None."""
        refusal = self._acquire_actuators(requester, chain, params)
        if refusal:
            return refusal
        self._chain = [*chain, requester.name]
        self.state = SkillState.ACTIVE
        self.holder = requester.name
        self.activation_id = activation_id
        self.current_params = params
        self._generation += 1
        self._pending_finish = None
        with self._wake:
            for latest in self._latest.values():
                latest.value, latest.count = None, 0
            self._stepped_count = 0
        self._connect_inputs()
        error = self._call_hook(lambda: self.skill.on_activate(params), "on_activate")
        if error:
            self._finish(Outcome(SkillState.FAILED, detail=error), call_hook=False)
            return error
        self.publish_report(detail=f"activated by {requester.name}")
        self._ready = True
        self._notify()
        return None

    def _acquire_actuators(self, requester: Requester, chain: list[str], params: Message) -> str | None:
        acquired: list[ActuatorLink] = []
        try:
            if self.is_complex:
                assert isinstance(self.skill, ComplexSkill)
                self._combiners = {
                    a: Combiner(a, schema, self.skill.combination(a, params), self.name)  # type: ignore[arg-type]
                    for a, schema in self.skill_cls.actuators.items()}
            for link in self._links.values():
                link.acquire(requester, chain)
                acquired.append(link)
        except (ActuatorUnavailable, CompositionError, RemoteError) as exc:
            for link in acquired:
                link.release()
            self._combiners = {}
            return str(exc)
        return None

    def _connect_inputs(self) -> None:
        assert self.session is not None
        for name, spec in self.skill_cls.inputs.items():
            key = self.keys.sensor(spec.sensor) if spec.sensor else self.keys.data(spec.skill or "", spec.obj or "")
            self._input_subs.append(self.session.declare_subscriber(key, self._input_receiver(name, key, spec.schema)))
            # A late joiner starts from the data object's latest value rather than waiting;
            # the first step sees it once on_activate has run.
            for answer in self.session.get(key, timeout=0.5):
                if answer.ok is not None:
                    self._store_input(name, key, spec.schema, answer.ok)
                    break

    def _input_receiver(self, name: str, key: str, schema: type[Message]) -> Callable[[zenoh.Sample], None]:
        trigger = self.skill_cls.trigger == name
        step_on_delivery = self.skill_cls.step_on_delivery

        def on_sample(sample: zenoh.Sample) -> None:
            if not self._store_input(name, key, schema, sample):
                return
            if trigger and self._ready:
                if step_on_delivery and self._lock.acquire(blocking=False):
                    try:
                        self._delivery.active = True
                        self._step_locked(self._generation)
                    finally:
                        self._delivery.active = False
                        self._lock.release()
                    if self._pending_finish is not None:
                        self._notify()
                else:
                    self._notify()
        return on_sample

    def _store_input(self, name: str, key: str, schema: type[Message], sample: zenoh.Sample) -> bool:
        try:
            value = decode_sample_as(sample, schema)
        except DecodeError as exc:
            log.warning("input %s on %s rejected: %s", name, key, exc)
            self.emit("input_rejected", InputRejected(input=name, key=str(sample.key_expr), reason=str(exc)))
            return False
        latest = self._latest[name]
        with self._wake_lock:
            latest.value, latest.count = value, latest.count + 1
        return True

    def _notify(self) -> None:
        with self._wake:
            self._wake.notify_all()

    def _refuse_on_delivery(self, what: str) -> None:
        if getattr(self._delivery, "active", False):
            raise SkillContractError(
                f"{self.name}.step() called {what}, a blocking call, while stepping on its trigger's delivery "
                f"thread; call it from on_activate, or set `step_on_delivery = False` on {type(self.skill).__name__}")

    def _release_inputs(self) -> None:
        subs, self._input_subs = self._input_subs, []
        for sub in subs:
            sub.undeclare()

    def _call_hook(self, fn: Callable[[], object], hook: str) -> str | None:
        try:
            fn()
        except Exception as exc:
            log.error("%s.%s raised:\n%s", self.name, hook, traceback.format_exc())
            return f"{hook} raised {type(exc).__name__}: {exc}"
        return None

    def request_finish(self, outcome: Outcome) -> None:
        if self.state is SkillState.ACTIVE and self._pending_finish is None:
            self._pending_finish = outcome
        self._notify()

    def _finish(self, outcome: Outcome, *, call_hook: bool = True) -> SkillReport:
        """End the current activation (lock held): hook, inputs, children, final report."""
        if call_hook:
            error = self._call_hook(self.skill.on_deactivate, "on_deactivate")
            if error and outcome.state is not SkillState.FAILED:
                outcome = Outcome(SkillState.FAILED, outcome.error, f"{outcome.detail}; {error}".strip("; "))
        self._release_inputs()
        for subs in self._child_subs.values():
            for sub in subs:
                sub.undeclare()
        self._child_subs = {}
        self.unlisten_all()
        children, self._children = self._children, {}
        for child, handle in children.items():
            try:
                handle.deactivate(reason=f"parent {self.name} stopped")
            except ADError as exc:
                log.warning("could not deactivate child %s: %s", child, exc)
            handle.close()
        with self._send_lock:
            self._combiners = {}
        for link in self._links.values():
            link.release()
        self._ready = False
        self.state = outcome.state
        self._generation += 1
        self._pending_finish = None
        report = self.publish_report(error=outcome.error, detail=outcome.detail, final=True)
        self.holder = None
        self._notify()
        return report

    # ------------------------------------------------------------------ active object
    def _active_object(self) -> None:
        rate = self.skill_cls.rate_hz
        while not self._stop.is_set():
            with self._wake:
                while self.state is not SkillState.ACTIVE and not self._notices and not self._stop.is_set():
                    self._wake.wait()
            self._drain()
            if self._stop.is_set():
                return
            generation = self._generation
            if self.state is not SkillState.ACTIVE:
                continue
            if rate:
                self._run_at_rate(generation, 1.0 / rate)
            else:
                self._run_on_trigger(generation)

    def _drain(self) -> None:
        """Work handed over by callbacks: children that stopped, a finish requested on delivery."""
        with self._wake:
            notices, self._notices = self._notices, []
        with self._lock:
            for child, report in notices:
                self.emit("child_lost", ChildLost(child=child, state=report.state, detail=report.detail))
                self._call_hook(lambda: self.skill.on_child_stopped(child, report.state, report.detail),
                                "on_child_stopped")
            if self._pending_finish is not None and self.state is SkillState.ACTIVE:
                self._finish(self._pending_finish)

    def _run_at_rate(self, generation: int, period: float) -> None:
        deadline = self.clock.now()
        while self._generation == generation and not self._stop.is_set():
            self._drain()
            self._step_once(generation)
            deadline += period
            now = self.clock.now()
            if deadline < now:  # overran: keep the rate, skip the missed ticks
                deadline = now
            if not self.clock.wait_until(deadline, self._stop):
                return

    def _run_on_trigger(self, generation: int) -> None:
        trigger = self._latest[self.skill_cls.trigger or ""]
        while True:
            with self._wake:
                while (trigger.count <= self._stepped_count and self._generation == generation
                       and self._pending_finish is None and not self._notices and not self._stop.is_set()):
                    self._wake.wait()
            self._drain()
            if self._generation != generation or self._stop.is_set():
                return
            if trigger.count > self._stepped_count:
                self._step_once(generation)

    def _step_once(self, generation: int) -> None:
        with self._lock:
            self._step_locked(generation)
            if self._pending_finish is not None and self.state is SkillState.ACTIVE:
                self._finish(self._pending_finish)

    def _step_locked(self, generation: int) -> None:
        """One step (lifecycle lock held). A finish it asks for is left for the active object."""
        if (self._generation != generation or self.state is not SkillState.ACTIVE or not self._ready
                or self._pending_finish):
            return
        trigger = self.skill_cls.trigger
        with self._wake_lock:
            values = {name: latest.value for name, latest in self._latest.items()}
            if trigger is not None:
                self._stepped_count = self._latest[trigger].count
        try:
            result = self.skill.step(**values)
            outputs = self._validate_outputs(result)
            self.steps += 1
        except Exception as exc:
            log.error("%s.step raised:\n%s", self.name, traceback.format_exc())
            self._pending_finish = Outcome(SkillState.FAILED, detail=f"step raised {type(exc).__name__}: {exc}")
            return
        if not self.is_complex:
            self._send(outputs)
            return
        with self._send_lock:
            try:
                outputs, selections = self._combine(outputs)
            except Exception as exc:
                log.error("%s combining failed:\n%s", self.name, traceback.format_exc())
                self._pending_finish = Outcome(SkillState.FAILED, detail=f"combining raised {type(exc).__name__}: {exc}")
                return
            self._send(outputs)
            self._send({f"fusion_{combiner.actuator}": combiner.decision(selection)
                        for combiner, selection in selections})

    def _send(self, outputs: Mapping[str, Message]) -> None:
        """Publish the outputs; actuator commands also go to the actuator (or reflex) key."""
        for out, message in outputs.items():
            link = self._links.get(out)
            reflex = self._reflex_pubs.get(out)
            if link is not None or reflex is not None:
                message = message.model_copy(update={"sender": self.name})
            wire = encode(message)
            if link is not None:
                link.send(wire)
            if reflex is not None:
                reflex.put(wire)
            self._outputs_latest[out] = message
            self._publishers[out].put(wire)

    def _send_combined(self, combiner: Combiner) -> None:
        """A child's command goes out at once, combined with the latest of the others (a zenoh callback)."""
        with self._send_lock:
            if not self._ready or self._combiners.get(combiner.actuator) is not combiner:
                return
            try:
                selection = combiner.select(self.clock.now())
            except CompositionError as exc:
                log.error("%s: %s", self.name, exc)
                self.request_finish(Outcome(SkillState.FAILED, detail=str(exc)))
                return
            self._send({combiner.actuator: selection.command})
            self._send({f"fusion_{combiner.actuator}": combiner.decision(selection)})

    def _combine(self, outputs: dict[str, Message]) -> tuple[dict[str, Message], list[tuple[Combiner, Selection]]]:
        """A complex skill's own commands join its children's; each actuator gets the combination
        (the FusionDecisions are built from the selections once the commands are out)."""
        now = self.clock.now()
        combined = dict(outputs)
        selections = []
        for actuator, combiner in self._combiners.items():
            own = outputs.get(actuator)
            if own is not None:
                if not combiner.allows(self.name):
                    raise CompositionError(
                        f"{self.name} commanded {actuator!r} itself but its combination rule has no entry for "
                        f"{self.name!r}; add one (weight or priority) or stop returning {actuator!r}")
                combiner.offer(self.name, own, now)
            selection = combiner.select(now)
            combined[actuator] = selection.command
            selections.append((combiner, selection))
        return combined, selections

    def _validate_outputs(self, result: object) -> Mapping[str, Message]:
        declared = self._declared_outputs
        if result is None:
            return {}
        if type(result) is self._single_output_schema:  # the common case, without the checks below
            return {self._single_output: result}  # type: ignore[dict-item]
        if isinstance(result, Message):
            if len(declared) != 1:
                raise SkillContractError(
                    f"{self.name}.step returned one {type(result).__name__} but the skill declares "
                    f"{len(declared)} outputs {sorted(declared)}; return a mapping {{output: message}}")
            result = {next(iter(declared)): result}
        if not isinstance(result, Mapping):
            raise SkillContractError(
                f"{self.name}.step returned {type(result).__name__}; return a message, a mapping "
                "{output: message}, or None")
        for out, message in result.items():
            schema = declared.get(out)
            if schema is None:
                raise SkillContractError(f"{self.name}.step returned unknown output {out!r}; declared: {sorted(declared)}")
            if not isinstance(message, schema):
                raise SkillContractError(
                    f"{self.name}.step returned {type(message).__name__} for output {out!r}; expected {schema.__name__}")
        return dict(result)

    # ------------------------------------------------------------------ services for hooks
    def _make_report(self, state: SkillState, *, final: bool = False, progress: float | None = None,
                     error: float | None = None, detail: str = "") -> SkillReport:
        self._report_seq += 1
        return SkillReport(skill=self.name, activation_id=self.activation_id, seq=self._report_seq,
                           stamp=self.clock.now(), state=state, final=final, progress=progress,
                           error=error, detail=detail)

    def now(self) -> float:
        return self.clock.now()

    def memory_for(self, skill: Skill) -> MemoryClient:
        if self.session is None:
            raise SkillContractError(f"skill {self.name!r} used its memory before its server started")
        if self._memory is None:
            self._memory = MemoryClient(self.session, self.keys, writer=skill.name)
        return self._memory

    def publish_report(self, *, progress: float | None = None, error: float | None = None,
                       detail: str = "", final: bool = False) -> SkillReport:
        with self._report_lock:
            report = self._make_report(self.state, final=final, progress=progress, error=error, detail=detail)
            self._last_report = report
            assert self._report_pub is not None
            self._report_pub.put(encode(report))
            return report

    def emit(self, event: str, payload: Message | None = None) -> None:
        declared = {**BUILTIN_EVENTS, **self.skill_cls.events}
        if event not in declared:
            raise SkillContractError(f"{self.name} emitted undeclared event {event!r}; declared: {sorted(declared)}")
        schema = declared[event]
        if schema is not None and not isinstance(payload, schema):
            raise SkillContractError(
                f"event {event!r} of {self.name} carries {schema.__name__}, got {type(payload).__name__}")
        with self._event_lock:
            self._event_seq += 1
            message = Event(name=event, source=self.name, seq=self._event_seq, stamp=self.clock.now(), payload=payload)
            self._event_publishers[event].put(encode(message))

    def activate_child(self, skill: str, params: Message | Mapping[str, Any] | None, *,
                       timeout: float) -> ActivationHandle:
        assert self._client is not None
        self._refuse_on_delivery(f"activate({skill!r})")
        generation = self._generation

        def on_stopped(report: SkillReport) -> None:
            # A zenoh callback: drop the child's commands now, tell the skill on its own thread.
            if self._generation != generation or self._children.get(skill) is not handle:
                return
            self._children.pop(skill, None)
            for combiner in list(self._combiners.values()):
                combiner.forget(skill)
            with self._wake:
                self._notices.append((skill, report))
                self._wake.notify_all()

        self._forget_inputs_from(skill)
        handle = self._client.activate(skill, params, timeout=timeout, on_final=on_stopped, chain=self._chain)
        with self._lock:
            self._children[skill] = handle
        if self._combiners:
            try:
                self._route_child_commands(skill, handle, timeout)
            except (CompositionError, ADError):
                with self._lock:
                    self._children.pop(skill, None)
                handle.deactivate(reason=f"{self.name} cannot combine its commands")
                handle.close()
                raise
        return handle

    def _forget_inputs_from(self, skill: str) -> None:
        """A skill we (re)activate starts afresh: its data from an earlier activation is stale."""
        with self._wake:
            for name, spec in self.skill_cls.inputs.items():
                if spec.skill == skill:
                    self._latest[name].value = None
                    if name == self.skill_cls.trigger:
                        self._stepped_count = self._latest[name].count

    def _route_child_commands(self, child: str, handle: ActivationHandle, timeout: float) -> None:
        """Feed the child's commands for our actuators into their combiners."""
        assert self._client is not None and self.session is not None
        status = self._client.status(child, timeout=timeout)
        subs = []
        for use in status.actuators:
            combiner = self._combiners.get(use.actuator)
            if combiner is None:
                continue
            if not combiner.allows(child):
                raise CompositionError(
                    f"{self.name} activated {child!r}, which commands {use.actuator!r}, but the combination "
                    f"rule for {use.actuator!r} has no weight or priority for {child!r}; add one")

            def on_command(sample: zenoh.Sample, combiner: Combiner = combiner) -> None:
                # A command still in flight when the child stopped is not its contribution any more.
                if self._children.get(child) is not handle:
                    return
                try:
                    command = decode_sample_as(sample, combiner.schema)
                except DecodeError as exc:
                    self.emit("input_rejected", InputRejected(input=child, key=str(sample.key_expr), reason=str(exc)))
                    return
                combiner.offer(child, command, self.clock.now())
                if combiner.on_child_command:
                    self._send_combined(combiner)
            subs.append(self.session.declare_subscriber(use.data_key, on_command))
        self._child_subs[child] = subs

    def deactivate_child(self, skill: str) -> None:
        self._refuse_on_delivery(f"deactivate({skill!r})")
        with self._lock:
            handle = self._children.pop(skill, None)
        if handle is None:
            raise SkillContractError(f"{self.name} has not activated {skill!r}; children: {sorted(self._children)}")
        handle.deactivate(reason=f"released by {self.name}")
        handle.close()

    def status_of(self, skill: str) -> SkillStatus:
        assert self._client is not None
        self._refuse_on_delivery(f"skill_status({skill!r})")
        return self._client.status(skill)

    def listen_events(self, skill: str, event: str, callback: Callable[[Event], None]) -> None:
        assert self._client is not None
        self._refuse_on_delivery(f"listen({skill!r}, {event!r})")
        subscription = self._client.events(skill, callback, event=event)
        with self._lock:
            self._event_subs.append(subscription)

    def unlisten_all(self) -> None:
        with self._lock:
            subs, self._event_subs = self._event_subs, []
        for subscription in subs:
            subscription.close()

    # ------------------------------------------------------------------ status
    def status(self) -> SkillStatus:
        cls = self.skill_cls
        inputs = [IOInfo(name=n, key=(self.keys.sensor(i.sensor) if i.sensor else self.keys.data(i.skill or "", i.obj or "")),
                         schema_ref=i.schema.schema_name) for n, i in cls.inputs.items()]
        outputs = [IOInfo(name=n, key=self.keys.data(self.name, n), schema_ref=s.schema_name)
                   for n, s in cls.outputs.items()]
        if self.is_complex:
            outputs += [IOInfo(name=f"fusion_{a}", key=self.keys.data(self.name, f"fusion_{a}"),
                               schema_ref=FusionDecision.schema_name) for a in cls.actuators]
        events = [IOInfo(name=n, key=self.keys.event(self.name, n), schema_ref=(s.schema_name if s else ""))
                  for n, s in {**cls.events, **BUILTIN_EVENTS}.items()]
        params = self.current_params.model_dump(mode="json") if self.current_params is not None else None
        actuators = [ActuatorUse(actuator=a, data_key=self.keys.data(self.name, a), schema_ref=schema.schema_name,
                                 mode=self._links[a].mode if a in self._links else None,
                                 holder=self._links[a].holder if a in self._links else None)
                     for a, schema in cls.actuators.items()]
        return SkillStatus(
            skill=self.name, robot=self.options.robot, level=cls.level, kind=cls.kind,
            always_active=cls.always_active, state=self.state, activated_by=self.holder,
            activation_id=self.activation_id, params_schema=cls.params.schema_name, params=params,
            inputs=inputs, outputs=outputs, actuators=actuators, events=events, listeners=sorted(list(self._listeners)),
            children=sorted(list(self._children)), last_report=self._last_report, pid=os.getpid(),
            host=socket.gethostname(), steps=self.steps)


def _refuse_payload(query: zenoh.Query, what: str) -> bool:
    """Queries that read take no payload; one that sends something has the wrong key or message."""
    if query.payload is None or not payload_bytes(query.payload):
        return False
    reply_error(query, "bad_request", f"{what} takes no payload (got {len(payload_bytes(query.payload))} bytes); "
                "send an empty query (`ad get`/`ad status`)")
    return True


def run_skill(skill_cls: type[Skill], options: ZenohOptions) -> None:
    """Serve ``skill_cls`` until SIGTERM or SIGINT; used by ``ad run``."""
    import signal

    server = SkillServer(skill_cls, options)
    server.start()
    done = threading.Event()
    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, lambda *_: done.set())
    try:
        while not done.wait(0.5):
            pass
    finally:
        server.stop()
