"""docking: docks the robot in the recess, learned from two demonstrations and refined (K&D 1997, 3.1.1).

A :class:`~ad_arch.refinement.skill.RefinedSkill` on the base, stepped at 10 Hz. Its situation x(t)
is the readings of the sonars that matter plus the offsets of the robot from the docked pose in
the dock's frame (along the recess axis, across it, heading error), from odometry relative to
the dock's known map pose: ``odometry_origin`` says where on the map the odometry started, the
dock pose comes from the map. Ground truth is never read by the skill (the scripted teacher in
``experiments.teaching`` reads it, as a human teacher would look).

Localisation at the dock (:func:`recess_fix`): odometry drifts by several centimetres over the
approach (8 cm across the recess from some starts), more than the dock's tolerance, so inside the
recess the offsets are corrected from the sonars. The echoes are put on the recess's three walls
(back and sides, known from the map) from the odometry's estimate, and the pose that puts them
on their walls is fitted by least squares; a fix that leaves the echoes more than
``max_rms`` off their walls, or moves the estimate further than ``max_correction``, is not
taken. A fix moves the odometry origin by ``gain`` of its correction, so the offsets stay
continuous and the fixes' noise averages out over the steps.

Learning, done by :func:`build_docking_model` from :class:`~schemas.refinement.DemonstrationRecord`
s of all 24 sonars and the offsets:

* Sensor selection: a sonar matters if it had an echo (a reading short of its maximum range) in at
  least 95 % of the demonstrated samples and its reading correlates with a demonstrated action
  component (|Pearson r| >= 0.5). Rear sonars that mostly see nothing, or the far walls as the
  robot turns, drop out.
* Input scaling: each component is divided by its spread in the demonstrations and by its
  relevance, the magnitude of its standardised ridge-regression coefficient on the demonstrated
  actions relative to the largest (at least 0.1), so that the lateral and heading offsets that
  steer the robot count most in the network's distances.
* C_s: a normalised time-delay RBF network (one delay) from the demonstrated actions; r_s: the
  same on r_n(t) = gamma^(T - t), gamma chosen so that a demonstration's first situation is
  worth 0.8 (the teacher's overall evaluation of a demonstration, step 10 of section 3.1).
* t_s: the box of the demonstrations' final situations widened by +-5 cm on each sonar reading,
  +-2 cm along, +-3 cm across and +-0.05 rad in heading (+-8 cm on the sonars lets t_s fire
  short of the dock: in-process, 12 of 24 trials succeeded against 18 at +-5 cm); e_s: the box
  of every demonstrated situation widened by one input scale.
* gamma_r: a quarter of the demonstrated action range. The full range (Fig. 9's reading of
  gamma_r) puts up to +-0.5 rad/s of noise on the turn rate at 10 Hz, and the robot then misses
  the 5 cm / 0.12 rad tolerance of the dock more often (measured in-process, Table 1 setting,
  6 seeds x 4 trials: goal reached in 21 of 24 trials at the full range, 23 at half, 24 at a
  quarter; success 15, 17 and 18).

A_s: the next place on the route is the dock (``route:next = dock``); E_s: the robot is docked
(``robot:place = dock``, ``robot:docked = true``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt
from pydantic import BaseModel, ConfigDict, Field

from ad_arch import Level, SkillKind, from_sensor, register
from ad_arch.geometry import compose, offsets_in, wrap_angle
from ad_arch.refinement.arrays import FloatArray
from ad_arch.refinement.persistence import skill_to_state
from ad_arch.refinement.region_list import error_regions_from_demonstrations, termination_regions_from_demonstrations
from ad_arch.refinement.skill import ADVICE_SENSOR, RefinedParams, RefinedSkill
from ad_arch.refinement.skill_model import (
    AttributeRequirement,
    ContextRequirements,
    Fact,
    Postconditions,
    RefinableSkill,
    SkillIdentity,
)
from ad_arch.refinement.srv import RefinementConfig, demonstration_reinforcement, exploration_width_from_demonstration
from ad_arch.refinement.tdrbf import ClusteringConfig, Demonstration, TimeDelayRBFNetwork
from ad_arch.refinement.teacher import TeacherView
from schemas.maps import DockSpec, load_site_map
from schemas.refinement import DemonstrationRecord, RefinableSkillState, TeacherAdvice
from schemas.robot import BaseVelocityCommand, Odometry, Pose2D, RangeScan
from schemas.robot_description import load_robot_description
from skills.base_drive import DrivesBase
from skills.localisation import WALL_THICKNESS, origin_for

ROBOT = load_robot_description()
SONAR_COUNT = ROBOT.sonar_count
OFFSETS = ("dock_along", "dock_lateral", "dock_heading")
CANDIDATE_SITUATION = tuple(f"range_{i:02d}" for i in range(SONAR_COUNT)) + OFFSETS
CONTROL_HZ = 10.0
MODEL_KEY = "skills/docking/model"


def dock_spec(world: str) -> DockSpec:
    """The dock of a world, from its site map."""
    dock = load_site_map(world).dock
    if dock is None:
        raise ValueError(f"world {world!r} has no dock; docking needs the 'docking' or 'rooms' world")
    return dock


def dock_pose(world: str) -> Pose2D:
    pose = dock_spec(world).pose
    return Pose2D(x=pose.x, y=pose.y, theta=pose.theta)


# The map is known: by default the skill docks at the docking world's dock.
DOCKING_WORLD_DOCK = dock_pose("docking")


class Recess(BaseModel):
    """The dock's recess seen from the docked pose: the walls the sonars localise the robot against."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    width: float = Field(gt=0.0, description="m between the side walls; they lie at +-width/2 across the axis")
    back: float = Field(gt=0.0, description="m from the docked pose to the back wall, along the recess axis")
    mouth: float = Field(gt=0.0, description="m from the docked pose back to the recess mouth (the wall's centre line)")
    front: float = Field(gt=0.0, description="m from the docked pose back to the room-side face of the wall the "
                                             "recess opens in")

    @classmethod
    def of(cls, dock: DockSpec, wall_thickness: float = WALL_THICKNESS) -> Recess:
        mouth = math.hypot(dock.pose.x - dock.mouth[0], dock.pose.y - dock.mouth[1])
        return cls(width=dock.recess_width, back=dock.recess_depth - mouth, mouth=mouth,
                   front=mouth + wall_thickness / 2.0)


