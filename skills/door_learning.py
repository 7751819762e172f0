"""door_pass_learned: takes the robot through a door (or round a corner) of the rooms world with a
passage skill learned from a teacher's demonstrations and refined while used (K&D 1997, section 4).

A :class:`~ad_arch.refinement.skill.RefinedSkill` on the base at 10 Hz, activated with the same
leg as the hand-made passage skills (``skills.door_passing``: waypoints on the map, the opening,
the odometry origin). Its situation x(t), from odometry corrected at the door
(:class:`~skills.door_passing.DoorLocalisation`) and the sonars:

* ``bearing``: the heading error to the next waypoint of the passage (the first the robot has not
  passed, along the path or within 0.2 m of it), rad;
* ``to_goal``: the length of the path left to the last waypoint, up to ``TO_GOAL_CAP`` (3 m: a
  longer way looks the same);
* ``clearance``: the shortest reading of the flank sonars (30-105 deg to either side), up to 1 m;
* ``centring``: inside the opening, the free space on the left less that on the right (sonars
  45-105 deg to each side), within +-0.5 m; 0 outside it;
* ``bumper``: 0 or 1.

Learning (:func:`build_passage_model`), from demonstrations through doors of several widths by
the scripted teacher (:class:`PassageDemonstrator`, which drives on the true pose):

* C_s: a normalised time-delay RBF network from the demonstrated (v, omega); r_s the same on
  r_n(t) = gamma^(T - t), the first situation worth 0.8; inputs divided by their demonstrated
  spread;
* t_s: a region list, the box of the demonstrations' final situations (to_goal within 5 cm of
  the longest final one; any bearing, clearance and centring; bumper released);
* e_s: a region list, the box of every demonstrated situation widened by ``error_margin``:
  a clearance below the narrowest demonstrated one by 3 cm, or the bumper, is outside it;
* gamma_r: a quarter of the demonstrated action range.

A_s: the edge is a door passing or a turn (``edge:kind``). E_s: the robot is in the passage's
destination (``robot:place``), set per activation.

Refinement on line is the refined skill's (new clusters for new situations, SRV exploration);
steps 9-13 run where a teacher watches (``experiments.routes`` with its scripted teacher). A clone
for a door is the same skill with its own model in memory (``model_key``), copied from the
original when the clone is first used (:func:`clone_model_key`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from ad_arch import Level, SkillKind, from_sensor, register
from ad_arch.geometry import wrap_angle
from ad_arch.memory import LongTermMemory
from ad_arch.refinement.arrays import FloatArray
from ad_arch.refinement.persistence import skill_to_state
from ad_arch.refinement.region_list import error_regions_from_demonstrations, termination_regions_from_demonstrations
from ad_arch.refinement.skill import ADVICE_SENSOR, RefinedParams, RefinedSkill, model_key
from ad_arch.refinement.skill_model import (
    AttributeRequirement,
    ContextRequirements,
    Fact,
    Postconditions,
    RefinableSkill,
    SkillIdentity,
    SkillModel,
)
from ad_arch.refinement.srv import RefinementConfig, demonstration_reinforcement, exploration_width_from_demonstration
from ad_arch.refinement.tdrbf import ClusteringConfig, Demonstration, TimeDelayRBFNetwork
from ad_arch.refinement.teacher import TeacherView
from schemas.refinement import DemonstrationRecord, RefinableSkillState, TeacherAdvice
from schemas.robot import BaseVelocityCommand, BumperState, Odometry, Pose2D, RangeScan

from .base_drive import DrivesBase
from .door_passing import (
    CONTROL_HZ,
    FLANK_SONARS,
    LEFT_SONARS,
    RIGHT_SONARS,
    DoorLocalisation,
    Opening,
    PassageGains,
    Waypoint,
    first_not_passed,
    lateral_room,
    map_pose,
    next_waypoint,
)
from .localisation import map_walls

NAME = "door_pass_learned"
SITUATION = ("bearing", "to_goal", "clearance", "centring", "bumper")
TO_GOAL_CAP = 3.0
CLEARANCE_CAP = 1.0
CENTRING_CAP = 0.5
PASSAGE_KINDS = frozenset({"door_passing", "turn"})
# Waypoint tracking and the door's zone as the hand-made skills have them.
TRACKING = PassageGains(speed=0.3, door_speed=0.3, turn=1.5, max_turn=1.0, centring=0.0)


def clone_model_key(variant: str) -> str:
    """Where a variant of the learned skill keeps its model: the original's (``skills/NAME/model``),
    or a clone's own (``door_pass_learned@door_r3_r4``: ``skills/door_pass_learned-door_r3_r4/model``,
    as a memory key takes no '@')."""
    return model_key(variant.replace("@", "-"))


def ensure_clone_model(store: LongTermMemory, variant: str, source: str = NAME) -> str:
    """The model key of ``variant``; a clone's model starts as a copy of its source's."""
    key = clone_model_key(variant)
    if variant != source and store.load(key, RefinableSkillState) is None:
        original = store.load(clone_model_key(source), RefinableSkillState)
        if original is not None:
            store.store(key, original)
    return key


@dataclass
class PassageTrack:
    """Where the robot is along a passage: the next waypoint, the path left, the door's zone."""

    waypoints: tuple[tuple[float, float], ...]
    opening: Opening | None
    index: int | None = None

    def features(self, x: float, y: float, theta: float) -> tuple[float, float, bool]:
        """(bearing to the next waypoint, path length left, inside the opening's zone)."""
        # The first waypoint not passed yet: one passed wide of it (beyond it along the path) counts too.
        passed = first_not_passed(self.waypoints, x, y, TRACKING.passed_lateral)
        self.index = passed if self.index is None else max(self.index, passed)
        self.index = next_waypoint(self.waypoints, self.index, x, y, TRACKING.switch_radius)
        wx, wy = self.waypoints[self.index]
        bearing = wrap_angle(math.atan2(wy - y, wx - x) - theta)
        left = math.hypot(wx - x, wy - y)
        for (ax, ay), (bx, by) in zip(self.waypoints[self.index:], self.waypoints[self.index + 1:], strict=False):
            left += math.hypot(bx - ax, by - ay)
        inside = False
        if self.opening is not None:
            o = self.opening
            c, s = math.cos(o.heading), math.sin(o.heading)
            along = c * (x - o.x) + s * (y - o.y)
            across = -s * (x - o.x) + c * (y - o.y)
            inside = abs(along) < TRACKING.opening_zone and abs(across) < o.width
        return bearing, left, inside


