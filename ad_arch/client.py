"""The client side of the skill protocol, for skills, scripts, tests and the ``ad`` CLI.

    with Client.connect(ZenohOptions.from_env()) as client:
        handle = client.activate("tally", {"target": 5})
        final = handle.wait(timeout=10)     # the final SkillReport
        print(final.state, final.error)

A handle follows the skill's liveliness: if the skill process dies, the handle receives a
synthesised ``failed`` final report at once, so an activator never waits on a dead skill. It
also follows the skill's heartbeat (:mod:`ad_arch.server.heartbeat`): a skill that sends none for
its ``heartbeat_timeout`` (hung: SIGSTOP, a deadlock, a step that never returns) gets a
synthesised ``failed`` final report saying it is not responding.
"""

from __future__ import annotations

import contextlib
import itertools
import os
import queue
import socket
import threading
import time
import uuid
from collections.abc import Callable, Iterator, Mapping
from typing import Any, TypeVar

import zenoh
from pydantic import ValidationError

from schemas import Message, encode
from schemas.codec import DecodeError
from schemas.control import (
    Ack,
    ActivationReply,
    ActivationRequest,
    DeactivationRequest,
    Event,
    EventRegistration,
    Heartbeat,
    Requester,
    SkillReport,
    SkillState,
    SkillStatus,
)

from .contract import HEARTBEAT_OBJECT, invalid_params_reason
from .errors import (
    ActivationRefused,
    ADError,
    InvalidParameters,
    RemoteError,
    RequestTimeout,
    SchemaError,
    SkillNotFound,
    SkillNotResponding,
)
from .keys import KeyLayout
from .registry import loaded_class
from .security.diagnostics import ACCESS_DENIED_HINT
from .skill import Skill
from .wire import SampleRejections, decode_any, decode_sample_as, encoding_of, error_of, subscribe_typed
from .zenoh_config import ZenohOptions, open_session

M = TypeVar("M", bound=Message)
_counter = itertools.count(1)


def default_user_name() -> str:
    host = "".join(c if c.isalnum() or c in "-_." else "-" for c in socket.gethostname()) or "host"
    return f"user-{host}-{os.getpid()}-{next(_counter)}"


def _unanswered(code: str, message: str) -> bool:
    """zenoh's error reply in place of a queryable that never replied (its process is hung)."""
    return code == "remote" and message == "Timeout"


def detached_user_name() -> str:
    """The name a user's detached activations are held under: the same for every command the user
    runs on this host (``user-<login>-<host>``), so a later one may re-parameterise them."""
    import getpass

    try:
        login = getpass.getuser()
    except (KeyError, OSError):  # no login name for this uid (e.g. a container's)
        login = str(os.getuid())

    def chunk(text: str) -> str:
        return "".join(c if c.isalnum() or c in "-_." else "-" for c in text).strip("-.") or "x"

    return f"user-{chunk(login)}-{chunk(socket.gethostname())}"


def activation_values(skill: str, params: Message | Mapping[str, Any] | None,
                      skill_cls: type[Skill] | None = None) -> dict[str, Any]:
    """The activation parameters for ``skill`` as sent: JSON values.

    If the class of ``skill`` is loaded in this process (:func:`ad_arch.registry.loaded_class`;
    nothing is loaded for it), ``params`` is validated against its parameter model here, and a
    refused one raises :class:`~ad_arch.errors.InvalidParameters` naming the skill and the fields,
    before anything is sent. Otherwise the skill validates them when it is activated, and refuses
    them with the same reasons (:class:`~ad_arch.errors.ActivationRefused`). ``skill_cls`` is the
    class that will run under that name when it is not the registered one (a harness running a
    stand-in, such as the benchmark's proportional controllers).
    """
    values = params.model_dump(mode="json") if isinstance(params, Message) else dict(params or {})
    skill_cls = skill_cls or loaded_class(skill)
    if skill_cls is not None and not isinstance(params, skill_cls.params):
        try:
            skill_cls.params.model_validate(values)
        except ValidationError as exc:
            raise InvalidParameters(skill, invalid_params_reason(skill_cls, exc)) from None
    return values