DOCKING_WORLD_RECESS = Recess.of(dock_spec("docking"))


class RecessLocalisation(BaseModel):
    """When the sonars' echoes off the recess walls fix the robot's offsets (see :func:`recess_fix`)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    gate: float = Field(default=0.1, gt=0.0, description="m; an echo further than this from every wall is not used")
    inlier_gate: float = Field(default=0.04, gt=0.0,
                               description="m; the echoes the final fit keeps (the sonars' noise is 0.01 m)")
    min_echoes: int = Field(default=4, ge=3, description="echoes off the dock's walls a fix needs")
    max_rms: float = Field(default=0.02, gt=0.0, description="m; the fitted echoes' RMS distance from their walls")
    max_correction: tuple[float, float, float] = Field(
        default=(0.15, 0.15, 0.15), description="the largest change of (along, across, heading) a fix may make")
    iterations: int = Field(default=4, ge=1, description="Gauss-Newton steps per assignment of echoes to walls")
    rounds: int = Field(default=6, ge=1, description="assignments of echoes to walls at the most")
    gain: float = Field(default=0.3, gt=0.0, le=1.0,
                        description="the fraction of a fix's correction taken at once: the fixes' noise (about 1 cm "
                                    "and 0.015 rad each, from the sonars' 1 cm) averages over the steps")


DEFAULT_LOCALISATION = RecessLocalisation()


def map_pose(origin: Pose2D, odometry: Odometry) -> Pose2D:
    """The odometry pose on the map, given where on the map the odometry started."""
    x, y, theta = compose(origin, odometry)
    return Pose2D(x=x, y=y, theta=theta)


def dock_offsets(pose: Pose2D, dock: Pose2D) -> tuple[float, float, float]:
    """The robot in the dock's frame: along the recess axis (< 0 in front), across it, heading error."""
    return offsets_in(dock, pose)


def situation_from(components: Sequence[str], ranges: RangeScan, odometry: Odometry, origin: Pose2D,
                   dock: Pose2D) -> FloatArray:
    """x(t) for the named components from one scan and one odometry reading."""
    offsets = dict(zip(OFFSETS, dock_offsets(map_pose(origin, odometry), dock), strict=True))
    values: list[float] = []
    for name in components:
        if name in offsets:
            values.append(offsets[name])
        elif name.startswith("range_"):
            index = int(name[len("range_"):])
            if not 0 <= index < len(ranges.ranges):
                raise ValueError(f"situation component {name!r}: the scan has {len(ranges.ranges)} readings")
            values.append(ranges.ranges[index])
        else:
            raise ValueError(f"situation component {name!r} is not one of docking's {list(CANDIDATE_SITUATION)}")
    return np.asarray(values, dtype=np.float64)


