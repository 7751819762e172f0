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

``ActuatorControl`` is all of that for the server's loop: it decides what arrives (on the zenoh
callbacks' threads, against the claim book), puts it in force, and enforces the watchdog and
the reflex timeout as sim time or the wall clock passes; it knows nothing of zenoh.
"""

from __future__ import annotations

import logging
import math
import time
from abc import ABC, abstractmethod
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import ClassVar

from ad_arch.errors import KeyLayoutError
from ad_arch.keys import KeyLayout
from schemas import Message
from schemas.codec import DecodeError, decode_as, decode_map
from schemas.provenance import Provenance
from schemas.robot import ActuatorState, BaseVelocityCommand, TurretVelocityCommand
from schemas.sim import ClaimReleased, CommandRejected, RejectionCause, Saturation, WatchdogStop
from simulator.claims import ClaimBook, ClaimChanged
from simulator.robot import RobotLimits
from simulator.schedule import steps_for
from simulator.settings import SimSettings
from simulator.timeline import Timeline
from simulator.world import SimWorld

log = logging.getLogger("ad.sim")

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


@dataclass(frozen=True)
class OwnerCommand:
    """A decoded command from the actuator's owner at arrival; its range is checked on applying."""

    actuator: str
    command: ActuatorCommand
    # The camera frame the command descends from, stamped on its arrival (ad_arch.provenance).
    provenance: Provenance | None = None


@dataclass(frozen=True)
class ReflexCommand:
    """A decoded command from a live reflex; its range is checked on applying."""

    actuator: str
    command: ActuatorCommand


@dataclass(frozen=True)
class Rejection:
    """A command refused at arrival; the loop publishes why."""

    payload: CommandRejected


