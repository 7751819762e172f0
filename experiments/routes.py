"""Routes over the rooms world in this process (the refinement benchmark): the coordinator's choices
(``skills.coordinator``) and the passage and docking skills run by ``simulator.inprocess``'s
runner against a SimWorld, instead of the skill processes and zenoh."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from ad_arch.memory import LongTermMemory
from ad_arch.refinement.integration import RouteCoordination, Selection
from ad_arch.skill import Skill
from experiments.door_teaching import PassageFeedback
from schemas.control import SkillState
from schemas.robot import Pose2D
from simulator.inprocess import WorldSkillRunner
from simulator.world import SimWorld
from skills.coordinator import LegOutcome, activation_for, conclude, evaluation_for, fallback_for, origin_after_teleport
from skills.docking import Docking
from skills.door_learning import NAME as LEARNED
from skills.door_learning import DoorPassLearned, ensure_clone_model
from skills.door_passing import PASSAGE_SKILLS, PassageSkill
from skills.route_planner import Leg, plan_route, rooms_graph, route_legs, with_reference_durations


@dataclass
class RouteRun:
    """One route execution: every leg's attempts and decisions; rescues when no attempt succeeded."""

    start: str
    goal: str
    legs: list[tuple[Leg, LegOutcome]]
    rescued: int

    @property
    def completed(self) -> bool:
        return self.rescued == 0 and all(outcome.succeeded for _, outcome in self.legs)


class WorldRoutes:
    """Routes over the rooms world in this process: the same coordination and skills as the
    processes, with ``WorldSkillRunner`` in place of zenoh.

    Each route starts with the robot's pose known (as after a localisation); within a route the
    skills see odometry only. A leg that no candidate managed is finished by putting the robot at
    the leg's end (a person carrying it there), so that a long run of routes can go on.
    """

    def __init__(self, world: SimWorld, coordination: RouteCoordination, model_store: LongTermMemory | None = None,
                 control_period: float = 0.1, localise_every_leg: bool = False,
                 feedback: PassageFeedback | None = None) -> None:
        self.feedback = feedback
        self.runs = 0
        self.localise_every_leg = localise_every_leg
        self.world = world
        self.coordination = coordination
        self.model_store = model_store
        self.runner = WorldSkillRunner(world, control_period)
        self.graph = rooms_graph()

    def _origin(self) -> Pose2D:
        truth = self.world.truth().robot
        odometry = self.world.odometry()
        return origin_after_teleport(Pose2D(x=truth.x, y=truth.y, theta=truth.theta),
                                     (odometry.x, odometry.y, odometry.theta))

    def _skill(self, name: str) -> Skill:
        if name == "docking":
            skill = Docking()
            skill.model_store = self.model_store
            return skill
        if name == LEARNED:
            learned = DoorPassLearned()
            learned.model_store = self.model_store
            return learned
        return PASSAGE_SKILLS[name]()

    def run(self, start: str, goal: str, rng: np.random.Generator) -> RouteRun:
        plan = plan_route(self.graph, start, goal)
        origin = self._origin()
        here = self.world.truth().robot
        legs = with_reference_durations(route_legs(self.graph, plan.places), (here.x, here.y), here.theta)
        done: list[tuple[Leg, LegOutcome]] = []
        rescued = 0
        for index, leg in enumerate(legs):
            following = legs[index + 1].context if index + 1 < len(legs) else None
            if self.localise_every_leg:
                origin = self._origin()
            outcome = LegOutcome()
            selection: Selection | None = self.coordination.select(leg.context, leg.kind, rng)
            for attempt in range(2):
                assert selection is not None
                self.runs += 1
                name, params, budget = activation_for(leg, selection, origin, seed=self.runs)
                skill = self._skill(name)
                if name == LEARNED and self.model_store is not None:
                    ensure_clone_model(self.model_store, selection.variant.name)
                activation_id = f"route-{self.runs}"
                result = self.runner.run(skill, skill.params.model_validate(params), max_duration=budget,
                                         activation_id=activation_id)
                if name == LEARNED and self.feedback is not None:
                    self.feedback.refine(self.world, leg, activation_id)
                succeeded = result.outcome.state is SkillState.SUCCEEDED
                if isinstance(skill, PassageSkill | DoorPassLearned) and skill.origin is not None:
                    origin = skill.origin  # corrected at the door: the next leg starts from it
                evaluation = evaluation_for(leg, selection, succeeded, result.duration, result.outcome.detail,
                                            fallback=attempt > 0)
                conclude(self.coordination, leg, selection, evaluation, following, outcome)
                if succeeded:
                    break
                selection = fallback_for(self.coordination, leg, selection.variant.name)
                if selection is None:
                    break
            if not outcome.succeeded:
                rescued += 1
                self._carry_to_end(leg)
                origin = self._origin()
            done.append((leg, outcome))
        return RouteRun(start, goal, done, rescued)

    def _carry_to_end(self, leg: Leg) -> None:
        (x0, y0), (x1, y1) = leg.waypoints[-2] if len(leg.waypoints) > 1 else leg.waypoints[-1], leg.waypoints[-1]
        heading = math.atan2(y1 - y0, x1 - x0) if (x1, y1) != (x0, y0) else 0.0
        if leg.dock is not None:
            x1, y1 = leg.dock[0] - 0.05 * math.cos(leg.dock[2]), leg.dock[1] - 0.05 * math.sin(leg.dock[2])
            heading = leg.dock[2]
        self.world.set_base_velocity(0.0, 0.0)
        self.world.place_robot(x1, y1, heading)


