"""Pure kinematic stand-ins for the watch and orientation skills, for unit tests.

No dynamics, no image processing: the real benchmark runs in MuJoCo. These
models exist so the learning network can be tested, quickly and
deterministically, on the cycles of section 7 of Boada et al. (2002).

Image coordinates are pixels from the image centre, x to the right and y up
(the paper puts the centre at (0, 0) and starts watch at (243, 82) on a 640x480
image, i.e. (121.5, 41) on the 320x240 image used here).

Watch. A pinhole camera on a pan-tilt turret looks at a target at a fixed
bearing. The camera is mounted rolled about its optical axis
(``mount_roll_rad``), so the image axes are rotated with respect to the pan and
tilt axes: a pan movement moves the target in x and in y and vice versa, the
coupling the paper mentions. The action is (pan rate, tilt rate) in rad/s; the
motors saturate at ``max_rate_rad_s`` like real ones, and ``WatchStep`` reports
the rates actually applied. The input given to the network is the target's
pixel offset divided by half the image width.

Orientation. The body turns at the commanded angular velocity (rad/s,
saturating at ``max_body_rate_rad_s``) while an ideal watch keeps the target
centred, so the turret counter-rotates and the body-turret angle changes by
minus the body's rotation. The input is the body-turret angle divided by the
turret's half range.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from ad_arch.learning.network import StochasticRBFNetwork, reward

FloatArray = NDArray[np.float64]
CycleOutcome = Literal["done", "lost", "timeout"]
"""done: centred (watch) or aligned (orientation) and held there."""

WATCH_START_PIXEL = (121.5, 41.0)
ORIENTATION_START_ANGLE_RAD = -0.61


@dataclass(frozen=True)
class PanTiltCameraConfig:
    image_width_px: int = 320
    image_height_px: int = 240
    fovy_rad: float = math.radians(45.0)
    mount_roll_rad: float = math.radians(20.0)
    dt_s: float = 0.1
    max_rate_rad_s: float = 1.5

    def __post_init__(self) -> None:
        if self.image_width_px <= 0 or self.image_height_px <= 0:
            raise ValueError(
                f"image size must be positive, got {self.image_width_px}x{self.image_height_px}"
            )
        if not 0.0 < self.fovy_rad < math.pi:
            raise ValueError(f"fovy_rad must be in (0, pi), got {self.fovy_rad}")
        if not (math.isfinite(self.mount_roll_rad) and abs(self.mount_roll_rad) < math.pi / 4):
            raise ValueError(
                f"mount_roll_rad must be finite and below pi/4 in magnitude (beyond it the "
                f"image axes swap roles), got {self.mount_roll_rad}"
            )
        if not (math.isfinite(self.dt_s) and self.dt_s > 0.0):
            raise ValueError(f"dt_s must be finite and positive, got {self.dt_s}")
        if not (math.isfinite(self.max_rate_rad_s) and self.max_rate_rad_s > 0.0):
            raise ValueError(f"max_rate_rad_s must be finite and positive, got {self.max_rate_rad_s}")

    @property
    def half_width_px(self) -> float:
        return self.image_width_px / 2.0

    @property
    def focal_px(self) -> float:
        return (self.image_height_px / 2.0) / math.tan(self.fovy_rad / 2.0)


def _rotation_x(angle: float) -> FloatArray:
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def _rotation_y(angle: float) -> FloatArray:
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def _rotation_z(angle: float) -> FloatArray:
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


@dataclass(frozen=True)
class WatchStep:
    target_px: tuple[float, float] | None
    """None when the target is out of the image."""
    applied_rates_rad_s: tuple[float, float]


class PanTiltCamera:
    """The turret starts at pan = tilt = 0 with the target seen at ``start_px``.

    World frame: x forward, y left, z up; the camera looks along its x axis;
    positive pan turns left, positive tilt looks up.
    """

    def __init__(self, config: PanTiltCameraConfig, start_px: tuple[float, float]) -> None:
        u, v = start_px
        if not (math.isfinite(u) and math.isfinite(v)):
            raise ValueError(f"start_px must be finite, got {start_px}")
        if abs(u) > config.image_width_px / 2 or abs(v) > config.image_height_px / 2:
            raise ValueError(
                f"start_px {start_px} is outside the {config.image_width_px}x"
                f"{config.image_height_px} image"
            )
        self.config = config
        self.pan_rad = 0.0
        self.tilt_rad = 0.0
        direction_in_camera = np.array([config.focal_px, -u, v])
        direction_in_camera /= np.linalg.norm(direction_in_camera)
        self._target_direction = self._camera_rotation() @ direction_in_camera

    def _camera_rotation(self) -> FloatArray:
        return (
            _rotation_z(self.pan_rad)
            @ _rotation_y(-self.tilt_rad)
            @ _rotation_x(self.config.mount_roll_rad)
        )

    def target_px(self) -> tuple[float, float] | None:
        direction = self._camera_rotation().T @ self._target_direction
        if direction[0] <= 0.0:
            return None
        u = -self.config.focal_px * direction[1] / direction[0]
        v = self.config.focal_px * direction[2] / direction[0]
        if abs(u) > self.config.image_width_px / 2 or abs(v) > self.config.image_height_px / 2:
            return None
        return float(u), float(v)

    def step(self, pan_rate_rad_s: float, tilt_rate_rad_s: float) -> WatchStep:
        limit = self.config.max_rate_rad_s
        applied = (
            float(np.clip(pan_rate_rad_s, -limit, limit)),
            float(np.clip(tilt_rate_rad_s, -limit, limit)),
        )
        self.pan_rad += applied[0] * self.config.dt_s
        self.tilt_rad += applied[1] * self.config.dt_s
        return WatchStep(target_px=self.target_px(), applied_rates_rad_s=applied)


@dataclass(frozen=True)
class CycleCriteria:
    """When a cycle is done: the error stays within ``tolerance`` (normalised
    pixels for watch, rad for orientation) for ``hold_steps`` consecutive steps;
    it times out after ``max_steps``."""

    tolerance: float
    hold_steps: int = 5
    max_steps: int = 100

    def __post_init__(self) -> None:
        if not (math.isfinite(self.tolerance) and self.tolerance > 0.0):
            raise ValueError(f"tolerance must be finite and positive, got {self.tolerance}")
        if not 1 <= self.hold_steps <= self.max_steps:
            raise ValueError(
                f"need 1 <= hold_steps <= max_steps, got hold_steps={self.hold_steps}, "
                f"max_steps={self.max_steps}"
            )


WATCH_CRITERIA = CycleCriteria(tolerance=0.05)
"""Within 5 % of the half-width (8 px) of the centre for 5 steps."""
ORIENTATION_CRITERIA = CycleCriteria(tolerance=0.02)
"""Within 0.02 rad of alignment for 5 steps."""


@dataclass(frozen=True)
class CycleResult:
    outcome: CycleOutcome
    steps: int
    steps_to_done: int | None
    """Steps until the error first entered the tolerance for good (None unless done)."""
    mean_reward: float
    errors: tuple[float, ...] = field(repr=False)
    """The error after each step, in normalised pixels or rad; inf when the
    target left the image."""

    @property
    def done(self) -> bool:
        return self.outcome == "done"


Policy = Callable[[FloatArray], FloatArray]
Learner = Callable[[float], None]


def _finish(
    outcome: CycleOutcome, errors: list[float], rewards: list[float], held: int
) -> CycleResult:
    steps = len(errors)
    return CycleResult(
        outcome=outcome,
        steps=steps,
        steps_to_done=steps - held + 1 if outcome == "done" else None,
        mean_reward=float(np.mean(rewards)) if rewards else 0.0,
        errors=tuple(errors),
    )


def run_watch_cycle(
    policy: Policy,
    learner: Learner | None,
    *,
    reward_k: float,
    start_px: tuple[float, float] = WATCH_START_PIXEL,
    config: PanTiltCameraConfig = PanTiltCameraConfig(),
    criteria: CycleCriteria = WATCH_CRITERIA,
) -> CycleResult:
    """One watch cycle from ``start_px``; ``learner`` gets eq. 10's reward of the
    normalised pixel error after each step (0 when the target is lost)."""
    camera = PanTiltCamera(config, start_px)
    position: tuple[float, float] = start_px
    errors: list[float] = []
    rewards: list[float] = []
    held = 0
    while len(errors) < criteria.max_steps:
        x = np.array(position) / config.half_width_px
        rates = policy(x)
        step = camera.step(float(rates[0]), float(rates[1]))
        if step.target_px is None:
            rewards.append(0.0)
            if learner is not None:
                learner(0.0)
            errors.append(math.inf)
            return _finish("lost", errors, rewards, held)
        position = step.target_px
        # eq. 11, normalised like the input
        error = math.hypot(*position) / config.half_width_px
        errors.append(error)
        rewards.append(reward(error, reward_k))
        if learner is not None:
            learner(rewards[-1])
        held = held + 1 if error <= criteria.tolerance else 0
        if held >= criteria.hold_steps:
            return _finish("done", errors, rewards, held)
    return _finish("timeout", errors, rewards, held)


@dataclass(frozen=True)
class OrientationConfig:
    dt_s: float = 0.1
    max_body_rate_rad_s: float = 1.0
    turret_half_range_rad: float = math.pi / 2

    def __post_init__(self) -> None:
        for name in ("dt_s", "max_body_rate_rad_s", "turret_half_range_rad"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"{name} must be finite and positive, got {value}")


def run_orientation_cycle(
    policy: Policy,
    learner: Learner | None,
    *,
    reward_k: float,
    start_angle_rad: float = ORIENTATION_START_ANGLE_RAD,
    config: OrientationConfig = OrientationConfig(),
    criteria: CycleCriteria = ORIENTATION_CRITERIA,
) -> CycleResult:
    """One orientation cycle; the error is the body-turret angle (eq. 12) and the
    cycle is lost when it exceeds the turret's range."""
    if not (math.isfinite(start_angle_rad) and abs(start_angle_rad) < config.turret_half_range_rad):
        raise ValueError(
            f"start_angle_rad must be finite and within the turret range "
            f"±{config.turret_half_range_rad}, got {start_angle_rad}"
        )
    angle = start_angle_rad
    errors: list[float] = []
    rewards: list[float] = []
    held = 0
    while len(errors) < criteria.max_steps:
        body_rate = float(policy(np.array([angle / config.turret_half_range_rad]))[0])
        limit = config.max_body_rate_rad_s
        angle -= float(np.clip(body_rate, -limit, limit)) * config.dt_s
        if abs(angle) > config.turret_half_range_rad:
            rewards.append(0.0)
            if learner is not None:
                learner(0.0)
            errors.append(abs(angle))
            return _finish("lost", errors, rewards, held)
        errors.append(abs(angle))
        rewards.append(reward(angle, reward_k))
        if learner is not None:
            learner(rewards[-1])
        held = held + 1 if abs(angle) <= criteria.tolerance else 0
        if held >= criteria.hold_steps:
            return _finish("done", errors, rewards, held)
    return _finish("timeout", errors, rewards, held)


def network_policy(
    network: StochasticRBFNetwork, explore: bool = True, limits: FloatArray | None = None
) -> Policy:
    """The network's actions; with the motors' ``limits`` the network learns from the
    performed action, as the skills do (``StochasticRBFNetwork.act``)."""
    return lambda x: network.act(x, explore=explore, limits=limits).performed


def learn_cycles(
    network: StochasticRBFNetwork,
    run_cycle: Callable[[Policy, Learner | None], CycleResult],
    n_cycles: int,
    explore: bool = True,
    limits: FloatArray | None = None,
) -> list[CycleResult]:
    """Run ``n_cycles`` learning cycles, ending each with ``network.end_cycle()``."""
    results = []
    for _ in range(n_cycles):
        results.append(run_cycle(network_policy(network, explore, limits), network.reinforce))
        network.end_cycle()
    return results


def first_learned_cycle(results: Sequence[CycleResult], streak: int = 3) -> int | None:
    """1-based index of the first of ``streak`` consecutive done cycles."""
    run = 0
    for index, result in enumerate(results):
        run = run + 1 if result.done else 0
        if run == streak:
            return index - streak + 2
    return None
