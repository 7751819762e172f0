"""Foxglove-typed views of ad_arch messages, and the live bridge (``ad foxglove``).

The recorder writes these views next to the lossless channels, and the bridge serves them live
with foxglove-sdk's WebSocket server, so that Foxglove (or Lichtblick) shows a system without
plugins. A view's topic is the zenoh key with a leading ``/`` (Foxglove's convention), or one of
two shared topics: ``/<prefix>/log`` (skill reports and events as ``foxglove.Log``) and ``/tf``
(frame transforms). The views:

    sensors/camera          CameraImage      foxglove.RawImage (or CompressedImage, JPEG)
    sensors/odometry        Odometry         foxglove.PoseInFrame in "odom", and /tf odom -> base_link
    sim/truth               GroundTruth      foxglove.PoseInFrame in "world", and /tf world -> base_link_truth
    sensors/ranges          RangeScan        foxglove.LaserScan in "base_link"
    skills/*/report         SkillReport      foxglove.Log on /<prefix>/log
    .../events/*            Event            foxglove.Log on /<prefix>/log
    actuators/*/state       ActuatorState    JSON
    fusion decisions        FusionDecision   JSON

A view's timestamp is the message's stamp (the sim clock's seconds under ``AD_CLOCK=sim``).
"""

from __future__ import annotations

import json
import math
import threading
from dataclasses import dataclass
from typing import TYPE_CHECKING

import zenoh

from schemas import Message, decode_named
from schemas.codec import DecodeError
from schemas.composition import FusionDecision
from schemas.control import Event, SkillReport, SkillState
from schemas.robot import ActuatorState, CameraImage, GroundTruth, Odometry, PixelEncoding, RangeScan

from ..extras import require
from ..keys import KeyLayout
from ..wire import schema_of

if TYPE_CHECKING:
    import foxglove
    import foxglove.messages as fm
else:
    foxglove = require("foxglove", "recording and the Foxglove bridge")
    fm = require("foxglove.messages", "recording and the Foxglove bridge")

JSON_ENCODING = "json"
PROTOBUF_ENCODING = "protobuf"
JPEG_QUALITY = 90


@dataclass(frozen=True)
class ViewSchema:
    """The schema of a Foxglove-typed channel: ``foxglove.RawImage`` (protobuf) or a JSON Schema."""

    name: str
    encoding: str  # the schema's encoding: "protobuf" or "jsonschema"
    data: bytes
    message_encoding: str  # "protobuf" or "json"


@dataclass(frozen=True)
class FoxgloveView:
    """One message of a Foxglove-typed channel."""

    topic: str
    schema: ViewSchema
    data: bytes


_SCHEMAS: dict[str, ViewSchema] = {}
_SCHEMA_LOCK = threading.Lock()


def _protobuf_schema(kind: type[fm.RawImage] | type[fm.CompressedImage] | type[fm.PoseInFrame]
                     | type[fm.FrameTransform] | type[fm.LaserScan] | type[fm.Log]) -> ViewSchema:
    name = kind.__name__
    with _SCHEMA_LOCK:
        schema = _SCHEMAS.get(name)
        if schema is None:
            found = kind.get_schema()
            schema = ViewSchema(found.name, found.encoding, bytes(found.data), PROTOBUF_ENCODING)
            _SCHEMAS[name] = schema
    return schema


def _json_schema(cls: type[Message]) -> ViewSchema:
    with _SCHEMA_LOCK:
        schema = _SCHEMAS.get(cls.schema_name)
        if schema is None:
            schema = ViewSchema(cls.schema_name, "jsonschema", json.dumps(cls.model_json_schema()).encode(),
                                JSON_ENCODING)
            _SCHEMAS[cls.schema_name] = schema
    return schema


def _stamp(seconds: float) -> fm.Timestamp:
    whole = math.floor(seconds)
    return fm.Timestamp(int(whole), min(round((seconds - whole) * 1e9), 999_999_999))


def _yaw(theta: float) -> fm.Quaternion:
    return fm.Quaternion(x=0.0, y=0.0, z=math.sin(theta / 2.0), w=math.cos(theta / 2.0))


