"""MJCF of an RWI B21-like robot: a differential-drive cylinder with a pan-tilt camera turret.

The robot of the 2002 paper (Section 7) is an RWI B21 with a monochrome CCD camera on a pan-tilt
platform; the 1997 paper docks with a ring of 24 ultrasonic sensors. This module writes that robot
as MJCF fragments (defaults, body tree, actuators, sensors) that a world document includes.

Conventions (SI units, angles in radians unless a name says ``_deg``):

* Base frame: origin on the floor under the base's axis, +x forward, +y left, +z up.
* Wheels: a driven wheel on each side (left at +y), velocity servos on the wheel hinges; wheel
  angles grow when the wheel rolls the robot forward. The wheels sit on the base's diameter, so
  the base turns on the spot. A passive ball caster in front carries about a third of the weight
  (the centre of mass is ahead of the axle); a rear ball caster 1 cm off the floor stops the base
  tipping back.
* Pan: rotation about the base's +z; positive pan turns the camera to the robot's left
  (counter-clockwise seen from above). Range about +-170 deg.
* Tilt: positive tilt raises the camera's optical axis (looks up). Range +-45 deg.
* Camera: looks along the tilt body's +x; image x to the right, image y down. ``fovy`` is the
  vertical field of view; pixels are square, so the horizontal field of view follows the aspect.
* Sonar ring: 24 rangefinders on the base's skin, sensor ``i`` points at ``i * 15`` deg
  counter-clockwise from the base's forward axis (0 = forward, 6 = left, 12 = back, 18 = right).
  Each measures from the skin (radius ``base_radius``) outwards, so range + ``base_radius`` is
  the distance from the robot's axis.
* Bumper: a ring just outside and below the skin; its touch zone only sees contacts of the ring.

The dimensions and limits that skills share with the simulator (radii, wheels, sonar count,
speed, joint and sensing limits) come from the robot's description, ``schemas.robot_description``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from schemas.robot_description import load_robot_description

_B21 = load_robot_description("b21")

# Names of the robot's MJCF elements; the world reads joints, sensors and the camera by them.
BASE_BODY = "robot_base"
ROOT_JOINT = "robot_root"
LEFT_WHEEL_JOINT = "robot_wheel_left"
RIGHT_WHEEL_JOINT = "robot_wheel_right"
PAN_JOINT = "robot_pan"
TILT_JOINT = "robot_tilt"
LEFT_WHEEL_ACTUATOR = "robot_wheel_left_servo"
RIGHT_WHEEL_ACTUATOR = "robot_wheel_right_servo"
PAN_ACTUATOR = "robot_pan_servo"
TILT_ACTUATOR = "robot_tilt_servo"
CAMERA = "robot_camera"
BUMPER_SENSOR = "robot_bumper"
PAN_POS_SENSOR = "robot_pan_pos"
PAN_VEL_SENSOR = "robot_pan_vel"
TILT_POS_SENSOR = "robot_tilt_pos"
TILT_VEL_SENSOR = "robot_tilt_vel"
LEFT_WHEEL_POS_SENSOR = "robot_wheel_left_pos"
LEFT_WHEEL_VEL_SENSOR = "robot_wheel_left_vel"
RIGHT_WHEEL_POS_SENSOR = "robot_wheel_right_pos"
RIGHT_WHEEL_VEL_SENSOR = "robot_wheel_right_vel"

# Collision bitmasks: robot geoms touch the world but never each other.
ROBOT_CONTYPE = 2
ROBOT_CONAFFINITY = 1
WORLD_CONTYPE = 1
WORLD_CONAFFINITY = 2


def sonar_sensor_name(index: int) -> str:
    return f"robot_sonar_{index:02d}"


@dataclass(frozen=True)
class RobotGeometry:
    """Dimensions (m) and masses (kg) of the B21-like robot."""

    base_radius: float = _B21.base_radius
    base_top_height: float = 0.95
    base_bottom_clearance: float = 0.07
    base_mass: float = 80.0
    wheel_radius: float = _B21.wheel_radius
    wheel_track: float = _B21.wheel_track  # distance between the two wheel contact points
    wheel_mass: float = 2.0
    caster_radius: float = 0.04
    caster_offset: float = 0.18  # casters sit this far ahead of and behind the wheel axle
    caster_mass: float = 0.1
    anti_tip_clearance: float = 0.01
    # Centre of mass ahead of the wheel axle, so that the front caster carries a fixed share, and
    # low (batteries), so that the base does not tip back below about 2.4 m/s^2 of acceleration.
    com_ahead_of_axle: float = 0.06
    com_height: float = 0.25
    bumper_radius: float = _B21.bumper_radius
    bumper_bottom: float = 0.06
    bumper_top: float = 0.20
    sonar_count: int = _B21.sonar_count
    sonar_height: float = 0.55
    pan_height: float = 0.95  # pan axis base, on the base's top
    tilt_above_pan: float = 0.12  # tilt axis height above the pan base
    camera_ahead_of_tilt: float = 0.05  # optical centre ahead of the tilt axis

    @property
    def sonar_spacing(self) -> float:
        return 2.0 * math.pi / self.sonar_count


@dataclass(frozen=True)
class RobotLimits:
    """Command and sensing limits; commands beyond them are refused, never clipped."""

    max_linear_speed: float = _B21.max_linear_speed  # m/s, |v|
    max_angular_speed: float = _B21.max_angular_speed  # rad/s, |omega|
    pan_min: float = _B21.pan_min
    pan_max: float = _B21.pan_max
    tilt_min: float = _B21.tilt_min
    tilt_max: float = _B21.tilt_max
    max_pan_rate: float = _B21.max_pan_rate  # rad/s, |pan rate|
    max_tilt_rate: float = _B21.max_tilt_rate  # rad/s, |tilt rate|
    sonar_max_range: float = _B21.sonar_max_range  # m; also the reading when no echo returns
    camera_fovy_deg: float = _B21.camera_fovy_deg  # vertical field of view
    wheel_radius: float = _B21.wheel_radius
    wheel_track: float = _B21.wheel_track

    @property
    def max_wheel_speed(self) -> float:
        """Wheel rate (rad/s) that full linear plus full angular speed needs."""
        rim_speed = self.max_linear_speed + self.max_angular_speed * self.wheel_track / 2.0
        return rim_speed / self.wheel_radius


@dataclass(frozen=True)
class RobotDrive:
    """Servo gains and torque limits: they set how fast commands are reached."""

    wheel_kv: float = 10.0  # N m per rad/s of wheel speed error
    wheel_torque_limit: float = 8.0  # N m: about 1.8 m/s^2, short of tipping the base back
    turret_kv: float = 2.0
    turret_torque_limit: float = 5.0
    wheel_friction: float = 1.0
    # Ball casters roll freely in any direction; sliding casters chatter on MuJoCo's soft contacts.
    caster_damping: float = 0.0005  # N m per rad/s: the casters' small rolling resistance


@dataclass(frozen=True)
class RobotMJCF:
    """MJCF fragments of the robot, to be placed in a world document's sections."""

    default: str
    worldbody: str
    actuator: str
    sensor: str


