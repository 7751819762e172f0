"""The live Foxglove bridge (``ad foxglove``): a system's samples as Foxglove-typed channels on a WebSocket.

foxglove-sdk's WebSocket server speaks the Foxglove WebSocket protocol; a Foxglove or Lichtblick
app connected to ``ws://HOST:PORT`` sees the same views the recorder writes (see
:mod:`ad_arch.recording.foxglove`). A view is converted only while some client subscribes to one
of its channels, so an idle bridge costs a decode of nothing but the channels it has not seen.
"""

from __future__ import annotations

import threading
import time
from typing import TYPE_CHECKING

import zenoh

from ..errors import RecordingError
from ..extras import require
from ..keys import KeyLayout
from .foxglove import FoxgloveConverter, FoxgloveView
from .selection import robot_selection

if TYPE_CHECKING:
    import foxglove
    import foxglove.websocket as foxglove_ws
else:
    foxglove = require("foxglove", "`ad foxglove`")
    foxglove_ws = require("foxglove.websocket", "`ad foxglove`")


def parse_listen(value: str) -> tuple[str, int]:
    """``HOST:PORT`` -> (host, port); a bad one is a RecordingError saying how to write it."""
    host, sep, port = value.rpartition(":")
    if not sep or not host or not port.isdigit() or not 0 <= int(port) <= 65535:
        raise RecordingError(f"--listen {value!r} is not HOST:PORT; write it like 127.0.0.1:8765")
    return host.strip("[]"), int(port)


class FoxgloveBridge:
    """Serves the Foxglove views of ``key_expr``'s samples on a WebSocket at ``host:port``."""

    def __init__(self, session: zenoh.Session, keys: KeyLayout, *, host: str = "127.0.0.1", port: int = 8765,
                 key_expr: str | None = None, jpeg: bool = False) -> None:
        self.session = session
        self.keys = keys
        self.converter = FoxgloveConverter(keys, jpeg=jpeg)
        self.context = foxglove.Context()
        try:
            self.server: foxglove_ws.WebSocketServer = foxglove.start_server(
                name=f"ad_arch {keys.robot}", host=host, port=port, context=self.context)
        except Exception as exc:
            raise RecordingError(f"cannot serve Foxglove on {host}:{port}: {exc}; choose another --listen") from None
        self._channels: dict[str, foxglove.Channel] = {}
        self._by_key: dict[str, list[foxglove.Channel]] = {}
        self._lock = threading.Lock()
        self.forwarded = 0
        exprs = [key_expr] if key_expr else robot_selection(keys, commands=False)
        self._subscribers = [session.declare_subscriber(e, self._on_sample) for e in exprs]

    @property
    def port(self) -> int:
        return self.server.port

    def close(self) -> None:
        for subscriber in self._subscribers:
            subscriber.undeclare()
        self.server.stop()

    def _channel(self, view: FoxgloveView) -> foxglove.Channel:
        with self._lock:
            channel = self._channels.get(view.topic)
            if channel is None:
                schema = foxglove.Schema(name=view.schema.name, encoding=view.schema.encoding, data=view.schema.data)
                channel = foxglove.Channel(view.topic, schema=schema, message_encoding=view.schema.message_encoding,
                                           context=self.context)
                self._channels[view.topic] = channel
            return channel

    def _on_sample(self, sample: zenoh.Sample) -> None:
        if sample.kind != zenoh.SampleKind.PUT:
            return
        key = str(sample.key_expr)
        known = self._by_key.get(key)
        if known is not None and not any(c.has_sinks() for c in known):
            return  # nobody is looking: no need to convert
        views = self.converter.views_of_payload(key, sample.payload.to_bytes(), str(sample.encoding))
        channels = [self._channel(v) for v in views]
        self._by_key[key] = channels
        log_time = time.time_ns()
        for view, channel in zip(views, channels, strict=True):
            channel.log(view.data, log_time=log_time)
            self.forwarded += 1