class Client:
    def __init__(self, session: zenoh.Session, robot: str, *, requester: Requester | None = None,
                 owns_session: bool = False) -> None:
        self.session = session
        self.keys = KeyLayout(robot)
        self.robot = robot
        self.requester = requester or Requester(name=default_user_name())
        self._owns_session = owns_session
        self._token: zenoh.LivelinessToken | None = None
        if self.requester.is_user:
            self._token = session.liveliness().declare_token(self.keys.alive_client(self.requester.name))

    @classmethod
    def connect(cls, options: ZenohOptions | None = None, *, requester: Requester | None = None) -> Client:
        """A client on its own session; without ``options``, those of the environment
        (``AD_ZENOH_*``, ``AD_ROBOT``: :meth:`ZenohOptions.from_env`)."""
        if options is None:
            options = ZenohOptions.from_env()
        return cls(open_session(options), options.robot, requester=requester, owns_session=True)

    def close(self) -> None:
        if self._token is not None:
            self._token.undeclare()
            self._token = None
        if self._owns_session:
            self.session.close()

    def __enter__(self) -> Client:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ------------------------------------------------------------------ queries
    def query(self, key: str, request: Message | None, reply_cls: type[M], *, timeout: float,
              skip_unanswered: bool = False) -> list[M]:
        """Every replier's answer to ``key`` as ``reply_cls``; an error reply raises RemoteError,
        except, with ``skip_unanswered``, zenoh's own for a queryable that never replied (a hung process)."""
        kwargs: dict[str, Any] = {"timeout": timeout, "target": zenoh.QueryTarget.ALL,
                                  "consolidation": zenoh.ConsolidationMode.NONE}
        if request is not None:
            kwargs.update(payload=encode(request), encoding=encoding_of(type(request)))
        answers: list[M] = []
        for answer in self.session.get(key, **kwargs):
            if answer.ok is not None:
                try:
                    answers.append(decode_sample_as(answer.ok, reply_cls))
                except DecodeError as exc:
                    raise SchemaError(f"reply on {key} did not decode: {exc}") from exc
            else:
                err = error_of(answer.err)
                if skip_unanswered and _unanswered(err.code, err.message):
                    continue
                raise RemoteError(key, err.code, err.message)
        return answers

    def _one(self, skill: str, key: str, request: Message | None, reply_cls: type[M], timeout: float) -> M:
        try:
            answers = self.query(key, request, reply_cls, timeout=timeout)
        except RemoteError as exc:
            # zenoh's own answer for a queryable that never replied: is the process hung?
            if _unanswered(exc.code, exc.remote_message) and self.not_responding(
                    set(), timeout=min(timeout, 1.0), among=[skill]):
                raise SkillNotResponding(skill, self.robot, self.live_skills(timeout=min(timeout, 1.0))) from None
            raise
        if not answers:
            live = self.live_skills(timeout=min(timeout, 1.0))
            if skill in self.not_responding(set(), timeout=min(timeout, 1.0), among=[skill]):
                raise SkillNotResponding(skill, self.robot, live)
            raise SkillNotFound(skill, self.robot, live)
        return answers[0]

    def not_responding(self, answered: set[str], *, timeout: float = 1.0,
                       among: list[str] | None = None) -> list[str]:
        """Skills with a liveliness token that are not in ``answered`` (the skills whose status
        came back): alive but hung, until zenoh's lease closes their session."""
        keys = [self.keys.alive_skill(s) for s in among] if among is not None else [self.keys.alive_skills()]
        names = set()
        for key in keys:
            for answer in self.session.liveliness().get(key, timeout=timeout):
                if answer.ok is not None:
                    names.add(str(answer.ok.key_expr).rsplit("/", 1)[-1])
        return sorted(names - answered)

    def live_skills(self, *, timeout: float = 1.0) -> list[str]:
        """Skills with a liveliness token, or answering status.

        Both are asked because a liveliness query can come back empty while tokens exist (seen
        with zenoh 1.x when the session also has a liveliness subscriber).
        """
        names = set()
        for answer in self.session.liveliness().get(self.keys.alive_skills(), timeout=timeout):
            if answer.ok is not None:
                names.add(str(answer.ok.key_expr).rsplit("/", 1)[-1])
        for answer in self.session.get(self.keys.all_status(), timeout=timeout, target=zenoh.QueryTarget.ALL,
                                       consolidation=zenoh.ConsolidationMode.NONE):
            if answer.ok is not None:
                skill = self.keys.skill_of(str(answer.ok.key_expr))
                if skill:
                    names.add(skill)
        return sorted(names)

    def list_skills(self, *, timeout: float = 2.0) -> list[SkillStatus]:
        """The status of every skill that answers; a hung one is left out (``not_responding`` names it)."""
        statuses = self.query(self.keys.all_status(), None, SkillStatus, timeout=timeout, skip_unanswered=True)
        return sorted(statuses, key=lambda s: s.skill)

    def status(self, skill: str, *, timeout: float = 2.0) -> SkillStatus:
        return self._one(skill, self.keys.ctl(skill, "status"), None, SkillStatus, timeout)

    def get(self, ref: str, *, timeout: float = 2.0) -> Message | object:
        """The latest value of a data object (``skill/object``), a sensor, or any key."""
        key = self.keys.resolve(ref)
        for answer in self.session.get(key, timeout=timeout):
            if answer.ok is not None:
                return decode_any(answer.ok.payload, answer.ok.encoding)
            err = error_of(answer.err)
            raise RemoteError(key, err.code, err.message)
        skill = self.keys.skill_of(key)
        if skill is not None:
            live = self.live_skills(timeout=min(timeout, 1.0))
            if skill not in live:
                raise SkillNotFound(skill, self.robot, live)
        raise RequestTimeout(f"nothing answered {key} within {timeout}s; check the name (`ad list`) "
                             f"and that its server is running ({ACCESS_DENIED_HINT})")

    def get_as(self, ref: str, cls: type[M], *, timeout: float = 2.0) -> M:
        value = self.get(ref, timeout=timeout)
        if not isinstance(value, cls):
            raise SchemaError(f"{ref} holds {type(value).__name__}, not {cls.__name__}")
        return value

    def subscribe(self, ref: str, callback: Callable[[str, Message | object], None], *,
                  on_error: Callable[[str, DecodeError], None] | None = None) -> zenoh.Subscriber[None]:
        """Call ``callback(key, value)`` with each sample on ``ref``, decoded by the schema its
        encoding names (a plain map or text for an unknown schema). A sample that does not decode
        goes to ``on_error(key, error)`` if given, else it is logged once per key and counted."""
        key = self.keys.resolve(ref)
        rejected = on_error if on_error is not None else SampleRejections(f"subscriber of {key}").reject

        def on_sample(sample: zenoh.Sample) -> None:
            sample_key = str(sample.key_expr)
            try:
                value = decode_any(sample.payload, sample.encoding)
            except DecodeError as exc:
                rejected(sample_key, exc)
                return
            callback(sample_key, value)
        return self.session.declare_subscriber(key, on_sample)

    # ------------------------------------------------------------------ events
    def events(self, skill: str, callback: Callable[[Event], None], *, event: str = "*",
               timeout: float = 2.0) -> EventSubscription:
        """Register with the skill's event manager and receive its events."""
        key = self.keys.events(skill) if event == "*" else self.keys.event(skill, event)
        sub = subscribe_typed(self.session, key, Event, lambda _key, message: callback(message))
        self._one(skill, self.keys.ctl(skill, "listeners", self.requester.name),
                  EventRegistration(listener=self.requester.name, subscribe=True), Ack, timeout)
        return EventSubscription(self, skill, sub)

    # ------------------------------------------------------------------ activation
    def activate(self, skill: str, params: Message | Mapping[str, Any] | None = None, *,
                 timeout: float = 2.0, on_final: Callable[[SkillReport], None] | None = None,
                 chain: list[str] | None = None, detach: bool = False) -> ActivationHandle:
        """Activate ``skill`` with ``params`` (its parameter model, or a mapping: see
        :func:`activation_values`); the handle follows the activation to its final report.

        The activation ends when this client's liveliness token goes away (the client closes or
        its process dies), unless ``detach``: then it outlives the client until a deactivation
        (``client.deactivate``, ``ad deactivate``) or the skill's own watchdogs end it. Only a
        user's client may detach (a skill's activations end with it)."""
        values = activation_values(skill, params)
        request = ActivationRequest(requester=self.requester, activation_id=uuid.uuid4().hex, params=values,
                                    chain=list(chain or []), detached=detach)
        handle = ActivationHandle(self, skill, request.activation_id, on_final)
        try:
            answer = self._one(skill, self.keys.ctl(skill, "activate", self.requester.name), request,
                               ActivationReply, timeout)
        except BaseException:
            handle.close()
            raise
        if not answer.accepted:
            handle.close()
            raise ActivationRefused(skill, answer.reason)
        handle._accepted(answer)
        return handle

    def deactivate(self, skill: str, *, timeout: float = 2.0, reason: str = "") -> SkillReport:
        return self._one(skill, self.keys.ctl(skill, "deactivate", self.requester.name),
                         DeactivationRequest(requester=self.requester, reason=reason), SkillReport, timeout)


