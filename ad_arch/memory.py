"""Long-term memory (section 2.1 of the AD paper): a process holding stable information.

Maps, learned skill parameters and other state that outlives a skill's activation live under
``ad/<robot>/memory/<path>``. Any client reads with a plain ``get`` (wildcards allowed) and
writes with a query carrying a :class:`~schemas.memory.MemoryWrite`.

Each record is one file under the memory directory, replaced atomically (write a temporary
file, fsync, rename, fsync the directory), so a restart, or a kill -9 at any moment, finds
every record either at its old or at its new version, never torn.
"""

from __future__ import annotations

import logging
import os
import tempfile
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Protocol, TypeVar

import zenoh

from schemas import Message
from schemas.codec import DecodeError, decode_as, encode
from schemas.memory import MemoryRecord, MemoryWrite

from .errors import MemoryError_, RemoteError
from .keys import KeyLayout, check_name
from .security.diagnostics import ACCESS_DENIED_HINT
from .security.limits import check_control_payload
from .wire import decode_query_as, decode_sample_as, encoding_of, error_of, reply, reply_error

log = logging.getLogger("ad.memory")
M = TypeVar("M", bound=Message)
SUFFIX = ".msgpack"
# Learned networks and maps are bigger than control requests, but still bounded.
MEMORY_RECORD_LIMIT = 16 * 1024 * 1024


class MemoryStore:
    """The records on disk, by memory path (``maps/rooms``, ``skills/watch/network``)."""

    def __init__(self, directory: Path) -> None:
        self.directory = directory
        directory.mkdir(parents=True, exist_ok=True)
        self._records: dict[str, MemoryRecord] = {}
        self._lock = threading.Lock()
        self._load()

    def _load(self) -> None:
        for path in sorted(self.directory.rglob(f"*{SUFFIX}")):
            relative = path.relative_to(self.directory).as_posix()[: -len(SUFFIX)]
            try:
                record = decode_as(path.read_bytes(), MemoryRecord)
            except DecodeError as exc:
                # Atomic replacement means this was never written by us: keep it for inspection.
                quarantine = path.with_suffix(".corrupt")
                path.rename(quarantine)
                log.error("memory record %s is unreadable (%s); moved to %s", relative, exc, quarantine)
                continue
            self._records[relative] = record

    def get(self, path: str) -> MemoryRecord | None:
        return self._records.get(path)

    def paths(self) -> list[str]:
        return sorted(self._records)

    def write(self, path: str, request: MemoryWrite) -> MemoryRecord:
        with self._lock:
            previous = self._records.get(path)
            record = MemoryRecord(key=path, version=(previous.version + 1) if previous else 1, stamp=time.time(),
                                  writer=request.writer, value=None if request.delete else request.value,
                                  value_schema=None if request.delete else request.value_schema,
                                  deleted=request.delete)
            target = self.directory / f"{path}{SUFFIX}"
            if request.delete:
                if target.exists():
                    target.unlink()
                    _fsync_dir(target.parent)
                self._records.pop(path, None)
            else:
                atomic_write(target, encode(record))
                self._records[path] = record
            return record


def atomic_write(target: Path, data: bytes) -> None:
    target.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=target.parent, prefix=f".{target.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as handle:
            handle.write(data)
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(tmp, target)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    _fsync_dir(target.parent)


