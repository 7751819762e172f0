"""door_pass_odometry and door_pass_sonar: take the robot through a door (or round a corner) of the
rooms world along waypoints on the map; two skills of one class that use different sensors.

Both are :class:`~ad_arch.refinement.skill.ModelledSkill` s on the base at 10 Hz, with the skill
model of Kaiser & Dillmann 1997 made by hand:

* x(t): the map pose from odometry (``odometry_origin`` is where the odometry started), the free
  space beside the robot on the left and on the right (from the sonars between 45 and 105 deg to
  each side, as a distance from the robot's flank), the shortest reading of the sonars from 30 to
  105 deg to either side (its clearance), whether that sonar looks ahead of the flank (cosine of
  its angle), and the bumper (0 or 1).
* C_s: pure pursuit of the waypoints (entry point, door centre, exit point), from the first one the
  robot has not passed yet; it turns on the spot while the next waypoint is more than a radian
  off the heading. An application that starts where an earlier one stopped (bumper pressed, or
  too close to a frame) first moves away from the nearest obstacle, straight back or forward,
  until it has ``recovery_clearance`` of room (for at most ``recovery_steps`` actions).
  ``door_pass_odometry`` steers on the map pose alone and drives fast (0.6 m/s).
  ``door_pass_sonar`` drives at 0.3 m/s and, inside the opening, adds a turn towards the side with
  more free space (gain ``centring`` rad/s per metre of left-right difference), so odometry drift
  does not take it into the door frame. The first is better in wide doors (it is faster), the
  second in narrow ones (the first touches their frames).
* e_s: ``collision`` when the bumper is pressed; ``too_close`` when the clearance is below
  ``min_clearance`` (a safety stop before a door frame is touched).
* t_s: ``goal`` within ``goal_radius`` of the last waypoint.
* A_s: the edge being traversed is a door passing, a turn or a docking (``edge:kind``).
  E_s: the robot is at the passage's destination (``robot:place``).

The gains are parameters (``gains``), so that a coordination skill can adapt a variant of the
skill to a context, or a clone of it (section 4.1), without another process.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np
from pydantic import Field, model_validator

from ad_arch import Level, SkillKind, from_sensor, register
from ad_arch.geometry import compose, wrap_angle
from ad_arch.refinement.arrays import FloatArray
from ad_arch.refinement.skill import ModelledParams, ModelledSkill
from ad_arch.refinement.skill_model import (
    AttributeRequirement,
    ContextRequirements,
    Fact,
    LocalSkillModel,
    Postconditions,
    SkillIdentity,
    SkillModel,
)
from schemas.base import Message as BaseMessage
from schemas.robot import BaseVelocityCommand, BumperState, Odometry, Pose2D, RangeScan
from schemas.robot_description import load_robot_description

from .base_drive import DrivesBase
from .localisation import MatchSettings, SonarRing, map_walls, match_pose, origin_for

ROBOT = load_robot_description()
CONTROL_HZ = 10.0
# Sonar i points i * 15 deg counter-clockwise from forward: 6 is left, 18 right, 0 ahead.
LEFT_SONARS = (3, 4, 5, 6, 7)
RIGHT_SONARS = (17, 18, 19, 20, 21)
FLANK_SONARS = (2, 3, 4, 5, 6, 7, 17, 18, 19, 20, 21, 22)
BASE_RADIUS = ROBOT.base_radius  # m: the sonars measure from the skin
SITUATION = ("x", "y", "theta", "left", "right", "clearance", "nearest_ahead", "bumper")


def lateral_room(readings: list[float], sonars: tuple[int, ...]) -> float:
    """Free space beside the robot (m from its side), from sonars that look sideways or ahead-sideways."""
    room = []
    for i in sonars:
        angle = math.radians(15.0 * i)
        room.append((BASE_RADIUS + readings[i]) * abs(math.sin(angle)) - BASE_RADIUS)
    return min(room)
PASSAGE_KINDS = frozenset({"door_passing", "turn", "docking"})


class Waypoint(BaseMessage):
    x: float
    y: float


class Opening(BaseMessage):
    """The narrow part of a passage: centre, direction of passage (either way) and free width."""

    x: float
    y: float
    heading: float
    width: float = Field(gt=0.0)


class PassageParams(ModelledParams):
    odometry_origin: Pose2D = Field(description="map pose at which the odometry read (0, 0, 0)")
    waypoints: list[Waypoint] = Field(min_length=1, description="map points to pass, the last is the goal")
    opening: Opening | None = Field(default=None, description="the door (or recess) the passage goes through")
    destination: str = Field(default="", description="the place the passage ends in (E_s: robot:place)")
    gains: dict[str, float] = Field(default_factory=dict, description="overrides of the skill's gains")
    site_map: str = Field(default="rooms", pattern="^(rooms|docking|visual_target)$",
                          description="the site map whose walls the pose is matched to near the door")

    @model_validator(mode="after")
    def _finite(self) -> PassageParams:
        for name, value in self.gains.items():
            if not math.isfinite(value):
                raise ValueError(f"gains.{name}: must be finite, got {value}")
        return self


@dataclass(frozen=True)
class PassageGains:
    """The adaptable parameters of a passage skill; names are those of ``PassageParams.gains``."""

    speed: float
    door_speed: float
    turn: float
    max_turn: float
    centring: float
    centring_limit: float = 0.5
    goal_radius: float = 0.2
    switch_radius: float = 0.2
    min_clearance: float = 0.04
    opening_zone: float = 0.6
    recovery_clearance: float = 0.12
    recovery_steps: float = 40.0
    passed_lateral: float = 0.4
    localise_radius: float = 2.0
    localise_step: float = 0.05
    localise_turn: float = 0.03

    def updated(self, overrides: Mapping[str, float]) -> PassageGains:
        known = set(self.__dataclass_fields__)
        unknown = sorted(set(overrides) - known)
        if unknown:
            raise ValueError(f"gains: unknown {unknown}; a passage skill has {sorted(known)}")
        values = {**{k: getattr(self, k) for k in known}, **overrides}
        for name in ("speed", "door_speed", "max_turn", "goal_radius", "switch_radius", "opening_zone",
                     "recovery_clearance", "passed_lateral"):
            if values[name] <= 0.0:
                raise ValueError(f"gains.{name}: must be > 0, got {values[name]}")
        for name in ("turn", "centring", "centring_limit", "min_clearance", "recovery_steps", "localise_radius",
                     "localise_step", "localise_turn"):
            if values[name] < 0.0:
                raise ValueError(f"gains.{name}: must be >= 0, got {values[name]}")
        return PassageGains(**values)

    def as_dict(self) -> dict[str, float]:
        return {k: float(getattr(self, k)) for k in self.__dataclass_fields__}


def first_not_passed(waypoints: tuple[tuple[float, float], ...], x: float, y: float, passed_lateral: float) -> int:
    """The first waypoint the robot is not already beyond, along the path and within ``passed_lateral`` of it."""
    index = 0
    while index < len(waypoints) - 1:
        (ax, ay), (bx, by) = waypoints[index], waypoints[index + 1]
        dx, dy = bx - ax, by - ay
        length = math.hypot(dx, dy)
        if length == 0.0:
            index += 1
            continue
        along = ((x - ax) * dx + (y - ay) * dy) / length
        across = abs((x - ax) * dy - (y - ay) * dx) / length
        if along <= 0.0 or across > passed_lateral:
            break
        index += 1
    return index


def next_waypoint(waypoints: tuple[tuple[float, float], ...], index: int, x: float, y: float,
                  switch_radius: float) -> int:
    """The waypoint to head for: ``index``, or a later one once the robot is within ``switch_radius``."""
    while index < len(waypoints) - 1:
        wx, wy = waypoints[index]
        if math.hypot(wx - x, wy - y) > switch_radius:
            break
        index += 1
    return index


@dataclass
class BackingOff:
    """Shared by C_s and e_s: the application started against an obstacle and is moving away."""

    active: bool = False
    started: bool = False
    steps: int = 0


@dataclass
class PassageControl:
    """C_s of a passage: pure pursuit of the waypoints, with sonar centring in the opening.

    An application that starts with the bumper pressed or too close to something (where an
    earlier attempt stopped) first moves away from the nearest obstacle along its heading (back
    if the obstacle is ahead of the flank, forward if behind) until there is room again.
    """

    waypoints: tuple[tuple[float, float], ...]
    opening: Opening | None
    gains: PassageGains
    use_sonar: bool
    backing: BackingOff = field(default_factory=BackingOff)
    index: int = field(default=0)

    def reset(self) -> None:
        self.index = 0
        self.backing.active = False
        self.backing.started = False
        self.backing.steps = 0

    def _in_opening(self, x: float, y: float) -> bool:
        if self.opening is None:
            return False
        o = self.opening
        c, s = math.cos(o.heading), math.sin(o.heading)
        along = c * (x - o.x) + s * (y - o.y)
        across = -s * (x - o.x) + c * (y - o.y)
        return abs(along) < self.gains.opening_zone and abs(across) < o.width

    def _recovering(self, clearance: float, bumper: float) -> bool:
        g = self.gains
        if not self.backing.started:
            self.backing.started = True
            self.backing.active = bumper > 0.5 or clearance < g.min_clearance + 0.03
        if self.backing.active:
            self.backing.steps += 1
            room = bumper < 0.5 and clearance >= g.recovery_clearance
            if room or self.backing.steps > g.recovery_steps:
                self.backing.active = False
        return self.backing.active

    def __call__(self, state: Any) -> FloatArray:
        x, y, theta, left, right, clearance, nearest_ahead, bumper = (float(v) for v in np.asarray(state)[:8])
        g = self.gains
        if not self.backing.started:
            self.index = first_not_passed(self.waypoints, x, y, g.passed_lateral)
        if self._recovering(clearance, bumper):
            return np.array([-0.1 if nearest_ahead >= 0.0 else 0.1, 0.0])
        self.index = next_waypoint(self.waypoints, self.index, x, y, g.switch_radius)
        wx, wy = self.waypoints[self.index]
        distance = math.hypot(wx - x, wy - y)
        heading_error = wrap_angle(math.atan2(wy - y, wx - x) - theta)
        in_opening = self._in_opening(x, y)
        omega = g.turn * heading_error
        if abs(heading_error) > 1.0:
            return np.array([0.0, float(np.clip(omega, -g.max_turn, g.max_turn))])
        if self.use_sonar and in_opening and abs(heading_error) < 0.5:
            # Towards the side with more room; bounded so that it corrects drift, not the route.
            omega += float(np.clip(g.centring * (left - right), -g.centring_limit, g.centring_limit))
        omega = float(np.clip(omega, -g.max_turn, g.max_turn))
        speed = g.door_speed if in_opening else g.speed
        if self.index == len(self.waypoints) - 1:
            speed = min(speed, 0.6 * distance + 0.05)
        return np.array([speed * math.cos(heading_error) ** 2, omega])


@dataclass(frozen=True)
class PassageErrors:
    """e_s: a collision, or too little free space beside the robot (not while backing away)."""

    min_clearance: float
    backing: BackingOff

    def __call__(self, state: Any) -> str | None:
        if self.backing.active:
            return None
        values = np.asarray(state)
        if values[7] > 0.5:
            return "collision"
        if values[5] < self.min_clearance:
            return "too_close"
        return None


@dataclass(frozen=True)
class PassageGoal:
    """t_s: near the last waypoint."""

    goal: tuple[float, float]
    radius: float

    def __call__(self, state: Any) -> str | None:
        values = np.asarray(state)
        return "goal" if math.hypot(values[0] - self.goal[0], values[1] - self.goal[1]) <= self.radius else None


RING = SonarRing.evenly_spaced(ROBOT.sonar_count, ROBOT.base_radius, ROBOT.sonar_max_range)


@dataclass
class DoorLocalisation:
    """The pose correction near a door: within ``radius`` of ``anchor`` (the door's centre), or
    everywhere when ``anchor`` is None (a turn: a corner has no door, and its corridors' walls are
    what fix the pose on the way to it), the map pose is matched to the walls the sonars see
    (``skills.localisation``) and the odometry origin moved to the match, by at most ``step``
    metres and ``turn`` radians per situation, so that one bad match cannot throw the robot off
    its path.

    The match's prior is the odometry pose with the uncertainty this filter keeps: ``prior_xy`` and
    ``prior_theta`` where the passage starts, the match's posterior (at least ``floor_xy`` and
    ``floor_theta``) after a match, growing with the distance driven (``drift_xy`` and
    ``drift_theta`` per metre, the odometry's drift). So the first match near a door moves the
    pose to what the walls say, and later ones only refine it instead of following each scan's noise.
    """

    anchor: tuple[float, float] | None
    radius: float
    step: float
    turn: float
    walls: FloatArray
    prior_xy: float = 0.3
    prior_theta: float = 0.15
    floor_xy: float = 0.02
    floor_theta: float = 0.01
    drift_xy: float = 0.05
    drift_theta: float = 0.03
    corrections: int = 0
    moved: float = 0.0
    sigma: tuple[float, float] = (0.0, 0.0)
    last: tuple[float, float] | None = None

    def __post_init__(self) -> None:
        self.sigma = (self.prior_xy, self.prior_theta)

    def corrected_origin(self, origin: Pose2D, odometry: Odometry, ranges: RangeScan) -> Pose2D:
        pose = map_pose(origin, odometry)
        if self.last is not None:
            driven = math.hypot(odometry.x - self.last[0], odometry.y - self.last[1])
            self.sigma = (min(self.prior_xy, self.sigma[0] + self.drift_xy * driven),
                          min(self.prior_theta, self.sigma[1] + self.drift_theta * driven))
        self.last = (odometry.x, odometry.y)
        if self.radius <= 0.0:
            return origin
        if self.anchor is not None and math.hypot(pose[0] - self.anchor[0], pose[1] - self.anchor[1]) > self.radius:
            return origin
        settings = MatchSettings(prior_xy=self.sigma[0], prior_theta=self.sigma[1])
        match = match_pose(pose, np.asarray(ranges.ranges), RING, self.walls, settings)
        if match is None:
            return origin
        self.sigma = (max(self.floor_xy, max(match.std[:2])), max(self.floor_theta, match.std[2]))
        dx, dy = match.pose[0] - pose[0], match.pose[1] - pose[1]
        shift = math.hypot(dx, dy)
        scale = min(1.0, self.step / shift) if shift > 0.0 else 1.0
        turn = float(np.clip(wrap_angle(match.pose[2] - pose[2]), -self.turn, self.turn))
        corrected = (pose[0] + scale * dx, pose[1] + scale * dy, wrap_angle(pose[2] + turn))
        self.corrections += 1
        self.moved += scale * shift
        x, y, theta = origin_for(corrected, (odometry.x, odometry.y, odometry.theta))
        return Pose2D(x=x, y=y, theta=theta)


class _NoEvaluation:
    def reset(self) -> None:
        pass

    def __call__(self, state: Any) -> FloatArray:
        return np.zeros(1)


def map_pose(origin: Pose2D, odometry: Odometry) -> tuple[float, float, float]:
    """(x, y, theta) on the map of the odometry pose, given where on the map the odometry started."""
    return compose(origin, odometry)


class PassageSkill(DrivesBase, ModelledSkill):
    """The class of both passage skills; a subclass sets ``default_gains`` and ``use_sonar``."""

    level = Level.AUTOMATIC
    kind = SkillKind.SENSORIMOTOR
    params = PassageParams
    inputs = {
        "ranges": from_sensor("ranges", RangeScan),
        "odometry": from_sensor("odometry", Odometry),
        "bumper": from_sensor("bumper", BumperState),
    }
    actuators = {"base": BaseVelocityCommand}
    rate_hz = CONTROL_HZ
    default_gains: ClassVar[PassageGains]
    use_sonar: ClassVar[bool]

    def __init__(self) -> None:
        super().__init__()
        self.origin: Pose2D | None = None
        self.localisation: DoorLocalisation | None = None

    def skill_model(self, params: PassageParams) -> SkillModel:
        gains = self.default_gains.updated(params.gains)
        self.origin = params.odometry_origin
        points = tuple((w.x, w.y) for w in params.waypoints)
        anchor = (params.opening.x, params.opening.y) if params.opening is not None else None
        self.localisation = DoorLocalisation(anchor, gains.localise_radius, gains.localise_step, gains.localise_turn,
                                             map_walls(params.site_map))
        effects = (Fact("robot", "place", params.destination),) if params.destination else ()
        backing = BackingOff()
        return SkillModel(
            identity=SkillIdentity(self.name, params.context_name or "rooms"),
            local=LocalSkillModel(
                control=PassageControl(points, params.opening, gains, self.use_sonar, backing),
                evaluation=_NoEvaluation(),
                error_criterion=PassageErrors(gains.min_clearance, backing),
                termination_criterion=PassageGoal(points[-1], gains.goal_radius),
            ),
            applicability=ContextRequirements((AttributeRequirement("edge", "kind", PASSAGE_KINDS),)),
            effects=Postconditions(effects),
        )

    def situation(self, ranges: RangeScan | None = None, odometry: Odometry | None = None,
                  bumper: BumperState | None = None, **_: Any) -> FloatArray | None:
        if ranges is None or odometry is None or bumper is None or self.origin is None:
            return None
        if self.localisation is not None:
            self.origin = self.localisation.corrected_origin(self.origin, odometry, ranges)
        x, y, theta = map_pose(self.origin, odometry)
        readings = ranges.ranges
        nearest = min(FLANK_SONARS, key=lambda i: readings[i])
        return np.array([x, y, theta, lateral_room(readings, LEFT_SONARS), lateral_room(readings, RIGHT_SONARS),
                         readings[nearest], math.cos(math.radians(15.0 * nearest)), 1.0 if bumper.pressed else 0.0])


@register
class DoorPassOdometry(PassageSkill):
    name = "door_pass_odometry"
    default_gains = PassageGains(speed=0.6, door_speed=0.6, turn=2.0, max_turn=1.5, centring=0.0)
    use_sonar = False


@register
class DoorPassSonar(PassageSkill):
    name = "door_pass_sonar"
    default_gains = PassageGains(speed=0.3, door_speed=0.2, turn=1.5, max_turn=1.0, centring=3.0)
    use_sonar = True


PASSAGE_SKILLS: dict[str, type[PassageSkill]] = {cls.name: cls for cls in (DoorPassOdometry, DoorPassSonar)}
