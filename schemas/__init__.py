"""Message schemas of ad_arch: pydantic models, msgpack on the wire.

Importing this package registers every built-in schema, so ``schema_class(name)`` finds it.
"""

from . import composition, control, demo, frames, memory, provenance, robot, sim, vision
from .base import Message, register_schema, registered_schemas, schema_class
from .codec import DecodeError, decode_as, decode_map, decode_named, encode

__all__ = [
    "DecodeError",
    "Message",
    "composition",
    "control",
    "decode_as",
    "decode_map",
    "decode_named",
    "demo",
    "encode",
    "frames",
    "memory",
    "provenance",
    "register_schema",
    "registered_schemas",
    "robot",
    "schema_class",
    "sim",
    "vision",
]
