"""Exclusive ownership of the actuators: who may command each one, decided when it is claimed.

A claim names the owner and the owner's liveliness token. It is refused at once, naming the
holder, when someone else holds the actuator; the holder may claim again (to change its token)
and release it. When the owner's token disappears the claim is dropped, so a crashed owner never
keeps an actuator.

``ClaimBook`` is shared between the claim thread (which decides claims), the liveliness
subscriber (which drops the claims of vanished tokens) and the simulation loop (which checks the
sender of every command), so every method takes its lock.

``ClaimDesk`` serves the ``actuators/<name>/claim`` queryables: claims wait on a liveliness
query, so they are decided on a thread of their own, and every change of ownership goes to the
simulation loop as a ``ClaimChanged``.
"""

from __future__ import annotations

import logging
import queue
import threading
from collections.abc import Callable, Iterable
from dataclasses import dataclass

import zenoh

from ad_arch.errors import KeyLayoutError
from ad_arch.keys import KeyLayout, check_name
from ad_arch.wire import decode_query_as, reply, reply_error
from schemas.codec import DecodeError
from schemas.robot import ActuatorClaim, ClaimReply
from schemas.sim import ReleaseCause

log = logging.getLogger("ad.sim")

_TOKEN_CHECK_TIMEOUT_S = 1.0
_TOKEN_PROPAGATION_S = 1.0  # how long a claim waits for a just-declared token to be seen


@dataclass(frozen=True)
class Claim:
    owner: str
    liveliness_key: str


@dataclass(frozen=True)
class Released:
    """An actuator that became free and must be stopped."""

    actuator: str
    claim: Claim


class ClaimBook:
    def __init__(self, actuators: Iterable[str]) -> None:
        self._lock = threading.Lock()
        self._token_arrived = threading.Condition(self._lock)
        self._holders: dict[str, Claim | None] = dict.fromkeys(actuators)
        # Tokens the liveliness subscriber has seen appear and not yet disappear.
        self._live: set[str] = set()
        # How often each token was seen to disappear: a claim whose token vanished while its
        # liveliness check was under way must not be granted on the strength of that check.
        self._disappearances: dict[str, int] = {}

    @property
    def actuators(self) -> tuple[str, ...]:
        return tuple(self._holders)

    def holder(self, actuator: str) -> Claim | None:
        with self._lock:
            return self._holders[actuator]

    def disappearances(self, liveliness_key: str) -> int:
        with self._lock:
            return self._disappearances.get(liveliness_key, 0)

    def grant(self, actuator: str, claim: Claim, disappearances_seen: int) -> Claim | None:
        """Give ``actuator`` to ``claim.owner``; returns the other holder instead if there is one.

        Raises ``TokenVanished`` if the claim's token disappeared since ``disappearances_seen``.
        """
        with self._lock:
            current = self._holders[actuator]
            if current is not None and current.owner != claim.owner:
                return current
            if self._disappearances.get(claim.liveliness_key, 0) != disappearances_seen:
                raise TokenVanished(claim.liveliness_key)
            self._holders[actuator] = claim
            return None

    def release(self, actuator: str, owner: str) -> tuple[Claim | None, bool]:
        """Free ``actuator`` if ``owner`` holds it: (the holder before, whether it was freed)."""
        with self._lock:
            current = self._holders[actuator]
            if current is None or current.owner != owner:
                return current, False
            self._holders[actuator] = None
            return current, True

    def token_seen(self, liveliness_key: str) -> None:
        with self._lock:
            self._live.add(liveliness_key)
            self._token_arrived.notify_all()

    def token_live(self, liveliness_key: str) -> bool:
        with self._lock:
            return liveliness_key in self._live

    def wait_for_token(self, liveliness_key: str, timeout: float) -> bool:
        """Whether the token is, or within ``timeout`` becomes, live as the subscriber sees it."""
        with self._token_arrived:
            return self._token_arrived.wait_for(lambda: liveliness_key in self._live, timeout)

    def token_gone(self, liveliness_key: str) -> list[Released]:
        """Drop every claim made with this token; the actuators to stop."""
        with self._lock:
            self._live.discard(liveliness_key)
            self._disappearances[liveliness_key] = self._disappearances.get(liveliness_key, 0) + 1
            freed = [Released(name, claim) for name, claim in self._holders.items()
                     if claim is not None and claim.liveliness_key == liveliness_key]
            for released in freed:
                self._holders[released.actuator] = None
            return freed


class TokenVanished(Exception):
    """The claimant's liveliness token disappeared while its claim was being decided."""


def check_token_key(keys: KeyLayout, liveliness_key: str) -> str | None:
    """Why ``liveliness_key`` cannot be an owner's token on this robot, or None if it can."""
    prefix = f"{keys.prefix}/alive/"
    example = f"{keys.alive_client('NAME')} (ad_arch.client.Client declares one) or {keys.alive_skill('SKILL')}"
    if not liveliness_key.startswith(prefix):
        return f"liveliness_key {liveliness_key!r} is not a liveliness token of robot {keys.robot!r}; use {example}"
    try:
        for chunk in liveliness_key[len(prefix):].split("/"):
            check_name(chunk, "liveliness key chunk")
    except KeyLayoutError as exc:
        return f"liveliness_key {liveliness_key!r} must be one concrete token ({exc}); use {example}"
    return None


