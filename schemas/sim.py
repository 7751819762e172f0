"""Messages of the simulator's services and events, under ``ad/<robot>/sim/``.

Services are queryables on ``sim/ctl/<service>``; each takes one request and answers one reply,
or an ``ErrorReply`` (via ``reply_err``) naming what was wrong:

    pause        NoArguments        -> SimClock       stop advancing (realtime and fast modes)
    resume       NoArguments        -> SimClock       advance again
    step         SimStepRequest     -> SimStepReply   N physics steps or a duration, then reply
    reset        SimResetRequest    -> SimInfo        new episode: seed, start, world
    move_object  MoveObjectRequest  -> GroundTruth    teleport a movable object (the target)
    place_robot  PlaceRobotRequest  -> GroundTruth    teleport the robot (odometry does not notice)
    info         NoArguments        -> SimInfo        world, seed, mode, rates, limits, camera

A request whose fields all have defaults may be sent with no payload at all.

Events are ``schemas.control.Event`` messages from source ``"sim"`` on ``sim/events/<name>``,
with these typed payloads (``SIM_EVENT_PAYLOADS``):

    command_rejected  CommandRejected   a command (owner's or reflex's) that was not applied, and why
    watchdog_stop     WatchdogStop      no valid command within the timeout: the actuator stopped
    saturation        Saturation        a valid command the actuator cannot fully follow
    claim_released    ClaimReleased     an actuator's owner released it or disappeared
"""

from __future__ import annotations

import enum

from pydantic import Field, model_validator

from .base import Message
from .robot import BaseVelocityCommand, TurretVelocityCommand

MAX_STEPS_PER_REQUEST = 1_000_000


class SimMode(str, enum.Enum):
    """How simulation time advances."""

    REALTIME = "realtime"  # paced by the wall clock
    FAST = "fast"  # as fast as the machine allows
    LOCKSTEP = "lockstep"  # only through the step service


class NoArguments(Message):
    """The request of a service that takes no arguments; the payload may also be absent."""


class SimStepRequest(Message):
    """Advance by ``steps`` physics steps, or by ``duration`` seconds rounded up to whole steps.

    With neither, one physics step. ``base`` and ``turret`` are commands applied just before
    stepping, checked like commands on the actuators' ``cmd`` keys (the sender must hold the
    actuator; limits are not clipped): zenoh does not order a put before a later query, even
    from one session, so a trainer that needs reproducible episodes sends its actions here.
    A rejected command refuses the whole request, and nothing is applied or stepped.

    Sensors that come due on the way are published as in free running; ``publish_all`` also
    publishes every sensor (a fresh camera frame included) at the final time, so their latest
    values all describe the new state.
    """

    steps: int | None = Field(default=None, ge=1, le=MAX_STEPS_PER_REQUEST)
    duration: float | None = Field(default=None, gt=0.0, le=3600.0)
    base: BaseVelocityCommand | None = None
    turret: TurretVelocityCommand | None = None
    publish_all: bool = False

    @model_validator(mode="after")
    def _one_of(self) -> SimStepRequest:
        if self.steps is not None and self.duration is not None:
            raise ValueError(f"give steps ({self.steps}) or duration ({self.duration}), not both")
        return self


class SimStepReply(Message):
    """The simulation after a step: ``time`` runs on across resets, ``episode_time`` restarts at 0."""

    time: float = Field(ge=0.0)
    episode_time: float = Field(ge=0.0)
    steps: int = Field(ge=0)


class SimResetRequest(Message):
    """Start a new episode. ``None`` keeps the current seed and start (and world).

    A new ``world`` without a ``start`` uses that world's default start.
    """

    seed: int | None = Field(default=None, ge=0)
    start: str | None = Field(default=None, min_length=1)
    world: str | None = Field(default=None, min_length=1)


class MoveObjectRequest(Message):
    """Move a movable object's origin (world frame, m); ``z=None`` keeps its height."""

    name: str = Field(min_length=1)
    x: float
    y: float
    z: float | None = None


class PlaceRobotRequest(Message):
    """Put the robot, at rest, at a world pose (m, rad)."""

    x: float
    y: float
    theta: float


class SensorRates(Message):
    """Publication rates in Hz of simulation time; 0 turns an output off."""

    camera: float = Field(default=30.0, ge=0.0)
    turret: float = Field(default=50.0, ge=0.0)
    wheels: float = Field(default=100.0, ge=0.0)
    odometry: float = Field(default=100.0, ge=0.0)
    ranges: float = Field(default=20.0, ge=0.0)
    bumper: float = Field(default=20.0, ge=0.0)
    clock: float = Field(default=100.0, ge=0.0)
    truth: float = Field(default=50.0, ge=0.0)
    actuator_state: float = Field(default=10.0, ge=0.0)


