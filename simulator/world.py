"""The MuJoCo simulation of the B21-like robot in a world, without any middleware.

One ``SimWorld`` owns one MuJoCo model and data. Commands set actuator set-points, ``step`` advances
the physics, readings are frozen dataclasses of plain floats and numpy arrays. Everything is
deterministic: the same seed and the same command sequence give bit-identical trajectories,
whether or not readings or images are taken in between.

Frames and signs (SI units, radians): world +z up, headings counter-clockwise from world +x.
Base: +x forward, +y left; ``omega > 0`` turns left. Pan > 0 turns the camera left of the body,
tilt > 0 looks up. Image pixels from ``pixel_of`` and the paper: origin at the image centre,
x to the right, y down, in pixel units of the configured image (pixel column ``i`` covers
``[i - W/2, i + 1 - W/2)``). Sonar ``i`` points ``i * 15`` deg counter-clockwise from the base's
forward axis and measures from the base's skin; with no echo within range it reads exactly
``limits.sonar_max_range``.

Odometry integrates the wheel encoders with a model of the robot that is slightly wrong: each
reset draws, from the seed, relative errors of the two wheel radii and of the wheel track, and
every wheel's travel gets random noise whose variance grows with the distance rolled. Its pose
starts at (0, 0, 0) at reset, i.e. it is relative to the start pose. Wheel slip in the physics
(against a wall, in hard acceleration) adds to that drift, as on a real base.
"""

from __future__ import annotations

import math
import numbers
import os
from dataclasses import dataclass, field, replace
from difflib import get_close_matches
from types import TracebackType
from typing import Self

# See simulator/render.py: the GL backend is chosen when mujoco is first imported.
os.environ.setdefault("MUJOCO_GL", "egl")

import mujoco
import numpy as np

from ad_arch.geometry import wrap_angle
from simulator import robot as rb
from simulator.render import RendererPool, check_image_size
from simulator.worlds import (
    WALL_HEIGHT,
    WORLD_STARTS,
    WORLDS,
    Pose2D,
    StartState,
    WorldSpec,
)

BUMPER_FORCE_THRESHOLD = 1.0  # N of normal force on the bumper ring to count as a bump
_OVERLAP_TOLERANCE = 0.002  # m of penetration accepted when placing the robot or an object
MIN_TIMESTEP = 0.0005
MAX_TIMESTEP = 0.005  # above this the wheel servos and contacts lose accuracy
TOPDOWN_CAMERA = "topdown"


def _suggest(value: str, options: tuple[str, ...] | list[str]) -> str:
    close = get_close_matches(value, options, n=1)
    hint = f" Did you mean {close[0]!r}?" if close else ""
    return f"choose one of {sorted(options)}.{hint}"


def _check_real(field_name: str, value: object, low: float, high: float, unit: str) -> float:
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise ValueError(f"{field_name}={value!r}: must be a real number in [{low:g}, {high:g}] {unit}")
    number = float(value)
    if not math.isfinite(number):
        raise ValueError(f"{field_name}={number}: must be finite, in [{low:g}, {high:g}] {unit}")
    if not low <= number <= high:
        raise ValueError(
            f"{field_name}={number:g} {unit} is beyond its limit: use a value in [{low:g}, {high:g}] {unit}"
        )
    return number


def _check_seed(value: object) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or int(value) < 0:
        raise ValueError(f"seed={value!r}: must be a non-negative integer")
    return int(value)


@dataclass(frozen=True)
class OdometryErrorModel:
    """How wrong the odometry's robot model is; set all to 0 for exact dead reckoning.

    ``wheel_radius_std`` and ``wheel_track_std`` are standard deviations of relative (unitless)
    errors drawn once per reset; ``travel_noise`` is the standard deviation of each wheel's travel
    error after rolling 1 m, in m per sqrt(m) (the variance grows linearly with distance).
    """

    wheel_radius_std: float = 0.003
    wheel_track_std: float = 0.01
    travel_noise: float = 0.01

    def __post_init__(self) -> None:
        _check_real("odometry_error.wheel_radius_std", self.wheel_radius_std, 0.0, 0.1, "(relative)")
        _check_real("odometry_error.wheel_track_std", self.wheel_track_std, 0.0, 0.1, "(relative)")
        _check_real("odometry_error.travel_noise", self.travel_noise, 0.0, 0.2, "m/sqrt(m)")


