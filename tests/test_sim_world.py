"""The MuJoCo simulator without middleware: real physics, real rendering (headless EGL)."""

from __future__ import annotations

import math
import os
from collections.abc import Callable, Iterator
from typing import Any

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np
import pytest

from ad_arch.errors import UnknownSensor
from schemas.maps import EdgeSkill, PlaceKind
from simulator.sensors import SENSORS, SensorSampler
from simulator.world import OdometryErrorModel, SimConfig, SimWorld
from simulator.worlds import Pose2D

# Wheel torque limits the base to about 1.8 m/s^2, so reaching 0.5 m/s takes ~0.28 s and costs
# ~0.07 m against an instantaneous start; after spin-up the servos hold the commanded speed.
SPIN_UP_S = 0.5
STEADY_DISPLACEMENT_TOLERANCE = 0.01  # m over 1 s at steady 0.5 m/s
ODOMETRY_POSITION_TOLERANCE = 0.02  # m after 1 s, with the default (seeded) odometry errors
ODOMETRY_HEADING_TOLERANCE = 0.03  # rad after 1 s
PIXEL_TOLERANCE = 1.5  # px between the red blob's centroid and the expected pixel


def steps_for(world: SimWorld, seconds: float) -> int:
    return round(seconds / world.config.timestep)


def red_centroid(image: np.ndarray) -> tuple[float, float] | None:
    """Centroid of saturated red pixels, relative to the image centre (x right, y down)."""
    rgb = image.astype(np.int32)
    r, g, b = rgb[..., 0], rgb[..., 1], rgb[..., 2]
    mask = (r > 40) & (g < 0.3 * r) & (b < 0.3 * r)
    rows, cols = np.nonzero(mask)
    if cols.size == 0:
        return None
    height, width = mask.shape
    return (float(cols.mean()) + 0.5 - width / 2.0, float(rows.mean()) + 0.5 - height / 2.0)


@pytest.fixture
def approach_world() -> Iterator[SimWorld]:
    with SimWorld(SimConfig(world="visual_target", start="approach", seed=7)) as world:
        yield world


def test_driving_forward_matches_command_and_odometry(approach_world: SimWorld) -> None:
    world = approach_world
    world.set_base_velocity(0.5, 0.0)
    world.step(steps_for(world, 1.0))
    from_rest = world.truth()
    odometry = world.odometry()
    # The acceleration transient is all that separates this from 0.5 m.
    assert 0.40 < from_rest.robot.x < 0.47
    assert abs(from_rest.robot.y) < 1e-3 and abs(from_rest.robot.theta) < 1e-3
    # approach starts at the world origin facing +x, so odometry and truth share a frame.
    assert math.hypot(odometry.x - from_rest.robot.x, odometry.y - from_rest.robot.y) < ODOMETRY_POSITION_TOLERANCE
    assert abs(odometry.theta - from_rest.robot.theta) < ODOMETRY_HEADING_TOLERANCE

    world.reset()
    world.set_base_velocity(0.5, 0.0)
    world.step(steps_for(world, SPIN_UP_S))
    before = world.truth()
    world.step(steps_for(world, 1.0))
    after = world.truth()
    assert after.robot.x - before.robot.x == pytest.approx(0.5, abs=STEADY_DISPLACEMENT_TOLERANCE)
    assert after.v == pytest.approx(0.5, abs=0.01)


def test_turning_gives_the_expected_heading(approach_world: SimWorld) -> None:
    world = approach_world
    world.set_base_velocity(0.0, 1.0)
    world.step(steps_for(world, 1.0))
    truth = world.truth()
    assert 0.90 < truth.robot.theta < 1.0
    assert math.hypot(truth.robot.x, truth.robot.y) < 0.01  # turns on the spot
    assert abs(world.odometry().theta - truth.robot.theta) < ODOMETRY_HEADING_TOLERANCE

    world.step(steps_for(world, 1.0))
    later = world.truth()
    turned = (later.robot.theta - truth.robot.theta) % (2 * math.pi)
    assert turned == pytest.approx(1.0, abs=0.02)
    assert later.omega == pytest.approx(1.0, abs=0.01)


