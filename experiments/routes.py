"""Routes over the rooms world in this process (the refinement benchmark): the coordinator's choices
(``skills.coordinator``) and the passage and docking skills run by ``simulator.inprocess``'s
runner against a SimWorld, instead of the skill processes and zenoh."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ad_arch.memory import LongTermMemory
from ad_arch.refinement.integration import RouteCoordination, Selection
from ad_arch.skill import Skill
from schemas.control import SkillState
from schemas.robot import Pose2D
from simulator.inprocess import WorldSkillRunner
from simulator.world import SimWorld
from skills.coordinator import LegOutcome, activation_for, conclude, evaluation_for, fallback_for, origin_after_teleport
from skills.docking import Docking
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
                 control_period: float = 0.1, localise_every_leg: bool = False) -> None:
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
        return PASSAGE_SKILLS[name]()

    def run(self, start: str, goal: str, rng: np.random.Generator) -> RouteRun:
        plan = plan_route(self.graph, start, goal)
        origin = self._origin()
        here = self.world.truth().robot
        legs = with_reference_durations(route_legs(self.graph, plan.places), (here.x, here.y))
        done: list[tuple[Leg, LegOutcome]] = []
        rescued = 0
        for index, leg in enumerate(legs):
            following = legs[index + 1].context if index + 1 < len(legs) else None
            if self.localise_every_leg:
                origin = self._origin()
            outcome = LegOutcome()
            selection: Selection | None = self.coordination.select(leg.context, leg.kind, rng)
            for _ in range(2):
                assert selection is not None
                name, params, budget = activation_for(leg, selection, origin)
                skill = self._skill(name)
                result = self.runner.run(skill, skill.params.model_validate(params), max_duration=budget)
                succeeded = result.outcome.state is SkillState.SUCCEEDED
                if isinstance(skill, PassageSkill) and skill.origin is not None:
                    origin = skill.origin  # corrected at the door: the next leg starts from it
                evaluation = evaluation_for(leg, selection, succeeded, result.duration, result.outcome.detail)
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
