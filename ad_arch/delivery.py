"""How each kind of stream travels: the one table of zenoh QoS every publisher declaration reads.

docs/delivery.md gives the table with its reasons. In short: every small stream on the control
path is reliable and never dropped (``BLOCK``: a full queue slows the publisher down instead);
camera frames are dropped when a queue is full (the next frame supersedes one, and a reader that
hangs must not stall the simulator) and go below the control path; commands, then heartbeats,
go before everything else.

Data objects, commands and sensor streams carry no sequence number in their messages: they are
published by a zenoh advanced publisher with sample miss detection, which numbers each sample in
zenoh's source info (the publisher's id and a sequence number). A subscriber that sees a gap in
one publisher's numbers counts it (:mod:`ad_arch.server.losses`); a restarted publisher has a new
id, so its numbers starting again at 0 are no gap. Events, reports and heartbeats number
themselves (their ``seq`` field).
"""

from __future__ import annotations

import enum
from dataclasses import dataclass
from types import MappingProxyType
from typing import Protocol

import zenoh
import zenoh.ext

from schemas import Message
from schemas.robot import CameraImage

from .wire import encoding_of


class Stream(enum.Enum):
    """The kinds of stream ad_arch publishes."""

    COMMAND = "command"          # actuators/<a>/cmd and /reflex: what an actuator does next
    DATA_OBJECT = "data object"  # skills/<s>/data/<o>: a skill's outputs, its commands, fusion decisions
    SENSOR = "sensor"            # sensors/<n> (but the camera), sim/clock, sim/truth, actuators/<a>/state
    FRAME = "camera frame"       # camera images, wherever they are published
    EVENT = "event"              # skills/<s>/events/<e>, sim/events/<e>
    REPORT = "report"            # skills/<s>/report
    HEARTBEAT = "heartbeat"      # skills/<s>/data/heartbeat


@dataclass(frozen=True)
class Delivery:
    reliability: zenoh.Reliability
    congestion_control: zenoh.CongestionControl
    priority: zenoh.Priority
    express: bool
    # Numbered by zenoh (an advanced publisher); False where the message numbers itself.
    sequenced: bool


_R, _BLOCK, _DROP = zenoh.Reliability.RELIABLE, zenoh.CongestionControl.BLOCK, zenoh.CongestionControl.DROP
DELIVERY = MappingProxyType({
    Stream.COMMAND: Delivery(_R, _BLOCK, zenoh.Priority.REAL_TIME, express=True, sequenced=True),
    Stream.DATA_OBJECT: Delivery(_R, _BLOCK, zenoh.Priority.DATA_HIGH, express=False, sequenced=True),
    Stream.SENSOR: Delivery(_R, _BLOCK, zenoh.Priority.DATA_HIGH, express=False, sequenced=True),
    Stream.FRAME: Delivery(_R, _DROP, zenoh.Priority.DATA, express=False, sequenced=True),
    Stream.EVENT: Delivery(_R, _BLOCK, zenoh.Priority.DATA, express=False, sequenced=False),
    Stream.REPORT: Delivery(_R, _BLOCK, zenoh.Priority.DATA, express=False, sequenced=False),
    Stream.HEARTBEAT: Delivery(_R, _DROP, zenoh.Priority.INTERACTIVE_HIGH, express=True, sequenced=False),
})

# Messages delivered as camera frames whatever their key: large, and superseded by the next one.
FRAME_SCHEMAS: tuple[type[Message], ...] = (CameraImage,)


class Publishing(Protocol):
    """What ad_arch does with a publisher (a zenoh Publisher or AdvancedPublisher)."""

    def put(self, payload: bytes, *, attachment: bytes | None = None,
            timestamp: zenoh.Timestamp | None = None) -> None: ...

    def undeclare(self) -> None: ...


def stream_of(kind: Stream, schema: type[Message]) -> Stream:
    """The stream a message of ``schema`` goes as: a frame is a frame, even as a data object."""
    return Stream.FRAME if issubclass(schema, FRAME_SCHEMAS) else kind


def declare_plain_publisher(session: zenoh.Session, key: str, schema: type[Message], kind: Stream,
                            **overrides: object) -> zenoh.Publisher:
    """A plain publisher with the table's delivery for ``kind`` (``overrides`` on top, e.g. BLOCK for a
    test that must get every frame), unnumbered: for a publisher that must know whether anyone
    subscribes (zenoh's matching status, which an advanced publisher lacks): a frame publisher's
    two keys (ad_arch.frames), whose readers count lost frames by the header's frame number."""
    delivery = DELIVERY[stream_of(kind, schema)]
    options: dict[str, object] = {"congestion_control": delivery.congestion_control, "priority": delivery.priority,
                                  "express": delivery.express, "reliability": delivery.reliability, **overrides}
    return session.declare_publisher(key, encoding=encoding_of(schema), **options)  # type: ignore[arg-type]


def declare_publisher(session: zenoh.Session, key: str, schema: type[Message], kind: Stream) -> Publishing:
    """A publisher on ``key`` for messages of ``schema``, delivered as the table says for ``kind``."""
    delivery = DELIVERY[stream_of(kind, schema)]
    if delivery.sequenced:
        return zenoh.ext.declare_advanced_publisher(
            session, key, encoding=encoding_of(schema), congestion_control=delivery.congestion_control,
            priority=delivery.priority, express=delivery.express, reliability=delivery.reliability,
            sample_miss_detection=zenoh.ext.MissDetectionConfig(heartbeat=None, sporadic_heartbeat=None))
    return session.declare_publisher(
        key, encoding=encoding_of(schema), congestion_control=delivery.congestion_control,
        priority=delivery.priority, express=delivery.express, reliability=delivery.reliability)