@pytest.mark.parametrize("size", [(320, 240), (160, 120)])
def test_paper_start_shows_target_at_the_papers_pixel(size: tuple[int, int]) -> None:
    width, height = size
    expected = (243.0 * width / 640.0, 82.0 * height / 480.0)
    with SimWorld(SimConfig(start="paper", camera_width=width, camera_height=height)) as world:
        target = world.truth().object("target")
        projected = world.pixel_of((target.x, target.y, target.z))
        assert projected == pytest.approx(expected, abs=1e-6)
        image = world.render_camera()
        assert image.shape == (height, width, 3) and image.dtype == np.uint8
        centroid = red_centroid(image)
        assert centroid is not None
        assert centroid == pytest.approx(expected, abs=PIXEL_TOLERANCE)


def test_orientation_start_centres_target_with_body_off_the_turret() -> None:
    with SimWorld(SimConfig(start="orientation")) as world:
        truth = world.truth()
        assert world.turret().pan == pytest.approx(0.61)
        assert truth.robot.theta - truth.pan_world == pytest.approx(-0.61, abs=1e-9)
        centroid = red_centroid(world.render_camera())
        assert centroid is not None and centroid == pytest.approx((0.0, 0.0), abs=PIXEL_TOLERANCE)


def test_random_starts_put_the_target_in_view_and_depend_on_the_seed() -> None:
    with SimWorld(SimConfig(seed=0)) as world:
        poses = set()
        for seed in range(4):
            world.reset(seed=seed)
            truth = world.truth()
            target = truth.object("target")
            assert world.pixel_of((target.x, target.y, target.z)) is not None
            assert red_centroid(world.render_camera()) is not None
            poses.add((truth.robot.x, truth.robot.y, truth.robot.theta))
        assert len(poses) == 4


def _drive_sequence(world: SimWorld) -> None:
    world.set_base_velocity(0.4, 0.3)
    world.set_turret_velocity(0.5, -0.2)
    world.step(300)
    world.set_base_velocity(-0.2, -1.0)
    world.step(200)


def test_same_seed_reproduces_and_different_seeds_differ() -> None:
    with SimWorld(SimConfig(seed=11)) as first, SimWorld(SimConfig(seed=11)) as second:
        _drive_sequence(first)
        # Readings and images taken in between must not change the trajectory.
        second.set_base_velocity(0.4, 0.3)
        second.set_turret_velocity(0.5, -0.2)
        for _ in range(300):
            second.step(1)
            second.ranges()
        second.render_camera()
        second.set_base_velocity(-0.2, -1.0)
        second.step(200)
        assert first.truth() == second.truth()
        assert first.odometry() == second.odometry()
        assert np.array_equal(first.ranges(), second.ranges())

        end_state = first.truth()
        first.reset()
        _drive_sequence(first)
        assert first.truth() == end_state

        first.reset(seed=12)
        _drive_sequence(first)
        assert first.truth() != end_state
        assert first.odometry() != second.odometry()


def test_odometry_drift_comes_from_the_seed_and_starts_at_zero() -> None:
    exact = OdometryErrorModel(wheel_radius_std=0.0, wheel_track_std=0.0, travel_noise=0.0)
    with SimWorld(SimConfig(start="approach", seed=1)) as drifting, SimWorld(
        SimConfig(start="approach", seed=1, odometry_error=exact)
    ) as ideal:
        assert (drifting.odometry().x, drifting.odometry().y, drifting.odometry().theta) == (0.0, 0.0, 0.0)
        for world in (drifting, ideal):
            world.set_base_velocity(0.5, 0.5)
            world.step(steps_for(world, 2.0))
        assert drifting.truth() == ideal.truth()  # the errors are in the estimate only
        assert drifting.odometry() != ideal.odometry()


