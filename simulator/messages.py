"""SimWorld's readings as wire messages (``schemas.robot``), stamped with the published sim time."""

from __future__ import annotations

import math
import time

from schemas.robot import (
    BumperState,
    CameraImage,
    GroundTruth,
    NamedPose,
    Odometry,
    Pose2D,
    RangeScan,
    TurretState,
    WheelEncoders,
)
from schemas.sim import SimLimits
from simulator.world import SimWorld


def camera_image(world: SimWorld, stamp: float, frame: int) -> CameraImage:
    pixels = world.render_camera()
    # The renderer makes a new array per frame: the frame takes it rather than a copy.
    return CameraImage.from_array(pixels, stamp=stamp, frame=frame, render_stamp=time.time(), copy=False)


def turret_state(world: SimWorld, stamp: float) -> TurretState:
    r = world.turret()
    return TurretState(stamp=stamp, pan=r.pan, tilt=r.tilt, pan_rate=r.pan_velocity, tilt_rate=r.tilt_velocity)


def wheel_encoders(world: SimWorld, stamp: float) -> WheelEncoders:
    r = world.wheels()
    return WheelEncoders(stamp=stamp, left=r.left_angle, right=r.right_angle,
                         left_rate=r.left_velocity, right_rate=r.right_velocity)


def odometry(world: SimWorld, stamp: float) -> Odometry:
    r = world.odometry()
    return Odometry(stamp=stamp, x=r.x, y=r.y, theta=r.theta, v=r.v, omega=r.omega)


def range_scan(world: SimWorld, stamp: float) -> RangeScan:
    ranges = world.ranges()
    return RangeScan(stamp=stamp, angle_min=0.0, angle_increment=2.0 * math.pi / len(ranges),
                     min_range=0.0, max_range=world.limits.sonar_max_range, ranges=ranges.tolist())


def bumper_state(world: SimWorld, stamp: float) -> BumperState:
    return BumperState(stamp=stamp, pressed=world.bumper())


def ground_truth(world: SimWorld, stamp: float) -> GroundTruth:
    t = world.truth()
    return GroundTruth(
        stamp=stamp,
        robot=Pose2D(x=t.robot.x, y=t.robot.y, theta=t.robot.theta),
        objects=[NamedPose(name=o.name, x=o.x, y=o.y, z=o.z) for o in t.objects],
    )


def sim_limits(world: SimWorld) -> SimLimits:
    lim = world.limits
    return SimLimits(
        max_linear_speed=lim.max_linear_speed, max_angular_speed=lim.max_angular_speed,
        max_wheel_speed=lim.max_wheel_speed, pan_min=lim.pan_min, pan_max=lim.pan_max,
        tilt_min=lim.tilt_min, tilt_max=lim.tilt_max, max_pan_rate=lim.max_pan_rate,
        max_tilt_rate=lim.max_tilt_rate, sonar_count=world.geometry.sonar_count,
        sonar_max_range=lim.sonar_max_range, camera_fovy_deg=lim.camera_fovy_deg,
        wheel_radius=lim.wheel_radius, wheel_track=lim.wheel_track,
    )
