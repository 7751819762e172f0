"""The Foxglove views of ad_arch messages, in-process: which Foxglove schema each message becomes."""

from __future__ import annotations

import numpy as np

from ad_arch.keys import KeyLayout
from ad_arch.recording.foxglove import FoxgloveConverter
from ad_arch.recording.selection import resolve_selection, robot_selection
from schemas import encode
from schemas.control import Event, SkillReport, SkillState
from schemas.robot import CameraImage, GroundTruth, Odometry, Pose2D, RangeScan, WheelEncoders

KEYS = KeyLayout("b21")


def test_each_message_becomes_its_foxglove_schema() -> None:
    views = FoxgloveConverter(KEYS)
    pixels = np.zeros((24, 32, 3), dtype=np.uint8)
    pixels[:, :16] = (255, 0, 0)
    image = CameraImage.from_array(pixels, stamp=1.25, frame=3)
    [raw] = views.views(KEYS.sensor("camera"), image)
    assert (raw.topic, raw.schema.name, raw.schema.message_encoding) == ("/ad/b21/sensors/camera", "foxglove.RawImage",
                                                                        "protobuf")
    assert bytes(image.data) in raw.data  # the pixels as they are
    odometry = views.views(KEYS.sensor("odometry"), Odometry(stamp=1.0, x=1.0, y=2.0, theta=0.5, v=0.0, omega=0.0))
    assert [(v.topic, v.schema.name) for v in odometry] == [("/ad/b21/sensors/odometry", "foxglove.PoseInFrame"),
                                                            ("/tf", "foxglove.FrameTransform")]
    truth = views.views(KEYS.sim_truth(), GroundTruth(stamp=1.0, robot=Pose2D(x=0.0, y=0.0, theta=0.0)))
    assert b"base_link_truth" in truth[1].data and b"world" in truth[1].data
    scan = RangeScan(stamp=1.0, angle_min=0.0, angle_increment=0.26, min_range=0.1, max_range=5.0, ranges=[1.0] * 24)
    assert [v.schema.name for v in views.views(KEYS.sensor("ranges"), scan)] == ["foxglove.LaserScan"]
    report = SkillReport(skill="approach", seq=2, stamp=3.0, state=SkillState.FAILED, final=True, detail="lost it")
    [log] = views.views(KEYS.report("approach"), report)
    assert (log.topic, log.schema.name) == ("/ad/b21/log", "foxglove.Log") and b"lost it" in log.data
    event = Event(name="found", source="object_center", seq=0, stamp=1.0)
    [logged] = views.views(KEYS.event("object_center", "found"), event)
    assert logged.topic == "/ad/b21/log" and b"event found" in logged.data
    wheels = WheelEncoders(stamp=0.0, left=0, right=0, left_rate=0, right_rate=0)
    assert views.views(KEYS.sensor("wheels"), wheels) == []  # no Foxglove view: the lossless channel only
    # from a raw sample, as the bridge gets it
    sampled = views.views_of_payload(KEYS.sensor("camera"), encode(image), "application/msgpack;ad.CameraImage")
    assert sampled == [raw]
    assert views.views_of_payload(KEYS.sensor("camera"), b"\xc1", "application/msgpack;ad.CameraImage") == []


def test_jpeg_frames_are_compressed_images() -> None:
    image = CameraImage.from_array(np.full((24, 32, 3), 200, dtype=np.uint8), stamp=0.5)
    [view] = FoxgloveConverter(KEYS, jpeg=True).views(KEYS.sensor("camera"), image)
    assert view.schema.name == "foxglove.CompressedImage" and b"\xff\xd8\xff" in view.data and b"jpeg" in view.data


def test_selections_resolve_like_ad_get_with_wildcards() -> None:
    assert resolve_selection(KEYS, []) == robot_selection(KEYS)
    assert resolve_selection(KEYS, ["sensors/camera", "watch/*", "sim/**", "ad/other/**"]) == [
        "ad/b21/sensors/camera", "ad/b21/skills/watch/data/*", "ad/b21/sim/**", "ad/other/**"]
    assert "ad/b21/actuators/*/cmd" not in robot_selection(KEYS, commands=False)