def test_forward_sonar_reads_the_distance_to_the_wall() -> None:
    config = SimConfig(start="approach", sonar_noise_std=0.0)
    with SimWorld(config) as world, SimWorld(SimConfig(start="approach")) as noisy:
        east_wall_face = 4.0 - 0.05
        for w in (world, noisy):
            w.place_robot(2.0, 0.0, 0.0)
            w.step(10)
        expected = east_wall_face - 2.0 - world.geometry.base_radius
        ranges = world.ranges()
        assert ranges.shape == (24,)
        assert ranges[0] == pytest.approx(expected, abs=0.005)
        assert noisy.ranges()[0] == pytest.approx(expected, abs=0.04)
        # Backwards the west wall is 5.7 m away: beyond range, so no echo.
        assert ranges[12] == world.limits.sonar_max_range
        # Sensor 18 looks right (-y), where the south wall face is 3.95 m away.
        assert ranges[18] == pytest.approx(3.95 - world.geometry.base_radius, abs=0.005)


def test_bumper_fires_when_driving_into_a_wall() -> None:
    with SimWorld(SimConfig(start="approach")) as world:
        world.place_robot(2.5, -2.0, 0.0)
        world.step(10)
        assert not world.bumper()
        world.set_base_velocity(0.5, 0.0)
        bumped_at = None
        for _ in range(100):
            world.step(25)
            if world.bumper():
                bumped_at = world.truth().robot.x
                break
        assert bumped_at is not None
        assert bumped_at == pytest.approx(3.95 - world.geometry.bumper_radius, abs=0.02)


def test_turret_stops_at_its_pan_limit() -> None:
    with SimWorld(SimConfig(start="approach")) as world:
        world.set_turret_velocity(world.limits.max_pan_rate, 0.0)
        world.step(steps_for(world, 0.2))
        assert world.turret().pan_velocity == pytest.approx(1.5, abs=0.02)
        world.step(steps_for(world, 2.0))
        reading = world.turret()
        assert reading.pan == pytest.approx(world.limits.pan_max, abs=0.01)
        assert abs(reading.pan_velocity) < 0.01


@pytest.mark.parametrize(
    ("call", "field"),
    [
        (lambda w: w.set_base_velocity(float("nan"), 0.0), "v="),
        (lambda w: w.set_base_velocity(0.0, float("inf")), "omega="),
        (lambda w: w.set_base_velocity(0.81, 0.0), "v="),
        (lambda w: w.set_base_velocity(0.0, -2.1), "omega="),
        (lambda w: w.set_turret_velocity(float("nan"), 0.0), "pan_rate="),
        (lambda w: w.set_turret_velocity(0.0, 1.6), "tilt_rate="),
        (lambda w: w.step(-1), "n="),
        (lambda w: w.render_topdown(0), "size="),
        (lambda w: w.move_object("targte", 0.0, 0.0), "name="),
        (lambda w: w.move_object("target", 40.0, 0.0), "x="),
        (lambda w: w.move_object("target", 0.0, 0.0, float("nan")), "z="),
        (lambda w: w.move_object("target", 0.1, 0.0), "overlap the robot"),
        (lambda w: w.place_robot(3.0, 0.9, 0.0), "overlap"),
        (lambda w: w.place_robot(3.9, 0.0, 0.0), "x="),
        (lambda w: w.pixel_of((0.0, float("nan"), 1.0)), "point="),
        (lambda w: w.reset(start="papr"), "start="),
        (lambda w: w.reset(seed=-1), "seed="),
    ],
)
def test_bad_commands_raise_naming_the_field(
    approach_world: SimWorld, call: Callable[[SimWorld], object], field: str
) -> None:
    with pytest.raises(ValueError, match=field):
        call(approach_world)


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"world": "visual"}, "world="),
        ({"start": "papr"}, "start="),
        ({"seed": -3}, "seed="),
        ({"camera_width": 0}, "camera_width="),
        ({"camera_height": 1.5}, "camera_height="),
        ({"timestep": float("nan")}, "timestep="),
        ({"timestep": 0.05}, "timestep="),
        ({"camera_fovy_deg": 170.0}, "camera_fovy_deg="),
        ({"sonar_noise_std": -0.1}, "sonar_noise_std="),
    ],
)
def test_bad_config_raises_naming_the_field(kwargs: dict[str, Any], field: str) -> None:
    with pytest.raises(ValueError, match=field):
        SimConfig(**kwargs)