def passage_situation(track: PassageTrack, pose: tuple[float, float, float], readings: Sequence[float],
                      bumper: bool) -> FloatArray:
    bearing, left, inside = track.features(*pose)
    clearance = min(readings[i] for i in FLANK_SONARS)
    centring = lateral_room(list(readings), LEFT_SONARS) - lateral_room(list(readings), RIGHT_SONARS) if inside else 0.0
    return np.array([bearing, min(left, TO_GOAL_CAP), min(clearance, CLEARANCE_CAP),
                     float(np.clip(centring, -CENTRING_CAP, CENTRING_CAP)), 1.0 if bumper else 0.0])


class LearnedPassageParams(RefinedParams):
    odometry_origin: Pose2D = Field(description="map pose at which the odometry read (0, 0, 0)")
    waypoints: list[Waypoint] = Field(min_length=1, description="map points to pass, the last is the goal")
    opening: Opening | None = Field(default=None, description="the door the passage goes through")
    destination: str = Field(default="", description="the place the passage ends in (E_s: robot:place)")
    site_map: str = Field(default="rooms", pattern="^(rooms|docking|visual_target)$",
                          description="the site map whose walls the pose is matched to near the door")


@register
class DoorPassLearned(DrivesBase, RefinedSkill):
    name = NAME
    level = Level.AUTOMATIC
    kind = SkillKind.SENSORIMOTOR
    params = LearnedPassageParams
    inputs = {
        "ranges": from_sensor("ranges", RangeScan),
        "odometry": from_sensor("odometry", Odometry),
        "bumper": from_sensor("bumper", BumperState),
        "advice": from_sensor(ADVICE_SENSOR, TeacherAdvice),
    }
    actuators = {"base": BaseVelocityCommand}
    rate_hz = CONTROL_HZ

    def __init__(self) -> None:
        super().__init__()
        self.origin: Pose2D | None = None
        self.track: PassageTrack | None = None
        self.localisation: DoorLocalisation | None = None
        self.destination = ""

    def on_activate(self, params: Any) -> None:
        assert isinstance(params, LearnedPassageParams)
        self.origin = params.odometry_origin
        points = tuple((w.x, w.y) for w in params.waypoints)
        self.track = PassageTrack(points, params.opening)
        anchor = (params.opening.x, params.opening.y) if params.opening is not None else None
        g = TRACKING
        self.localisation = DoorLocalisation(anchor, g.localise_radius, g.localise_step, g.localise_turn,
                                             map_walls(params.site_map))
        self.destination = params.destination
        super().on_activate(params)

    def skill_model(self, params: Any) -> SkillModel:
        model = super().skill_model(params)
        effects = (Fact("robot", "place", self.destination),) if self.destination else ()
        return replace(model, effects=Postconditions(effects))

    def candidate_situation(self) -> list[str]:
        return list(SITUATION)

    def situation(self, components: list[str] | None = None, ranges: RangeScan | None = None,
                  odometry: Odometry | None = None, bumper: BumperState | None = None,
                  **_: Any) -> FloatArray | None:
        if ranges is None or odometry is None or bumper is None or self.origin is None or self.track is None:
            return None
        if components is not None and list(components) != list(SITUATION):
            raise ValueError(f"situation components {components}: {NAME} records {list(SITUATION)}")
        if self.localisation is not None:
            self.origin = self.localisation.corrected_origin(self.origin, odometry, ranges)
        return passage_situation(self.track, map_pose(self.origin, odometry), ranges.ranges, bumper.pressed)


