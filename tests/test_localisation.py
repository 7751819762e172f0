"""The pose correction at doors from the sonars (``skills.localisation``): its pure geometry."""

from __future__ import annotations

import math

import numpy as np

from ad_arch.geometry import compose
from schemas.maps import load_site_map
from schemas.robot import Pose2D
from simulator.robot import RobotGeometry
from simulator.worlds.geometry import site_boxes
from skills.localisation import SonarRing, cast_rays, map_walls, match_pose, origin_for, wall_boxes

RING = SonarRing.evenly_spaced(24, 0.26, 5.0)


def test_a_ray_meets_the_near_face_of_the_first_box() -> None:
    boxes = np.array([[1.0, 2.0, -0.5, 0.5], [3.0, 4.0, -0.5, 0.5], [-0.5, 0.5, 2.0, 2.2]])
    hits = cast_rays(0.0, 0.0, np.array([0.0, math.pi / 2, math.pi, math.atan2(0.5, 1.0)]), boxes)
    assert hits.distance[0] == 1.0 and hits.x_face[0]
    assert math.isclose(hits.distance[1], 2.0) and not hits.x_face[1]
    assert hits.distance[2] == math.inf
    assert math.isclose(hits.distance[3], math.hypot(1.0, 0.5))


def test_the_walls_are_the_simulators_walls() -> None:
    site_map = load_site_map("rooms")
    simulated = sorted(
        (round(b.x - b.hx, 6), round(b.x + b.hx, 6), round(b.y - b.hy, 6), round(b.y + b.hy, 6))
        for b in site_boxes(site_map, RobotGeometry()) if not b.name.startswith("dock_recess"))
    ours = sorted(tuple(round(float(v), 6) for v in box) for box in wall_boxes(site_map))
    assert ours == simulated


def test_a_pose_38_cm_off_at_a_door_is_brought_back_from_the_readings() -> None:
    walls = map_walls("rooms")
    truth = (4.0 - 0.7, 3.0, 0.02)  # 0.7 m before the 0.9 m door of room 3, facing it
    readings = RING.predict(truth, walls) + np.random.default_rng(3).normal(0.0, 0.01, 24)
    for odometry in [(truth[0], truth[1] + 0.38, truth[2]), (truth[0] + 0.2, truth[1] - 0.3, truth[2] - 0.1)]:
        match = match_pose(odometry, readings, RING, walls)
        assert match is not None
        assert math.hypot(match.pose[0] - truth[0], match.pose[1] - truth[1]) < 0.02
        assert abs(match.pose[2] - truth[2]) < 0.01
        assert match.echoes_used >= 12


def test_what_the_walls_do_not_constrain_stays_at_the_odometry_pose() -> None:
    # A long straight corridor: its walls fix the position across it and the heading, not the
    # position along it, which rests on the prior (the odometry pose).
    walls = np.array([[-20.0, 20.0, 0.95, 1.05], [-20.0, 20.0, -1.05, -0.95]])
    truth = (0.0, 0.1, 0.05)
    readings = RING.predict(truth, walls)
    match = match_pose((0.3, -0.1, 0.0), readings, RING, walls)
    assert match is not None
    assert abs(match.pose[1] - truth[1]) < 0.01 and abs(match.pose[2] - truth[2]) < 0.005
    assert abs(match.pose[0] - 0.3) < 0.05
    assert match.std[1] < 0.02 < 0.2 < match.std[0]


def test_no_match_without_enough_echoes_that_agree_with_the_map() -> None:
    walls = map_walls("rooms")
    assert match_pose((0.0, -4.0, 0.0), np.full(24, RING.max_range), RING, walls) is None
    assert match_pose((0.0, -4.0, 0.0), np.full(24, 0.05), RING, walls) is None


def test_the_origin_for_a_corrected_pose_puts_the_odometry_there() -> None:
    odometry = (2.0, -1.0, 0.7)
    corrected = (1.2, 3.4, -2.5)
    x, y, theta = origin_for(corrected, odometry)
    again = compose(Pose2D(x=x, y=y, theta=theta), Pose2D(x=odometry[0], y=odometry[1], theta=odometry[2]))
    assert np.allclose(again, corrected)
