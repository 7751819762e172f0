"""Messages of the demo skills (ticker, tally) that exercise the protocol without a robot."""

from __future__ import annotations

from pydantic import Field

from .base import Message


class Count(Message):
    value: int = Field(ge=0)
    stamp: float