_BACK, _LEFT, _RIGHT, _FRONT = 0, 1, 2, 3


def _echo_points(ranges: Sequence[float]) -> FloatArray:
    """The echoes as points in the robot's frame (a sonar measures from the skin; no echo: dropped)."""
    readings = np.asarray(ranges, dtype=np.float64)
    angles = np.arange(len(readings)) * ROBOT.sonar_spacing
    echo = readings < ROBOT.sonar_max_range
    distance = ROBOT.base_radius + readings[echo]
    return np.stack([distance * np.cos(angles[echo]), distance * np.sin(angles[echo])], axis=1)


def _walls(points: FloatArray, pose: FloatArray, recess: Recess,
           gate: float) -> tuple[npt.NDArray[np.intp], FloatArray]:
    """Each point's wall (back, left, right, the wall the recess opens in; -1: none within ``gate``)
    and its signed distance from it, with the robot at ``pose`` (along, across, heading)."""
    along, lateral, heading = pose
    c, s = math.cos(heading), math.sin(heading)
    qa = along + points[:, 0] * c - points[:, 1] * s
    ql = lateral + points[:, 0] * s + points[:, 1] * c
    half = recess.width / 2.0
    inside_along = (qa > -recess.mouth) & (qa < recess.back + gate)
    candidates = np.stack([
        np.where(np.abs(ql) <= half + gate, qa - recess.back, np.inf),
        np.where(inside_along, ql - half, np.inf),
        np.where(inside_along, ql + half, np.inf),
        np.where(np.abs(ql) >= half - gate, qa + recess.front, np.inf),
    ], axis=1)
    nearest = np.argmin(np.abs(candidates), axis=1)
    residual = np.asarray(candidates[np.arange(len(points)), nearest], dtype=np.float64)
    return np.where(np.abs(residual) <= gate, nearest, -1).astype(np.intp), residual


def _fit(points: FloatArray, wall: npt.NDArray[np.intp], pose: FloatArray, targets: FloatArray,
         iterations: int) -> FloatArray:
    """Gauss-Newton on (along, across, heading): the pose that puts the used echoes on their walls."""
    used = wall >= 0
    px, py, on = points[used, 0], points[used, 1], wall[used]
    across = (on == _LEFT) | (on == _RIGHT)
    for _ in range(iterations):
        c, s = math.cos(pose[2]), math.sin(pose[2])
        value = np.where(across, pose[1] + px * s + py * c, pose[0] + px * c - py * s)
        jacobian = np.zeros((len(on), 3))
        jacobian[~across, 0] = 1.0
        jacobian[across, 1] = 1.0
        jacobian[:, 2] = np.where(across, px * c - py * s, -px * s - py * c)
        step, *_ = np.linalg.lstsq(jacobian, targets[on] - value, rcond=None)
        pose = pose + step
    return pose


def recess_fix(ranges: Sequence[float], estimate: tuple[float, float, float], recess: Recess,
               config: RecessLocalisation = DEFAULT_LOCALISATION) -> tuple[float, float, float] | None:
    """The robot's offsets from the docked pose (along, across, heading) fitted to the sonars'
    echoes off the dock's walls (the recess's back and sides, and the wall it opens in), starting
    from ``estimate`` (odometry's); None when the echoes do not fix them (too few, or they fit no
    pose well). Without echoes off the recess's sides the offset across stays the estimate's.

    The echoes are put on their nearest wall within ``gate`` and the pose fitted, again from the
    fit until the assignment stays; then the same within ``inlier_gate``, which drops the echoes
    off other things (a corner, the station's edge) that the wide gate let in."""
    points = _echo_points(ranges)
    if len(points) == 0:
        return None
    start = np.asarray(estimate, dtype=np.float64)
    pose = start.copy()
    targets = np.array([recess.back, recess.width / 2.0, -recess.width / 2.0, -recess.front])
    for gate in (config.gate, config.inlier_gate):
        assigned: npt.NDArray[np.intp] | None = None
        for _ in range(config.rounds):
            wall, _residual = _walls(points, pose, recess, gate)
            if assigned is not None and np.array_equal(wall, assigned):
                break
            if np.sum(wall >= 0) < config.min_echoes:
                return None
            assigned = wall
            pose = _fit(points, wall, pose, targets, config.iterations)
    wall, residual = _walls(points, pose, recess, config.inlier_gate)
    used = wall >= 0
    if np.sum(used) < config.min_echoes or float(np.sqrt(np.mean(residual[used] ** 2))) > config.max_rms:
        return None
    change = np.abs(pose - start)
    change[2] = abs(wrap_angle(float(pose[2] - start[2])))
    if np.any(change > np.asarray(config.max_correction)):
        return None
    return float(pose[0]), float(pose[1]), wrap_angle(float(pose[2]))


