"""The skill protocol's control queryables: ``ctl/activate/<caller>``, ``ctl/deactivate/<caller>``,
``ctl/status`` and ``ctl/listeners/<caller>``; who may ask (the caller and level rules) and whether
the request is well formed (its payload, its parameters).

Activation and deactivation run on one control thread, in order (they may block on other skills);
status and listener queries are answered at once from zenoh's callbacks.
"""

from __future__ import annotations

import logging
import queue
from collections.abc import Callable
from typing import Protocol

import zenoh
from pydantic import ValidationError

from schemas import Message
from schemas.codec import DecodeError
from schemas.control import (
    Ack,
    ActivationReply,
    ActivationRequest,
    DeactivationRequest,
    EventRegistration,
    Requester,
    SkillReport,
    SkillState,
    SkillStatus,
)

from ..contract import invalid_params_reason
from ..errors import RegistryError
from ..keys import KeyLayout
from ..registry import level_of_registered
from ..security.limits import check_control_payload
from ..skill import Skill
from ..wire import decode_query_as, refuse_payload, reply, reply_error
from .activation import Activation, Undeclarable
from .events import EventManager
from .reports import Reports

log = logging.getLogger("ad.server")


class Lifecycle(Protocol):
    """What the protocol asks of the server once a request is accepted (lifecycle lock held)."""

    def begin(self, requester: Requester, activation_id: str, params: Message, *, chain: list[str],
              detached: bool = False) -> str | None:
        """Start an activation (``detached``: not bound to the requester's liveliness); the refusal
        reason, or None."""

    def reparameterise(self, params: Message) -> str | None:
        """The holder activated the active skill again: on_activate with the new parameters."""

    def end(self, requester: Requester, reason: str) -> SkillReport:
        """Deactivate at ``requester``'s request; the final report."""

    def status(self) -> SkillStatus: ...


