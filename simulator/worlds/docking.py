"""``docking``: a 6 x 6 m room whose north wall has a recess with a docking station at its back.

Named starts (``random`` is the default and is randomised by the seed): ``random``: 1.0-2.2 m in
front of the recess, +-0.8 m to the side, heading within 0.6 rad of facing it; ``front``: 1.5 m
in front, facing it; ``docked``: at the docked pose.
"""

from __future__ import annotations

import math

import numpy as np

from ad_arch.geometry import wrap_angle
from schemas.maps import Rect, load_site_map
from simulator.robot import RobotGeometry, RobotMJCF
from simulator.worlds.geometry import WALL_THICKNESS, site_boxes, wall_extent
from simulator.worlds.mjcf import box_object, document
from simulator.worlds.spec import CameraRays, ObjectPlacement, Pose2D, StartState, WorldSpec

STARTS = ("random", "front", "docked")


def build_docking(
    robot: RobotMJCF, geometry: RobotGeometry, timestep: float, camera_size: tuple[int, int]
) -> WorldSpec:
    site_map = load_site_map("docking")
    dock = site_map.dock
    if dock is None:
        raise ValueError("the docking world's map has no dock")
    outer = wall_extent(site_map)
    t = WALL_THICKNESS / 2
    depth = dock.recess_depth
    boxes = site_boxes(site_map, geometry)
    inner = Rect(x_min=outer.x_min + t, x_max=outer.x_max - t, y_min=outer.y_min + t, y_max=outer.y_max + depth)
    crate = box_object("crate", -2.2, -2.2, (0.2, 0.2, 0.3))
    crate_default = ObjectPlacement("crate", -2.2, -2.2, 0.3)
    docked = Pose2D(dock.pose.x, dock.pose.y, dock.pose.theta)

    def sample(start: str, rng: np.random.Generator, camera: CameraRays) -> StartState:
        facing = dock.pose.theta
        mx, my = dock.mouth
        ux, uy = math.cos(facing), math.sin(facing)
        if start == "docked":
            return StartState(docked, 0.0, 0.0, (crate_default,))
        if start == "front":
            return StartState(Pose2D(mx - 1.5 * ux, my - 1.5 * uy, facing), 0.0, 0.0, (crate_default,))
        distance = float(rng.uniform(1.0, 2.2))
        lateral = float(rng.uniform(-0.8, 0.8))
        heading = wrap_angle(facing + float(rng.uniform(-0.6, 0.6)))
        pose = Pose2D(mx - distance * ux - lateral * uy, my - distance * uy + lateral * ux, heading)
        return StartState(pose, 0.0, 0.0, (crate_default,))

    document_bounds = Rect(x_min=outer.x_min, x_max=outer.x_max, y_min=outer.y_min, y_max=outer.y_max + depth)
    return WorldSpec(
        name="docking",
        mjcf=document("docking", robot, document_bounds, boxes, [crate], timestep, camera_size),
        bounds=inner,
        starts=STARTS,
        default_start="random",
        movable_objects=("crate",),
        sample_start=sample,
        site_map=site_map,
    )
