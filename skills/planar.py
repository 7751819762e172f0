"""Plane geometry shared by the navigation skills (no skill here): angles and goals seen from odometry."""

from __future__ import annotations

import math
from dataclasses import dataclass

from schemas.robot import Odometry


def wrap_angle(angle: float) -> float:
    """The same angle in [-pi, pi)."""
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


def limited(value: float, bound: float) -> float:
    """``value`` held within [-bound, bound]: a controller's output saturating at its maximum."""
    return max(-bound, min(bound, value))


@dataclass(frozen=True)
class Bearing:
    """Where a goal is from the robot: ``distance`` (m) and ``heading_error`` (rad, > 0: to the left)."""

    distance: float
    heading_error: float


def bearing(odometry: Odometry, x: float, y: float) -> Bearing:
    dx, dy = x - odometry.x, y - odometry.y
    return Bearing(math.hypot(dx, dy), wrap_angle(math.atan2(dy, dx) - odometry.theta))