@dataclass(frozen=True)
class SimConfig:
    """What to simulate. ``start=None`` means the world's default start (randomised by ``seed``).

    ``camera_fovy_deg`` is the camera's vertical field of view; the horizontal one follows from
    the image's aspect (square pixels): 57.8 deg at the default 320x240 and 45 deg.
    ``sonar_noise_std`` (m) is Gaussian noise on every echo; no-echo readings stay exact.
    """

    world: str = "visual_target"
    seed: int = 0
    start: str | None = None
    camera_width: int = 320
    camera_height: int = 240
    timestep: float = 0.002
    camera_fovy_deg: float = 45.0
    sonar_noise_std: float = 0.01
    odometry_error: OdometryErrorModel = field(default_factory=OdometryErrorModel)

    def __post_init__(self) -> None:
        if not isinstance(self.world, str) or self.world not in WORLDS:
            raise ValueError(f"world={self.world!r}: unknown world; {_suggest(str(self.world), list(WORLDS))}")
        _check_seed(self.seed)
        if self.start is not None:
            starts = WORLD_STARTS[self.world]
            if not isinstance(self.start, str) or self.start not in starts:
                raise ValueError(
                    f"start={self.start!r}: world {self.world!r} has no such start; "
                    f"{_suggest(str(self.start), list(starts))} (or None for the default)"
                )
        check_image_size("camera_width", self.camera_width)
        check_image_size("camera_height", self.camera_height)
        _check_real("timestep", self.timestep, MIN_TIMESTEP, MAX_TIMESTEP, "s")
        _check_real("camera_fovy_deg", self.camera_fovy_deg, 10.0, 120.0, "deg")
        _check_real("sonar_noise_std", self.sonar_noise_std, 0.0, 0.5, "m")
        if not isinstance(self.odometry_error, OdometryErrorModel):
            raise ValueError(
                f"odometry_error={self.odometry_error!r}: must be an OdometryErrorModel"
            )


@dataclass(frozen=True)
class Command:
    """The set-points in force: base speeds (m/s, rad/s) and turret rates (rad/s)."""

    v: float
    omega: float
    pan_rate: float
    tilt_rate: float


@dataclass(frozen=True)
class TurretReading:
    """Pan-tilt encoders: angles (rad) and rates (rad/s)."""

    time: float
    pan: float
    tilt: float
    pan_velocity: float
    tilt_velocity: float


@dataclass(frozen=True)
class WheelReading:
    """Wheel encoders: accumulated angles (rad, positive rolls forward) and rates (rad/s)."""

    time: float
    left_angle: float
    right_angle: float
    left_velocity: float
    right_velocity: float


@dataclass(frozen=True)
class OdometryReading:
    """Dead-reckoned pose relative to the pose at reset, and the base's speeds as odometry sees them."""

    time: float
    x: float
    y: float
    theta: float
    v: float
    omega: float


@dataclass(frozen=True)
class ObjectPose:
    name: str
    x: float
    y: float
    z: float


@dataclass(frozen=True)
class TruthReading:
    """Ground truth in the world frame: the robot's base pose and speeds, and the movable objects."""

    time: float
    robot: Pose2D
    v: float  # forward speed of the base, m/s
    omega: float  # yaw rate, rad/s
    pan_world: float  # heading of the camera's optical axis in plan view
    objects: tuple[ObjectPose, ...]

    def object(self, name: str) -> ObjectPose:
        for o in self.objects:
            if o.name == name:
                return o
        raise ValueError(f"name={name!r}: no such object; {_suggest(name, [o.name for o in self.objects])}")


class _NormalStream:
    """Standard normals drawn in fixed blocks, so the values do not depend on how steps are batched."""

    _BLOCK = 4096

    def __init__(self, seed: np.random.SeedSequence) -> None:
        self._rng = np.random.Generator(np.random.PCG64(seed))
        self._buffer = self._rng.standard_normal(self._BLOCK)
        self._next = 0

    def draw(self) -> float:
        if self._next == self._BLOCK:
            self._buffer = self._rng.standard_normal(self._BLOCK)
            self._next = 0
        value = float(self._buffer[self._next])
        self._next += 1
        return value


