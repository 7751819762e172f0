"""A site map's walls and dock recess as boxes: the solid geometry of a simulator world.

Every wall is 2 m high and 0.1 m thick, on its centre line in the map; an opening in a wall is a
door of the map's graph or the dock's recess mouth. A recess is a pocket behind its opening,
axis-aligned like the walls, with the docking station at its back.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

from schemas.maps import DockSpec, Rect, SiteMap, Wall
from simulator.robot import RobotGeometry

WALL_HEIGHT = 2.0
WALL_THICKNESS = 0.1
STATION_DEPTH = 0.12  # m of the recess's back taken by the docking station
STATION_CLEARANCE = 0.01  # m between the docked robot's bumper and the station
_DOCK_POSE_TOLERANCE = 1e-9


@dataclass(frozen=True)
class Box:
    name: str
    x: float
    y: float
    z: float
    hx: float
    hy: float
    hz: float
    material: str


def wall(
    name: str,
    start: tuple[float, float],
    end: tuple[float, float],
    gaps: Sequence[tuple[float, float]] = (),
) -> list[Box]:
    """An axis-aligned wall on the line start-end, with openings (centre along the line, width).

    The wall overhangs its end points by half a thickness so that walls meeting at a corner close it.
    """
    (x0, y0), (x1, y1) = start, end
    if x0 != x1 and y0 != y1:
        raise ValueError(f"{name}: walls must be axis-aligned, got {start} -> {end}")
    horizontal = y0 == y1
    lo, hi = (min(x0, x1), max(x0, x1)) if horizontal else (min(y0, y1), max(y0, y1))
    fixed = y0 if horizontal else x0
    half = WALL_THICKNESS / 2.0
    cuts = sorted((c - w / 2.0, c + w / 2.0) for c, w in gaps)
    pieces: list[tuple[float, float]] = []
    cursor = lo - half
    for a, b in cuts:
        if not (lo < a < b < hi):
            raise ValueError(f"{name}: opening {a:.3f}..{b:.3f} does not fit in {lo}..{hi}")
        pieces.append((cursor, a))
        cursor = b
    pieces.append((cursor, hi + half))
    boxes = []
    for i, (a, b) in enumerate(pieces):
        centre, length = (a + b) / 2.0, (b - a) / 2.0
        if horizontal:
            boxes.append(Box(f"{name}_{i}", centre, fixed, WALL_HEIGHT / 2, length, half, WALL_HEIGHT / 2, "wall"))
        else:
            boxes.append(Box(f"{name}_{i}", fixed, centre, WALL_HEIGHT / 2, half, length, WALL_HEIGHT / 2, "wall"))
    return boxes


def map_wall(site_map: SiteMap, spec: Wall) -> list[Box]:
    """The boxes of one of the map's walls, its openings cut."""
    gaps = []
    for opening in spec.openings:
        (x, y), width = site_map.opening(opening)
        gaps.append((x if spec.horizontal else y, width))
    return wall(spec.name, spec.start, spec.end, gaps)


def recess(name: str, dock: DockSpec, robot: RobotGeometry) -> list[Box]:
    """The pocket behind the dock's opening (cut by its wall), with the station at its back.

    The dock's docked pose must be where the robot's bumper stops short of the station.
    """
    theta = dock.pose.theta
    ux, uy = round(math.cos(theta)), round(math.sin(theta))
    if abs(math.cos(theta) - ux) > _DOCK_POSE_TOLERANCE or abs(math.sin(theta) - uy) > _DOCK_POSE_TOLERANCE:
        raise ValueError(f"{name}: the dock faces {theta} rad; a recess is axis-aligned like the walls "
                         "(0, pi/2, pi or -pi/2)")
    lx, ly = -uy, ux  # lateral direction
    mx, my = dock.mouth
    width, depth = dock.recess_width, dock.recess_depth
    half = WALL_THICKNESS / 2.0
    boxes: list[Box] = []
    for side, sign in (("a", 1.0), ("b", -1.0)):
        offset = sign * (width / 2.0 + half)
        cx = mx + lx * offset + ux * depth / 2.0
        cy = my + ly * offset + uy * depth / 2.0
        hx = abs(ux) * (depth / 2.0 + half) + abs(lx) * half
        hy = abs(uy) * (depth / 2.0 + half) + abs(ly) * half
        boxes.append(Box(f"{name}_side_{side}", cx, cy, WALL_HEIGHT / 2, hx, hy, WALL_HEIGHT / 2, "wall"))
    back = depth + half
    span = width / 2.0 + WALL_THICKNESS
    boxes.append(
        Box(
            f"{name}_back",
            mx + ux * back,
            my + uy * back,
            WALL_HEIGHT / 2,
            abs(ux) * half + abs(lx) * span,
            abs(uy) * half + abs(ly) * span,
            WALL_HEIGHT / 2,
            "wall",
        )
    )
    station_centre = depth - STATION_DEPTH / 2.0
    station_half_width = width / 2.0 - 0.05
    boxes.append(
        Box(
            f"{name}_station",
            mx + ux * station_centre,
            my + uy * station_centre,
            0.25,
            abs(ux) * STATION_DEPTH / 2.0 + abs(lx) * station_half_width,
            abs(uy) * STATION_DEPTH / 2.0 + abs(ly) * station_half_width,
            0.25,
            "dock",
        )
    )
    docked_along = depth - STATION_DEPTH - robot.bumper_radius - STATION_CLEARANCE
    expected = (mx + ux * docked_along, my + uy * docked_along)
    if math.dist(expected, (dock.pose.x, dock.pose.y)) > _DOCK_POSE_TOLERANCE:
        raise ValueError(
            f"{name}: the map's docked pose ({dock.pose.x}, {dock.pose.y}) is not where a robot of bumper radius "
            f"{robot.bumper_radius} m stops {STATION_CLEARANCE} m short of the station {expected}; fix the map")
    return boxes


def site_boxes(site_map: SiteMap, robot: RobotGeometry, recess_name: str = "dock_recess") -> list[Box]:
    """Every wall of the map, then the dock's recess if it has a dock."""
    boxes = [box for spec in site_map.walls for box in map_wall(site_map, spec)]
    if site_map.dock is not None:
        boxes += recess(recess_name, site_map.dock, robot)
    return boxes


def wall_extent(site_map: SiteMap) -> Rect:
    """The rectangle spanned by the map's wall centre lines."""
    xs = [x for w in site_map.walls for x in (w.start[0], w.end[0])]
    ys = [y for w in site_map.walls for y in (w.start[1], w.end[1])]
    return Rect(x_min=min(xs), x_max=max(xs), y_min=min(ys), y_max=max(ys))
