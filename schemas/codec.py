"""The one codec: msgpack maps on the wire, validated by the message's pydantic model.

``bytes`` fields travel as msgpack ``bin``, enums as their values, nested messages as nested
maps. Both directions are msgpack's own C code on the whole map.

Camera frames are the exception (``wire_mime`` of the class): a packed header and the pixels
as they are (schemas.frames), so no msgpack or pydantic pass touches the pixels.
"""

from __future__ import annotations

import threading
from typing import Protocol, TypeVar

import msgpack
from pydantic import ValidationError

from .base import Message, schema_class
from .frames import FRAME_MIME, decode_frame, encode_frame

MSGPACK_MIME = Message.wire_mime

M = TypeVar("M", bound=Message)


class DecodeError(ValueError):
    """A payload that is not valid msgpack, or does not validate against its schema."""


# One packer per thread: ``msgpack.packb`` builds a packer (and its buffer) on every call, and a
# data-object hop is short enough for that to show (bench/bench_hop.py).
_packers = threading.local()


class _Packer(Protocol):
    """What msgpack.Packer is (msgpack ships no types)."""

    def pack(self, value: object) -> bytes: ...


def pack(value: object) -> bytes:
    """``msgpack.packb(value, use_bin_type=True)``, with this thread's packer."""
    try:
        packer: _Packer = _packers.packer
    except AttributeError:
        packer = _packers.packer = msgpack.Packer(use_bin_type=True)
    return packer.pack(value)


def encode(message: Message) -> bytes:
    if type(message).wire_mime == FRAME_MIME:
        return encode_frame(message)  # type: ignore[arg-type]  # only frames have the frame wire form
    # The serializer directly: what model_dump(mode="python") calls, one frame less on every hop.
    return pack(type(message).__pydantic_serializer__.to_python(message))


def decode_map(payload: bytes) -> object:
    try:
        return msgpack.unpackb(payload, raw=False, strict_map_key=True)
    except (msgpack.UnpackException, ValueError, TypeError) as exc:
        raise DecodeError(
            f"payload is not valid msgpack ({type(exc).__name__}: {exc}); "
            "encode messages with msgpack (see `ad schemas export` for their fields)"
        ) from exc


def decode_as(payload: bytes, cls: type[M]) -> M:
    """Decode and validate ``payload`` as ``cls``; raises DecodeError naming the bad fields."""
    if cls.wire_mime == FRAME_MIME:
        try:
            frame: M = decode_frame(payload, cls)  # type: ignore[arg-type, assignment]  # a frame class
        except ValueError as exc:
            raise DecodeError(f"invalid {cls.schema_name}: {exc}") from exc
        return frame
    data = decode_map(payload)
    if type(data) is not dict:
        raise DecodeError(
            f"{cls.schema_name} payload must be a msgpack map, got {type(data).__name__}"
        )
    try:
        # model_validate, one frame less; the model's validator returns an instance of the model
        message: M = cls.__pydantic_validator__.validate_python(data)
        return message
    except ValidationError as exc:
        raise DecodeError(f"invalid {cls.schema_name}: {describe_validation_error(exc)}") from exc


def decode_named(payload: bytes, schema_name: str) -> Message | object:
    """Decode by schema name; an unknown schema gives the plain decoded map."""
    cls = schema_class(schema_name)
    if cls is None:
        return decode_map(payload)
    return decode_as(payload, cls)


def describe_validation_error(exc: object) -> str:
    """One line per bad field: ``field.path: message (got value)``."""
    if not isinstance(exc, ValidationError):
        return str(exc)
    parts = []
    for err in exc.errors(include_url=False):
        where = ".".join(str(p) for p in err["loc"]) or "(message)"
        got = err.get("input")
        shown = repr(got)
        if len(shown) > 60:
            shown = shown[:57] + "..."
        parts.append(f"{where}: {err['msg']} (got {shown})")
    return "; ".join(parts)


def mime_of(message_cls: type[Message]) -> str:
    return f"{message_cls.wire_mime};{message_cls.schema_name}"


def split_mime(encoding: str) -> tuple[str, str | None]:
    """``"application/msgpack;ad.Event"`` -> ``("application/msgpack", "ad.Event")``."""
    mime, _, schema = encoding.partition(";")
    return mime, (schema or None)
