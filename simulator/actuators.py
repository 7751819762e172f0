"""The actuators as the server sees them: command decoding, limits, saturation and the watchdog.

A command is applied only if it decodes, comes from the actuator's owner and is within the
robot's documented limits; otherwise it is rejected with its cause and the actuator keeps the
last valid command in force (nothing is clipped). A valid command that the hardware cannot
fully follow is applied and reported as saturated:

* base: ``v`` and ``omega`` together need a wheel faster than ``limits.max_wheel_speed``
  (the wheel servos then stop at that speed);
* turret: a rate that pushes a joint against its range limit (the joint stays at the limit).

Acceleration limits are not saturation: they delay reaching a command, not whether it is
reached.

The watchdog stops an actuator whose owner has sent no valid command for ``timeout`` seconds
while a non-zero command is in force, once per stop.

Reflex overrides (section 2.2 of the AD paper) come on the actuator's ``reflex`` key from any
sender with a live liveliness token (``alive/skills/<sender>`` or ``alive/clients/<sender>``);
no claim is needed. They are checked like the owner's commands. While they keep arriving, each
within the reflex timeout of the last, the latest one is in force, whoever holds the actuator
(or nobody); the owner's commands go on being received and the latest is kept back. When the
override lapses, the owner's latest command applies again (and the watchdog judges its age),
or the actuator stops if nobody holds it. Two reflexes on one actuator: the latest command wins.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import ClassVar

from schemas.codec import DecodeError, decode_as, decode_map
from schemas.robot import BaseVelocityCommand, TurretVelocityCommand
from simulator.robot import RobotLimits
from simulator.world import SimWorld

# A turret joint this close to its range limit (rad) counts as at the limit: MuJoCo's soft joint
# limits let a joint pushed by its servo stop a little short of, or a little past, the range.
JOINT_LIMIT_MARGIN = 0.01


@dataclass(frozen=True)
class SaturatedAxis:
    axis: str
    command: float
    limit: float
    detail: str


ActuatorCommand = BaseVelocityCommand | TurretVelocityCommand


@dataclass(frozen=True)
class DecodedCommand:
    """A command payload: the command, or why it did not decode; ``sender`` as far as readable."""

    command: ActuatorCommand | None
    sender: str
    problem: str = ""


class Actuator(ABC):
    """One actuator of SimWorld: how its commands are applied, stopped and checked for saturation."""

    name: ClassVar[str]
    command_type: ClassVar[type[ActuatorCommand]]

    def decode(self, payload: bytes) -> DecodedCommand:
        try:
            command = decode_as(payload, self.command_type)
        except DecodeError as exc:
            return DecodedCommand(None, _sender_of(payload), str(exc))
        return DecodedCommand(command, command.sender)

    @abstractmethod
    def check_limits(self, limits: RobotLimits, command: ActuatorCommand) -> str | None:
        """Why ``command`` is beyond the robot's limits, or None when it is within them."""

    @abstractmethod
    def apply(self, world: SimWorld, command: ActuatorCommand) -> None:
        """Set the command in force; ValueError (and no change) when it is beyond the limits."""

    @abstractmethod
    def stop(self, world: SimWorld) -> None: ...

    @abstractmethod
    def is_moving(self, world: SimWorld) -> bool:
        """Whether a non-zero command is in force."""

    @abstractmethod
    def saturation(self, world: SimWorld) -> list[SaturatedAxis]:
        """The axes on which the command in force cannot be followed now."""


class BaseActuator(Actuator):
    name = "base"
    command_type = BaseVelocityCommand

    def check_limits(self, limits: RobotLimits, command: ActuatorCommand) -> str | None:
        assert isinstance(command, BaseVelocityCommand)
        return (_beyond("v", command.v, limits.max_linear_speed, "m/s")
                or _beyond("omega", command.omega, limits.max_angular_speed, "rad/s"))

    def apply(self, world: SimWorld, command: ActuatorCommand) -> None:
        assert isinstance(command, BaseVelocityCommand)
        world.set_base_velocity(command.v, command.omega)

    def stop(self, world: SimWorld) -> None:
        world.set_base_velocity(0.0, 0.0)

    def is_moving(self, world: SimWorld) -> bool:
        return world.command.v != 0.0 or world.command.omega != 0.0

    def saturation(self, world: SimWorld) -> list[SaturatedAxis]:
        limits, command = world.limits, world.command
        rim_offset = command.omega * limits.wheel_track / 2.0
        found = []
        for axis, rim_speed in (("left_wheel", command.v - rim_offset), ("right_wheel", command.v + rim_offset)):
            wheel_speed = rim_speed / limits.wheel_radius
            if abs(wheel_speed) > limits.max_wheel_speed * (1.0 + 1e-9):
                found.append(SaturatedAxis(axis, wheel_speed, limits.max_wheel_speed, (
                    f"v={command.v:g} m/s with omega={command.omega:g} rad/s needs the {axis.replace('_', ' ')} "
                    f"at {abs(wheel_speed):.3g} rad/s; it turns at most {limits.max_wheel_speed:.3g} rad/s")))
        return found


