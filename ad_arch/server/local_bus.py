"""The hand-over of data objects between the skills of one skill host, in process, without encoding.

In a host (:mod:`.skill_host`) every skill's subscriptions to data objects (its inputs, and a
complex skill's routes of its children's commands) are made twice: on the :class:`LocalBus`, and
on zenoh for publications from other processes only (``allowed_origin=REMOTE``). A skill's
published output goes to the bus first, where each sibling subscribed to its key gets the very
message object, and then to zenoh, encoded, for everyone outside. So a sibling sees each
publication exactly once, and what it sees is what a separate process would decode.

Rules of the hand-over:

- The message is shared, not copied. Messages are frozen pydantic models; a receiver must not
  mutate what they contain either (a list, an array): build a new message instead.
- The receiver's callback runs on the publisher's thread, at once, as zenoh runs a callback on
  its delivery thread. So an input-driven sibling steps on its publisher's thread (unless
  ``step_on_delivery = False``), and a chain of in-host skills runs without a thread switch.
- Latest value: the receiver stores it as it stores a sample from zenoh (its input keeps the
  latest), and counts it as one delivery. Its provenance (:mod:`ad_arch.provenance`) comes along
  as an object, stamped ``sent`` by the publisher and ``received`` by the sibling.
- A receiver whose schema is not the publisher's class gets the message re-validated through its
  wire form, as it would from zenoh; one that does not fit is rejected as a bad sample would be.
- A receiver's callback that raises is logged and does not reach the publisher (a bug in one
  skill fails only that skill).
- A data cycle (A's output reaches B, whose output reaches A again on the same thread) does not
  re-enter A: A stores the value and steps on its own thread; a complex skill offers the child's
  command to its combiner and sends the combination at its next step.
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable
from typing import Generic, TypeVar

import zenoh

from schemas import Message, decode_as, encode
from schemas.codec import DecodeError
from schemas.provenance import Provenance

from ..provenance import subscribe_traced, with_received
from .activation import Undeclarable

log = logging.getLogger("ad.server")

M = TypeVar("M", bound=Message)


class _LocalSubscriber(Generic[M]):
    __slots__ = ("callback", "node", "on_error", "schema")

    def __init__(self, schema: type[M], callback: Callable[[str, M, Provenance | None], None], node: str,
                 on_error: Callable[[str, DecodeError], None]) -> None:
        self.schema = schema
        self.callback = callback
        self.node = node
        self.on_error = on_error

    def deliver(self, key: str, message: Message, provenance: Provenance | None) -> None:
        if type(message) is self.schema:
            self.callback(key, message, with_received(provenance, self.node))
            return
        try:
            typed = decode_as(encode(message), self.schema)
        except DecodeError as exc:
            self.on_error(key, exc)
            return
        self.callback(key, typed, with_received(provenance, self.node))


class LocalBus:
    """The in-process subscribers of one host's skills, by concrete key."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        # Copied on write, so that a publication reads its key's subscribers without a lock.
        self._subscribers: dict[str, tuple[_LocalSubscriber[Message], ...]] = {}
        # The skills whose publications this thread is handing over, outermost first.
        self._chain = threading.local()

    def subscribe(self, session: zenoh.Session, key: str, schema: type[M],
                  callback: Callable[[str, M, Provenance | None], None], *, node: str,
                  on_error: Callable[[str, DecodeError], None],
                  on_miss: Callable[[int, str], None] | None = None) -> Undeclarable:
        """A server's typed, traced subscription for ``node``, a skill of the host: siblings'
        publications through the bus, the rest through zenoh (where ``on_miss`` counts the gaps
        in a publisher's sequence: a hand-over has none). A wildcard key is left to zenoh alone
        (the bus matches keys exactly)."""
        if "*" in key:
            return subscribe_traced(session, key, schema, callback, node=node, on_error=on_error, on_miss=on_miss)
        local: _LocalSubscriber[M] = _LocalSubscriber(schema, callback, node, on_error)
        with self._lock:
            self._subscribers[key] = (*self._subscribers.get(key, ()), local)  # type: ignore[arg-type]
        try:
            remote = subscribe_traced(session, key, schema, callback, node=node, on_error=on_error,
                                      on_miss=on_miss, allowed_origin=zenoh.Locality.REMOTE)
        except BaseException:
            self._remove(key, local)
            raise
        return _HostSubscription(self, key, local, remote)

    def publish(self, publisher: str, key: str, message: Message, provenance: Provenance | None = None) -> None:
        """Hand ``message``, ``publisher``'s output (with its ``provenance``, stamped as sent), to every
        sibling subscribed to ``key``, on this thread."""
        subscribers = self._subscribers.get(key)
        if not subscribers:
            return
        chain: list[str] | None = getattr(self._chain, "skills", None)
        if chain is None:
            chain = self._chain.skills = []
        chain.append(publisher)
        try:
            for subscriber in subscribers:
                try:
                    subscriber.deliver(key, message, provenance)
                except Exception:
                    log.exception("an in-host subscriber of %s raised; the publisher goes on", key)
        finally:
            chain.pop()

    def publishing(self, skill: str) -> bool:
        """Whether this thread is inside a hand-over of ``skill``'s own output: a data cycle came
        back to it, so it must not step or send again here (it would re-enter itself)."""
        return skill in getattr(self._chain, "skills", ())

    def _remove(self, key: str, local: _LocalSubscriber[M]) -> None:
        with self._lock:
            left = tuple(s for s in self._subscribers.get(key, ()) if s is not local)
            if left:
                self._subscribers[key] = left
            else:
                self._subscribers.pop(key, None)


class _HostSubscription:
    """Both halves of a host skill's subscription, undeclared together."""

    def __init__(self, bus: LocalBus, key: str, local: _LocalSubscriber[M], remote: Undeclarable) -> None:
        self._bus = bus
        self._key = key
        self._local: _LocalSubscriber[M] | None = local
        self._remote = remote

    def undeclare(self) -> None:
        if self._local is not None:
            self._bus._remove(self._key, self._local)
            self._local = None
        self._remote.undeclare()


def subscribe_data(session: zenoh.Session, bus: LocalBus | None, key: str, schema: type[M],
                   callback: Callable[[str, M, Provenance | None], None], *, node: str,
                   on_error: Callable[[str, DecodeError], None],
                   on_miss: Callable[[int, str], None] | None = None) -> Undeclarable:
    """A server's subscription to a data object (typed and traced for ``node``, its losses counted
    by ``on_miss``): through the host's bus when it runs in one."""
    if bus is None:
        return subscribe_traced(session, key, schema, callback, node=node, on_error=on_error, on_miss=on_miss)
    return bus.subscribe(session, key, schema, callback, node=node, on_error=on_error, on_miss=on_miss)
