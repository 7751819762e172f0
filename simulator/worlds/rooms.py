"""``rooms``: four rooms and an L-shaped corridor joined by doors of different widths, a corridor
turn, and a dock in a recess, with the connectivity graph of Fig. 7 of Kaiser & Dillmann 1997.

Door free widths differ so that a fast, straight pass suits the wide doors and only a careful,
centred pass gets the robot (0.54 m across its bumper) through the narrow ones. The walls, doors,
dock and graph are the shipped site map ``rooms`` (``schemas.maps``).

Named starts (``random`` is the default and is randomised by the seed): ``random``: anywhere in
a room or the corridor; ``corridor``: west end of the south corridor facing east;
``dock_front``: 1.5 m in front of the dock, facing it.
"""

from __future__ import annotations

import math

import numpy as np

from schemas.maps import Rect, load_site_map
from simulator.robot import RobotGeometry, RobotMJCF
from simulator.worlds.geometry import WALL_THICKNESS, site_boxes, wall_extent
from simulator.worlds.mjcf import box_object, document
from simulator.worlds.spec import CameraRays, ObjectPlacement, Pose2D, StartState, WorldSpec
from simulator.worlds.starts import MAX_SAMPLING_ATTEMPTS, robot_clear_of, sampling_failed

STARTS = ("random", "corridor", "dock_front")
# The map is laid out on a 12 x 10 m plan with its south-west corner at (0, 0), centred on the origin.
_PLAN_ORIGIN = (6.0, 5.0)


def _plan(x: float, y: float) -> tuple[float, float]:
    return (x - _PLAN_ORIGIN[0], y - _PLAN_ORIGIN[1])


def build_rooms(
    robot: RobotMJCF, geometry: RobotGeometry, timestep: float, camera_size: tuple[int, int]
) -> WorldSpec:
    site_map = load_site_map("rooms")
    dock, graph = site_map.dock, site_map.graph
    if dock is None or graph is None:
        raise ValueError("the rooms world's map needs its dock and its connectivity graph")
    boxes = site_boxes(site_map, geometry)
    crate_defaults = (
        ObjectPlacement("crate_1", *_plan(6.0, 5.2), 0.3),
        ObjectPlacement("crate_2", *_plan(8.8, 9.2), 0.3),
    )
    objects = [box_object(o.name, o.x, o.y, (0.2, 0.2, 0.3)) for o in crate_defaults]
    free_areas = [place.area for place in graph.places if place.area is not None]

    def sample(start: str, rng: np.random.Generator, camera: CameraRays) -> StartState:
        if start == "corridor":
            x, y = _plan(1.0, 1.0)
            return StartState(Pose2D(x, y, 0.0), 0.0, 0.0, crate_defaults)
        if start == "dock_front":
            facing = dock.pose.theta
            mx, my = dock.mouth
            pose = Pose2D(mx - 1.5 * math.cos(facing), my - 1.5 * math.sin(facing), facing)
            return StartState(pose, 0.0, 0.0, crate_defaults)
        clearance = geometry.bumper_radius + 0.1
        for _ in range(MAX_SAMPLING_ATTEMPTS):
            rect = free_areas[int(rng.integers(len(free_areas)))].shrunk(clearance)
            x = float(rng.uniform(rect.x_min, rect.x_max))
            y = float(rng.uniform(rect.y_min, rect.y_max))
            if robot_clear_of(x, y, crate_defaults, 0.6):
                return StartState(Pose2D(x, y, float(rng.uniform(-math.pi, math.pi))), 0.0, 0.0, crate_defaults)
        raise sampling_failed("rooms", start)

    outer = wall_extent(site_map)
    t = WALL_THICKNESS / 2
    depth = dock.recess_depth
    return WorldSpec(
        name="rooms",
        mjcf=document(
            "rooms", robot,
            Rect(x_min=outer.x_min - depth, x_max=outer.x_max, y_min=outer.y_min, y_max=outer.y_max),
            boxes, objects, timestep, camera_size,
        ),
        bounds=Rect(x_min=outer.x_min - depth, x_max=outer.x_max - t, y_min=outer.y_min + t, y_max=outer.y_max - t),
        starts=STARTS,
        default_start="random",
        movable_objects=tuple(o.name for o in crate_defaults),
        sample_start=sample,
        site_map=site_map,
    )