class DockingParams(RefinedParams):
    odometry_origin: Pose2D = Field(description="map pose at which the odometry read (0, 0, 0): the start pose")
    dock: Pose2D = Field(default=DOCKING_WORLD_DOCK, description="map pose of the docked robot")
    recess: Recess = Field(default=DOCKING_WORLD_RECESS, description="the dock's recess, from the map")
    localise: bool = Field(default=True, description="correct the odometry from the sonars inside the recess")


@register
class Docking(DrivesBase, RefinedSkill):
    name = "docking"
    level = Level.AUTOMATIC
    kind = SkillKind.SENSORIMOTOR
    params = DockingParams
    inputs = {
        "ranges": from_sensor("ranges", RangeScan),
        "odometry": from_sensor("odometry", Odometry),
        "advice": from_sensor(ADVICE_SENSOR, TeacherAdvice),
    }
    actuators = {"base": BaseVelocityCommand}
    rate_hz = CONTROL_HZ

    def __init__(self) -> None:
        super().__init__()
        self.origin: Pose2D | None = None
        self.dock = DOCKING_WORLD_DOCK
        self.recess = DOCKING_WORLD_RECESS
        self.localise = True
        self.localisation = DEFAULT_LOCALISATION
        self.fixes = 0

    def on_activate(self, params: DockingParams) -> None:
        self.origin = params.odometry_origin
        self.dock = params.dock
        self.recess = params.recess
        self.localise = params.localise
        self.fixes = 0
        super().on_activate(params)

    def correct_odometry(self, ranges: RangeScan, odometry: Odometry) -> None:
        """Move the odometry origin so that odometry agrees with a fix from the recess walls, if any."""
        assert self.origin is not None
        estimate = dock_offsets(map_pose(self.origin, odometry), self.dock)
        fix = recess_fix(ranges.ranges, estimate, self.recess, self.localisation)
        if fix is None:
            return
        gain = self.localisation.gain
        along, lateral = (e + gain * (f - e) for e, f in zip(estimate[:2], fix[:2], strict=True))
        heading = estimate[2] + gain * wrap_angle(fix[2] - estimate[2])
        x, y, theta = compose(self.dock, Pose2D(x=along, y=lateral, theta=heading))
        ox, oy, otheta = origin_for((x, y, theta), (odometry.x, odometry.y, odometry.theta))
        self.origin = Pose2D(x=ox, y=oy, theta=otheta)
        self.fixes += 1

    def candidate_situation(self) -> list[str]:
        return list(CANDIDATE_SITUATION)

    def situation(self, components: list[str] | None = None, ranges: RangeScan | None = None,
                  odometry: Odometry | None = None, **_: Any) -> FloatArray | None:
        if ranges is None or odometry is None or self.origin is None or components is None:
            return None
        if self.localise:
            self.correct_odometry(ranges, odometry)
        return situation_from(components, ranges, odometry, self.origin, self.dock)


# ---- the teacher's demonstrations (they see the real pose) -----------------------------------