class EventSubscription:
    def __init__(self, client: Client, skill: str, sub: zenoh.Subscriber[None]) -> None:
        self._client, self._skill, self._sub = client, skill, sub

    def close(self) -> None:
        self._sub.undeclare()
        with contextlib.suppress(RemoteError):  # the skill is gone: no registration is left to remove
            self._client.query(self._client.keys.ctl(self._skill, "listeners", self._client.requester.name),
                               EventRegistration(listener=self._client.requester.name, subscribe=False),
                               Ack, timeout=1.0)


class _HeartbeatWatch:
    """One thread per process, while any handle is watched: fails the handles whose skill went silent."""

    POLL_S = 0.02
    STALL_S = 0.25

    def __init__(self) -> None:
        self._handles: set[ActivationHandle] = set()
        self._condition = threading.Condition()
        self._thread: threading.Thread | None = None

    def watch(self, handle: ActivationHandle) -> None:
        with self._condition:
            self._handles.add(handle)
            if self._thread is None:
                self._thread = threading.Thread(target=self._run, name="ad-heartbeat-watch", daemon=True)
                self._thread.start()
            self._condition.notify_all()

    def unwatch(self, handle: ActivationHandle) -> None:
        with self._condition:
            self._handles.discard(handle)

    def _run(self) -> None:
        previous = time.monotonic()
        while True:
            with self._condition:
                while not self._handles:
                    self._condition.wait()
                handles = list(self._handles)
            now = time.monotonic()
            # This process itself was stopped or starved (its heartbeats queued unheard): nobody is
            # judged on that gap; each watched skill gets a fresh timeout from now.
            stalled = now - previous > self.STALL_S
            previous = now
            for handle in handles:
                if stalled:
                    handle._heard = max(handle._heard, now)
                else:
                    handle._check_heartbeat(now)
            time.sleep(self.POLL_S)  # readiness-ok: the watch's own polling period


