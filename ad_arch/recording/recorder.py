"""The recorder: zenoh samples into an MCAP file (``ad record``), as rosbag2 records a ROS 2 graph.

Each zenoh key is one lossless MCAP channel: its topic is the key, its schema the message's JSON
Schema (from pydantic, named by the schema name the sample's encoding carries), its messages the
original msgpack payloads. The channel's metadata keeps the key and the zenoh encoding, so a
replay republishes exactly what was received. A message's log time is when the recorder received
it (wall clock, ns since the epoch), its publish time the message's own ``stamp`` where it has one.
With ``foxglove`` the Foxglove-typed views of :mod:`ad_arch.recording.foxglove` are written too.

Samples are taken off zenoh's callback threads into a queue and written by one thread, which
closes a chunk at least every ``flush_interval`` seconds: a recorder killed with SIGKILL leaves a
file whose complete chunks the ``mcap`` reader still reads.
"""

from __future__ import annotations

import json
import logging
import queue
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import IO, TYPE_CHECKING

import zenoh

from schemas import Message, decode_named, schema_class
from schemas.codec import MSGPACK_MIME, DecodeError, split_mime

from ..errors import RecordingOutputError
from ..extras import require
from ..keys import KeyLayout
from .foxglove import FoxgloveConverter, FoxgloveView

if TYPE_CHECKING:
    import mcap.writer as mcap_writer
else:
    mcap_writer = require("mcap.writer", "`ad record`")

RECORDING_METADATA = "ad_arch.recording"  # the name of the file's metadata record
KEY_METADATA = "zenoh_key"  # a lossless channel's metadata: its zenoh key ...
ENCODING_METADATA = "zenoh_encoding"  # ... and the samples' zenoh encoding
FLUSH_INTERVAL_S = 1.0
CHUNK_SIZE = 4 * 1024 * 1024
STATUS_TIMEOUT_S = 1.0

log = logging.getLogger("ad.recording")


@dataclass
class ChannelStats:
    """What one channel of a recording holds."""

    topic: str
    schema: str
    message_encoding: str
    count: int = 0
    bytes: int = 0
    first_ns: int = 0
    last_ns: int = 0
    undecodable: int = 0  # lossless samples kept as they are although they did not validate

    @property
    def duration(self) -> float:
        return (self.last_ns - self.first_ns) / 1e9

    @property
    def rate(self) -> float:
        """Messages per second (0 for fewer than two)."""
        return (self.count - 1) / self.duration if self.count > 1 and self.duration > 0 else 0.0

    def add(self, log_ns: int, size: int) -> None:
        if self.count == 0:
            self.first_ns = log_ns
        self.count += 1
        self.bytes += size
        self.last_ns = max(self.last_ns, log_ns)


@dataclass(frozen=True)
class RecordingSummary:
    """What a finished recording holds: its channels, in the order they appeared."""

    path: Path
    channels: tuple[ChannelStats, ...]
    samples: int  # zenoh samples recorded (the lossless messages)
    elapsed: float  # seconds the recorder ran
    selection: tuple[str, ...]
    silent: tuple[str, ...] = field(default=())  # selected key expressions no sample arrived on

    @property
    def bytes(self) -> int:
        return sum(c.bytes for c in self.channels)


@dataclass(frozen=True)
class _Sample:
    log_ns: int
    key: str
    payload: bytes
    encoding: str


_IDLE = _Sample(0, "", b"", "")  # nothing arrived for a while: time to see whether a chunk is due


def message_encoding_of(encoding: str) -> str:
    """The MCAP message encoding of a zenoh encoding: ``msgpack`` for ad_arch messages."""
    mime, _ = split_mime(encoding)
    return "msgpack" if mime == MSGPACK_MIME else mime