def _fsync_dir(directory: Path) -> None:
    fd = os.open(directory, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _concrete(key: str) -> bool:
    """A key naming one record: no wildcard chunk, no selector characters."""
    return not any(c in key for c in "*$?#")


class MemoryServer:
    def __init__(self, session: zenoh.Session, keys: KeyLayout, store: MemoryStore) -> None:
        self.keys = keys
        self.store = store
        self._root = keys.memory()
        self._queryable = session.declare_queryable(f"{self._root}/**", self._on_query, complete=True)
        self._token = session.liveliness().declare_token(f"{keys.prefix}/alive/memory")

    def _path_of(self, key: str) -> str | None:
        prefix = f"{self._root}/"
        return key[len(prefix):] if key.startswith(prefix) else None

    def _on_query(self, query: zenoh.Query) -> None:
        key = str(query.key_expr)
        if query.payload is None or not query.payload.to_bytes():
            self._answer_read(query, key)
            return
        if not check_control_payload(query, MEMORY_RECORD_LIMIT):
            return
        path = self._path_of(key)
        if path is None or not _concrete(path):
            reply_error(query, "bad_request", f"write to a concrete key under {self._root}/, not {key!r}")
            return
        try:
            for part in path.split("/"):
                check_name(part, "memory key part")
            request = decode_query_as(query, MemoryWrite)
        except (DecodeError, ValueError) as exc:
            reply_error(query, "bad_request", f"memory write to {key} rejected: {exc}")
            return
        try:
            record = self.store.write(path, request)
        except OSError as exc:
            reply_error(query, "storage", f"memory could not persist {path}: {exc}; check the disk and "
                        "the memory directory's permissions")
            return
        reply(query, key, record)

    def _answer_read(self, query: zenoh.Query, selector: str) -> None:
        if _concrete(selector):
            path = self._path_of(selector)
            record = self.store.get(path) if path else None
            if record is None:
                # Said, not left silent: a reader must tell "no record" from "no memory running".
                reply_error(query, "no_value", "no record at this key; store one first")
            else:
                reply(query, selector, record)
            return
        ke = zenoh.KeyExpr(selector)
        for path in self.store.paths():
            key = f"{self._root}/{path}"
            if ke.intersects(zenoh.KeyExpr(key)):
                record = self.store.get(path)
                if record is not None:
                    reply(query, key, record)

    def close(self) -> None:
        self._token.undeclare()
        self._queryable.undeclare()


class LongTermMemory(Protocol):
    """What a skill's ``memory`` offers: typed records by path (``watch/network``, ``places/dock``).

    :class:`MemoryClient` is the one over zenoh (``ad memory``); ``ad_arch.testing`` has one in
    process. ``load`` returns None when there is no record and raises MemoryError_ when no
    memory answers, so a skill never takes a stopped memory for an empty one.
    """

    def store(self, path: str, value: Message, *, timeout: float = 3.0) -> MemoryRecord: ...

    def delete(self, path: str, *, timeout: float = 3.0) -> MemoryRecord: ...

    def record(self, path: str, *, timeout: float = 3.0) -> MemoryRecord | None: ...

    def load(self, path: str, cls: type[M], *, timeout: float = 3.0) -> M | None: ...


class MemoryClient:
    """Store and load records over zenoh; values are typed messages."""

    def __init__(self, session: zenoh.Session, keys: KeyLayout, writer: str) -> None:
        self.session, self.keys, self.writer = session, keys, writer

    def store(self, path: str, value: Message, *, timeout: float = 3.0) -> MemoryRecord:
        return self._write(path, MemoryWrite(writer=self.writer, value=value), timeout)

    def delete(self, path: str, *, timeout: float = 3.0) -> MemoryRecord:
        return self._write(path, MemoryWrite(writer=self.writer, delete=True), timeout)

    def _write(self, path: str, request: MemoryWrite, timeout: float) -> MemoryRecord:
        key = self.keys.memory(*path.split("/"))
        for answer in self.session.get(key, payload=encode(request), encoding=encoding_of(MemoryWrite),
                                       timeout=timeout):
            if answer.ok is not None:
                return decode_sample_as(answer.ok, MemoryRecord)
            err = error_of(answer.err)
            raise RemoteError(key, err.code, err.message)
        raise self._unanswered(key, timeout)

    def record(self, path: str, *, timeout: float = 3.0) -> MemoryRecord | None:
        """The record at ``path``, None if memory has none; MemoryError_ if no memory answers."""
        key = self.keys.memory(*path.split("/"))
        for answer in self.session.get(key, timeout=timeout):
            if answer.ok is not None:
                return decode_sample_as(answer.ok, MemoryRecord)
            err = error_of(answer.err)
            if err.code == "no_value":
                return None
            raise RemoteError(key, err.code, err.message)
        raise self._unanswered(key, timeout)

    def _unanswered(self, key: str, timeout: float) -> MemoryError_:
        return MemoryError_(f"no long-term memory answered for {key} within {timeout:g} s; start it with "
                            f"`ad memory --dir DIR` on robot {self.keys.robot!r} ({ACCESS_DENIED_HINT})")

    def load(self, path: str, cls: type[M], *, timeout: float = 3.0) -> M | None:
        record = self.record(path, timeout=timeout)
        if record is None:
            return None
        if not isinstance(record.value, cls):
            raise MemoryError_(f"memory {path!r} holds {record.value_schema}, not {cls.schema_name}")
        return record.value


def run_memory(directory: Path, session: zenoh.Session, keys: KeyLayout, stop: threading.Event, *,
               serving: Callable[[int], None] | None = None) -> None:
    """Serve the records of ``directory`` until ``stop``; ``serving(records)`` once it answers."""
    store = MemoryStore(directory)
    server = MemoryServer(session, keys, store)
    log.info("long-term memory serving %d records from %s", len(store.paths()), directory)
    if serving is not None:
        serving(len(store.paths()))
    try:
        stop.wait()
    finally:
        server.close()
