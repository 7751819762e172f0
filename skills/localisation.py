"""Localisation against the site map from the sonar ring: the pose correction the passage skills make
at each door.

Odometry drifts (1.5-3.5 cm per metre in the simulator), so a robot that left its last known pose
several metres back reaches a door off its centre line. Near a door the walls are close and known:
the wall the door is cut in faces the robot, and the door posts (or the walls beside the opening)
are to either side. :func:`match_pose` compares the readings with those the map predicts from the
odometry pose and moves the pose to where they agree best.

* Prediction: each sonar is a ray from the robot's centre, at ``i * 15`` deg counter-clockwise from
  its heading, reading the distance from the skin (``base_radius``) to the first wall it meets; the
  walls are the map's centre lines made boxes of ``WALL_THICKNESS``, their openings cut, as the
  simulator builds them. A ray that meets nothing within range reads the maximum range.
* Estimate: a maximum a posteriori fit of the pose (x, y, theta) by Gauss-Newton iterations, with
  the odometry pose as the prior (standard deviations ``prior_xy`` and ``prior_theta``) and the
  echoes as measurements (``range_std``). A reading is used only if it and its prediction are
  echoes, the ray meets its wall at more than ``min_incidence`` from grazing, and it lies within
  ``gate`` of the prediction at the current estimate (a crate, a reflection past a door post, a
  reading of the other side of the opening are left out). Directions the echoes do not constrain
  stay at the odometry pose: the prior holds them.
* Result: a :class:`PoseMatch` with the pose, the number of readings used and the posterior
  standard deviations, or ``None`` if fewer than ``min_echoes`` readings agreed with the map.

Pure geometry, numpy only; the skills decide when to use it (``skills.door_passing``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cache

import numpy as np

from ad_arch.geometry import wrap_angle
from ad_arch.refinement.arrays import FloatArray
from schemas.maps import SiteMap, load_site_map

WALL_THICKNESS = 0.1  # m: every wall of a site map, as the simulator builds it (simulator.worlds.geometry)
_PARALLEL = 1e-12


@cache
def map_walls(name: str) -> FloatArray:
    """The walls of the shipped site map ``name`` as boxes (see :func:`wall_boxes`)."""
    return wall_boxes(load_site_map(name))


def wall_boxes(site_map: SiteMap, thickness: float = WALL_THICKNESS) -> FloatArray:
    """The map's walls as axis-aligned boxes (x_min, x_max, y_min, y_max), shape (n, 4), openings cut.

    A wall overhangs its end points by half its thickness, so that walls meeting at a corner close it.
    """
    half = thickness / 2.0
    boxes: list[tuple[float, float, float, float]] = []
    for spec in site_map.walls:
        (x0, y0), (x1, y1) = spec.start, spec.end
        horizontal = spec.horizontal
        lo, hi = (min(x0, x1), max(x0, x1)) if horizontal else (min(y0, y1), max(y0, y1))
        fixed = y0 if horizontal else x0
        cuts = []
        for name in spec.openings:
            (cx, cy), width = site_map.opening(name)
            centre = cx if horizontal else cy
            cuts.append((centre - width / 2.0, centre + width / 2.0))
        cursor = lo - half
        for a, b in sorted(cuts):
            if a > cursor:
                boxes.append(_box(horizontal, fixed, cursor, a, half))
            cursor = b
        if hi + half > cursor:
            boxes.append(_box(horizontal, fixed, cursor, hi + half, half))
    return np.asarray(boxes, dtype=np.float64).reshape(-1, 4)


def _box(horizontal: bool, fixed: float, a: float, b: float, half: float) -> tuple[float, float, float, float]:
    return (a, b, fixed - half, fixed + half) if horizontal else (fixed - half, fixed + half, a, b)


@dataclass(frozen=True)
class RayHits:
    """Where each ray first meets a box: distance from the ray's start (inf: none) and whether the
    face it meets is perpendicular to x (else to y)."""

    distance: FloatArray
    x_face: np.ndarray


def cast_rays(x: float, y: float, angles: FloatArray, boxes: FloatArray) -> RayHits:
    """The first box each ray from (x, y) at the map angles ``angles`` meets (slab method)."""
    c = np.cos(angles)[:, None]
    s = np.sin(angles)[:, None]
    c = np.where(np.abs(c) < _PARALLEL, _PARALLEL, c)
    s = np.where(np.abs(s) < _PARALLEL, _PARALLEL, s)
    tx1, tx2 = (boxes[None, :, 0] - x) / c, (boxes[None, :, 1] - x) / c
    ty1, ty2 = (boxes[None, :, 2] - y) / s, (boxes[None, :, 3] - y) / s
    tx_near, tx_far = np.minimum(tx1, tx2), np.maximum(tx1, tx2)
    ty_near, ty_far = np.minimum(ty1, ty2), np.maximum(ty1, ty2)
    near, far = np.maximum(tx_near, ty_near), np.minimum(tx_far, ty_far)
    hit = (near <= far) & (near > 0.0)
    t = np.where(hit, near, np.inf)
    first = np.argmin(t, axis=1)
    rows = np.arange(len(angles))
    return RayHits(t[rows, first], (tx_near >= ty_near)[rows, first])


@dataclass(frozen=True)
class SonarRing:
    """The sonars as rays: their angles on the robot, the skin they measure from, their range."""

    angles: FloatArray
    base_radius: float
    max_range: float

    @classmethod
    def evenly_spaced(cls, count: int, base_radius: float, max_range: float) -> SonarRing:
        return cls(np.arange(count, dtype=np.float64) * (2.0 * math.pi / count), base_radius, max_range)

    def predict(self, pose: tuple[float, float, float], boxes: FloatArray) -> FloatArray:
        """The readings the map predicts at ``pose`` (maximum range where a ray meets nothing)."""
        hits = cast_rays(pose[0], pose[1], pose[2] + self.angles, boxes)
        readings = hits.distance - self.base_radius
        return np.where(readings < self.max_range, np.maximum(readings, 0.0), self.max_range)


@dataclass(frozen=True)
class MatchSettings:
    range_std: float = 0.03
    prior_xy: float = 0.3
    prior_theta: float = 0.15
    gates: tuple[float, ...] = (0.6, 0.45, 0.3, 0.2, 0.15, 0.15)
    min_incidence: float = 0.35  # cosine between the ray and its wall's normal
    min_echoes: int = 12


@dataclass(frozen=True)
class PoseMatch:
    """The map pose that best explains the readings, and how well they pin it."""

    pose: tuple[float, float, float]
    echoes_used: int
    std: tuple[float, float, float]


def match_pose(pose: tuple[float, float, float], readings: FloatArray, ring: SonarRing, boxes: FloatArray,
               settings: MatchSettings = MatchSettings()) -> PoseMatch | None:
    """The pose near ``pose`` (the odometry's) at which the map predicts ``readings`` best (see the module)."""
    z = np.asarray(readings, dtype=np.float64)
    prior = np.asarray(pose, dtype=np.float64)
    prior_info = np.diag([settings.prior_xy ** -2, settings.prior_xy ** -2, settings.prior_theta ** -2])
    estimate = prior.copy()
    measured_echo = z < ring.max_range
    used = np.zeros(len(z), dtype=bool)
    info = prior_info
    for gate in settings.gates:
        angles = estimate[2] + ring.angles
        hits = cast_rays(float(estimate[0]), float(estimate[1]), angles, boxes)
        t = hits.distance
        predicted = t - ring.base_radius
        c, s = np.cos(angles), np.sin(angles)
        incidence = np.where(hits.x_face, np.abs(c), np.abs(s))
        residual = z - predicted
        used = (measured_echo & np.isfinite(t) & (predicted < ring.max_range)
                & (incidence >= settings.min_incidence) & (np.abs(residual) <= gate))
        if int(used.sum()) < settings.min_echoes:
            return None
        tt = np.where(np.isfinite(t), t, 0.0)
        with np.errstate(divide="ignore", invalid="ignore"):
            jacobian = np.where(
                hits.x_face[:, None],
                np.stack([-1.0 / c, np.zeros_like(c), tt * s / c], axis=1),
                np.stack([np.zeros_like(s), -1.0 / s, -tt * c / s], axis=1),
            )
        j = jacobian[used]
        r = residual[used]
        info = j.T @ j / settings.range_std ** 2 + prior_info
        gradient = j.T @ r / settings.range_std ** 2 - prior_info @ (estimate - prior)
        delta = np.linalg.solve(info, gradient)
        estimate = estimate + delta
        estimate[2] = wrap_angle(float(estimate[2]))
    std = np.sqrt(np.diag(np.linalg.inv(info)))
    return PoseMatch((float(estimate[0]), float(estimate[1]), float(estimate[2])), int(used.sum()),
                     (float(std[0]), float(std[1]), float(std[2])))


Pose = tuple[float, float, float]


def origin_for(map_pose: Pose, odometry: Pose) -> Pose:
    """The odometry origin (x, y, theta on the map) that puts the ``odometry`` reading at ``map_pose``."""
    ox, oy, ot = odometry
    theta = wrap_angle(map_pose[2] - ot)
    c, s = math.cos(theta), math.sin(theta)
    return (map_pose[0] - (c * ox - s * oy), map_pose[1] - (s * ox + c * oy), theta)