@dataclass(frozen=True)
class DockingDemonstrator:
    """How the scripted teacher drives into the dock, from the true pose.

    It steers at a point ``look_ahead`` metres beyond the robot along the recess axis (the
    heading that closes the lateral offset smoothly and tends to 0 as the offset does), turns at
    most ``max_turn`` rad/s, slows over the last ``slow_down`` metres, and stops ``stop_short``
    metres before the docked pose.
    """

    look_ahead: float = 0.6
    turn_gain: float = 1.5
    max_turn: float = 0.6
    cruise: float = 0.3
    creep: float = 0.04
    slow_down: float = 0.5
    stop_short: float = 0.015

    def action(self, pose: Pose2D, dock: Pose2D) -> FloatArray:
        along, lateral, heading = dock_offsets(pose, dock)
        remaining = -along
        if remaining <= self.stop_short:
            return np.zeros(2)
        heading_error = wrap_angle(math.atan2(-lateral, self.look_ahead) - heading)
        omega = float(np.clip(self.turn_gain * heading_error, -self.max_turn, self.max_turn))
        alignment = max(0.0, math.cos(heading_error))
        v = max(self.cruise * min(1.0, remaining / self.slow_down) * alignment**2, self.creep * alignment)
        return np.array([v, omega])


def docking_start(dock: Pose2D, mouth_distance: float, lateral: float, heading: float,
                  recess_depth_to_docked: float = 0.35) -> Pose2D:
    """A map pose ``mouth_distance`` in front of the recess mouth, ``lateral`` to its left, and
    turned ``heading`` from facing the dock (the trial starts of the Table 1 analogue)."""
    ux, uy = math.cos(dock.theta), math.sin(dock.theta)
    back = mouth_distance + recess_depth_to_docked
    return Pose2D(
        x=dock.x - back * ux - lateral * uy,
        y=dock.y - back * uy + lateral * ux,
        theta=wrap_angle(dock.theta + heading),
    )


# ---- building the skill from demonstrations --------------------------------------------------


