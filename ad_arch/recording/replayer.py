"""The replayer: a recording's lossless channels published again on zenoh (``ad replay``).

Each message is published on its recorded key (moved into another robot namespace if asked),
with its recorded zenoh encoding, at its recorded time offset divided by ``rate``. The replayer
also answers latest-value queries on every key it has published, as the live system's sensors
and data objects do, so ``ad get``, ``ad sub`` and skills' first reads work on a replay; and it
answers ``ad list`` with the skills' statuses the recorder asked for (for the skills that are
not live in the target namespace). The sim
clock (``sim/clock``) is one of the channels, so skills under ``AD_CLOCK=sim`` follow the
recording's time.

Actuator commands (``actuators/*/cmd`` and ``actuators/*/reflex``) are left out unless
``with_commands``: a replay must never drive a real robot by surprise.

Before publishing, every channel whose recorded JSON Schema differs from today's is checked: its
first message must still validate, or the replay stops with the channel and the fields named.
"""

from __future__ import annotations

import json
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import zenoh

from schemas import decode_as, schema_class
from schemas.codec import DecodeError, split_mime

from ..errors import RecordingError, RecordingSchemaMismatch
from ..keys import ROOT, KeyLayout
from .reading import ChannelInfo, RecordingContents, iter_messages, read_contents
from .selection import resolve_selection

SPIN_S = 0.002  # the last moments before a message's time are waited by spinning: sleep overshoots


def is_command_key(key: str) -> bool:
    """An actuator command key (``ad/<robot>/actuators/<actuator>/cmd`` or ``/reflex``)."""
    parts = key.split("/")
    return len(parts) == 5 and parts[0] == ROOT and parts[2] == "actuators" and parts[4] in ("cmd", "reflex")


def is_status_key(key: str) -> bool:
    """A skill's status key (``ad/<robot>/skills/<skill>/ctl/status``): recorded answers, served, never put."""
    parts = key.split("/")
    return len(parts) == 6 and parts[0] == ROOT and parts[2] == "skills" and parts[4:] == ["ctl", "status"]


def retarget(key: str, robot: str) -> str:
    """``key`` moved into robot namespace ``robot`` (``ad/<old>/...`` -> ``ad/<robot>/...``)."""
    parts = key.split("/", 2)
    if len(parts) < 3 or parts[0] != ROOT:
        return key
    return f"{ROOT}/{robot}/{parts[2]}"


@dataclass
class ReplayStats:
    """What a replay published."""

    published: int = 0
    commands_left_out: int = 0
    loops: int = 0
    lateness_s: list[float] = field(default_factory=list)  # how late each message went out, in s
    per_key: dict[str, int] = field(default_factory=dict)


def check_schemas(contents: RecordingContents, channels: Sequence[ChannelInfo]) -> None:
    """Raise RecordingSchemaMismatch for a channel whose messages today's schema refuses."""
    changed = []
    for channel in channels:
        name = split_mime(channel.zenoh_encoding or "")[1]
        cls = schema_class(name) if name else None
        if cls is None or channel.schema_encoding != "jsonschema":
            continue
        if json.loads(channel.schema_data or b"{}") != json.loads(json.dumps(cls.model_json_schema())):
            changed.append((channel, cls))
    for channel, cls in changed:
        first = next(iter_messages(contents, {channel.topic}), None)
        if first is None:
            continue
        try:
            decode_as(bytes(first[1].data), cls)
        except DecodeError as exc:
            raise RecordingSchemaMismatch(
                f"channel {channel.topic} was recorded with an older {cls.schema_name} schema and its messages "
                f"no longer validate ({exc}); replay the other channels with --only, or re-record it") from None