class SimLimits(Message):
    """The robot's documented limits; commands beyond them are rejected, never clipped."""

    max_linear_speed: float  # m/s, |v|
    max_angular_speed: float  # rad/s, |omega|
    max_wheel_speed: float  # rad/s of each wheel
    pan_min: float  # rad
    pan_max: float
    tilt_min: float
    tilt_max: float
    max_pan_rate: float  # rad/s
    max_tilt_rate: float
    sonar_count: int
    sonar_max_range: float  # m; also the reading with no echo
    camera_fovy_deg: float
    wheel_radius: float  # m
    wheel_track: float  # m


class SimInfo(Message):
    world: str
    worlds: list[str]
    seed: int
    start: str
    starts: list[str]
    movable_objects: list[str]
    mode: SimMode
    paused: bool
    time: float
    episode_time: float
    timestep: float
    rates: SensorRates
    camera_width: int
    camera_height: int
    watchdog_timeout: float
    # "wall" in realtime mode, "sim" in fast and lockstep modes; the reflex timeout uses it too.
    watchdog_clock: str
    reflex_timeout: float
    limits: SimLimits
    sensors: list[str]
    actuators: list[str]
    real_time_factor: float = Field(ge=0.0)
    # Fraction of the last wall-clock second the simulation loop was working rather than waiting.
    loop_busy_fraction: float = Field(ge=0.0, le=1.0)


# ------------------------------------------------------------------ event payloads


class RejectionCause(str, enum.Enum):
    INVALID = "invalid"  # not decodable: not msgpack, missing or extra fields, NaN or inf
    OUT_OF_RANGE = "out_of_range"  # beyond the limits in SimInfo.limits
    NOT_CLAIMED = "not_claimed"  # nobody holds the actuator
    NOT_OWNER = "not_owner"  # someone else holds it
    NOT_LIVE = "not_live"  # a reflex command whose sender has no live liveliness token
    STALE = "stale"  # sent longer ago than the command timeout (realtime: it waited while the server was stopped)


class CommandRejected(Message):
    """A command that was not applied; the actuator keeps the last valid command in force."""

    actuator: str
    sender: str  # "" when the command named none (or did not decode far enough to tell)
    holder: str | None = None
    cause: RejectionCause
    reason: str


class WatchdogStop(Message):
    """No valid command within ``timeout`` seconds: the actuator's velocities were set to zero."""

    actuator: str
    owner: str | None = None
    timeout: float
    last_command_age: float
    clock: str  # "wall" or "sim": which clock measured the timeout


class Saturation(Message):
    """A valid command the actuator cannot follow on one axis; it was applied as far as possible.

    ``command`` is what that axis was asked for and ``limit`` what it can do, in the axis's units
    (wheel speed in rad/s; for a turret joint, its angle limit in rad, which it is pushing against).
    """

    actuator: str
    axis: str
    command: float
    limit: float
    detail: str


class ReleaseCause(str, enum.Enum):
    RELEASED = "released"  # the owner released it
    OWNER_LOST = "owner_lost"  # the owner's liveliness token disappeared


class ClaimReleased(Message):
    """An actuator became free; it was stopped."""

    actuator: str
    owner: str
    cause: ReleaseCause
    detail: str


class HopLatency(Message):
    """One hop of a path (between two consecutive stamps of a provenance), over the window."""

    hop: str = Field(description="'<node> <event> -> <node> <event>', e.g. 'sim sent -> object_center received'")
    median: float = Field(ge=0.0, description="s")
    p99: float = Field(ge=0.0, description="s")


class PathLatency(Message):
    """Commands on one actuator that came the same way from the camera, over the window."""

    actuator: str
    path: list[str] = Field(description="the nodes a frame passed, the camera first: ['sim', 'object_center', ...]")
    count: int = Field(ge=0, description="commands in the window")
    render: HopLatency = Field(description="the frame's render")
    hops: list[HopLatency] = Field(description="from the render's end to the command taking effect, hop by hop")
    total: HopLatency = Field(description="from the render's end to the command taking effect")


class LatencyReport(Message):
    """``sim/latency``: camera-to-actuator latency of the latest commands applied (wall time)."""

    stamp: float = Field(description="wall time of the report, s")
    window: int = Field(gt=0, description="the latest commands per path the figures cover")
    paths: list[PathLatency] = Field(default_factory=list)


SIM_EVENT_PAYLOADS: dict[str, type[Message]] = {
    "command_rejected": CommandRejected,
    "watchdog_stop": WatchdogStop,
    "saturation": Saturation,
    "claim_released": ClaimReleased,
}