class DockingLearning(BaseModel):
    """How :func:`build_docking_model` turns demonstrations into a skill (see the module docstring)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    min_echo_fraction: float = Field(default=0.95, gt=0.0, le=1.0)
    min_action_correlation: float = Field(default=0.5, ge=0.0, le=1.0)
    relevance_floor: float = Field(default=0.1, gt=0.0, le=1.0)
    ridge: float = Field(default=0.1, gt=0.0, description="ridge penalty per sample, on standardised inputs")
    control: ClusteringConfig = ClusteringConfig(
        cluster_radius=0.5,
        output_tolerance=0.05,
        insertion_threshold=0.3,
        overlap_threshold=0.3,
        similar_overlap=0.6,
        hidden_delays=1,
        training_epochs=300,
        normalised_output=True,
    )
    evaluation_output_tolerance: float = Field(default=0.15, gt=0.0)
    demonstration_evaluation: float = Field(default=0.8, gt=0.0, le=1.0)
    termination_range_margin: float = Field(default=0.05, gt=0.0)
    termination_offset_margin: tuple[float, float, float] = (0.02, 0.03, 0.05)
    error_margin_scales: float = Field(default=1.0, ge=0.0)
    exploration_fraction: float = Field(default=0.25, gt=0.0, le=1.0)


@dataclass(frozen=True)
class SensorSelection:
    """Which sonars the demonstrations showed to matter, and why the others did not."""

    selected: tuple[int, ...]
    echo_fraction: tuple[float, ...]
    action_correlation: tuple[float, ...]

    def describe(self) -> str:
        dropped = [i for i in range(len(self.echo_fraction)) if i not in self.selected]
        return (f"{len(self.selected)} of {len(self.echo_fraction)} sonars selected {list(self.selected)}; "
                f"dropped {dropped}")


@dataclass(frozen=True)
class DockingModel:
    state: RefinableSkillState
    selection: SensorSelection
    relevance: tuple[float, ...]


def select_sonars(states: FloatArray, actions: FloatArray, max_range: float,
                  learning: DockingLearning) -> SensorSelection:
    echo, correlation, selected = [], [], []
    for i in range(SONAR_COUNT):
        readings = states[:, i]
        echo_fraction = float(np.mean(readings < max_range))
        best = 0.0
        if readings.std() > 0.0:
            for k in range(actions.shape[1]):
                if actions[:, k].std() > 0.0:
                    best = max(best, abs(float(np.corrcoef(readings, actions[:, k])[0, 1])))
        echo.append(echo_fraction)
        correlation.append(best)
        if echo_fraction >= learning.min_echo_fraction and best >= learning.min_action_correlation:
            selected.append(i)
    return SensorSelection(tuple(selected), tuple(echo), tuple(correlation))


def _relevance(inputs: FloatArray, targets: FloatArray, spread: FloatArray, ridge: float) -> FloatArray:
    """|standardised ridge coefficient| of each input on the actions, relative to the largest."""
    standardised = (inputs - inputs.mean(axis=0)) / spread
    action_spread = targets.std(axis=0)
    action_spread = np.where(action_spread > 0.0, action_spread, 1.0)
    wanted = (targets - targets.mean(axis=0)) / action_spread
    gram = standardised.T @ standardised + ridge * len(standardised) * np.eye(standardised.shape[1])
    coefficients = np.abs(np.linalg.solve(gram, standardised.T @ wanted)).max(axis=1)
    return np.asarray(coefficients / coefficients.max(), dtype=np.float64)


DEFAULT_LEARNING = DockingLearning()
SONAR_MAX_RANGE = ROBOT.sonar_max_range


def build_docking_model(
    demonstrations: Sequence[DemonstrationRecord],
    learning: DockingLearning = DEFAULT_LEARNING,
    max_range: float = SONAR_MAX_RANGE,
    context: str = "docking_world",
) -> DockingModel:
    """C_s, r_s, t_s, e_s and gamma_r of the docking skill from the teacher's demonstrations."""
    if len(demonstrations) < 1:
        raise ValueError("demonstrations: pass at least one demonstration of docking")
    for index, record in enumerate(demonstrations):
        if list(record.situation) != list(CANDIDATE_SITUATION):
            raise ValueError(
                f"demonstrations[{index}]: records {record.situation[:3]}... but docking demonstrations record "
                f"every sonar and the offsets {list(CANDIDATE_SITUATION)}; record it with mode=demonstrate"
            )
        if record.reached_goal is False:
            raise ValueError(f"demonstrations[{index}]: the teacher judged it did not dock; demonstrate again")
    all_states = np.concatenate([np.asarray(r.states[:-1]) for r in demonstrations])
    all_actions = np.concatenate([np.asarray(r.actions) for r in demonstrations])
    selection = select_sonars(all_states, all_actions, max_range, learning)
    columns = list(selection.selected) + [SONAR_COUNT + i for i in range(len(OFFSETS))]
    sonars = len(selection.selected)
    names = [CANDIDATE_SITUATION[c] for c in columns]

    def encode(states: FloatArray) -> FloatArray:
        return np.asarray(states, dtype=np.float64)[:, columns]

    control_demos = [Demonstration(encode(np.asarray(r.states[:-1])), np.asarray(r.actions)) for r in demonstrations]
    inputs = np.concatenate([d.inputs for d in control_demos])
    spread = inputs.std(axis=0)
    spread = np.where(spread > 0.0, spread, 1.0)
    relevance = _relevance(inputs, all_actions, spread, learning.ridge)
    scale = spread / np.maximum(relevance, learning.relevance_floor)
    control = TimeDelayRBFNetwork.from_demonstrations(control_demos, learning.control, scale)
    evaluation_demos = []
    for demo in control_demos:
        steps = demo.inputs.shape[0]
        discount = learning.demonstration_evaluation ** (1.0 / max(1, steps - 1))
        evaluation_demos.append(Demonstration(demo.inputs, demonstration_reinforcement(steps, discount)[:, None]))
    evaluation_config = learning.control.model_copy(update={"output_tolerance": learning.evaluation_output_tolerance})
    evaluation = TimeDelayRBFNetwork.from_demonstrations(evaluation_demos, evaluation_config, scale)
    visited = np.concatenate([encode(np.asarray(r.states)) for r in demonstrations])
    finals = np.stack([encode(np.asarray(r.states[-1])[None, :])[0] for r in demonstrations])
    sonar_margin = np.full(sonars, learning.termination_range_margin)
    goal_margin = np.concatenate([sonar_margin, learning.termination_offset_margin])
    termination_regions = termination_regions_from_demonstrations(
        finals, margin=goal_margin, new_region_half_width=goal_margin * 2.0, max_growth=goal_margin * 2.0)
    skill = RefinableSkill(
        identity=SkillIdentity("docking", context),
        control=control,
        evaluation=evaluation,
        error_regions=error_regions_from_demonstrations(
            visited, margin=scale * learning.error_margin_scales, new_region_half_width=spread * 0.25,
            max_growth=spread),
        termination_regions=termination_regions,
        exploration_width=learning.exploration_fraction * exploration_width_from_demonstration(all_actions),
        applicability=ContextRequirements((AttributeRequirement("route", "next", frozenset({"dock"})),)),
        effects=Postconditions((Fact("robot", "place", "dock"), Fact("robot", "docked", True))),
    )
    return DockingModel(skill_to_state(skill, names), selection, tuple(float(r) for r in relevance))


