"""Long-term memory in this process: the records a skill loads and stores, without a memory process.

:class:`InProcessMemory` is a :class:`~ad_arch.memory.LongTermMemory` with the semantics of the
memory process and its client (:class:`~ad_arch.memory.MemoryClient`): records by path
(``skills/watch/network``), each write a new version stamped with its writer, None for a path
without a record, and a :class:`~ad_arch.errors.MemoryError_` when the record holds another kind
of value. A value goes through the wire encoding on the way in and out, as over zenoh: what a
skill loads is a copy, never the object another skill stored, and a value the wire cannot carry
fails here as it would there.

    memory = InProcessMemory()
    memory.store("places/dock", Pose2D(x=1.0, y=2.0, theta=0.0))
    assert memory.load("places/dock", Pose2D).x == 1.0
"""

from __future__ import annotations

import time
from typing import TypeVar

from schemas import Message
from schemas.codec import decode_as, encode
from schemas.memory import MemoryRecord, MemoryWrite

from ..errors import MemoryError_, RemoteError
from ..keys import check_name

M = TypeVar("M", bound=Message)


class InProcessMemory:
    """Records by memory path, in this process; see the module docstring.

    ``for_writer`` gives a view on the same records that writes under another name (each skill
    writes under its own, as each skill's memory client does).
    """

    def __init__(self, *, writer: str = "in-process") -> None:
        self.writer = writer
        self._records: dict[str, bytes] = {}

    def for_writer(self, writer: str) -> InProcessMemory:
        view = InProcessMemory(writer=writer)
        view._records = self._records
        return view

    def paths(self) -> list[str]:
        """The paths that hold a record."""
        return sorted(self._records)

    def store(self, path: str, value: Message, *, timeout: float = 3.0) -> MemoryRecord:
        return self._write(path, MemoryWrite(writer=self.writer, value=value))

    def delete(self, path: str, *, timeout: float = 3.0) -> MemoryRecord:
        return self._write(path, MemoryWrite(writer=self.writer, delete=True))

    def record(self, path: str, *, timeout: float = 3.0) -> MemoryRecord | None:
        """The record at ``path``, None if there is none."""
        self._check(path)
        stored = self._records.get(path)
        return None if stored is None else decode_as(stored, MemoryRecord)

    def load(self, path: str, cls: type[M], *, timeout: float = 3.0) -> M | None:
        record = self.record(path)
        if record is None:
            return None
        if not isinstance(record.value, cls):
            raise MemoryError_(f"memory {path!r} holds {record.value_schema}, not {cls.schema_name}")
        return record.value

    def _write(self, path: str, request: MemoryWrite) -> MemoryRecord:
        self._check(path)
        request = decode_as(encode(request), MemoryWrite)
        previous = self.record(path)
        record = MemoryRecord(key=path, version=(previous.version + 1) if previous else 1, stamp=time.time(),
                              writer=request.writer, value=None if request.delete else request.value,
                              value_schema=None if request.delete else request.value_schema,
                              deleted=request.delete)
        if request.delete:
            self._records.pop(path, None)
        else:
            self._records[path] = encode(record)
        return record

    @staticmethod
    def _check(path: str) -> None:
        try:
            for part in path.split("/"):
                check_name(part, "memory key part")
        except ValueError as exc:
            raise RemoteError(f"memory/{path}", "bad_request", f"memory key {path!r} rejected: {exc}") from None