class Replayer:
    """Publishes the lossless channels of ``path`` on ``session``; ``run()`` blocks until done or ``stop()``."""

    def __init__(self, session: zenoh.Session, path: Path, *, robot: str | None = None, rate: float = 1.0,
                 loop: bool = False, only: Sequence[str] = (), start: float = 0.0, end: float | None = None,
                 with_commands: bool = False) -> None:
        if not rate > 0:
            raise RecordingError(f"--rate must be a positive factor (1 = recorded speed), got {rate}")
        if start < 0:
            raise RecordingError(f"--start must be seconds from the recording's start, >= 0; got {start}")
        if end is not None and end <= start:
            raise RecordingError(f"--end ({end} s) must come after --start ({start} s)")
        self.session = session
        self.contents = read_contents(path)
        recorded = self.contents.robot
        self.robot = robot or recorded
        if self.robot is None:
            raise RecordingError(f"{path} names no recorded robot; give the namespace to replay into with --robot")
        self.keys = KeyLayout(self.robot)
        self.rate = rate
        self.loop = loop
        self.with_commands = with_commands
        self.start_ns = self.contents.start_ns + int(start * 1e9)
        self.end_ns = None if end is None else self.contents.start_ns + int(end * 1e9)
        if self.contents.messages and self.start_ns > self.contents.end_ns:
            raise RecordingError(f"--start {start} s is past the recording's end ({self.contents.duration:.1f} s)")
        selectors = [zenoh.KeyExpr(e) for e in resolve_selection(self.keys, only)] if only else []
        self.channels: dict[str, ChannelInfo] = {}
        for channel in self.contents.lossless():
            assert channel.zenoh_key is not None
            key = retarget(channel.zenoh_key, self.robot)
            if selectors and not any(s.includes(zenoh.KeyExpr(key)) for s in selectors):
                continue
            self.channels[channel.topic] = channel
        if only and not self.channels:
            raise RecordingError(f"--only {' '.join(only)} selects none of the recorded keys; `ad info {path}` "
                                 "lists them")
        check_schemas(self.contents, list(self.channels.values()))
        self.stats = ReplayStats()
        self._stop = threading.Event()
        self._publishers: dict[str, zenoh.Publisher] = {}
        self._queryables: list[zenoh.Queryable[None]] = []
        self._latest: dict[str, tuple[bytes, zenoh.Encoding]] = {}
        self._lock = threading.Lock()
        self.on_message: Callable[[str, int], None] | None = None

    def stop(self) -> None:
        self._stop.set()

    def close(self) -> None:
        for publisher in self._publishers.values():
            publisher.undeclare()
        for queryable in self._queryables:
            queryable.undeclare()
        self._publishers.clear()
        self._queryables.clear()

    def __enter__(self) -> Replayer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _publisher(self, key: str, encoding: zenoh.Encoding) -> zenoh.Publisher:
        publisher = self._publishers.get(key)
        if publisher is None:
            publisher = self._publishers[key] = self.session.declare_publisher(key, encoding=encoding)
            self._queryables.append(self.session.declare_queryable(key, self._answer(key)))
        return publisher

    def _answer(self, key: str) -> Callable[[zenoh.Query], None]:
        def on_query(query: zenoh.Query) -> None:
            with self._lock:
                latest = self._latest.get(key)
            if latest is not None:
                query.reply(key, latest[0], encoding=latest[1])
        return on_query

    def run(self) -> ReplayStats:
        topics = set(self.channels)
        encodings = {t: zenoh.Encoding(c.zenoh_encoding or "") for t, c in self.channels.items()}
        keys = {t: retarget(c.zenoh_key or t, self.keys.robot) for t, c in self.channels.items()}
        # A recorded status is served only for a skill that is not live in the target namespace.
        live = {self.keys.skill_of(str(r.ok.key_expr)) for r in self.session.liveliness().get(
            self.keys.alive_skills(), timeout=1.0) if r.ok is not None}
        keys = {t: k for t, k in keys.items() if not (is_status_key(k) and self.keys.skill_of(k) in live)}
        for topic, target in keys.items():  # declared before the clock starts: the first messages are not late
            if self.with_commands or not is_command_key(target):
                self._publisher(target, encodings[topic])
        while not self._stop.is_set():
            wall_start = time.monotonic()
            for channel, message in iter_messages(self.contents, topics, start_ns=self.start_ns, end_ns=self.end_ns):
                if channel.topic not in keys:
                    continue
                key = keys[channel.topic]
                if not self.with_commands and is_command_key(key):
                    self.stats.commands_left_out += 1
                    continue
                due = wall_start + (message.log_time - self.start_ns) / 1e9 / self.rate
                if self._wait_until(due):
                    return self.stats
                payload = bytes(message.data)
                encoding = encodings[channel.topic]
                publisher = self._publisher(key, encoding)
                with self._lock:
                    self._latest[key] = (payload, encoding)
                if not is_status_key(key):
                    publisher.put(payload)
                self.stats.lateness_s.append(time.monotonic() - due)
                self.stats.published += 1
                self.stats.per_key[key] = self.stats.per_key.get(key, 0) + 1
                if self.on_message is not None:
                    self.on_message(key, message.log_time)
            self.stats.loops += 1
            if not self.loop:
                break
        return self.stats

    def _wait_until(self, due: float) -> bool:
        """Wait for ``due`` (monotonic s); True if stopped meanwhile."""
        remaining = due - time.monotonic()
        if remaining > SPIN_S and self._stop.wait(remaining - SPIN_S):
            return True
        while time.monotonic() < due:
            pass
        return self._stop.is_set()
