"""Robot messages served by the sensor and actuator servers (the simulator, or a real robot).

Units are SI: metres, radians, seconds. Angles are counter-clockwise positive; the base frame
has x forward, y left. Image pixel offsets have x to the right, y down, centre = (0, 0).
"""

from __future__ import annotations

import enum

import numpy as np
from pydantic import Field, model_validator

from .base import Binary, Message


class PixelEncoding(str, enum.Enum):
    RGB8 = "rgb8"
    BGR8 = "bgr8"
    MONO8 = "mono8"

    @property
    def channels(self) -> int:
        return 1 if self is PixelEncoding.MONO8 else 3


class CameraImage(Message):
    """A frame: a small typed header and the raw row-major pixel bytes."""

    stamp: float
    frame: int = Field(ge=0)
    width: int = Field(gt=0)
    height: int = Field(gt=0)
    encoding: PixelEncoding = PixelEncoding.RGB8
    data: Binary

    @model_validator(mode="after")
    def _size_matches(self) -> CameraImage:
        expected = self.width * self.height * self.encoding.channels
        if len(self.data) != expected:
            raise ValueError(
                f"data has {len(self.data)} bytes but {self.width}x{self.height} "
                f"{self.encoding.value} needs {expected}"
            )
        return self

    @classmethod
    def from_array(cls, pixels: np.ndarray, *, stamp: float, frame: int = 0) -> CameraImage:
        if pixels.dtype != np.uint8 or pixels.ndim not in (2, 3):
            raise ValueError(f"expected a uint8 HxW or HxWx3 array, got {pixels.dtype} {pixels.shape}")
        encoding = PixelEncoding.MONO8 if pixels.ndim == 2 else PixelEncoding.RGB8
        height, width = pixels.shape[:2]
        return cls(stamp=stamp, frame=frame, width=width, height=height, encoding=encoding,
                   data=np.ascontiguousarray(pixels).tobytes())

    def to_array(self) -> np.ndarray:
        shape: tuple[int, ...] = (self.height, self.width)
        if self.encoding.channels == 3:
            shape = (*shape, 3)
        return np.frombuffer(self.data, dtype=np.uint8).reshape(shape)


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