# A tour of eight routes over the rooms world: each of the six doors once, the corridor corner both ways.
TOUR = (
    ("corridor_south", "room_2"),
    ("room_2", "corridor_east"),
    ("corridor_east", "room_3"),
    ("room_3", "room_4"),
    ("room_4", "room_1"),
    ("room_1", "corridor_south"),
    ("corridor_south", "corridor_east"),
    ("corridor_east", "corridor_south"),
)


@dataclass(frozen=True)
class Attempt:
    """One attempt at one leg of a tour: which route execution, where, by which variant, how it went."""

    execution: int
    context: str
    variant: str
    skill: str
    succeeded: bool
    duration: float
    evaluation: float
    first: bool


def run_tours(coordination: RouteCoordination, loops: int, seed: int,
              on_route: Callable[[int], None] | None = None) -> list[Attempt]:
    """``loops`` tours in a fresh rooms world, choosing by ``coordination`` (seed of its selections).

    When ``door_pass_learned`` is a candidate, the scripted teacher first demonstrates it through
    four doors (``experiments.door_teaching``) and refines it after each of its applications.
    """
    from experiments.door_teaching import teach_passage
    from simulator.world import SimConfig

    attempts: list[Attempt] = []
    executions = 0
    rng = np.random.default_rng(seed)
    with SimWorld(SimConfig(world="rooms", seed=0, start="corridor")) as world:
        learned = any(v.skill == LEARNED for variants in coordination.base_variants.values() for v in variants)
        if learned:
            backend, _, _ = teach_passage(world, seed=0)
            world.reset(0, "corridor")
            routes = WorldRoutes(world, coordination, model_store=backend.store,
                                 feedback=PassageFeedback(backend.store))
        else:
            routes = WorldRoutes(world, coordination)
        for _ in range(loops):
            for start, goal in TOUR:
                run = routes.run(start, goal, rng)
                executions += 1
                for leg, outcome in run.legs:
                    for index, attempt in enumerate(outcome.attempts):
                        attempts.append(Attempt(executions, leg.context, attempt.variant, attempt.skill,
                                                attempt.succeeded, attempt.duration, attempt.evaluation, index == 0))
                if on_route is not None:
                    on_route(executions)
    return attempts
