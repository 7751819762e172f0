"""The robot's sensors: the one table of what each publishes and how it is sampled from a SimWorld.

The simulator's server publishes every sensor of ``SENSORS`` on ``sensors/<name>`` at its rate
(``SensorRates.<name>``, in Hz of sim time); the in-process runners sample the same table, so a
skill reads the same messages in a process of its own and in the caller's.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from types import MappingProxyType

from ad_arch.errors import UnknownSensor
from schemas import Message
from schemas.robot import BumperState, CameraImage, Odometry, RangeScan, TurretState, WheelEncoders
from schemas.sim import SensorRates
from simulator import messages
from simulator.world import SimWorld

# (world, stamp, frame) -> the message; frame numbers the sensor's samples (the camera's frames).
Sampler = Callable[[SimWorld, float, int], Message]


@dataclass(frozen=True)
class SensorSpec:
    """One sensor: its name (``sensors/<name>``), its message type and how to sample it."""

    name: str
    schema: type[Message]
    sample: Sampler
    # Sampled by rendering the scene (slow, and needs a renderer), not by reading the physics.
    rendered: bool = False

    def rate(self, rates: SensorRates) -> float:
        """Its publication rate in Hz of sim time under ``rates`` (0: off)."""
        return float(getattr(rates, self.name))


def _camera(world: SimWorld, stamp: float, frame: int) -> CameraImage:
    return messages.camera_image(world, stamp, frame)


def _turret(world: SimWorld, stamp: float, frame: int) -> TurretState:
    return messages.turret_state(world, stamp)


def _wheels(world: SimWorld, stamp: float, frame: int) -> WheelEncoders:
    return messages.wheel_encoders(world, stamp)


def _odometry(world: SimWorld, stamp: float, frame: int) -> Odometry:
    return messages.odometry(world, stamp)


def _ranges(world: SimWorld, stamp: float, frame: int) -> RangeScan:
    return messages.range_scan(world, stamp)


def _bumper(world: SimWorld, stamp: float, frame: int) -> BumperState:
    return messages.bumper_state(world, stamp)


SENSORS: Mapping[str, SensorSpec] = MappingProxyType({
    spec.name: spec for spec in (
        SensorSpec("camera", CameraImage, _camera, rendered=True),
        SensorSpec("turret", TurretState, _turret),
        SensorSpec("wheels", WheelEncoders, _wheels),
        SensorSpec("odometry", Odometry, _odometry),
        SensorSpec("ranges", RangeScan, _ranges),
        SensorSpec("bumper", BumperState, _bumper),
    )
})


def sensor(name: str) -> SensorSpec:
    """The sensor called ``name``, or UnknownSensor naming the ones there are."""
    try:
        return SENSORS[name]
    except KeyError:
        raise UnknownSensor(f"the robot has no sensor {name!r}; it has {', '.join(SENSORS)}") from None


class SensorSampler:
    """Samples the table's sensors from a world, numbering each sensor's samples from 1.

    The numbering (the camera's ``frame``) runs on across resets and world replacements, as
    the stream a subscriber sees does.
    """

    def __init__(self) -> None:
        self._counts: dict[str, int] = {}

    def count(self, name: str) -> int:
        """How many samples of sensor ``name`` were taken (the number of the latest)."""
        return self._counts.get(name, 0)

    def sample(self, world: SimWorld, name: str, stamp: float | None = None) -> Message:
        """Sensor ``name`` now, stamped ``stamp`` (default: the world's time)."""
        spec = sensor(name)
        frame = self._counts.get(name, 0) + 1
        self._counts[name] = frame
        return spec.sample(world, world.time if stamp is None else stamp, frame)