def docking_context(place: str = "dock_front") -> list[dict[str, Any]]:
    """The symbolic context in which docking applies: the robot's next place is the dock."""
    return [{"obj": "robot", "attribute": "place", "value": place},
            {"obj": "route", "attribute": "next", "value": "dock"}]


# ---- the scripted teacher's judgement and the teaching task ----------------------------------


@dataclass(frozen=True)
class DockingJudge:
    """When the scripted teacher calls docking done or wrong (it sees the real pose and bumper).

    Goal: the dock's docked region (schemas.maps.DockSpec: 5 cm along and across, 0.12 rad).
    Error: the bumper touches something outside it. The teacher stops the robot once it is
    docked and stands, or when it bumps. Overall evaluation (step 10): 1 - 0.5 T / budget for a
    docking in T actions (at least 0.05), -0.5 for a failure.
    """

    dock: DockSpec
    budget: int
    demonstrator: DockingDemonstrator = DockingDemonstrator()
    standing_speed: float = 0.01

    @property
    def dock_pose(self) -> Pose2D:
        return Pose2D(x=self.dock.pose.x, y=self.dock.pose.y, theta=self.dock.pose.theta)

    def _docked(self, view: TeacherView) -> bool:
        return self.dock.is_docked(view.pose)

    def is_goal(self, view: TeacherView) -> bool:
        return self._docked(view)

    def is_error(self, view: TeacherView) -> bool:
        return view.bumper and not self._docked(view)

    def should_abort(self, view: TeacherView) -> bool:
        return (self._docked(view) and abs(view.speed) < self.standing_speed) or view.bumper

    def demonstrate(self, view: TeacherView) -> FloatArray | None:
        action = self.demonstrator.action(view.pose, self.dock_pose)
        return None if not np.any(action) else action

    def advise(self, view: TeacherView) -> FloatArray | None:
        return self.demonstrator.action(view.pose, self.dock_pose)

    def overall_evaluation(self, actions: int, reached_goal: bool) -> float | None:
        return max(0.05, 1.0 - 0.5 * actions / self.budget) if reached_goal else -0.5


# Starts as (distance in front of the recess mouth, lateral offset to its left, heading from
# facing the dock): the demonstrations come from either side, the trials from in between.
DEMONSTRATION_STARTS = ((1.8, 0.45, -0.3), (1.6, -0.45, 0.3))
TRIAL_STARTS = ((1.5, 0.2, 0.2), (2.0, -0.2, -0.1), (1.2, 0.35, -0.25), (1.8, 0.0, 0.0))


@dataclass(frozen=True)
class DockingTask:
    """Everything a teaching session needs to teach docking in a world."""

    world: str
    judge: DockingJudge
    demonstration_starts: tuple[Pose2D, ...]
    trial_starts: tuple[Pose2D, ...]
    refinement: RefinementConfig
    learning: DockingLearning
    model_key: str = MODEL_KEY
    localise: bool = True

    @property
    def base_params(self) -> dict[str, Any]:
        return {"dock": self.judge.dock_pose.model_dump(), "recess": Recess.of(self.judge.dock).model_dump(),
                "localise": self.localise, "context": docking_context(),
                "context_name": f"{self.world}:dock_front>dock"}

    def build(self, demonstrations: Sequence[DemonstrationRecord]) -> RefinableSkillState:
        return build_docking_model(demonstrations, self.learning, context=self.world).state


def docking_task(world: str = "docking", budget: int = 250, localise: bool = True) -> DockingTask:
    """Docking in ``world``; ``localise=False`` keeps the offsets on odometry alone (the skill before
    the recess fix, for comparison)."""
    dock = dock_spec(world)
    pose = Pose2D(x=dock.pose.x, y=dock.pose.y, theta=dock.pose.theta)
    return DockingTask(
        world=world,
        judge=DockingJudge(dock, budget),
        demonstration_starts=tuple(docking_start(pose, *s) for s in DEMONSTRATION_STARTS),
        trial_starts=tuple(docking_start(pose, *s) for s in TRIAL_STARTS),
        refinement=RefinementConfig(max_actions=budget, control_rate=0.05, critic_rate=0.3, discount=0.99),
        learning=DockingLearning(),
        localise=localise,
    )
