"""Helpers of the worlds' named starts: clearances, targets placed along camera rays, sampling limits."""

from __future__ import annotations

import math
from collections.abc import Sequence

from simulator.worlds.spec import CameraRays, ObjectPlacement, Pose2D

# Paper's watch experiment (2002, Section 7): target at (243, 82) px from the centre of 640x480.
PAPER_PIXEL_640x480 = (243.0, 82.0)
PAPER_IMAGE_SIZE = (640, 480)
MAX_SAMPLING_ATTEMPTS = 1000


def robot_clear_of(x: float, y: float, objects: Sequence[ObjectPlacement], clearance: float) -> bool:
    return all(math.hypot(x - o.x, y - o.y) >= clearance for o in objects)


def place_along_ray(
    camera: CameraRays, robot: Pose2D, pan: float, tilt: float, pixel: tuple[float, float], ground_range: float
) -> tuple[float, float, float]:
    """The point on the ray through ``pixel`` that lies ``ground_range`` from the camera in plan view."""
    origin, direction = camera.ray(robot, pan, tilt, pixel)
    horizontal = math.hypot(direction[0], direction[1])
    distance = ground_range / horizontal
    point = origin + distance * direction
    return float(point[0]), float(point[1]), float(point[2])


def scaled_paper_pixel(image_size: tuple[int, int]) -> tuple[float, float]:
    width, height = image_size
    return (
        PAPER_PIXEL_640x480[0] * width / PAPER_IMAGE_SIZE[0],
        PAPER_PIXEL_640x480[1] * height / PAPER_IMAGE_SIZE[1],
    )


def sampling_failed(world: str, start: str) -> RuntimeError:
    return RuntimeError(
        f"world {world!r}, start {start!r}: no valid start found in {MAX_SAMPLING_ATTEMPTS} "
        "attempts; the world's free space is too small for its sampling limits"
    )