_watch = _HeartbeatWatch()


class ActivationHandle:
    """One activation: its report stream, its final report, and deactivation."""

    def __init__(self, client: Client, skill: str, activation_id: str,
                 on_final: Callable[[SkillReport], None] | None) -> None:
        self.client = client
        self.skill = skill
        self.activation_id = activation_id
        self.reparameterised = False
        self.final: SkillReport | None = None
        # Whether the final report is this handle's own, for a skill that stopped sending heartbeats:
        # its process may still run its activation (heartbeats lost on the way), so it is still to be ended.
        self.unresponsive = False
        self._on_final = on_final
        self._reports: queue.Queue[SkillReport] = queue.Queue()
        self._done = threading.Event()
        self._lock = threading.Lock()
        keys = client.keys
        self._sub: zenoh.Subscriber[None] | None = subscribe_typed(client.session, keys.report(skill), SkillReport,
                                                             self._on_report)
        self._alive: zenoh.Subscriber[None] | None = client.session.liveliness().declare_subscriber(
            keys.alive_skill(skill), self._on_alive)
        # s without a heartbeat before the skill is taken as not responding (None: not watched)
        self.heartbeat_timeout: float | None = None
        self._heard = time.monotonic()
        self._beats: zenoh.Subscriber[None] | None = subscribe_typed(
            client.session, keys.data(skill, HEARTBEAT_OBJECT), Heartbeat, self._on_heartbeat)

    def _accepted(self, answer: ActivationReply) -> None:
        self.reparameterised = answer.reparameterised
        self.activation_id = answer.activation_id
        if answer.heartbeat_timeout is not None and self.final is None:
            self.heartbeat_timeout = answer.heartbeat_timeout
            self._heard = max(self._heard, time.monotonic() - answer.heartbeat_timeout / 2.0)
            _watch.watch(self)

    def _on_heartbeat(self, key: str, beat: Heartbeat) -> None:
        if beat.activation_id == self.activation_id:
            self._heard = time.monotonic()

    def _check_heartbeat(self, now: float) -> None:
        """On the watch's thread: a final report if the skill has been silent beyond its timeout."""
        timeout = self.heartbeat_timeout
        silence = now - self._heard
        if timeout is None or silence <= timeout or self.final is not None:
            return
        _watch.unwatch(self)
        self.unresponsive = True
        self._deliver(SkillReport(
            skill=self.skill, activation_id=self.activation_id, seq=0, stamp=time.time(),
            state=SkillState.FAILED, final=True,
            detail=f"{self.skill} is not responding (no heartbeat for {silence:.2f} s, more than its "
                   f"{timeout:g} s)"))

    def _on_report(self, key: str, report: SkillReport) -> None:
        if report.activation_id != self.activation_id:
            return
        self._heard = time.monotonic()
        self._deliver(report)

    def _on_alive(self, sample: zenoh.Sample) -> None:
        if sample.kind == zenoh.SampleKind.DELETE and self.final is None:
            self._deliver(SkillReport(
                skill=self.skill, activation_id=self.activation_id, seq=0, stamp=time.time(),
                state=SkillState.FAILED, final=True,
                detail=f"skill process {self.skill!r} was lost (its liveliness token disappeared)"))

    def _deliver(self, report: SkillReport) -> None:
        with self._lock:
            if self.final is not None:
                return
            if report.final:
                self.final = report
        self._reports.put(report)
        if report.final:
            _watch.unwatch(self)
            self._done.set()
            if self._on_final is not None:
                self._on_final(report)

    def next_report(self, timeout: float | None) -> SkillReport:
        """The next report; within ``timeout`` s (None: however long it takes)."""
        try:
            return self._reports.get(timeout=timeout)
        except queue.Empty:
            raise RequestTimeout(f"no report from {self.skill!r} within {timeout}s") from None

    def reports(self, timeout: float | None) -> Iterator[SkillReport]:
        """Reports until the final one; each must arrive within ``timeout`` (None: no limit)."""
        while True:
            report = self.next_report(timeout)
            yield report
            if report.final:
                return

    def wait(self, timeout: float) -> SkillReport:
        """The final report, once the activation ends."""
        if not self._done.wait(timeout):
            raise RequestTimeout(f"{self.skill!r} did not finish within {timeout}s")
        assert self.final is not None
        return self.final

    def deactivate(self, *, timeout: float = 2.0, reason: str = "") -> SkillReport:
        if self.final is not None:
            return self.final
        report = self.client.deactivate(self.skill, timeout=timeout, reason=reason)
        if report.activation_id == self.activation_id:
            self._deliver(report)
        return report

    def __enter__(self) -> ActivationHandle:
        return self

    def __exit__(self, *exc: object) -> None:
        """Deactivate if the activation is still running, then stop following it."""
        try:
            if self.final is None:
                with contextlib.suppress(ADError):  # the skill is gone: nothing is left to end
                    self.deactivate(reason="the activating block ended")
        finally:
            self.close()

    def close(self) -> None:
        _watch.unwatch(self)
        for entity in (self._sub, self._alive, self._beats):
            if entity is not None:
                entity.undeclare()
        self._sub = self._alive = self._beats = None


