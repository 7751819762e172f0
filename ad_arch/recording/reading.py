"""Reading a recording with the ``mcap`` reader: its channels, counts and messages, also of a file cut short.

A finished recording has a summary (channels, schemas, statistics, chunk index) that the seeking
reader uses. A recorder killed before it finished leaves no summary: the file is then read from
the start, record by record, up to its last complete chunk, and ``truncated`` says so.
"""

from __future__ import annotations

import json
import struct
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, TYPE_CHECKING

from ..errors import RecordingFileError
from ..extras import require
from .recorder import ENCODING_METADATA, KEY_METADATA, RECORDING_METADATA

if TYPE_CHECKING:
    import mcap.exceptions as mcap_exceptions
    import mcap.reader as mcap_reader
    import mcap.records as mcap_records
    import mcap.stream_reader as mcap_stream
else:
    mcap_reader = require("mcap.reader", "reading recordings")
    mcap_records = require("mcap.records", "reading recordings")
    mcap_exceptions = require("mcap.exceptions", "reading recordings")
    mcap_stream = require("mcap.stream_reader", "reading recordings")


@dataclass(frozen=True)
class ChannelInfo:
    """One channel of a recording file."""

    id: int
    topic: str
    message_encoding: str
    schema_name: str
    schema_encoding: str
    schema_data: bytes
    metadata: dict[str, str]
    count: int

    @property
    def zenoh_key(self) -> str | None:
        """The key a lossless channel was recorded from (None for a Foxglove view)."""
        return self.metadata.get(KEY_METADATA)

    @property
    def zenoh_encoding(self) -> str | None:
        return self.metadata.get(ENCODING_METADATA)


@dataclass(frozen=True)
class RecordingContents:
    """What ``ad info`` shows: the channels, the time span, the recorded robot, whether it was cut short."""

    path: Path
    channels: tuple[ChannelInfo, ...]
    start_ns: int
    end_ns: int
    messages: int
    truncated: bool
    metadata: dict[str, str] = field(default_factory=dict)

    @property
    def duration(self) -> float:
        return (self.end_ns - self.start_ns) / 1e9 if self.messages else 0.0

    @property
    def robot(self) -> str | None:
        return self.metadata.get("robot")

    @property
    def selection(self) -> list[str]:
        return list(json.loads(self.metadata.get("selection", "[]")))

    def lossless(self) -> tuple[ChannelInfo, ...]:
        return tuple(c for c in self.channels if c.zenoh_key is not None)


def _open(path: Path) -> IO[bytes]:
    try:
        return open(path, "rb")
    except FileNotFoundError:
        raise RecordingFileError(f"no recording at {path}; give the path of an .mcap file `ad record` wrote") from None
    except OSError as exc:
        raise RecordingFileError(f"cannot read {path}: {exc.strerror or exc}") from None


def _not_mcap(path: Path, exc: Exception) -> RecordingFileError:
    return RecordingFileError(f"{path} is not an MCAP file ({exc}); give a file that `ad record` wrote")


def _channel_info(channel: mcap_records.Channel, schema: mcap_records.Schema | None, count: int) -> ChannelInfo:
    return ChannelInfo(channel.id, channel.topic, channel.message_encoding, schema.name if schema else "",
                       schema.encoding if schema else "", bytes(schema.data) if schema else b"",
                       dict(channel.metadata), count)


def read_contents(path: Path) -> RecordingContents:
    """The channels, counts and time span of the recording at ``path`` (RecordingFileError if it is none)."""
    path = Path(path)
    with _open(path) as stream:
        try:
            reader = mcap_reader.make_reader(stream)
        except (mcap_exceptions.McapError, struct.error, ValueError) as exc:
            raise _not_mcap(path, exc) from None
        try:
            summary = reader.get_summary()
        except (mcap_exceptions.McapError, struct.error, ValueError, OSError):
            summary = None  # no footer: the recorder did not finish the file
        if summary is not None and summary.statistics is not None:
            stats = summary.statistics
            metadata = {}
            for record in reader.iter_metadata():
                if record.name == RECORDING_METADATA:
                    metadata = dict(record.metadata)
            channels = tuple(_channel_info(c, summary.schemas.get(c.schema_id),
                                           stats.channel_message_counts.get(c.id, 0))
                             for c in summary.channels.values())
            return RecordingContents(path, channels, stats.message_start_time, stats.message_end_time,
                                     stats.message_count, truncated=False, metadata=metadata)
    return _scan(path)


def _records(stream: IO[bytes], path: Path) -> Iterator[mcap_records.McapRecord]:
    """The records of a file from its start, chunks opened, up to where it was cut short."""
    try:
        yield from mcap_stream.StreamReader(stream, skip_magic=False, emit_chunks=False).records
    except mcap_exceptions.InvalidMagic as exc:
        raise _not_mcap(path, exc) from None
    except (mcap_exceptions.McapError, struct.error, ValueError):
        return  # cut short: the last, incomplete record is lost


def _scan(path: Path) -> RecordingContents:
    schemas: dict[int, mcap_records.Schema] = {}
    channels: dict[int, mcap_records.Channel] = {}
    counts: dict[int, int] = {}
    metadata: dict[str, str] = {}
    start, end, messages = 0, 0, 0
    with _open(path) as stream:
        for record in _records(stream, path):
            if isinstance(record, mcap_records.Schema):
                schemas[record.id] = record
            elif isinstance(record, mcap_records.Channel):
                channels[record.id] = record
            elif isinstance(record, mcap_records.Metadata) and record.name == RECORDING_METADATA:
                metadata = dict(record.metadata)
            elif isinstance(record, mcap_records.Message):
                counts[record.channel_id] = counts.get(record.channel_id, 0) + 1
                start = record.log_time if messages == 0 else min(start, record.log_time)
                end = max(end, record.log_time)
                messages += 1
            elif isinstance(record, mcap_records.Footer):
                break
    if not channels and not metadata and messages == 0:
        with _open(path) as stream:
            if stream.read(8) != b"\x89MCAP0\r\n":
                raise RecordingFileError(f"{path} is not an MCAP file; give a file that `ad record` wrote")
    infos = tuple(_channel_info(c, schemas.get(c.schema_id), counts.get(c.id, 0)) for c in channels.values())
    return RecordingContents(path, infos, start, end, messages, truncated=True, metadata=metadata)


def iter_messages(contents: RecordingContents, topics: set[str] | None = None, *, start_ns: int | None = None,
                  end_ns: int | None = None) -> Iterator[tuple[ChannelInfo, mcap_records.Message]]:
    """The messages on ``topics`` (every topic if None) in log-time order, from ``start_ns`` to before ``end_ns``."""
    by_id = {c.id: c for c in contents.channels}
    with _open(contents.path) as stream:
        if not contents.truncated:
            reader = mcap_reader.make_reader(stream)
            for _, channel, message in reader.iter_messages(topics=topics, starting_at=start_ns, ending_before=end_ns,
                                                            log_time_order=True):
                yield by_id[channel.id], message
            return
        # a file cut short: its records in the order written (the receive order)
        for record in _records(stream, contents.path):
            if not isinstance(record, mcap_records.Message):
                continue
            info = by_id.get(record.channel_id)
            if info is None or (topics is not None and info.topic not in topics):
                continue
            if (start_ns is not None and record.log_time < start_ns) or (end_ns is not None
                                                                         and record.log_time >= end_ns):
                continue
            yield info, record
