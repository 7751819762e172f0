"""``ad info FILE.mcap``: a recording's channels, schemas, counts, duration, start and end stamps."""

from __future__ import annotations

from datetime import UTC, datetime

from .reading import RecordingContents


def _when(ns: int) -> str:
    return datetime.fromtimestamp(ns / 1e9, UTC).isoformat(timespec="milliseconds")


def format_info(contents: RecordingContents) -> str:
    """The text ``ad info`` prints."""
    lines = [f"file:      {contents.path}"]
    if contents.truncated:
        lines.append("state:     cut short (the recorder did not finish it): read up to its last complete chunk")
    lines.append(f"robot:     {contents.robot or '-'}")
    lines.append(f"messages:  {contents.messages} on {len(contents.channels)} channels")
    if contents.messages:
        lines.append(f"duration:  {contents.duration:.3f} s")
        lines.append(f"start:     {_when(contents.start_ns)}")
        lines.append(f"end:       {_when(contents.end_ns)}")
    rows = [("CHANNEL", "SCHEMA", "ENCODING", "COUNT", "RATE/s")]
    for channel in sorted(contents.channels, key=lambda c: c.topic):
        rate = (channel.count - 1) / contents.duration if channel.count > 1 and contents.duration > 0 else 0.0
        rows.append((channel.topic, channel.schema_name or "-", channel.message_encoding, str(channel.count),
                     f"{rate:.1f}"))
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
    for row in rows:
        lines.append("  ".join(c.ljust(w) if i < 3 else c.rjust(w)
                               for i, (c, w) in enumerate(zip(row, widths, strict=True))).rstrip())
    return "\n".join(lines)


def contents_as_json(contents: RecordingContents) -> dict[str, object]:
    """``ad info --json``."""
    return {
        "path": str(contents.path), "robot": contents.robot, "truncated": contents.truncated,
        "messages": contents.messages, "start_ns": contents.start_ns, "end_ns": contents.end_ns,
        "duration": contents.duration,
        "channels": [{"topic": c.topic, "schema": c.schema_name, "schema_encoding": c.schema_encoding,
                      "message_encoding": c.message_encoding, "count": c.count, "zenoh_key": c.zenoh_key}
                     for c in contents.channels],
    }