def decide_claim(
    book: ClaimBook,
    keys: KeyLayout,
    actuator: str,
    request: ActuatorClaim,
    token_exists: Callable[[str], bool],
) -> tuple[ClaimReply, Released | None]:
    """Answer a claim or release of ``actuator``; also the actuator to stop, if one was freed.

    ``token_exists`` asks the network whether a liveliness token is live (it may block briefly).
    """
    if request.release:
        before, freed = book.release(actuator, request.owner)
        if freed:
            assert before is not None
            return ClaimReply(actuator=actuator, granted=True, reason=f"released by {request.owner}"), \
                Released(actuator, before)
        if before is None:
            return ClaimReply(actuator=actuator, granted=True, reason=f"{actuator} was not held"), None
        return ClaimReply(actuator=actuator, granted=False, holder=before.owner, reason=(
            f"{actuator} is held by {before.owner!r}, not by {request.owner!r}; only the holder may "
            "release it")), None

    problem = check_token_key(keys, request.liveliness_key)
    if problem is not None:
        holder = book.holder(actuator)
        return ClaimReply(actuator=actuator, granted=False, holder=holder.owner if holder else None,
                          reason=problem), None
    current = book.holder(actuator)
    if current is not None and current.owner != request.owner:
        return _held_by(actuator, current), None
    seen = book.disappearances(request.liveliness_key)
    if not token_exists(request.liveliness_key):
        return ClaimReply(actuator=actuator, granted=False, holder=current.owner if current else None, reason=(
            f"no liveliness token is live at {request.liveliness_key!r}; declare it before claiming "
            f"(the server stops {actuator} and frees it when that token disappears)")), None
    claim = Claim(owner=request.owner, liveliness_key=request.liveliness_key)
    try:
        other = book.grant(actuator, claim, seen)
    except TokenVanished:
        return ClaimReply(actuator=actuator, granted=False, reason=(
            f"the liveliness token {request.liveliness_key!r} disappeared while the claim was decided; "
            "declare it again and claim again")), None
    if other is not None:
        return _held_by(actuator, other), None
    again = current is not None
    return ClaimReply(actuator=actuator, granted=True, holder=request.owner,
                      reason="already held by you; claim renewed" if again else "granted"), None


def _held_by(actuator: str, holder: Claim) -> ClaimReply:
    return ClaimReply(actuator=actuator, granted=False, holder=holder.owner, reason=(
        f"{actuator} is held by {holder.owner!r}; it must release it (or stop) before anyone else "
        "may claim it"))


@dataclass(frozen=True)
class ClaimChanged:
    """Ownership changed: publish the state; if it was freed, stop it and say why."""

    actuator: str
    released: Released | None = None
    cause: ReleaseCause | None = None
    detail: str = ""


class ClaimDesk:
    """Decides the claims that arrive over zenoh, one at a time on its own thread.

    ``changed`` hands every change of ownership to the simulation loop.
    """

    def __init__(self, book: ClaimBook, keys: KeyLayout, changed: Callable[[ClaimChanged], None]) -> None:
        self.book = book
        self._keys = keys
        self._changed = changed
        self._queue: queue.Queue[tuple[str, zenoh.Query] | None] = queue.Queue()
        self._thread: threading.Thread | None = None
        self._session: zenoh.Session | None = None

    def start(self, session: zenoh.Session) -> None:
        self._session = session
        self._thread = threading.Thread(target=self._work, name="sim-claims", daemon=True)
        self._thread.start()

    def close(self) -> None:
        if self._thread is not None:
            self._queue.put(None)
            self._thread.join(timeout=2.0)
            self._thread = None

    def receiver(self, actuator: str) -> Callable[[zenoh.Query], None]:
        """The callback of ``actuators/<actuator>/claim``."""
        def on_query(query: zenoh.Query) -> None:
            self._queue.put((actuator, query))
        return on_query

    def on_liveliness(self, sample: zenoh.Sample) -> None:
        """The callback of the liveliness subscriber: a token appeared or disappeared."""
        key = str(sample.key_expr)
        if sample.kind != zenoh.SampleKind.DELETE:
            self.book.token_seen(key)
            return
        for released in self.book.token_gone(key):
            self._changed(ClaimChanged(released.actuator, released, ReleaseCause.OWNER_LOST,
                                       f"the liveliness token {key} of {released.claim.owner!r} disappeared"))

    def _work(self) -> None:
        while True:
            item = self._queue.get()
            if item is None:
                return
            actuator, query = item
            try:
                self._decide(actuator, query)
            except Exception as exc:  # a bug here must not stop the claim thread
                log.exception("claim of %s failed", actuator)
                reply_error(query, "internal", f"{type(exc).__name__}: {exc}")
            finally:
                query.drop()

    def _decide(self, actuator: str, query: zenoh.Query) -> None:
        key = self._keys.actuator(actuator, "claim")
        try:
            request = decode_query_as(query, ActuatorClaim)
        except DecodeError as exc:
            reply_error(query, "bad_request", f"{key}: {exc}")
            return
        answer, released = decide_claim(self.book, self._keys, actuator, request, self._token_exists)
        if released is not None:
            self._changed(ClaimChanged(actuator, released, ReleaseCause.RELEASED, f"released by {request.owner}"))
        elif answer.granted and not request.release:
            self._changed(ClaimChanged(actuator))
        reply(query, key, answer)

    def _token_exists(self, liveliness_key: str) -> bool:
        # A token declared a few milliseconds ago can be missing from a liveliness query's
        # answer (its declaration is still on its way through the router), so the history
        # subscriber's view counts too, and a short wait lets a fresh token arrive.
        if self.book.token_live(liveliness_key):
            return True
        assert self._session is not None
        replies = self._session.liveliness().get(liveliness_key, timeout=_TOKEN_CHECK_TIMEOUT_S)
        if any(r.ok is not None for r in replies):
            return True
        return self.book.wait_for_token(liveliness_key, _TOKEN_PROPAGATION_S)
