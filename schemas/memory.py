"""Messages of the long-term memory: stable information (maps, learned skill parameters)."""

from __future__ import annotations

from typing import Any

from pydantic import Field, SerializeAsAny, model_validator

from .base import Message, resolve_typed_payload


class MemoryWrite(Message):
    """Store ``value`` under the key the query was sent to (or delete it)."""

    writer: str = Field(min_length=1)
    value_schema: str | None = None
    value: SerializeAsAny[Message] | dict[str, Any] | None = None
    delete: bool = False

    @model_validator(mode="before")
    @classmethod
    def _typed_value(cls, data: Any) -> Any:
        return resolve_typed_payload(data, "value", "value_schema")

    @model_validator(mode="after")
    def _value_unless_delete(self) -> MemoryWrite:
        if not self.delete and self.value is None:
            raise ValueError("a write needs a value (or delete=true)")
        return self


class MemoryRecord(Message):
    key: str
    version: int = Field(ge=1)
    stamp: float
    writer: str
    value_schema: str | None = None
    value: SerializeAsAny[Message] | dict[str, Any] | None = None
    deleted: bool = False

    @model_validator(mode="before")
    @classmethod
    def _typed_value(cls, data: Any) -> Any:
        return resolve_typed_payload(data, "value", "value_schema")