# ---- the teacher (it sees the real pose) -------------------------------------------------------


@dataclass
class PassageDemonstrator:
    """How the scripted teacher drives a passage, from the true pose: it heads for the next
    waypoint (turning on the spot while it is more than a radian off), at ``cruise`` and at
    ``door`` speed in the opening, slowing for the last waypoint, and stops within ``stop_within``."""

    waypoints: tuple[tuple[float, float], ...]
    opening: Opening | None
    cruise: float = 0.4
    door: float = 0.3
    turn_gain: float = 2.0
    max_turn: float = 1.2
    stop_within: float = 0.15
    track: PassageTrack = field(init=False)

    def __post_init__(self) -> None:
        self.track = PassageTrack(self.waypoints, self.opening)

    def done(self, pose: Pose2D) -> bool:
        gx, gy = self.waypoints[-1]
        return math.hypot(gx - pose.x, gy - pose.y) <= self.stop_within

    def action(self, pose: Pose2D) -> FloatArray:
        if self.done(pose):
            return np.zeros(2)
        bearing, left, inside = self.track.features(pose.x, pose.y, pose.theta)
        omega = float(np.clip(self.turn_gain * bearing, -self.max_turn, self.max_turn))
        if abs(bearing) > 1.0:
            return np.array([0.0, omega])
        speed = min(self.door if inside else self.cruise, 0.6 * left + 0.05)
        return np.array([speed * math.cos(bearing) ** 2, omega])


@dataclass
class PassageJudge:
    """When the scripted teacher calls a passage done or wrong: the goal is the last waypoint
    (within ``goal_radius``), an error is the bumper. Overall evaluation (step 10): 1 - 0.5 T / budget
    for a passage in T actions, -0.5 for a failure."""

    demonstrator: PassageDemonstrator
    budget: int
    goal_radius: float = 0.25

    def is_goal(self, view: TeacherView) -> bool:
        gx, gy = self.demonstrator.waypoints[-1]
        return math.hypot(gx - view.pose.x, gy - view.pose.y) <= self.goal_radius

    def is_error(self, view: TeacherView) -> bool:
        return view.bumper

    def should_abort(self, view: TeacherView) -> bool:
        return view.bumper

    def demonstrate(self, view: TeacherView) -> FloatArray | None:
        return None if self.demonstrator.done(view.pose) else self.demonstrator.action(view.pose)

    def advise(self, view: TeacherView) -> FloatArray | None:
        return self.demonstrator.action(view.pose)

    def overall_evaluation(self, actions: int, reached_goal: bool) -> float | None:
        return max(0.05, 1.0 - 0.5 * actions / self.budget) if reached_goal else -0.5


