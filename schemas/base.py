"""The base of every message on the wire, and the registry of schema names.

Every message class has a schema name (``ad.<ClassName>`` unless it sets ``schema_name``).
The name travels with each sample in the zenoh encoding (``application/msgpack;ad.Event``),
so a receiver knows which model validates the payload, and a client with only msgpack still
gets a plain map.
"""

from __future__ import annotations

import base64
from typing import Annotated, Any, ClassVar, get_args

from pydantic import BaseModel, ConfigDict, PlainSerializer, PlainValidator, WithJsonSchema


class Message(BaseModel):
    """A typed, validated message. Unknown fields, NaN and inf are rejected."""

    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)

    schema_name: ClassVar[str] = ""
    # How the message travels: a msgpack map, unless the class has its own wire form (schemas.frames).
    wire_mime: ClassVar[str] = "application/msgpack"
    # The fields that may hold bytes (bytes or Binary), which a terminal shows as their size.
    binary_fields: ClassVar[tuple[str, ...]] = ()

    def __init_subclass__(cls, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        if "schema_name" not in cls.__dict__:
            cls.schema_name = f"ad.{cls.__name__}"

    @classmethod
    def __pydantic_init_subclass__(cls, **kwargs: Any) -> None:
        super().__pydantic_init_subclass__(**kwargs)
        if not cls.__pydantic_generic_metadata__["origin"]:
            cls.binary_fields = tuple(name for name, f in cls.model_fields.items() if _may_hold_bytes(f.annotation))
            register_schema(cls)


def _binary(value: object) -> bytes | memoryview:
    if isinstance(value, bytes):
        return value
    if isinstance(value, memoryview) and value.readonly and value.c_contiguous:
        # A read-only view (of bytes, say): it cannot change under its reader, so it is kept, not copied.
        return value.cast("B") if value.format != "B" or value.ndim != 1 else value
    if isinstance(value, (bytearray, memoryview)):
        return bytes(value)  # a frozen message must not change under its reader
    raise ValueError(f"expected bytes, got {type(value).__name__}")


def _dump_binary_json(value: bytes | memoryview) -> str:
    return base64.b64encode(value).decode("ascii")


Binary = Annotated[
    bytes,
    PlainValidator(_binary),
    # Python mode hands the value (bytes or a view) to the codec as it is, with no call per message;
    # JSON (`ad get --json`) shows it as base64.
    PlainSerializer(_dump_binary_json, return_type=str, when_used="json"),
    WithJsonSchema({"type": "string", "format": "binary"}),
]
"""Bytes, or a read-only memoryview that holds them (kept as it is; ``bytes(x)`` copies)."""


def _may_hold_bytes(annotation: Any) -> bool:
    if annotation in (bytes, memoryview, Any):
        return True
    return any(_may_hold_bytes(arg) for arg in get_args(annotation))


_REGISTRY: dict[str, type[Message]] = {}


def register_schema(cls: type[Message]) -> None:
    """Make ``cls`` decodable by its schema name; a second class with the same name is an error."""
    existing = _REGISTRY.get(cls.schema_name)
    if existing is not None and existing is not cls and _qualname(existing) != _qualname(cls):
        raise ValueError(
            f"schema name {cls.schema_name!r} is used by both {_qualname(existing)} and "
            f"{_qualname(cls)}; give one of them its own `schema_name`"
        )
    _REGISTRY[cls.schema_name] = cls


def schema_class(name: str) -> type[Message] | None:
    """The message class registered under ``name``, or None if this process does not know it."""
    return _REGISTRY.get(name)


def registered_schemas() -> dict[str, type[Message]]:
    return dict(sorted(_REGISTRY.items()))


def resolve_typed_payload(data: Any, payload_field: str, schema_field: str) -> Any:
    """For a model carrying another message: name its schema on the way out, validate it on the way in.

    A sender passes the message instance (its schema name is filled in); a receiver gets a nested
    map plus the name, and the registered class validates it. An unknown name keeps the map.
    """
    if not isinstance(data, dict):
        return data
    payload = data.get(payload_field)
    if isinstance(payload, Message):
        return {**data, schema_field: payload.schema_name}
    name = data.get(schema_field)
    if isinstance(payload, dict) and isinstance(name, str):
        model = schema_class(name)
        if model is not None:
            return {**data, payload_field: model.model_validate(payload)}
    return data


def _qualname(cls: type) -> str:
    return f"{cls.__module__}.{cls.__qualname__}"