class ControlProtocol:
    def __init__(self, session: zenoh.Session, keys: KeyLayout, skill_cls: type[Skill], activation: Activation,
                 lifecycle: Lifecycle, *, events: EventManager, reports: Reports,
                 declared: list[Undeclarable], heartbeat_timeout: float | None = None) -> None:
        self._keys = keys
        self._heartbeat_timeout = heartbeat_timeout
        self._skill_cls = skill_cls
        self._name = name = skill_cls.name
        self._activation = activation
        self._lifecycle = lifecycle
        self._events = events
        self._reports = reports
        self._control: queue.Queue[tuple[str, zenoh.Query] | None] = queue.Queue()
        for op in ("activate", "deactivate"):
            declared.append(session.declare_queryable(keys.ctl_served(name, op), self._enqueuer(op), complete=True))
        declared.append(session.declare_queryable(keys.ctl(name, "status"), self._on_status, complete=True))
        declared.append(session.declare_queryable(keys.ctl_served(name, "listeners"), self._on_listeners,
                                                  complete=True))

    def _enqueuer(self, op: str) -> Callable[[zenoh.Query], None]:
        def on_query(query: zenoh.Query) -> None:
            if check_control_payload(query):
                self._control.put((op, query))
        return on_query

    # ------------------------------------------------------------------ answered at once
    def _on_status(self, query: zenoh.Query) -> None:
        if refuse_payload(query, f"status of {self._name}"):
            return
        reply(query, self._keys.ctl(self._name, "status"), self._lifecycle.status())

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
        self._events.register(reg.listener, reg.subscribe)
        reply(query, key, Ack(detail=f"{reg.listener} {'registered' if reg.subscribe else 'unregistered'}"))

    # ------------------------------------------------------------------ the control thread
    def serve(self) -> None:
        """The control thread: activation and deactivation requests, in order, until :meth:`stop`."""
        while True:
            item = self._control.get()
            if item is None:
                return
            op, query = item
            try:
                if op == "activate":
                    self._on_activate(query)
                else:
                    self._on_deactivate(query)
            except Exception as exc:  # a bug here must not stop the control thread
                log.exception("control query %s failed", op)
                reply_error(query, "internal", f"{type(exc).__name__}: {exc}")
            finally:
                query.drop()

    def stop(self) -> None:
        self._control.put(None)

    def _caller_key(self, query: zenoh.Query, name: str, what: str) -> str | None:
        """The query's key, the one to reply on, if it names ``name`` as its caller; otherwise None
        (the request is refused with an error reply)."""
        key = str(query.key_expr)
        caller = self._keys.caller_of(key)
        if name == caller:
            return key
        reply_error(query, "bad_request", (
            f"the {what} {name!r} is not the caller {caller!r} named by the key {key}; send the request "
            f"on {self._keys.skill(self._name)}/ctl/<operation>/{name}, as the ad_arch client does"))
        return None

    def _level_refusal(self, requester: Requester, verb: str) -> str | None:
        level = self._skill_cls.level
        try:
            registered = level_of_registered(requester.name)
        except RegistryError as exc:  # a registered skill whose class cannot be loaded here
            return str(exc)
        if registered is not None and requester.level is not registered:
            # The name is bound to the caller (its key, and under the secure profile its
            # certificate); a level that is not the named skill's is not believed.
            declared = "a user (no level)" if requester.level is None else f"level {requester.level.value}"
            return (f"requester {requester.name!r} is a registered {registered.value} skill but declared "
                    f"{declared}; a skill requests with its own level (the ad_arch client does)")
        if requester.level is None or requester.level.rank >= level.rank:
            return None
        return (f"{requester.level.value} skill {requester.name!r} may not {verb} "
                f"{level.value} skill {self._name!r}: skills are activated only by "
                "skills of the same or a higher level, or by a user")

    @staticmethod
    def _detach_refusal(request: ActivationRequest) -> str | None:
        if not request.detached or request.requester.is_user:
            return None
        return (f"skill {request.requester.name!r} may not detach an activation: what a skill activates ends "
                "with it; only a user (a client without a level) may")

    def _answer(self, request: ActivationRequest, *, accepted: bool, reason: str = "") -> ActivationReply:
        return ActivationReply(skill=self._name, activation_id=request.activation_id,
                               accepted=accepted, reason=reason,
                               heartbeat_timeout=self._heartbeat_timeout if accepted else None)

    def _on_activate(self, query: zenoh.Query) -> None:
        try:
            request = decode_query_as(query, ActivationRequest)
        except DecodeError as exc:
            reply_error(query, "bad_request", f"activation request rejected: {exc}")
            return
        key = self._caller_key(query, request.requester.name, "requester")
        if key is None:
            return
        refusal = self._level_refusal(request.requester, "activate") or self._detach_refusal(request)
        if refusal:
            reply(query, key, self._answer(request, accepted=False, reason=refusal))
            return
        params_model = self._skill_cls.params
        try:
            params = params_model.model_validate(request.params)
        except ValidationError as exc:
            reply(query, key, self._answer(request, accepted=False, reason=invalid_params_reason(self._skill_cls, exc)))
            return
        activation = self._activation
        with activation.lock:
            if activation.active:
                holder = activation.holder
                if request.requester.name != holder and not self._skill_cls.always_active:
                    reply(query, key, self._answer(request, accepted=False, reason=(
                        f"already active, held detached by {holder!r}; `ad deactivate {self._name}` ends it"
                        if activation.detached else
                        f"already active, activated by {holder!r}; it must deactivate "
                        f"{self._name} first (or re-activate from {holder!r} to re-parameterise)")))
                    return
                error = self._lifecycle.reparameterise(params)
                if error:
                    reply(query, key, self._answer(request, accepted=False, reason=error))
                    return
                reply(query, key, ActivationReply(skill=self._name, activation_id=activation.id or "",
                                                  accepted=True, reparameterised=True,
                                                  heartbeat_timeout=self._heartbeat_timeout))
                return
            error = self._lifecycle.begin(request.requester, request.activation_id, params, chain=request.chain,
                                          detached=request.detached)
        reply(query, key, self._answer(request, accepted=error is None, reason=error or ""))

    def _on_deactivate(self, query: zenoh.Query) -> None:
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
        activation = self._activation
        with activation.lock:
            if self._skill_cls.always_active:
                reply_error(query, "refused", f"skill {self._name!r} is always active; it cannot be deactivated")
                return
            if not activation.active:
                reply(query, key, self._reports.last or self._reports.make(SkillState.IDLE, final=True,
                                                                           detail="was not active"))
                return
            final = self._lifecycle.end(request.requester, request.reason)
        reply(query, key, final)