# ---- building the skill from demonstrations ------------------------------------------------------


class PassageLearning(BaseModel):
    """How :func:`build_passage_model` turns demonstrations into a skill (see the module docstring)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    control: ClusteringConfig = ClusteringConfig(
        cluster_radius=0.5, output_tolerance=0.05, insertion_threshold=0.3, overlap_threshold=0.3,
        similar_overlap=0.6, hidden_delays=1, training_epochs=300, normalised_output=True)
    evaluation_output_tolerance: float = Field(default=0.15, gt=0.0)
    demonstration_evaluation: float = Field(default=0.8, gt=0.0, le=1.0)
    goal_margin: float = Field(default=0.05, gt=0.0, description="m of to_goal beyond the demonstrated final ones")
    error_margin: tuple[float, float, float, float, float] = (math.pi, 0.5, 0.03, 2 * CENTRING_CAP, 0.4)
    exploration_fraction: float = Field(default=0.25, gt=0.0, le=1.0)


DEFAULT_PASSAGE_LEARNING = PassageLearning()
PASSAGE_REFINEMENT = RefinementConfig(max_actions=600, control_rate=0.05, critic_rate=0.3, discount=0.99)


def build_passage_model(demonstrations: Sequence[DemonstrationRecord],
                        learning: PassageLearning = DEFAULT_PASSAGE_LEARNING,
                        context: str = "rooms") -> RefinableSkillState:
    """C_s, r_s, t_s, e_s and gamma_r of the passage skill from the teacher's demonstrations."""
    if not demonstrations:
        raise ValueError("demonstrations: pass at least one demonstration of a passage")
    for index, record in enumerate(demonstrations):
        if list(record.situation) != list(SITUATION):
            raise ValueError(f"demonstrations[{index}]: records {record.situation}, a passage records "
                             f"{list(SITUATION)}; record it with {NAME} in mode=demonstrate")
        if record.reached_goal is False:
            raise ValueError(f"demonstrations[{index}]: the teacher judged it did not pass; demonstrate again")
    demos = [Demonstration(np.asarray(r.states[:-1], dtype=np.float64), np.asarray(r.actions, dtype=np.float64))
             for r in demonstrations]
    inputs = np.concatenate([d.inputs for d in demos])
    actions = np.concatenate([d.targets for d in demos])
    spread = inputs.std(axis=0)
    scale = np.where(spread > 0.0, spread, 1.0)
    control = TimeDelayRBFNetwork.from_demonstrations(demos, learning.control, scale)
    evaluation_demos = []
    for demo in demos:
        steps = demo.inputs.shape[0]
        discount = learning.demonstration_evaluation ** (1.0 / max(1, steps - 1))
        evaluation_demos.append(Demonstration(demo.inputs, demonstration_reinforcement(steps, discount)[:, None]))
    evaluation_config = learning.control.model_copy(update={"output_tolerance": learning.evaluation_output_tolerance})
    evaluation = TimeDelayRBFNetwork.from_demonstrations(evaluation_demos, evaluation_config, scale)
    visited = np.concatenate([np.asarray(r.states, dtype=np.float64) for r in demonstrations])
    finals = np.stack([np.asarray(r.states[-1], dtype=np.float64) for r in demonstrations])
    goal_margin = np.array([math.pi, learning.goal_margin, CLEARANCE_CAP, 2 * CENTRING_CAP, 0.4])
    termination = termination_regions_from_demonstrations(
        finals, margin=goal_margin, new_region_half_width=goal_margin, max_growth=goal_margin * 2.0)
    margin = np.asarray(learning.error_margin)
    skill = RefinableSkill(
        identity=SkillIdentity(NAME, context),
        control=control,
        evaluation=evaluation,
        error_regions=error_regions_from_demonstrations(visited, margin=margin, new_region_half_width=margin,
                                                        max_growth=margin),
        termination_regions=termination,
        exploration_width=learning.exploration_fraction * exploration_width_from_demonstration(actions),
        applicability=ContextRequirements((AttributeRequirement("edge", "kind", PASSAGE_KINDS),)),
        effects=Postconditions(()),
    )
    return skill_to_state(skill, list(SITUATION))