class Recorder:
    """Records the samples on ``key_exprs`` (minus ``exclude``) from ``session`` into ``path``.

    ``start()`` opens the file (an unwritable path is a RecordingOutputError) and subscribes;
    ``stop()`` drains what was received, finishes the file with its summary and index, and
    returns what it holds. Also a context manager.
    """

    def __init__(self, session: zenoh.Session, path: Path, key_exprs: Sequence[str], *, keys: KeyLayout,
                 exclude: Sequence[str] = (), foxglove: bool = True, jpeg: bool = False,
                 flush_interval: float = FLUSH_INTERVAL_S) -> None:
        self.session = session
        self.path = Path(path)
        self.key_exprs = tuple(key_exprs)
        self.keys = keys
        self.exclude = tuple(zenoh.KeyExpr(e) for e in exclude)
        self._exclude_text = tuple(exclude)
        self.converter = FoxgloveConverter(keys, jpeg=jpeg) if foxglove else None
        self.flush_interval = flush_interval
        self._queue: queue.SimpleQueue[_Sample | None] = queue.SimpleQueue()
        self._subscribers: list[zenoh.Subscriber[None]] = []
        self._excluded: dict[str, bool] = {}
        self._selectors = tuple(zenoh.KeyExpr(e) for e in self.key_exprs)
        self._first: dict[str, int] = {}
        self._stream: IO[bytes] | None = None
        self._writer: mcap_writer.Writer | None = None
        self._thread: threading.Thread | None = None
        self._statuses: threading.Thread | None = None
        self._schemas: dict[tuple[str, str], int] = {}
        self._channels: dict[str, int] = {}
        self._stats: dict[str, ChannelStats] = {}
        self._lock = threading.Lock()
        self._received = 0
        self._received_bytes = 0
        self._written = 0
        self._started = 0.0
        self._error: BaseException | None = None

    # ------------------------------------------------------------------ lifecycle

    def __enter__(self) -> Recorder:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def start(self) -> None:
        try:
            self._stream = open(self.path, "wb")  # noqa: SIM115 - closed by stop()
        except OSError as exc:
            raise RecordingOutputError(f"cannot write the recording to {self.path}: {exc.strerror or exc}; "
                                       "give -o a path in a directory you can write to") from None
        self._writer = mcap_writer.Writer(self._stream, chunk_size=CHUNK_SIZE,
                                          compression=mcap_writer.CompressionType.ZSTD)
        self._writer.start(profile="", library="ad_arch recorder")
        self._writer.add_metadata(RECORDING_METADATA, {
            "robot": self.keys.robot,
            "selection": json.dumps(list(self.key_exprs)),
            "exclude": json.dumps(list(self._exclude_text)),
            "started": datetime.now(UTC).isoformat(),
        })
        self._writer.flush()  # type: ignore[no-untyped-call]  # mcap leaves it unannotated
        self._started = time.monotonic()
        self._thread = threading.Thread(target=self._write_loop, name="recorder-writer", daemon=True)
        self._thread.start()
        for index, expr in enumerate(self.key_exprs):
            self._subscribers.append(self.session.declare_subscriber(expr, self._receiver(index)))
        self._statuses = threading.Thread(target=self._record_statuses, name="recorder-statuses", daemon=True)
        self._statuses.start()

    def stop(self) -> RecordingSummary:
        """Finish the file: every sample received so far is in it."""
        for subscriber in self._subscribers:
            subscriber.undeclare()
        self._subscribers.clear()
        if self._statuses is not None:
            self._statuses.join()
            self._statuses = None
            self._record_statuses()  # the skills' last states, for `ad list` on a replay
        if self._thread is not None:
            self._queue.put(None)
            self._thread.join()
            self._thread = None
        if self._writer is not None:
            self._writer.finish()  # type: ignore[no-untyped-call]  # mcap leaves it unannotated
            self._writer = None
        if self._stream is not None:
            self._stream.close()
            self._stream = None
        if self._error is not None:
            raise RecordingOutputError(f"writing {self.path} failed: {self._error}; the samples received "
                                       "before the failure are in the file") from self._error
        return self.summary()

    # ------------------------------------------------------------------ progress

    @property
    def samples(self) -> int:
        """Samples received so far."""
        return self._received

    @property
    def received_bytes(self) -> int:
        return self._received_bytes

    @property
    def elapsed(self) -> float:
        return time.monotonic() - self._started if self._started else 0.0

    def summary(self) -> RecordingSummary:
        with self._lock:
            channels = tuple(ChannelStats(**vars(s)) for s in self._stats.values())
        seen = [zenoh.KeyExpr(c.topic) for c in channels if not c.topic.startswith("/")]
        silent = tuple(e for e in self.key_exprs if not any(zenoh.KeyExpr(e).intersects(k) for k in seen))
        return RecordingSummary(self.path, channels, self._written, self.elapsed, self.key_exprs, silent)

    # ------------------------------------------------------------------ receiving and writing

    def _is_excluded(self, key: str) -> bool:
        excluded = self._excluded.get(key)
        if excluded is None:
            kexpr = zenoh.KeyExpr(key)
            excluded = self._excluded[key] = any(e.includes(kexpr) for e in self.exclude)
        return excluded

    def _record_statuses(self) -> None:
        """Every live skill's status (a query's answer, never a publication), recorded on its
        ``ctl/status`` key when the selection includes those keys, so a replay can answer ``ad list``."""
        status = zenoh.KeyExpr(self.keys.all_status())
        if not any(selector.intersects(status) for selector in self._selectors):
            return
        try:
            for answer in self.session.get(str(status), timeout=STATUS_TIMEOUT_S):
                if answer.ok is not None:
                    ok = answer.ok
                    self._queue.put(_Sample(time.time_ns(), str(ok.key_expr), ok.payload.to_bytes(), str(ok.encoding)))
        except zenoh.ZError as exc:  # the session is closing: the statuses are extras, the samples are not
            log.debug("recorder: skill statuses not recorded: %s", exc)

    def _first_selecting(self, key: str) -> int:
        """The first of the key expressions that includes ``key``: only its subscriber records the sample
        (selections may overlap, ``sensors/camera`` and ``sensors/*``, and each would receive it)."""
        index = self._first.get(key)
        if index is None:
            kexpr = zenoh.KeyExpr(key)
            index = next((i for i, e in enumerate(self._selectors) if e.includes(kexpr)), 0)
            self._first[key] = index
        return index

    def _receiver(self, index: int) -> Callable[[zenoh.Sample], None]:
        def on_sample(sample: zenoh.Sample) -> None:
            if len(self._selectors) == 1 or self._first_selecting(str(sample.key_expr)) == index:
                self._on_sample(sample)
        return on_sample

    def _on_sample(self, sample: zenoh.Sample) -> None:
        if sample.kind != zenoh.SampleKind.PUT:
            return
        key = str(sample.key_expr)
        if self.exclude and self._is_excluded(key):
            return
        payload = sample.payload.to_bytes()
        with self._lock:
            self._received += 1
            self._received_bytes += len(payload)
        self._queue.put(_Sample(time.time_ns(), key, payload, str(sample.encoding)))

    def _write_loop(self) -> None:
        last_flush = time.monotonic()
        pending = False
        while True:
            try:
                item = self._queue.get(timeout=self.flush_interval / 4)
            except queue.Empty:
                item = _IDLE
            if item is None:
                return
            try:
                if item is not _IDLE:
                    self._write(item)
                    pending = True
                if pending and time.monotonic() - last_flush >= self.flush_interval:
                    assert self._writer is not None
                    self._writer.flush()  # type: ignore[no-untyped-call]  # mcap leaves it unannotated
                    last_flush = time.monotonic()
                    pending = False
            except Exception as exc:  # the disk is full, say: keep what is written, stop writing
                self._error = exc
                return

    def _schema_id(self, name: str, encoding: str, data: bytes) -> int:
        assert self._writer is not None
        schema_id = self._schemas.get((name, encoding))
        if schema_id is None:
            schema_id = self._schemas[(name, encoding)] = self._writer.register_schema(name, encoding, data)
        return schema_id

    def _lossless_channel(self, key: str, encoding: str) -> int:
        assert self._writer is not None
        name = split_mime(encoding)[1]
        cls = schema_class(name) if name else None
        schema_id = 0
        if name and cls is not None:
            schema_id = self._schema_id(name, "jsonschema", json.dumps(cls.model_json_schema()).encode())
        channel = self._writer.register_channel(key, message_encoding_of(encoding), schema_id,
                                                {KEY_METADATA: key, ENCODING_METADATA: encoding})
        with self._lock:
            self._stats[key] = ChannelStats(key, name or "", message_encoding_of(encoding))
        return channel

    def _view_channel(self, view: FoxgloveView) -> int:
        assert self._writer is not None
        schema = view.schema
        channel = self._writer.register_channel(view.topic, schema.message_encoding,
                                                self._schema_id(schema.name, schema.encoding, schema.data))
        with self._lock:
            self._stats[view.topic] = ChannelStats(view.topic, schema.name, schema.message_encoding)
        return channel

    def _write(self, sample: _Sample) -> None:
        assert self._writer is not None
        channel = self._channels.get(sample.key)
        if channel is None:
            channel = self._channels[sample.key] = self._lossless_channel(sample.key, sample.encoding)
        message: Message | object = None
        name = split_mime(sample.encoding)[1]
        undecodable = False
        if name is not None:
            try:
                message = decode_named(sample.payload, name)
            except DecodeError:
                undecodable = True
        stamp = getattr(message, "stamp", None) if isinstance(message, Message) else None
        publish_ns = int(stamp * 1e9) if isinstance(stamp, (int, float)) and stamp >= 0 else sample.log_ns
        self._writer.add_message(channel, sample.log_ns, sample.payload, publish_ns)
        with self._lock:
            stats = self._stats[sample.key]
            stats.add(sample.log_ns, len(sample.payload))
            stats.undecodable += undecodable
        self._written += 1
        if self.converter is None or not isinstance(message, Message):
            return
        for view in self.converter.views(sample.key, message):
            view_channel = self._channels.get(view.topic)
            if view_channel is None:
                view_channel = self._channels[view.topic] = self._view_channel(view)
            self._writer.add_message(view_channel, sample.log_ns, view.data, publish_ns)
            with self._lock:
                self._stats[view.topic].add(sample.log_ns, len(view.data))