def test_unknown_world_suggests_the_closest_name() -> None:
    with pytest.raises(ValueError, match="visual_target"):
        SimConfig(world="visual_targt")


def test_move_object_and_pixel_of(approach_world: SimWorld) -> None:
    world = approach_world
    height = world.truth().object("target").z
    world.move_object("target", 2.0, -0.5)
    moved = world.truth().object("target")
    assert (moved.x, moved.y, moved.z) == (2.0, -0.5, height)
    px = world.pixel_of((moved.x, moved.y, moved.z))
    assert px is not None and px[0] > 0  # to the right of the image centre
    assert world.pixel_of((-3.0, 0.0, 1.0)) is None  # behind the camera
    centroid = red_centroid(world.render_camera())
    assert centroid is not None and centroid == pytest.approx(px, abs=PIXEL_TOLERANCE)


def test_docking_world_loads_and_the_recess_leads_to_the_dock() -> None:
    with SimWorld(SimConfig(world="docking", start="front")) as world:
        dock = world.spec.dock
        assert dock is not None and not world.is_docked()
        assert world.render_topdown(200).shape == (200, 200, 3)
        world.set_base_velocity(0.3, 0.0)
        for _ in range(1000):
            world.step(10)
            if world.truth().robot.y >= dock.pose.y - 0.02:
                break
        world.set_base_velocity(0.0, 0.0)
        world.step(steps_for(world, 0.5))
        assert world.is_docked()
        ranges = world.ranges()
        side_gap = dock.recess_width / 2.0 - world.geometry.base_radius
        assert ranges[6] == pytest.approx(side_gap, abs=0.04)  # left side wall of the recess
        assert ranges[18] == pytest.approx(side_gap, abs=0.04)  # right side wall

        world.reset(start="docked")
        assert world.is_docked()


def test_rooms_world_loads_with_a_connected_graph() -> None:
    with SimWorld(SimConfig(world="rooms")) as world:
        graph = world.spec.graph
        assert graph is not None and graph.is_connected()
        kinds = {p.kind for p in graph.places}
        assert {PlaceKind.ROOM, PlaceKind.DOOR, PlaceKind.DOCK} <= kinds
        assert sum(p.kind is PlaceKind.ROOM for p in graph.places) >= 4
        assert {e.skill for e in graph.edges} == set(EdgeSkill)
        widths = [door.width for door in graph.doors()]
        assert len(set(widths)) == len(widths)
        robot_width = 2.0 * world.geometry.bumper_radius
        assert all(w is not None and w > robot_width for w in widths)
        path = graph.shortest_path("corridor_south", "dock")
        assert path is not None and path[-1] == "dock"
        dock_place = graph.place("dock")
        dock = world.spec.dock
        assert dock is not None and (dock_place.x, dock_place.y) == (dock.pose.x, dock.pose.y)
        # Door centres are openings: the sonar of a robot in the doorway sees no wall ahead there.
        door = graph.place("door_r2_corridor")
        assert door.heading is not None
        world.place_robot(door.x, door.y, door.heading)
        world.step(10)
        assert world.ranges()[0] > 1.0
        assert not world.bumper()
        wall_between_rooms_1_and_2 = (-1.0, -1.0)
        with pytest.raises(ValueError, match="middle_south"):
            world.place_robot(*wall_between_rooms_1_and_2, 0.0)
        assert dock.is_docked(Pose2D(dock.pose.x, dock.pose.y, dock.pose.theta))
        assert not dock.is_docked(Pose2D(dock.pose.x, dock.pose.y, dock.pose.theta + 0.5))


def test_the_sensor_table_samples_each_sensor_as_its_message(approach_world: SimWorld) -> None:
    world = approach_world
    world.step(5)
    sampler = SensorSampler()
    for name, spec in SENSORS.items():
        message = sampler.sample(world, name)
        assert isinstance(message, spec.schema) and message.stamp == world.time, name
    assert sampler.sample(world, "camera", stamp=12.5).frame == 2
    assert [name for name, spec in SENSORS.items() if spec.rendered] == ["camera"]
    with pytest.raises(UnknownSensor, match="no sensor 'lidar'; it has camera, turret"):
        sampler.sample(world, "lidar")