def _f(value: float) -> str:
    return f"{value:.9g}"


def _vec(*values: float) -> str:
    return " ".join(_f(v) for v in values)


def build_robot_mjcf(
    geometry: RobotGeometry = RobotGeometry(),
    limits: RobotLimits = RobotLimits(),
    drive: RobotDrive = RobotDrive(),
) -> RobotMJCF:
    """Returns the robot's MJCF fragments; the base starts at the world origin, facing +x."""
    if limits.wheel_radius != geometry.wheel_radius or limits.wheel_track != geometry.wheel_track:
        raise ValueError(
            "limits.wheel_radius/wheel_track must equal geometry.wheel_radius/wheel_track "
            f"(got {limits.wheel_radius}/{limits.wheel_track} vs "
            f"{geometry.wheel_radius}/{geometry.wheel_track}); build both from the same values"
        )
    g = geometry
    shell_half = (g.base_top_height - g.base_bottom_clearance) / 2.0
    shell_z = g.base_bottom_clearance + shell_half
    bumper_half = (g.bumper_top - g.bumper_bottom) / 2.0
    bumper_z = g.bumper_bottom + bumper_half
    # Inertia of a solid cylinder of the shell's size (the mass sits at the centre of mass above).
    height = g.base_top_height
    ixx = g.base_mass * (3.0 * g.base_radius**2 + height**2) / 12.0
    izz = g.base_mass * g.base_radius**2 / 2.0

    default = f"""
    <default class="robot">
      <geom contype="{ROBOT_CONTYPE}" conaffinity="{ROBOT_CONAFFINITY}" condim="3" mass="0"
            rgba="0.25 0.25 0.27 1"/>
      <joint damping="0.01" armature="0.01"/>
      <site group="4" rgba="0.2 0.8 0.2 1"/>
      <default class="robot_visual">
        <geom contype="0" conaffinity="0" group="1"/>
      </default>
    </default>"""

    sonar_sites = []
    for i in range(g.sonar_count):
        angle = i * g.sonar_spacing
        c, s = math.cos(angle), math.sin(angle)
        sonar_sites.append(
            f'<site name="{sonar_sensor_name(i)}" type="sphere" size="0.012" '
            f'pos="{_vec(g.base_radius * c, g.base_radius * s, g.sonar_height)}" '
            f'zaxis="{_vec(c, s, 0.0)}"/>'
        )
    sonar_xml = "\n        ".join(sonar_sites)

    wheel_offset = g.wheel_track / 2.0
    # Four contacts on a rigid plane leave the load split undetermined (the wheels can end up
    # carrying nothing and slip), so only the front caster is loaded; the rear one is an anti-tip
    # caster a little off the floor.
    casters = []
    for label, x, lift in (("front", g.caster_offset, 0.0), ("rear", -g.caster_offset, g.anti_tip_clearance)):
        casters.append(f"""
      <body name="robot_caster_{label}_body" pos="{_vec(x, 0, g.caster_radius + lift)}">
        <joint name="robot_caster_{label}_ball" type="ball" damping="{_f(drive.caster_damping)}"
               armature="0.0001"/>
        <geom name="robot_caster_{label}" type="sphere" size="{_f(g.caster_radius)}"
              mass="{_f(g.caster_mass)}"/>
      </body>""")
    casters_xml = "".join(casters)
    inertial = (f'pos="{_vec(g.com_ahead_of_axle, 0, g.com_height)}" mass="{_f(g.base_mass)}" '
                f'diaginertia="{_vec(ixx, ixx, izz)}"')
    worldbody = f"""
    <body name="{BASE_BODY}" childclass="robot" pos="0 0 0">
      <freejoint name="{ROOT_JOINT}"/>
      <inertial {inertial}/>
      <geom name="robot_shell" type="cylinder" size="{_vec(g.base_radius, shell_half)}"
            pos="{_vec(0, 0, shell_z)}"/>
      <geom name="robot_top" class="robot_visual" type="cylinder"
            size="{_vec(g.base_radius - 0.01, 0.005)}" pos="{_vec(0, 0, g.base_top_height)}"
            rgba="0.55 0.55 0.58 1"/>
      <geom name="robot_heading_mark" class="robot_visual" type="box" size="0.04 0.02 0.006"
            pos="{_vec(g.base_radius - 0.05, 0, g.base_top_height + 0.002)}" rgba="0.95 0.95 0.95 1"/>
{casters_xml}
        {sonar_xml}
      <body name="robot_bumper_ring">
        <geom name="robot_bumper_ring" type="cylinder" size="{_vec(g.bumper_radius, bumper_half)}"
              pos="{_vec(0, 0, bumper_z)}" rgba="0.08 0.08 0.08 1"/>
        <site name="robot_bumper_zone" type="cylinder"
              size="{_vec(g.bumper_radius + 0.015, bumper_half + 0.015)}" pos="{_vec(0, 0, bumper_z)}"/>
      </body>
      <body name="robot_wheel_left_body" pos="{_vec(0, wheel_offset, g.wheel_radius)}">
        <joint name="{LEFT_WHEEL_JOINT}" type="hinge" axis="0 1 0"/>
        <geom name="robot_wheel_left_tread" type="sphere" size="{_f(g.wheel_radius)}"
              mass="{_f(g.wheel_mass)}" friction="{_vec(drive.wheel_friction, 0.005, 0.0001)}"/>
        <geom class="robot_visual" type="cylinder" size="{_vec(g.wheel_radius, 0.02)}"
              euler="1.5707963 0 0" rgba="0.05 0.05 0.05 1"/>
      </body>
      <body name="robot_wheel_right_body" pos="{_vec(0, -wheel_offset, g.wheel_radius)}">
        <joint name="{RIGHT_WHEEL_JOINT}" type="hinge" axis="0 1 0"/>
        <geom name="robot_wheel_right_tread" type="sphere" size="{_f(g.wheel_radius)}"
              mass="{_f(g.wheel_mass)}" friction="{_vec(drive.wheel_friction, 0.005, 0.0001)}"/>
        <geom class="robot_visual" type="cylinder" size="{_vec(g.wheel_radius, 0.02)}"
              euler="1.5707963 0 0" rgba="0.05 0.05 0.05 1"/>
      </body>
      <body name="robot_pan_body" pos="{_vec(0, 0, g.pan_height)}">
        <joint name="{PAN_JOINT}" type="hinge" axis="0 0 1"
               range="{_vec(limits.pan_min, limits.pan_max)}" limited="true"/>
        <geom name="robot_pan_housing" type="cylinder" size="0.06 0.04" pos="0 0 0.04"
              mass="1.0" rgba="0.15 0.15 0.16 1"/>
        <geom class="robot_visual" type="box" size="0.02 0.07 0.04" pos="0 0 0.1"
              rgba="0.15 0.15 0.16 1"/>
        <body name="robot_tilt_body" pos="{_vec(0, 0, g.tilt_above_pan)}">
          <joint name="{TILT_JOINT}" type="hinge" axis="0 -1 0"
                 range="{_vec(limits.tilt_min, limits.tilt_max)}" limited="true"/>
          <geom name="robot_camera_housing" type="box" size="0.035 0.045 0.03"
                pos="{_vec(g.camera_ahead_of_tilt - 0.045, 0, 0)}" mass="0.5"
                rgba="0.1 0.1 0.1 1"/>
          <camera name="{CAMERA}" pos="{_vec(g.camera_ahead_of_tilt, 0, 0)}"
                  xyaxes="0 -1 0 0 0 1" fovy="{_f(limits.camera_fovy_deg)}"/>
        </body>
      </body>
    </body>"""

    max_wheel = limits.max_wheel_speed
    actuator = f"""
    <velocity name="{LEFT_WHEEL_ACTUATOR}" joint="{LEFT_WHEEL_JOINT}" kv="{_f(drive.wheel_kv)}"
              ctrlrange="{_vec(-max_wheel, max_wheel)}"
              forcerange="{_vec(-drive.wheel_torque_limit, drive.wheel_torque_limit)}"/>
    <velocity name="{RIGHT_WHEEL_ACTUATOR}" joint="{RIGHT_WHEEL_JOINT}" kv="{_f(drive.wheel_kv)}"
              ctrlrange="{_vec(-max_wheel, max_wheel)}"
              forcerange="{_vec(-drive.wheel_torque_limit, drive.wheel_torque_limit)}"/>
    <velocity name="{PAN_ACTUATOR}" joint="{PAN_JOINT}" kv="{_f(drive.turret_kv)}"
              ctrlrange="{_vec(-limits.max_pan_rate, limits.max_pan_rate)}"
              forcerange="{_vec(-drive.turret_torque_limit, drive.turret_torque_limit)}"/>
    <velocity name="{TILT_ACTUATOR}" joint="{TILT_JOINT}" kv="{_f(drive.turret_kv)}"
              ctrlrange="{_vec(-limits.max_tilt_rate, limits.max_tilt_rate)}"
              forcerange="{_vec(-drive.turret_torque_limit, drive.turret_torque_limit)}"/>"""

    sonar_sensors = "\n    ".join(
        f'<rangefinder name="{sonar_sensor_name(i)}" site="{sonar_sensor_name(i)}"/>'
        for i in range(g.sonar_count)
    )
    sensor = f"""
    <jointpos name="{PAN_POS_SENSOR}" joint="{PAN_JOINT}"/>
    <jointvel name="{PAN_VEL_SENSOR}" joint="{PAN_JOINT}"/>
    <jointpos name="{TILT_POS_SENSOR}" joint="{TILT_JOINT}"/>
    <jointvel name="{TILT_VEL_SENSOR}" joint="{TILT_JOINT}"/>
    <jointpos name="{LEFT_WHEEL_POS_SENSOR}" joint="{LEFT_WHEEL_JOINT}"/>
    <jointvel name="{LEFT_WHEEL_VEL_SENSOR}" joint="{LEFT_WHEEL_JOINT}"/>
    <jointpos name="{RIGHT_WHEEL_POS_SENSOR}" joint="{RIGHT_WHEEL_JOINT}"/>
    <jointvel name="{RIGHT_WHEEL_VEL_SENSOR}" joint="{RIGHT_WHEEL_JOINT}"/>
    <touch name="{BUMPER_SENSOR}" site="robot_bumper_zone"/>
    {sonar_sensors}"""

    return RobotMJCF(default=default, worldbody=worldbody, actuator=actuator, sensor=sensor)
