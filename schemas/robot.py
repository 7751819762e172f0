"""Robot messages served by the sensor and actuator servers (the simulator, or a real robot).

Units are SI: metres, radians, seconds. Angles are counter-clockwise positive; the base frame
has x forward, y left. Image pixel offsets have x to the right, y down, centre = (0, 0).
"""

from __future__ import annotations

from pydantic import Field

from .base import Message
from .frames import CameraImage, PixelEncoding

__all__ = ["CameraImage", "PixelEncoding"]  # frames live in schemas.frames; robot code finds them here too


class TurretState(Message):
    stamp: float
    pan: float
    tilt: float
    pan_rate: float
    tilt_rate: float


class WheelEncoders(Message):
    stamp: float
    left: float
    right: float
    left_rate: float
    right_rate: float


class Odometry(Message):
    """Pose integrated from the wheel encoders (it drifts), relative to where the robot started."""

    stamp: float
    x: float
    y: float
    theta: float
    v: float
    omega: float


class RangeScan(Message):
    """A ring of range readings; ``max_range`` means no echo."""

    stamp: float
    angle_min: float
    angle_increment: float
    min_range: float = Field(ge=0.0)
    max_range: float = Field(gt=0.0)
    ranges: list[float]


class BumperState(Message):
    stamp: float
    pressed: bool


class BaseVelocityCommand(Message):
    """Forward speed (m/s) and turn rate (rad/s) for the differential-drive base.

    ``sender`` names who produced it: on an actuator key it must be the actuator's owner.
    """

    v: float
    omega: float
    sender: str = ""


class TurretVelocityCommand(Message):
    """Pan and tilt rates in rad/s."""

    pan_rate: float
    tilt_rate: float
    sender: str = ""


class ActuatorClaim(Message):
    """Claim (or release) exclusive command of an actuator.

    ``liveliness_key`` is the owner's liveliness token: when it disappears (the owner crashed
    or stopped), the actuator server releases the claim and stops the actuator.
    """

    owner: str = Field(min_length=1)
    liveliness_key: str = Field(min_length=1)
    release: bool = False


class ClaimReply(Message):
    actuator: str
    granted: bool
    holder: str | None = None
    reason: str = ""


class ActuatorState(Message):
    """``owner`` holds the claim; ``reflex`` names the reflex whose override is in force (its
    commands win over the owner's until they stop for the reflex timeout), or None."""

    actuator: str
    stamp: float
    owner: str | None = None
    last_command_age: float | None = None
    stopped_by_watchdog: bool = False
    saturated: bool = False
    reflex: str | None = None


class Pose2D(Message):
    x: float
    y: float
    theta: float


class NamedPose(Message):
    name: str
    x: float
    y: float
    z: float


class GroundTruth(Message):
    """For evaluation only: skills never read it."""

    stamp: float
    robot: Pose2D
    objects: list[NamedPose] = Field(default_factory=list)


class SimClock(Message):
    """Simulation time, and how fast it runs against the wall clock."""

    time: float = Field(ge=0.0)
    real_time_factor: float = Field(ge=0.0)
    paused: bool = False