class FoxgloveConverter:
    """Turns decoded messages into their Foxglove views (none for a message that has no view)."""

    def __init__(self, keys: KeyLayout, *, jpeg: bool = False) -> None:
        self.keys = keys
        self.jpeg = jpeg
        self.log_topic = f"/{keys.prefix}/log"
        self._cv2: object | None = None
        if jpeg:
            self._cv2 = require("cv2", "JPEG camera frames (--jpeg)")

    def views(self, key: str, message: Message) -> list[FoxgloveView]:
        topic = f"/{key}"
        if isinstance(message, CameraImage):
            return [self._image(topic, message)]
        if isinstance(message, Odometry):
            return self._pose(topic, message.stamp, message.x, message.y, message.theta, "odom", "base_link")
        if isinstance(message, GroundTruth):
            robot = message.robot
            return self._pose(topic, message.stamp, robot.x, robot.y, robot.theta, "world", "base_link_truth")
        if isinstance(message, RangeScan):
            return [self._scan(topic, message)]
        if isinstance(message, SkillReport):
            return [self._report(message)]
        if isinstance(message, Event):
            return [self._event(key, message)]
        if isinstance(message, (ActuatorState, FusionDecision)):
            return [FoxgloveView(topic, _json_schema(type(message)), message.model_dump_json().encode())]
        return []

    def views_of_payload(self, key: str, payload: bytes, encoding: str | None) -> list[FoxgloveView]:
        """The views of a raw sample (its payload and zenoh encoding); an undecodable one has none."""
        name = schema_of(zenoh.Encoding(encoding)) if encoding else None
        if name is None:
            return []
        try:
            message = decode_named(payload, name)
        except DecodeError:
            return []
        return self.views(key, message) if isinstance(message, Message) else []

    def _image(self, topic: str, image: CameraImage) -> FoxgloveView:
        if self.jpeg and self._cv2 is not None:
            import cv2

            pixels = image.to_array()
            if image.encoding is PixelEncoding.RGB8:
                pixels = cv2.cvtColor(pixels, cv2.COLOR_RGB2BGR)
            ok, jpeg = cv2.imencode(".jpg", pixels, [cv2.IMWRITE_JPEG_QUALITY, JPEG_QUALITY])
            if not ok:  # pragma: no cover - OpenCV encodes any uint8 image
                raise ValueError(f"OpenCV could not encode frame {image.frame} as JPEG")
            compressed = fm.CompressedImage(timestamp=_stamp(image.stamp), frame_id="camera",
                                            data=jpeg.tobytes(), format="jpeg")
            return FoxgloveView(topic, _protobuf_schema(fm.CompressedImage), compressed.encode())
        raw = fm.RawImage(timestamp=_stamp(image.stamp), frame_id="camera", width=image.width, height=image.height,
                          encoding=image.encoding.value, step=image.width * image.encoding.channels,
                          data=bytes(image.data))
        return FoxgloveView(topic, _protobuf_schema(fm.RawImage), raw.encode())

    def _pose(self, topic: str, stamp: float, x: float, y: float, theta: float, parent: str,
              child: str) -> list[FoxgloveView]:
        when = _stamp(stamp)
        pose = fm.PoseInFrame(timestamp=when, frame_id=parent,
                              pose=fm.Pose(position=fm.Vector3(x=x, y=y, z=0.0), orientation=_yaw(theta)))
        transform = fm.FrameTransform(timestamp=when, parent_frame_id=parent, child_frame_id=child,
                                      translation=fm.Vector3(x=x, y=y, z=0.0), rotation=_yaw(theta))
        return [FoxgloveView(topic, _protobuf_schema(fm.PoseInFrame), pose.encode()),
                FoxgloveView("/tf", _protobuf_schema(fm.FrameTransform), transform.encode())]

    def _scan(self, topic: str, scan: RangeScan) -> FoxgloveView:
        count = len(scan.ranges)
        end = scan.angle_min + scan.angle_increment * max(count - 1, 0)
        laser = fm.LaserScan(timestamp=_stamp(scan.stamp), frame_id="base_link",
                             pose=fm.Pose(position=fm.Vector3(), orientation=_yaw(0.0)),
                             start_angle=scan.angle_min, end_angle=end, ranges=list(scan.ranges))
        return FoxgloveView(topic, _protobuf_schema(fm.LaserScan), laser.encode())

    def _report(self, report: SkillReport) -> FoxgloveView:
        level = fm.LogLevel.Error if report.state is SkillState.FAILED else fm.LogLevel.Info
        text = f"{report.state.value}{' (final)' if report.final else ''}"
        if report.detail:
            text += f": {report.detail}"
        log = fm.Log(timestamp=_stamp(report.stamp), level=level, message=text, name=report.skill)
        return FoxgloveView(self.log_topic, _protobuf_schema(fm.Log), log.encode())

    def _event(self, key: str, event: Event) -> FoxgloveView:
        where = self.keys.skill_of(key) or event.source
        text = f"event {event.name}" + (f" ({event.payload_schema})" if event.payload_schema else "")
        log = fm.Log(timestamp=_stamp(event.stamp), level=fm.LogLevel.Info, message=text, name=where)
        return FoxgloveView(self.log_topic, _protobuf_schema(fm.Log), log.encode())