def format_channel_table(summary: RecordingSummary) -> str:
    """The table ``ad record`` prints at the end: one line per channel, counts, rates and sizes."""
    rows = [("CHANNEL", "SCHEMA", "ENCODING", "COUNT", "RATE/s", "SIZE")]
    for c in summary.channels:
        rows.append((c.topic, c.schema or "-", c.message_encoding, str(c.count), f"{c.rate:.1f}", _size(c.bytes)))
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
    lines = ["  ".join(cell.ljust(w) if i < 3 else cell.rjust(w) for i, (cell, w) in enumerate(zip(r, widths,
                                                                                                   strict=True)))
             for r in rows]
    on_disk = summary.path.stat().st_size if summary.path.exists() else 0
    lines.append(f"{summary.samples} samples in {summary.elapsed:.1f} s, {_size(summary.bytes)} of messages, "
                 f"{_size(on_disk)} on disk (zstd) -> {summary.path}")
    for expr in summary.silent:
        lines.append(f"warning: no sample arrived on {expr} (is the name right, and is its publisher running?)")
    return "\n".join(lines)


def _size(count: int) -> str:
    for unit, scale in (("GB", 1e9), ("MB", 1e6), ("kB", 1e3)):
        if count >= scale:
            return f"{count / scale:.1f} {unit}"
    return f"{count} B"