class ActuatorControl:
    """The commands in force on every actuator: the owner's, a reflex's override, the watchdog's stops.

    ``emit`` publishes a sim event; ``state_changed`` publishes an actuator's ActuatorState.
    """

    def __init__(self, settings: SimSettings, keys: KeyLayout, claims: ClaimBook, timeline: Timeline,
                 emit: Callable[[str, Message], None], state_changed: Callable[[str], None]) -> None:
        self._settings = settings
        self._keys = keys
        self._claims = claims
        self._timeline = timeline
        self._emit = emit
        self._state_changed = state_changed
        self.channels = {name: ActuatorChannel(actuator) for name, actuator in ACTUATORS.items()}

    def command_clock(self) -> float:
        return time.monotonic() if self._settings.watchdog_clock == "wall" else self._timeline.time

    def forget(self) -> None:
        """A new episode: no command, owner's or reflex's, is remembered."""
        for channel in self.channels.values():
            channel.forget()

    def state(self, actuator: str) -> ActuatorState:
        channel = self.channels[actuator]
        holder = self._claims.holder(actuator)
        last = channel.last_valid_at
        return ActuatorState(
            actuator=actuator, stamp=self._timeline.time, owner=holder.owner if holder else None,
            last_command_age=None if last is None else max(0.0, self.command_clock() - last),
            stopped_by_watchdog=channel.stopped_by_watchdog, saturated=bool(channel.saturated),
            reflex=channel.reflex.sender if channel.reflex is not None else None)

    # ------------------------------------------------------------------ arrival (zenoh's threads)

    def receive_command(self, actuator: str, payload: bytes, provenance: Provenance | None = None,
                        sent: float | None = None) -> OwnerCommand | Rejection:
        """A payload on ``actuators/<actuator>/cmd``, decided at arrival against the claim book;
        ``sent``: its zenoh timestamp (wall time, s), if it has one."""
        decoded = ACTUATORS[actuator].decode(payload)
        if decoded.command is None:
            holder = self._claims.holder(actuator)
            return Rejection(CommandRejected(
                actuator=actuator, sender=decoded.sender, holder=holder.owner if holder else None,
                cause=RejectionCause.INVALID,
                reason=f"{decoded.problem}; {actuator} keeps its last valid command"))
        stale = self.stale_refusal(actuator, decoded.sender, sent)
        if stale is not None:
            return Rejection(stale)
        # The owner is checked now, in arrival order with claims and releases: an owner's last
        # command sent just before its release is still its own.
        refusal = self.owner_refusal(actuator, decoded.sender)
        return OwnerCommand(actuator, decoded.command, provenance) if refusal is None else Rejection(refusal)

    def receive_reflex(self, actuator: str, payload: bytes, sent: float | None = None) -> ReflexCommand | Rejection:
        """A payload on ``actuators/<actuator>/reflex``: taken from any sender with a live token."""
        decoded = ACTUATORS[actuator].decode(payload)
        holder = self._claims.holder(actuator)
        if decoded.command is None:
            return Rejection(CommandRejected(
                actuator=actuator, sender=decoded.sender, holder=holder.owner if holder else None,
                cause=RejectionCause.INVALID,
                reason=f"reflex command: {decoded.problem}; {actuator} keeps the command in force"))
        stale = self.stale_refusal(actuator, decoded.sender, sent)
        if stale is not None:
            return Rejection(stale.model_copy(update={"reason": f"reflex command: {stale.reason}"}))
        if not self._sender_is_live(decoded.sender):
            return Rejection(CommandRejected(
                actuator=actuator, sender=decoded.sender, holder=holder.owner if holder else None,
                cause=RejectionCause.NOT_LIVE, reason=(
                    f"reflex command from {decoded.sender or '(no sender)'!r}, which has no live token at "
                    f"{self._keys.prefix}/alive/skills/<sender> or alive/clients/<sender>; a reflex names "
                    "itself in `sender` and runs as a skill (ad_arch.reflex.Reflex does both)")))
        return ReflexCommand(actuator, decoded.command)

    def stale_refusal(self, actuator: str, sender: str, sent: float | None) -> CommandRejected | None:
        """Why a command sent at ``sent`` (wall time) is too old to apply now, or None.

        In realtime mode a command older than the watchdog's timeout would be stopped by the
        watchdog had it come in time; one that arrives that late waited somewhere (this process
        was stopped, or a link was down) and would move the robot on a decision made on what its
        sender saw then. The other modes run on sim time, which a wall-clock age says nothing about.
        """
        if sent is None or self._settings.watchdog_clock != "wall":
            return None
        age = time.time() - sent
        timeout = self._settings.watchdog_timeout
        if age <= timeout:
            return None
        holder = self._claims.holder(actuator)
        return CommandRejected(actuator=actuator, sender=sender, holder=holder.owner if holder else None,
                               cause=RejectionCause.STALE, reason=(
            f"command sent {age:.2f} s ago, longer than the command timeout ({timeout:g} s): it waited while "
            f"this server or the link was stopped, or the hosts' clocks differ by that much (synchronise "
            f"them, e.g. with NTP); not applied, and the watchdog stops {actuator}"))

    def owner_refusal(self, actuator: str, sender: str) -> CommandRejected | None:
        """Why a decoded command from ``sender`` may not drive ``actuator`` now, or None."""
        holder = self._claims.holder(actuator)
        if holder is None:
            return CommandRejected(actuator=actuator, sender=sender, holder=None, cause=RejectionCause.NOT_CLAIMED,
                                   reason=f"nobody holds {actuator}; claim it on "
                                          f"{self._keys.actuator(actuator, 'claim')} before commanding it")
        if sender != holder.owner:
            return CommandRejected(actuator=actuator, sender=sender, holder=holder.owner,
                                   cause=RejectionCause.NOT_OWNER, reason=(
                f"{actuator} is held by {holder.owner!r}, so the command from {sender or '(no sender)'!r} "
                f"was ignored; set sender to the owner's name, or have {holder.owner!r} release it"))
        return None

    def _sender_is_live(self, sender: str) -> bool:
        try:
            candidates = (self._keys.alive_skill(sender), self._keys.alive_client(sender))
        except KeyLayoutError:
            return False
        return any(self._claims.token_live(key) for key in candidates)

    # ------------------------------------------------------------------ in force (the loop)

    def range_refusal(self, world: SimWorld, item: OwnerCommand) -> CommandRejected | None:
        problem = self.channels[item.actuator].actuator.check_limits(world.limits, item.command)
        if problem is None:
            return None
        holder = self._claims.holder(item.actuator)
        return CommandRejected(
            actuator=item.actuator, sender=item.command.sender,
            holder=holder.owner if holder else None, cause=RejectionCause.OUT_OF_RANGE,
            reason=f"{problem}; {item.actuator} keeps its last valid command (see sim/ctl/info for the limits)")

    def apply_command(self, world: SimWorld, item: OwnerCommand) -> bool:
        """Put a command from the owner in force (kept back while a reflex overrides it), or
        publish why not (beyond the limits); whether it took effect now."""
        rejection = self.range_refusal(world, item)
        if rejection is not None:
            self._emit("command_rejected", rejection)
            return False
        channel = self.channels[item.actuator]
        channel.owner_command = item.command
        channel.last_valid_at = self.command_clock()
        if channel.reflex is not None:
            return False
        channel.actuator.apply(world, item.command)
        if channel.stopped_by_watchdog:
            channel.stopped_by_watchdog = False
            self._state_changed(item.actuator)
        self.update_saturation(world, item.actuator)
        return True

    def apply_together(self, world: SimWorld, commands: list[OwnerCommand]) -> CommandRejected | None:
        """All of ``commands``, or (publishing and returning the first refusal) none of them."""
        for item in commands:
            refusal = self.owner_refusal(item.actuator, item.command.sender) or self.range_refusal(world, item)
            if refusal is not None:
                self._emit("command_rejected", refusal)
                return refusal
        for item in commands:
            self.apply_command(world, item)
        return None

    def apply_reflex(self, world: SimWorld, item: ReflexCommand) -> None:
        """Put a reflex's command in force over the owner's, or publish why not (beyond the limits)."""
        rejection = self.range_refusal(world, OwnerCommand(item.actuator, item.command))
        if rejection is not None:
            self._emit("command_rejected", rejection.model_copy(
                update={"reason": f"reflex command: {rejection.reason}"}))
            return
        channel = self.channels[item.actuator]
        before = channel.reflex
        channel.reflex = ReflexOverride(item.command.sender, item.command, self.command_clock())
        channel.actuator.apply(world, item.command)
        channel.stopped_by_watchdog = False
        if before is None or before.sender != item.command.sender:
            log.info("%s: reflex override by %s", item.actuator, item.command.sender)
            self._state_changed(item.actuator)
        self.update_saturation(world, item.actuator)

    def claim_changed(self, world: SimWorld, item: ClaimChanged) -> None:
        """Ownership changed: publish the state; if the actuator was freed, stop it and say why."""
        if item.released is not None and item.cause is not None:
            channel = self.channels[item.actuator]
            channel.actuator.stop(world)
            channel.forget_owner()
            if channel.reflex is not None:
                channel.actuator.apply(world, channel.reflex.command)
            self._emit("claim_released", ClaimReleased(
                actuator=item.actuator, owner=item.released.claim.owner, cause=item.cause,
                detail=f"{item.detail}; {item.actuator} stopped"))
        self._state_changed(item.actuator)

    # ------------------------------------------------------------------ reflex timeout and watchdog

    def reflex_deadline(self) -> int | None:
        """The episode step at which a sim-time reflex override lapses, if one is in force."""
        if self._settings.watchdog_clock != "sim":
            return None
        deadlines = [self._reflex_lapse_total(c.reflex) - self._timeline.episode_start
                     for c in self.channels.values() if c.reflex is not None]
        return min(deadlines) if deadlines else None

    def _reflex_lapse_total(self, override: ReflexOverride) -> int:
        timeline = self._timeline
        return timeline.step_at(override.received_at) + steps_for(self._settings.reflex_timeout, timeline.timestep)

    def enforce_reflexes(self, world: SimWorld) -> None:
        """End the overrides whose reflex went quiet: the owner's latest command applies again."""
        for name, channel in self.channels.items():
            override = channel.reflex
            if override is None:
                continue
            if self._settings.watchdog_clock == "sim":
                expired = self._timeline.total_steps >= self._reflex_lapse_total(override)
            else:
                expired = time.monotonic() - override.received_at >= self._settings.reflex_timeout
            if not expired:
                continue
            channel.reflex = None
            if channel.owner_command is not None and self._claims.holder(name) is not None:
                # The watchdog, enforced next, stops it if the owner itself has gone quiet.
                channel.actuator.apply(world, channel.owner_command)
            else:
                channel.actuator.stop(world)
            log.info("%s: reflex override by %s ended", name, override.sender)
            self._state_changed(name)
            self.update_saturation(world, name)

    def watchdog_deadline(self, world: SimWorld) -> int | None:
        """The episode step at which the sim-time watchdog stops something, if it will."""
        if self._settings.watchdog_clock != "sim":
            return None
        deadlines = [self._sim_deadline_total(c) - self._timeline.episode_start for c in self.channels.values()
                     if c.last_valid_at is not None and c.reflex is None and c.actuator.is_moving(world)]
        return min(deadlines) if deadlines else None

    def _sim_deadline_total(self, channel: ActuatorChannel) -> int:
        assert channel.last_valid_at is not None
        timeline = self._timeline
        return timeline.step_at(channel.last_valid_at) + steps_for(self._settings.watchdog_timeout, timeline.timestep)

    def enforce_watchdog(self, world: SimWorld) -> None:
        timeout = self._settings.watchdog_timeout
        for name, channel in self.channels.items():
            # A reflex in force answers to the reflex timeout, not to the owner's watchdog.
            if channel.last_valid_at is None or channel.reflex is not None or not channel.actuator.is_moving(world):
                continue
            if self._settings.watchdog_clock == "sim":
                expired = self._timeline.total_steps >= self._sim_deadline_total(channel)
            else:
                expired = time.monotonic() - channel.last_valid_at >= timeout
            if not expired:
                continue
            channel.actuator.stop(world)
            channel.stopped_by_watchdog = True
            channel.saturated = frozenset()
            holder = self._claims.holder(name)
            self._emit("watchdog_stop", WatchdogStop(
                actuator=name, owner=holder.owner if holder else None, timeout=timeout,
                last_command_age=self.command_clock() - channel.last_valid_at,
                clock=self._settings.watchdog_clock))
            self._state_changed(name)

    def update_saturation(self, world: SimWorld, *actuators: str) -> None:
        names: Iterable[str] = actuators or ACTUATORS
        for name in names:
            channel = self.channels[name]
            found = channel.actuator.saturation(world)
            axes = frozenset(f.axis for f in found)
            if axes == channel.saturated:
                continue
            for axis in found:
                if axis.axis not in channel.saturated:
                    self._emit("saturation", Saturation(actuator=name, axis=axis.axis, command=axis.command,
                                                        limit=axis.limit, detail=axis.detail))
            channel.saturated = axes
            self._state_changed(name)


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