class _Odometry:
    def __init__(
        self,
        geometry: rb.RobotGeometry,
        error: OdometryErrorModel,
        parameter_seed: np.random.SeedSequence,
        noise_seed: np.random.SeedSequence,
        left_angle: float,
        right_angle: float,
    ) -> None:
        draws = np.random.Generator(np.random.PCG64(parameter_seed)).standard_normal(3)
        self.left_radius = geometry.wheel_radius * (1.0 + error.wheel_radius_std * float(draws[0]))
        self.right_radius = geometry.wheel_radius * (1.0 + error.wheel_radius_std * float(draws[1]))
        self.track = geometry.wheel_track * (1.0 + error.wheel_track_std * float(draws[2]))
        self._travel_noise = error.travel_noise
        self._noise = _NormalStream(noise_seed)
        self._left = left_angle
        self._right = right_angle
        self.x = 0.0
        self.y = 0.0
        self.theta = 0.0

    def update(self, left_angle: float, right_angle: float) -> None:
        left = self.left_radius * (left_angle - self._left)
        right = self.right_radius * (right_angle - self._right)
        self._left, self._right = left_angle, right_angle
        if self._travel_noise > 0.0:
            left += self._travel_noise * math.sqrt(abs(left)) * self._noise.draw()
            right += self._travel_noise * math.sqrt(abs(right)) * self._noise.draw()
        distance = (left + right) / 2.0
        turn = (right - left) / self.track
        mid_heading = self.theta + turn / 2.0
        self.x += distance * math.cos(mid_heading)
        self.y += distance * math.sin(mid_heading)
        self.theta += turn


class _StartCamera:
    """Rays of the robot's camera for a candidate start, by forward kinematics of the real model."""

    def __init__(self, world: SimWorld) -> None:
        self._world = world

    @property
    def image_size(self) -> tuple[int, int]:
        return (self._world.config.camera_width, self._world.config.camera_height)

    def ray(
        self, robot: Pose2D, pan: float, tilt: float, pixel: tuple[float, float]
    ) -> tuple[np.ndarray, np.ndarray]:
        world = self._world
        world._pose_robot(StartState(robot, pan, tilt))
        mujoco.mj_kinematics(world._model, world._data)
        mujoco.mj_camlight(world._model, world._data)
        origin = world._data.cam_xpos[world._camera_id].copy()
        rotation = world._data.cam_xmat[world._camera_id].reshape(3, 3)
        focal = world._focal_length()
        local = np.array([pixel[0] / focal, -pixel[1] / focal, -1.0])
        direction = rotation @ local
        return origin, direction / np.linalg.norm(direction)


