"""object_center and watch: the blob finder in-process, then the real processes on the simulator.

The integration tests run a router, the simulator in lockstep mode and the skills as processes
(``System``); they wait on samples, events and reports with timeouts, never on sleeps.
"""

from __future__ import annotations

import math
import queue
import time
from collections.abc import Callable, Iterator
from typing import Generic, TypeVar

import cv2
import numpy as np
import pytest
from pydantic import ValidationError

from ad_arch.learning.messages import LearningStep, NetworkOrigin, NetworkSummary
from ad_arch.testing import System
from ad_arch.wire import decode_sample_as
from experiments.training.launch import start_simulator, start_skills
from schemas import Message
from schemas.control import ActuatorMode, Event, SkillReport, SkillState
from schemas.robot import CameraImage, PixelEncoding
from schemas.vision import ObjectCenter, TargetColour
from simulator.remote import SimRemote
from skills.object_center import ObjectCenterParams, find_blob

M = TypeVar("M", bound=Message)
WAIT_S = 10.0
PAPER_PIXEL_320 = (121.5, 41.0)  # (243, 82) px of 640x480, on the 320x240 camera
PIXEL_TOLERANCE = 1.0


# ------------------------------------------------------------------ the blob finder, in-process


def frame_with_disk(centre: tuple[float, float], radius: int, rgb: tuple[int, int, int] = (220, 10, 10),
                    size: tuple[int, int] = (320, 240)) -> CameraImage:
    width, height = size
    pixels = np.full((height, width, 3), 128, dtype=np.uint8)
    column, row = centre[0] - 0.5 + width / 2.0, centre[1] - 0.5 + height / 2.0
    cv2.circle(pixels, (round(column), round(row)), radius, rgb, thickness=-1)
    return CameraImage.from_array(pixels, stamp=1.5, frame=7)


@pytest.mark.parametrize("centre", [(0.0, 0.0), (121.0, 41.0), (-100.0, -60.0), (40.0, 90.0)])
def test_finds_the_disk_centre_relative_to_the_image_centre(centre: tuple[float, float]) -> None:
    found = find_blob(frame_with_disk(centre, 12), ObjectCenterParams())
    assert found.found and found.x is not None and found.y is not None and found.radius is not None
    assert (found.stamp, found.frame, found.colour) == (1.5, 7, TargetColour.RED)
    assert abs(found.x - centre[0]) <= 0.5 and abs(found.y - centre[1]) <= 0.5
    assert found.radius == pytest.approx(12.0, abs=0.6) and not found.touches_border


def test_takes_the_largest_blob_and_ignores_specks_and_other_colours() -> None:
    pixels = np.full((240, 320, 3), 128, dtype=np.uint8)
    cv2.circle(pixels, (60, 60), 5, (220, 10, 10), thickness=-1)
    cv2.circle(pixels, (250, 180), 15, (220, 10, 10), thickness=-1)
    cv2.circle(pixels, (160, 120), 30, (10, 220, 10), thickness=-1)
    found = find_blob(CameraImage.from_array(pixels, stamp=0.0), ObjectCenterParams())
    assert found.x == pytest.approx(250 + 0.5 - 160, abs=0.5) and found.y == pytest.approx(180 + 0.5 - 120, abs=0.5)
    green = find_blob(CameraImage.from_array(pixels, stamp=0.0), ObjectCenterParams(colour=TargetColour.GREEN))
    assert green.x == pytest.approx(0.5, abs=0.5) and green.radius == pytest.approx(30, abs=1.0)
    speck = frame_with_disk((0.0, 0.0), 1)
    assert not find_blob(speck, ObjectCenterParams(min_area=20)).found


def test_reports_not_found_with_no_blob_fields_and_flags_cut_blobs() -> None:
    grey = CameraImage.from_array(np.full((240, 320, 3), 128, dtype=np.uint8), stamp=2.0, frame=3)
    missing = find_blob(grey, ObjectCenterParams(tag="t1"))
    assert not missing.found and missing.x is None and missing.radius is None and missing.tag == "t1"
    cut = find_blob(frame_with_disk((155.0, 0.0), 12), ObjectCenterParams())
    assert cut.found and cut.touches_border


def whole_mask_blob(pixels: np.ndarray) -> tuple[float, float, float, bool] | None:
    """The largest red blob labelled over the whole mask: what find_blob's bounding box must equal."""
    hsv = cv2.cvtColor(pixels, cv2.COLOR_RGB2HSV)
    mask = cv2.inRange(hsv, (0, 120, 60), (10, 255, 255)) | cv2.inRange(hsv, (170, 120, 60), (179, 255, 255))
    count, _, stats, centroids = cv2.connectedComponentsWithStats(mask, connectivity=8)
    if count <= 1:
        return None
    largest = 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))
    left, top, width, height = (int(v) for v in stats[largest, :4])
    border = left == 0 or top == 0 or left + width == 320 or top + height == 240
    return float(centroids[largest][0]), float(centroids[largest][1]), float(stats[largest, cv2.CC_STAT_AREA]), border


def test_the_blob_is_the_one_labelling_the_whole_mask_finds() -> None:
    rng = np.random.default_rng(17)
    for _ in range(40):
        pixels = np.full((240, 320, 3), 128, dtype=np.uint8)
        for _ in range(int(rng.integers(0, 4))):  # equal sizes too: the tie goes to the first in raster order
            centre = (int(rng.integers(-10, 330)), int(rng.integers(-10, 250)))
            cv2.circle(pixels, centre, int(rng.choice([3, 8, 8, 20])), (220, 10, 10), thickness=-1)
        expected = whole_mask_blob(pixels)
        found = find_blob(CameraImage.from_array(pixels, stamp=0.0), ObjectCenterParams(min_area=1))
        if expected is None:
            assert not found.found
            continue
        cx, cy, area, border = expected
        assert found.found and found.x is not None and found.y is not None
        assert (found.x, found.y) == pytest.approx((cx + 0.5 - 160, cy + 0.5 - 120), abs=1e-9)
        assert found.area == area and found.touches_border == border


