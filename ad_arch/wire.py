"""Typed messages over zenoh: encodings, typed subscribers, replies and decoding of samples and queries."""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable
from typing import Any, TypeVar

import zenoh
import zenoh.ext

from schemas import Message, decode_as, decode_named, encode
from schemas.codec import MSGPACK_MIME, DecodeError, split_mime
from schemas.control import ErrorReply

M = TypeVar("M", bound=Message)

log = logging.getLogger("ad.wire")

_ENCODINGS: dict[str, zenoh.Encoding] = {}


def encoding_of(cls: type[Message]) -> zenoh.Encoding:
    enc = _ENCODINGS.get(cls.schema_name)
    if enc is None:
        enc = zenoh.Encoding(cls.wire_mime).with_schema(cls.schema_name)
        _ENCODINGS[cls.schema_name] = enc
    return enc


def payload_bytes(payload: zenoh.ZBytes | None) -> bytes:
    return b"" if payload is None else payload.to_bytes()


def schema_of(encoding: zenoh.Encoding | None) -> str | None:
    if encoding is None:
        return None
    return split_mime(str(encoding))[1]


def decode_sample_as(sample: zenoh.Sample, cls: type[M]) -> M:
    return decode_as(sample.payload.to_bytes(), cls)  # a sample always has a payload, maybe empty


def decode_any(payload: zenoh.ZBytes | None, encoding: zenoh.Encoding | None) -> Message | object:
    """Decode by the schema named in the encoding; unknown schemas give the plain map."""
    raw = payload_bytes(payload)
    name = schema_of(encoding)
    if name is None:
        if encoding is not None and str(encoding).startswith(MSGPACK_MIME):
            return decode_named(raw, "")
        try:
            return raw.decode()
        except UnicodeDecodeError:
            return raw
    return decode_named(raw, name)


def reply(query: zenoh.Query, key: str, message: Message) -> None:
    """Reply on ``key``, the replier's own concrete key (the query's may be a wildcard)."""
    query.reply(key, encode(message), encoding=encoding_of(type(message)))


def reply_error(query: zenoh.Query, code: str, message: str) -> None:
    query.reply_err(encode(ErrorReply(code=code, message=message)), encoding=encoding_of(ErrorReply))


def refuse_payload(query: zenoh.Query, what: str) -> bool:
    """Queries that read take no payload; one that sends something has the wrong key or message
    and gets an error reply. True if ``query`` was refused."""
    if query.payload is None or not payload_bytes(query.payload):
        return False
    reply_error(query, "bad_request", f"{what} takes no payload (got {len(payload_bytes(query.payload))} bytes); "
                "send an empty query (`ad get`/`ad status`)")
    return True


def decode_query_as(query: zenoh.Query, cls: type[M]) -> M:
    """The query's payload as ``cls``; a missing payload is a DecodeError that says what to send."""
    if query.payload is None:
        raise DecodeError(f"{query.key_expr} expects a {cls.schema_name} payload (msgpack); none was sent")
    return decode_as(payload_bytes(query.payload), cls)


def error_of(reply_err: zenoh.ReplyError | None) -> ErrorReply:
    """The error a replier sent (its ErrorReply, or its text as a ``remote`` error)."""
    if reply_err is None:  # a reply carries a value or an error; this is for the type checker
        return ErrorReply(code="remote", message="the reply carried neither a value nor an error")
    try:
        return decode_as(payload_bytes(reply_err.payload), ErrorReply)
    except DecodeError:
        return ErrorReply(code="remote", message=payload_bytes(reply_err.payload).decode(errors="replace"))


class SampleRejections:
    """Samples that did not decode, counted per key; the first on each key is logged as a warning.

    A subscriber must not log every bad sample (a fuzzer or a wrong publisher would flood the log)
    nor drop them silently: the first says which key and why, the count says how many followed.
    """

    def __init__(self, what: str) -> None:
        self.what = what
        self._counts: dict[str, int] = {}
        self._lock = threading.Lock()

    def reject(self, key: str, error: DecodeError) -> None:
        with self._lock:
            count = self._counts.get(key, 0) + 1
            self._counts[key] = count
        if count == 1:
            log.warning("%s: a sample on %s was rejected and dropped (later ones on this key are only "
                        "counted): %s", self.what, key, error)
        else:
            log.debug("%s: sample %d rejected on %s: %s", self.what, count, key, error)

    def count(self, key: str | None = None) -> int:
        """Rejected samples on ``key``, or on every key."""
        with self._lock:
            return sum(self._counts.values()) if key is None else self._counts.get(key, 0)

    def counts(self) -> dict[str, int]:
        with self._lock:
            return dict(self._counts)


def subscribe_typed(session: zenoh.Session, key: str, schema: type[M], callback: Callable[[str, M], None], *,
                    on_error: Callable[[str, DecodeError], None] | None = None,
                    **kwargs: Any) -> zenoh.Subscriber[None]:
    """Subscribe to ``key`` and call ``callback(sample_key, message)`` with each sample decoded as ``schema``.

    A sample that does not decode never reaches ``callback``: it goes to ``on_error(sample_key,
    error)`` if given, else to a :class:`SampleRejections` (logged once per key, then counted).
    ``kwargs`` go to ``declare_subscriber``.
    """
    if on_error is None:
        on_error = SampleRejections(f"subscriber of {key} ({schema.schema_name})").reject
    rejected = on_error

    if "*" not in key:
        # A concrete key is every sample's key: no string to make per sample (inputs are a hot path).
        concrete = str(zenoh.KeyExpr(key))

        def on_concrete_sample(sample: zenoh.Sample) -> None:
            try:
                message = decode_as(sample.payload.to_bytes(), schema)
            except DecodeError as exc:
                rejected(concrete, exc)
                return
            callback(concrete, message)
        return session.declare_subscriber(key, on_concrete_sample, **kwargs)

    def on_sample(sample: zenoh.Sample) -> None:
        sample_key = str(sample.key_expr)
        try:
            message = decode_as(sample.payload.to_bytes(), schema)
        except DecodeError as exc:
            rejected(sample_key, exc)
            return
        callback(sample_key, message)
    return session.declare_subscriber(key, on_sample, **kwargs)


class SequencedSubscriber:
    """A subscriber that also tells ``on_miss(count, publisher)`` of each gap in a publisher's
    numbered sequence (:mod:`ad_arch.delivery`); undeclare it as a subscriber."""

    def __init__(self, session: zenoh.Session, key: str, handler: Callable[[zenoh.Sample], None], *,
                 on_miss: Callable[[int, str], None], allowed_origin: zenoh.Locality | None = None) -> None:
        self._subscriber = zenoh.ext.declare_advanced_subscriber(session, key, handler, allowed_origin=allowed_origin)
        self._listener = self._subscriber.sample_miss_listener(lambda miss: on_miss(miss.nb, str(miss.source)))

    def undeclare(self) -> None:
        self._listener.undeclare()
        self._subscriber.undeclare()
