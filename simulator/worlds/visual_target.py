"""``visual_target``: an 8 x 8 m room centred on the origin with a saturated red ball on a grey pole,
for the watch / orientation / approach skills.

Named starts (``random`` is the default and is randomised by the seed; the others are fixed, the
seed then only changes the odometry's errors and the sonar noise):

* ``random``: robot pose, turret angles and target drawn so that the target is inside the image
  (within 80 % of the half-width and half-height from the centre);
* ``random_anywhere``: target anywhere in the room, seen or not;
* ``paper``: the watch experiment, robot at (-2, 0, 0) with pan and tilt 0 and the target at
  (243 W/640, 82 H/480) px from the centre of a W x H image, 3 m away in plan;
* ``orientation``: turret pan +0.61 rad (turret left of the body), body heading -0.61 rad, so
  body heading minus turret heading is -0.61 rad, with the target centred in the image;
* ``approach``: robot at (0, 0, 0), turret straight, target at (3.0, 0.9), 0.75 m high.
"""

from __future__ import annotations

import math

import numpy as np

from schemas.maps import Rect, load_site_map
from simulator.robot import RobotGeometry, RobotMJCF
from simulator.worlds.geometry import WALL_THICKNESS, site_boxes, wall_extent
from simulator.worlds.mjcf import document, target_object
from simulator.worlds.spec import CameraRays, ObjectPlacement, Pose2D, StartState, WorldSpec
from simulator.worlds.starts import (
    MAX_SAMPLING_ATTEMPTS,
    place_along_ray,
    robot_clear_of,
    sampling_failed,
    scaled_paper_pixel,
)

STARTS = ("random", "random_anywhere", "paper", "orientation", "approach")
ORIENTATION_BODY_TO_TURRET = -0.61  # body heading minus turret heading at the orientation start


def build_visual_target(
    robot: RobotMJCF, geometry: RobotGeometry, timestep: float, camera_size: tuple[int, int]
) -> WorldSpec:
    site_map = load_site_map("visual_target")
    outer = wall_extent(site_map)
    t = WALL_THICKNESS / 2
    inner = Rect(x_min=outer.x_min + t, x_max=outer.x_max - t, y_min=outer.y_min + t, y_max=outer.y_max - t)
    boxes = site_boxes(site_map, geometry)
    target_height_range = (0.25, 1.6)
    robot_margin = geometry.bumper_radius + 0.35
    target_margin = 0.4

    def sample(start: str, rng: np.random.Generator, camera: CameraRays) -> StartState:
        if start == "paper":
            robot_pose = Pose2D(-2.0, 0.0, 0.0)
            x, y, z = place_along_ray(camera, robot_pose, 0.0, 0.0, scaled_paper_pixel(camera.image_size), 3.0)
            return StartState(robot_pose, 0.0, 0.0, (ObjectPlacement("target", x, y, z),))
        if start == "orientation":
            pan = -ORIENTATION_BODY_TO_TURRET
            robot_pose = Pose2D(-2.0, 1.0, ORIENTATION_BODY_TO_TURRET)
            x, y, z = place_along_ray(camera, robot_pose, pan, 0.0, (0.0, 0.0), 3.0)
            return StartState(robot_pose, pan, 0.0, (ObjectPlacement("target", x, y, z),))
        if start == "approach":
            return StartState(Pose2D(0.0, 0.0, 0.0), 0.0, 0.0, (ObjectPlacement("target", 3.0, 0.9, 0.75),))
        robot_area = inner.shrunk(robot_margin)
        target_area = inner.shrunk(target_margin)
        width, height = camera.image_size
        for _ in range(MAX_SAMPLING_ATTEMPTS):
            robot_pose = Pose2D(
                float(rng.uniform(robot_area.x_min, robot_area.x_max)),
                float(rng.uniform(robot_area.y_min, robot_area.y_max)),
                float(rng.uniform(-math.pi, math.pi)),
            )
            pan = float(rng.uniform(-1.5, 1.5))
            tilt = float(rng.uniform(-0.3, 0.3))
            if start == "random":
                pixel = (
                    float(rng.uniform(-0.4, 0.4) * width),
                    float(rng.uniform(-0.4, 0.4) * height),
                )
                x, y, z = place_along_ray(camera, robot_pose, pan, tilt, pixel, float(rng.uniform(1.2, 4.5)))
            else:
                x = float(rng.uniform(target_area.x_min, target_area.x_max))
                y = float(rng.uniform(target_area.y_min, target_area.y_max))
                z = float(rng.uniform(*target_height_range))
            target = ObjectPlacement("target", x, y, z)
            if (
                target_area.contains(x, y)
                and target_height_range[0] <= z <= target_height_range[1]
                and robot_clear_of(robot_pose.x, robot_pose.y, (target,), 1.0)
            ):
                return StartState(robot_pose, pan, tilt, (target,))
        raise sampling_failed("visual_target", start)

    return WorldSpec(
        name="visual_target",
        mjcf=document("visual_target", robot, outer, boxes, [target_object(2.0, 0.0, 0.8)], timestep, camera_size),
        bounds=inner,
        starts=STARTS,
        default_start="random",
        movable_objects=("target",),
        sample_start=sample,
        site_map=site_map,
    )