def test_a_mono_image_and_an_inconsistent_centre_are_refused_with_the_reason() -> None:
    mono = CameraImage.from_array(np.zeros((240, 320), dtype=np.uint8), stamp=0.0)
    assert mono.encoding is PixelEncoding.MONO8
    with pytest.raises(ValueError, match="needs a colour image"):
        find_blob(mono, ObjectCenterParams())
    with pytest.raises(ValidationError, match=r"a found object needs \['x'"):
        ObjectCenter(stamp=0.0, frame=0, image_width=320, image_height=240, colour=TargetColour.RED, found=True)
    with pytest.raises(ValidationError, match="has no"):
        ObjectCenter(stamp=0.0, frame=0, image_width=320, image_height=240, colour=TargetColour.RED, found=False,
                     x=1.0)


# ------------------------------------------------------------------ the real processes


class Samples(Generic[M]):
    """Decoded samples of one key, queued as they arrive."""

    def __init__(self, system: System, ref: str, cls: type[M]) -> None:
        self.key = system.keys.resolve(ref)
        self._queue: queue.Queue[M] = queue.Queue()
        self._sub = system.client.session.declare_subscriber(
            self.key, lambda sample: self._queue.put(decode_sample_as(sample, cls)))

    def next(self, where: Callable[[M], bool] = lambda _: True, *, timeout: float = WAIT_S) -> M:
        deadline = time.monotonic() + timeout
        while True:
            try:
                sample = self._queue.get(timeout=max(deadline - time.monotonic(), 0.0))
            except queue.Empty:
                raise AssertionError(f"nothing matching on {self.key} within {timeout}s") from None
            if where(sample):
                return sample

    def close(self) -> None:
        self._sub.undeclare()


@pytest.fixture
def vision(system: System) -> Iterator[tuple[System, SimRemote]]:
    start_simulator(system, lockstep=True, start="paper")
    start_skills(system, ["object_center", "watch"], sim_clock=True)
    yield system, SimRemote.for_client(system.client)


def test_object_center_finds_the_target_and_reports_when_it_is_hidden(vision: tuple[System, SimRemote]) -> None:
    system, sim = vision
    centres = Samples(system, "object_center/center", ObjectCenter)
    events: queue.Queue[Event] = queue.Queue()
    subscription = system.client.events("object_center", events.put)
    handle = system.client.activate("object_center", {"colour": "red", "tag": "test"})
    # It starts from the simulator's latest frame (the paper start), as a late joiner.
    seen = centres.next(lambda c: c.tag == "test")
    assert seen.found and seen.x is not None and seen.y is not None
    assert math.hypot(seen.x - PAPER_PIXEL_320[0], seen.y - PAPER_PIXEL_320[1]) <= PIXEL_TOLERANCE
    assert events.get(timeout=WAIT_S).name == "found"

    truth = sim.move_object("target", x=-3.5, y=3.5)  # behind the robot, which looks along +x
    assert any(o.name == "target" and o.x == -3.5 for o in truth.objects)
    stepped = sim.step(duration=0.1)
    hidden = centres.next(lambda c: c.stamp >= stepped.time - 1e-9)
    assert not hidden.found and hidden.x is None
    event = events.get(timeout=WAIT_S)
    assert event.name == "not_found" and isinstance(event.payload, ObjectCenter) and not event.payload.found
    report: SkillReport = handle.next_report(timeout=WAIT_S)
    while "not found" not in report.detail:
        report = handle.next_report(timeout=WAIT_S)
    assert report.state is SkillState.ACTIVE and "no red blob" in report.detail

    sim.move_object("target", x=1.0, y=0.0, z=1.0)
    back = sim.step(duration=0.1)
    assert centres.next(lambda c: c.stamp >= back.time - 1e-9).found
    assert events.get(timeout=WAIT_S).name == "found"
    subscription.close()
    handle.deactivate()
    centres.close()


def test_watch_activates_object_center_claims_the_turret_and_centres_the_target(
        vision: tuple[System, SimRemote]) -> None:
    """With the shipped weights (no memory running), greedily: data flow of Fig. 9 end to end."""
    system, sim = vision
    records = Samples(system, "watch/learning", LearningStep)
    summaries = Samples(system, "watch/network", NetworkSummary)
    handle = system.client.activate("watch", {"learn": False})
    status = system.client.status("watch")
    assert status.children == ["object_center"]
    assert system.client.status("object_center").activated_by == "watch"
    assert [(a.actuator, a.mode) for a in status.actuators] == [("turret", ActuatorMode.DIRECT)]
    assert summaries.next().origin is NetworkOrigin.SHIPPED

    first = records.next()
    assert first.error == pytest.approx(math.hypot(*PAPER_PIXEL_320), abs=2.0) and first.reinforcement is None
    errors = [first.error]
    for _ in range(12):
        after = sim.step(duration=0.1).time - 1e-9
        record = records.next(lambda r, after=after: r.stamp >= after)
        assert record.observation is not None and record.error is not None
        errors.append(record.error)
    assert min(errors[:6]) < 10.0, errors  # centred within half a second
    assert max(errors[-4:]) < 10.0, errors  # and kept there
    final = handle.deactivate()
    assert final.state is SkillState.IDLE
    assert system.client.status("object_center").state is SkillState.IDLE  # released with its activator
    records.close()
    summaries.close()