class SimWorld:
    """A B21-like robot in one of the worlds of ``simulator.worlds``, stepped by the caller.

    Not thread-safe: one thread steps, commands and renders (rendering is a cheap call on a
    persistent renderer, meant to be interleaved with physics in one loop).
    """

    def __init__(self, config: SimConfig) -> None:
        if not isinstance(config, SimConfig):
            raise ValueError(f"config={config!r}: must be a SimConfig")
        self._config = config
        self._geometry = rb.RobotGeometry()
        self._limits = rb.RobotLimits(
            camera_fovy_deg=config.camera_fovy_deg,
            wheel_radius=self._geometry.wheel_radius,
            wheel_track=self._geometry.wheel_track,
        )
        robot_mjcf = rb.build_robot_mjcf(self._geometry, self._limits)
        camera_size = (config.camera_width, config.camera_height)
        self._spec: WorldSpec = WORLDS[config.world](robot_mjcf, self._geometry, config.timestep, camera_size)
        self._model = mujoco.MjModel.from_xml_string(self._spec.mjcf)
        self._data = mujoco.MjData(self._model)
        # Sensors never feed back into the physics, so they are computed only when read.
        self._model.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_SENSOR)
        self._bind_names()
        self._renderers: RendererPool | None = None
        self._synced = False
        self._seed = config.seed
        self._start = config.start if config.start is not None else self._spec.default_start
        self._steps = 0
        self._command = Command(0.0, 0.0, 0.0, 0.0)
        self.reset(config.seed, self._start)

    def _bind_names(self) -> None:
        m = self._model

        def obj_id(kind: mujoco.mjtObj, name: str) -> int:
            index = mujoco.mj_name2id(m, kind, name)
            if index < 0:
                raise RuntimeError(f"the model has no {kind.name} named {name!r}")
            return int(index)

        def joint_qpos(name: str) -> int:
            return int(m.jnt_qposadr[obj_id(mujoco.mjtObj.mjOBJ_JOINT, name)])

        def joint_dof(name: str) -> int:
            return int(m.jnt_dofadr[obj_id(mujoco.mjtObj.mjOBJ_JOINT, name)])

        def sensor(name: str) -> int:
            return int(m.sensor_adr[obj_id(mujoco.mjtObj.mjOBJ_SENSOR, name)])

        def actuator(name: str) -> int:
            return obj_id(mujoco.mjtObj.mjOBJ_ACTUATOR, name)

        self._root_qpos = joint_qpos(rb.ROOT_JOINT)
        self._root_dof = joint_dof(rb.ROOT_JOINT)
        self._left_qpos = joint_qpos(rb.LEFT_WHEEL_JOINT)
        self._right_qpos = joint_qpos(rb.RIGHT_WHEEL_JOINT)
        self._pan_qpos = joint_qpos(rb.PAN_JOINT)
        self._tilt_qpos = joint_qpos(rb.TILT_JOINT)
        self._base_body = obj_id(mujoco.mjtObj.mjOBJ_BODY, rb.BASE_BODY)
        self._camera_id = obj_id(mujoco.mjtObj.mjOBJ_CAMERA, rb.CAMERA)
        self._left_act = actuator(rb.LEFT_WHEEL_ACTUATOR)
        self._right_act = actuator(rb.RIGHT_WHEEL_ACTUATOR)
        self._pan_act = actuator(rb.PAN_ACTUATOR)
        self._tilt_act = actuator(rb.TILT_ACTUATOR)
        self._sensor = {
            name: sensor(name)
            for name in (
                rb.PAN_POS_SENSOR, rb.PAN_VEL_SENSOR, rb.TILT_POS_SENSOR, rb.TILT_VEL_SENSOR,
                rb.LEFT_WHEEL_POS_SENSOR, rb.LEFT_WHEEL_VEL_SENSOR,
                rb.RIGHT_WHEEL_POS_SENSOR, rb.RIGHT_WHEEL_VEL_SENSOR, rb.BUMPER_SENSOR,
            )
        }
        self._sonar_adr = np.array(
            [sensor(rb.sonar_sensor_name(i)) for i in range(self._geometry.sonar_count)], dtype=np.intp
        )
        self._mocap_body = {name: obj_id(mujoco.mjtObj.mjOBJ_BODY, name) for name in self._spec.movable_objects}
        self._mocap = {name: int(m.body_mocapid[body]) for name, body in self._mocap_body.items()}
        self._floor_geom = obj_id(mujoco.mjtObj.mjOBJ_GEOM, "floor")
        # Persistent views into mjData's buffers, which mj_resetData never reallocates.
        self._qpos = self._data.qpos
        self._qvel = self._data.qvel
        self._ctrl = self._data.ctrl

    # ------------------------------------------------------------ properties

    @property
    def config(self) -> SimConfig:
        return self._config

    @property
    def spec(self) -> WorldSpec:
        """The world: bounds, starts, movable objects, dock and connectivity graph."""
        return self._spec

    @property
    def limits(self) -> rb.RobotLimits:
        return self._limits

    @property
    def geometry(self) -> rb.RobotGeometry:
        return self._geometry

    @property
    def time(self) -> float:
        return float(self._data.time)

    @property
    def seed(self) -> int:
        return self._seed

    @property
    def start(self) -> str:
        return self._start

    @property
    def command(self) -> Command:
        return self._command

    # ------------------------------------------------------------ lifecycle

    def reset(self, seed: int | None = None, start: str | None = None) -> None:
        """Restart the episode. ``None`` keeps the seed and the start of the previous reset."""
        new_seed = self._seed if seed is None else _check_seed(seed)
        if start is not None and (not isinstance(start, str) or start not in self._spec.starts):
            raise ValueError(
                f"start={start!r}: world {self._spec.name!r} has no such start; "
                f"{_suggest(str(start), list(self._spec.starts))}"
            )
        self._seed = new_seed
        if start is not None:
            self._start = start
        start_seed, odometry_seed, noise_seed, sonar_seed = np.random.SeedSequence(self._seed).spawn(4)
        mujoco.mj_resetData(self._model, self._data)
        state = self._spec.sample_start(
            self._start, np.random.Generator(np.random.PCG64(start_seed)), _StartCamera(self)
        )
        mujoco.mj_resetData(self._model, self._data)
        self._pose_robot(state)
        for placement in state.objects:
            self._data.mocap_pos[self._mocap[placement.name]] = (placement.x, placement.y, placement.z)
        self._command = Command(0.0, 0.0, 0.0, 0.0)
        self._ctrl[:] = 0.0
        self._steps = 0
        self._sonar_key = int(sonar_seed.generate_state(1)[0])
        self._odometry = _Odometry(
            self._geometry,
            self._config.odometry_error,
            odometry_seed,
            noise_seed,
            float(self._qpos[self._left_qpos]),
            float(self._qpos[self._right_qpos]),
        )
        self._synced = False

    def close(self) -> None:
        if self._renderers is not None:
            self._renderers.close()
            self._renderers = None

    def __enter__(self) -> Self:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        traceback: TracebackType | None,
    ) -> None:
        self.close()

    # ------------------------------------------------------------ commands

    def set_base_velocity(self, v: float, omega: float) -> None:
        """Forward speed ``v`` (m/s) and yaw rate ``omega`` (rad/s, > 0 turns left) of the base."""
        lim = self._limits
        v = _check_real("v", v, -lim.max_linear_speed, lim.max_linear_speed, "m/s")
        omega = _check_real("omega", omega, -lim.max_angular_speed, lim.max_angular_speed, "rad/s")
        half_track = self._geometry.wheel_track / 2.0
        radius = self._geometry.wheel_radius
        self._ctrl[self._left_act] = (v - omega * half_track) / radius
        self._ctrl[self._right_act] = (v + omega * half_track) / radius
        self._command = replace(self._command, v=v, omega=omega)

    def set_turret_velocity(self, pan_rate: float, tilt_rate: float) -> None:
        """Pan and tilt rates (rad/s); the joints stop at their range limits."""
        lim = self._limits
        pan_rate = _check_real("pan_rate", pan_rate, -lim.max_pan_rate, lim.max_pan_rate, "rad/s")
        tilt_rate = _check_real("tilt_rate", tilt_rate, -lim.max_tilt_rate, lim.max_tilt_rate, "rad/s")
        self._ctrl[self._pan_act] = pan_rate
        self._ctrl[self._tilt_act] = tilt_rate
        self._command = replace(self._command, pan_rate=pan_rate, tilt_rate=tilt_rate)

    def step(self, n: int = 1) -> None:
        """Advance the physics by ``n`` timesteps (``n * config.timestep`` seconds)."""
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 0:
            raise ValueError(f"n={n!r}: must be a non-negative integer number of timesteps")
        model, data, qpos, odometry = self._model, self._data, self._qpos, self._odometry
        left, right = self._left_qpos, self._right_qpos
        for _ in range(int(n)):
            mujoco.mj_step(model, data)
            odometry.update(float(qpos[left]), float(qpos[right]))
        self._steps += int(n)
        if n:
            self._synced = False

    def place_robot(self, x: float, y: float, theta: float) -> None:
        """Teleport the base (at rest) to a world pose; the odometry does not notice, as when kidnapped."""
        margin = self._geometry.bumper_radius
        b = self._spec.bounds
        x = _check_real("x", x, b.x_min + margin, b.x_max - margin, "m")
        y = _check_real("y", y, b.y_min + margin, b.y_max - margin, "m")
        theta = _check_real("theta", theta, -4.0 * math.pi, 4.0 * math.pi, "rad")
        pan = float(self._qpos[self._pan_qpos])
        tilt = float(self._qpos[self._tilt_qpos])
        saved = self._qpos[self._root_qpos : self._root_qpos + 7].copy()
        self._pose_robot(StartState(Pose2D(x, y, theta), pan, tilt))
        blocking = self._robot_overlaps(other_body=None)
        if blocking:
            self._qpos[self._root_qpos : self._root_qpos + 7] = saved
            self._synced = False
            raise ValueError(
                f"x={x:g}, y={y:g}: the robot would overlap {sorted(blocking)}; choose a free spot"
            )
        self._qvel[self._root_dof : self._root_dof + 6] = 0.0
        self._synced = False

    def move_object(self, name: str, x: float, y: float, z: float | None = None) -> None:
        """Move a movable object's origin; ``z=None`` keeps its height."""
        if not isinstance(name, str) or name not in self._mocap:
            raise ValueError(
                f"name={name!r}: not a movable object of world {self._spec.name!r}; "
                f"{_suggest(str(name), list(self._mocap))}"
            )
        b = self._spec.bounds
        x = _check_real("x", x, b.x_min, b.x_max, "m")
        y = _check_real("y", y, b.y_min, b.y_max, "m")
        index = self._mocap[name]
        height = float(self._data.mocap_pos[index][2]) if z is None else _check_real("z", z, 0.0, WALL_HEIGHT, "m")
        saved = self._data.mocap_pos[index].copy()
        self._data.mocap_pos[index] = (x, y, height)
        if self._robot_overlaps(other_body=self._mocap_body[name]):
            self._data.mocap_pos[index] = saved
            self._synced = False
            raise ValueError(
                f"x={x:g}, y={y:g}: {name!r} would overlap the robot; move it clear of the robot "
                f"(at {self.truth().robot}) first"
            )
        self._synced = False

    # ------------------------------------------------------------ readings

    def _sync(self) -> None:
        if self._synced:
            return
        opt = self._model.opt
        opt.disableflags &= ~int(mujoco.mjtDisableBit.mjDSBL_SENSOR)
        mujoco.mj_forward(self._model, self._data)
        opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_SENSOR)
        self._synced = True

    def _sensor_value(self, name: str) -> float:
        return float(self._data.sensordata[self._sensor[name]])

    def turret(self) -> TurretReading:
        self._sync()
        return TurretReading(
            time=self.time,
            pan=self._sensor_value(rb.PAN_POS_SENSOR),
            tilt=self._sensor_value(rb.TILT_POS_SENSOR),
            pan_velocity=self._sensor_value(rb.PAN_VEL_SENSOR),
            tilt_velocity=self._sensor_value(rb.TILT_VEL_SENSOR),
        )

    def wheels(self) -> WheelReading:
        self._sync()
        return WheelReading(
            time=self.time,
            left_angle=self._sensor_value(rb.LEFT_WHEEL_POS_SENSOR),
            right_angle=self._sensor_value(rb.RIGHT_WHEEL_POS_SENSOR),
            left_velocity=self._sensor_value(rb.LEFT_WHEEL_VEL_SENSOR),
            right_velocity=self._sensor_value(rb.RIGHT_WHEEL_VEL_SENSOR),
        )

    def odometry(self) -> OdometryReading:
        wheels = self.wheels()
        o = self._odometry
        left_speed = o.left_radius * wheels.left_velocity
        right_speed = o.right_radius * wheels.right_velocity
        return OdometryReading(
            time=wheels.time,
            x=o.x,
            y=o.y,
            theta=wrap_angle(o.theta),
            v=(left_speed + right_speed) / 2.0,
            omega=(right_speed - left_speed) / o.track,
        )

    def ranges(self) -> np.ndarray:
        """Sonar ring, shape (24,), metres from the skin; sensor i at i*15 deg CCW from forward.

        No echo within ``limits.sonar_max_range`` reads exactly that maximum range.
        """
        self._sync()
        max_range = self._limits.sonar_max_range
        raw = self._data.sensordata[self._sonar_adr].astype(np.float64)
        echo = (raw >= 0.0) & (raw < max_range)
        readings = np.full(raw.shape, max_range)
        if self._config.sonar_noise_std > 0.0:
            # Keyed by the step count, so a reading is the same however often it is taken.
            noise = np.random.default_rng([self._sonar_key, self._steps]).standard_normal(raw.shape)
            measured = raw + self._config.sonar_noise_std * noise
            # An echo cannot come from beyond the sensor's range or from behind its face.
            readings[echo] = np.clip(measured[echo], 0.0, max_range)
        else:
            readings[echo] = raw[echo]
        return readings

    def bumper(self) -> bool:
        self._sync()
        return self._sensor_value(rb.BUMPER_SENSOR) > BUMPER_FORCE_THRESHOLD

    def truth(self) -> TruthReading:
        self._sync()
        rotation = self._data.xmat[self._base_body].reshape(3, 3)
        theta = math.atan2(rotation[1, 0], rotation[0, 0])
        position = self._data.xpos[self._base_body]
        linear = self._qvel[self._root_dof : self._root_dof + 3]
        angular_world = rotation @ self._qvel[self._root_dof + 3 : self._root_dof + 6]
        camera = self._data.cam_xmat[self._camera_id].reshape(3, 3)
        # The optical axis is the camera's -z.
        pan_world = math.atan2(-camera[1, 2], -camera[0, 2])
        objects = tuple(
            ObjectPose(name, *(float(c) for c in self._data.mocap_pos[index]))
            for name, index in self._mocap.items()
        )
        return TruthReading(
            time=self.time,
            robot=Pose2D(float(position[0]), float(position[1]), theta),
            v=float(linear[0] * math.cos(theta) + linear[1] * math.sin(theta)),
            omega=float(angular_world[2]),
            pan_world=pan_world,
            objects=objects,
        )

    def _focal_length(self) -> float:
        fovy = math.radians(float(self._model.cam_fovy[self._camera_id]))
        return (self._config.camera_height / 2.0) / math.tan(fovy / 2.0)

    def pixel_of(self, point: tuple[float, float, float] | np.ndarray) -> tuple[float, float] | None:
        """Where a world point appears in the camera image, relative to the image centre (x right, y down).

        None when the point is behind the camera or projects outside the image.
        """
        p = np.asarray(point, dtype=np.float64)
        if p.shape != (3,) or not np.all(np.isfinite(p)):
            raise ValueError(f"point={point!r}: must be three finite world coordinates (x, y, z) in m")
        self._sync()
        origin = self._data.cam_xpos[self._camera_id]
        rotation = self._data.cam_xmat[self._camera_id].reshape(3, 3)
        local = rotation.T @ (p - origin)
        depth = -local[2]
        if depth <= 0.0:
            return None
        focal = self._focal_length()
        px = float(focal * local[0] / depth)
        py = float(-focal * local[1] / depth)
        if abs(px) > self._config.camera_width / 2.0 or abs(py) > self._config.camera_height / 2.0:
            return None
        return (px, py)

    def is_docked(self) -> bool:
        """Whether the robot is in the dock's docked region; False in worlds without a dock."""
        dock = self._spec.dock
        return dock is not None and dock.is_docked(self.truth().robot)

    # ------------------------------------------------------------ images

    def _pool(self) -> RendererPool:
        if self._renderers is None:
            self._renderers = RendererPool(self._model)
        return self._renderers

    def render_camera(self) -> np.ndarray:
        """The turret camera's image, (camera_height, camera_width, 3) uint8 RGB."""
        self._sync()
        return self._pool().render(self._data, rb.CAMERA, self._config.camera_width, self._config.camera_height)

    def render_topdown(self, size: int = 480) -> np.ndarray:
        """Orthographic view from above of the whole world, (size, size, 3) uint8 RGB, +x right, +y up."""
        size = check_image_size("size", size)
        self._sync()
        return self._pool().render(self._data, TOPDOWN_CAMERA, size, size)

    # ------------------------------------------------------------ internals

    def _robot_overlaps(self, other_body: int | None) -> set[str]:
        """Names of geoms that penetrate the robot, other than the floor (or only ``other_body``'s).

        A robot placed into a wall or an object would be thrown out of it by the contact solver.
        """
        self._synced = False
        self._sync()
        m, d = self._model, self._data
        names: set[str] = set()
        for contact in d.contact[: d.ncon]:
            bodies = [int(m.geom_bodyid[g]) for g in contact.geom]
            robot_side = [int(m.body_rootid[b]) == self._base_body for b in bodies]
            if robot_side[0] == robot_side[1] or contact.dist > -_OVERLAP_TOLERANCE:
                continue
            other_geom = int(contact.geom[1] if robot_side[0] else contact.geom[0])
            other = bodies[1] if robot_side[0] else bodies[0]
            if other_geom == self._floor_geom or (other_body is not None and other != other_body):
                continue
            names.add(mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, other_geom) or f"geom {other_geom}")
        return names

    def _pose_robot(self, state: StartState) -> None:
        q = self._qpos
        r = self._root_qpos
        half = state.robot.theta / 2.0
        q[r : r + 3] = (state.robot.x, state.robot.y, 0.0)
        q[r + 3 : r + 7] = (math.cos(half), 0.0, 0.0, math.sin(half))
        q[self._pan_qpos] = state.pan
        q[self._tilt_qpos] = state.tilt
