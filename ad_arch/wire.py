"""Typed messages over zenoh: encodings, puts, replies and decoding of samples and queries."""

from __future__ import annotations

from typing import TypeVar

import zenoh

from schemas import Message, decode_as, decode_named, encode
from schemas.codec import MSGPACK_MIME, DecodeError, split_mime
from schemas.control import ErrorReply

M = TypeVar("M", bound=Message)

_ENCODINGS: dict[str, zenoh.Encoding] = {}


def encoding_of(cls: type[Message]) -> zenoh.Encoding:
    enc = _ENCODINGS.get(cls.schema_name)
    if enc is None:
        enc = zenoh.Encoding(MSGPACK_MIME).with_schema(cls.schema_name)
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


def decode_query_as(query: zenoh.Query, cls: type[M]) -> M:
    """The query's payload as ``cls``; a missing payload is a DecodeError that says what to send."""
    if query.payload is None:
        raise DecodeError(f"{query.key_expr} expects a {cls.schema_name} payload (msgpack); none was sent")
    return decode_as(payload_bytes(query.payload), cls)


def error_of(reply_err: zenoh.ReplyError) -> ErrorReply:
    try:
        return decode_as(payload_bytes(reply_err.payload), ErrorReply)
    except DecodeError:
        return ErrorReply(code="remote", message=payload_bytes(reply_err.payload).decode(errors="replace"))