class TurretActuator(Actuator):
    name = "turret"
    command_type = TurretVelocityCommand

    def check_limits(self, limits: RobotLimits, command: ActuatorCommand) -> str | None:
        assert isinstance(command, TurretVelocityCommand)
        return (_beyond("pan_rate", command.pan_rate, limits.max_pan_rate, "rad/s")
                or _beyond("tilt_rate", command.tilt_rate, limits.max_tilt_rate, "rad/s"))

    def apply(self, world: SimWorld, command: ActuatorCommand) -> None:
        assert isinstance(command, TurretVelocityCommand)
        world.set_turret_velocity(command.pan_rate, command.tilt_rate)

    def stop(self, world: SimWorld) -> None:
        world.set_turret_velocity(0.0, 0.0)

    def is_moving(self, world: SimWorld) -> bool:
        return world.command.pan_rate != 0.0 or world.command.tilt_rate != 0.0

    def saturation(self, world: SimWorld) -> list[SaturatedAxis]:
        command = world.command
        if command.pan_rate == 0.0 and command.tilt_rate == 0.0:
            return []
        limits, reading = world.limits, world.turret()
        found = []
        for axis, angle, rate, low, high in (
            ("pan", reading.pan, command.pan_rate, limits.pan_min, limits.pan_max),
            ("tilt", reading.tilt, command.tilt_rate, limits.tilt_min, limits.tilt_max),
        ):
            limit = high if rate > 0.0 else low
            if rate != 0.0 and (angle - limit) * math.copysign(1.0, rate) >= -JOINT_LIMIT_MARGIN:
                found.append(SaturatedAxis(axis, rate, limit, (
                    f"{axis} rate {rate:g} rad/s pushes the {axis} joint against its limit "
                    f"{math.degrees(limit):g} deg (at {math.degrees(angle):.1f} deg)")))
        return found


ACTUATORS: dict[str, Actuator] = {a.name: a for a in (BaseActuator(), TurretActuator())}


@dataclass(frozen=True)
class ReflexOverride:
    """A reflex's command in force; it lapses ``reflex_timeout`` after ``received_at``."""

    sender: str
    command: ActuatorCommand
    received_at: float  # on the watchdog's clock


@dataclass
class ActuatorChannel:
    """What the loop tracks for one actuator between commands (owner excepted: see ClaimBook)."""

    actuator: Actuator
    # When the owner's last valid command arrived, on the watchdog's clock; None since a stop or reset.
    last_valid_at: float | None = None
    # The owner's latest valid command: in force, or kept back while a reflex overrides it.
    owner_command: ActuatorCommand | None = None
    reflex: ReflexOverride | None = None
    stopped_by_watchdog: bool = False
    saturated: frozenset[str] = frozenset()

    def forget_owner(self) -> None:
        """The owner is gone (released, lost): nothing of its commands is kept."""
        self.last_valid_at = None
        self.owner_command = None
        self.stopped_by_watchdog = False
        self.saturated = frozenset()

    def forget(self) -> None:
        self.forget_owner()
        self.reflex = None


def _beyond(name: str, value: float, limit: float, unit: str) -> str | None:
    if abs(value) <= limit:
        return None
    return f"{name}={value:g} {unit} is beyond its limit: use a value in [{-limit:g}, {limit:g}] {unit}"


def _sender_of(payload: bytes) -> str:
    """The ``sender`` of a payload that did not validate, if it is a msgpack map with one."""
    try:
        data = decode_map(payload)
    except DecodeError:
        return ""
    sender = data.get("sender") if isinstance(data, dict) else None
    return sender if isinstance(sender, str) else ""
