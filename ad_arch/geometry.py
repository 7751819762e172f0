"""Plane geometry shared by the simulator and the skills: angles, saturation, poses seen from poses.

Frame conventions: metres and radians, headings counter-clockwise from +x. A pose is anything
with ``x``, ``y`` and ``theta`` (``schemas.robot.Pose2D``, ``Odometry``, the simulator's truth).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from schemas.maps import PoseLike

# A position and heading in the plane: the protocol the site maps already declare.
PlanarPose = PoseLike


def wrap_angle(angle: float) -> float:
    """The same angle in [-pi, pi)."""
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


def limited(value: float, bound: float) -> float:
    """``value`` held within [-bound, bound]: a controller's output saturating at its maximum."""
    return max(-bound, min(bound, value))


def offsets_in(frame: PlanarPose, pose: PlanarPose) -> tuple[float, float, float]:
    """``pose`` seen from ``frame``: ahead along its heading, to its left, and the heading error."""
    c, s = math.cos(frame.theta), math.sin(frame.theta)
    dx, dy = pose.x - frame.x, pose.y - frame.y
    return c * dx + s * dy, -s * dx + c * dy, wrap_angle(pose.theta - frame.theta)


def compose(origin: PlanarPose, local: PlanarPose) -> tuple[float, float, float]:
    """(x, y, theta) of ``local``, a pose in ``origin``'s frame, in the frame ``origin`` is given in."""
    c, s = math.cos(origin.theta), math.sin(origin.theta)
    return (origin.x + c * local.x - s * local.y,
            origin.y + s * local.x + c * local.y,
            wrap_angle(origin.theta + local.theta))


@dataclass(frozen=True)
class Bearing:
    """Where a goal is from the robot: ``distance`` (m) and ``heading_error`` (rad, > 0: to the left)."""

    distance: float
    heading_error: float


def bearing(pose: PlanarPose, x: float, y: float) -> Bearing:
    """The point (x, y) seen from ``pose``."""
    dx, dy = x - pose.x, y - pose.y
    return Bearing(math.hypot(dx, dy), wrap_angle(math.atan2(dy, dx) - pose.theta))
