"""Teaching the learned passage skill (``skills.door_learning``) in the rooms world, in this process:
the scripted teacher's demonstrations through doors of several widths, and its feedback after an
application (steps 9-13 of K&D 1997, section 3.1).

    state, records = teach_passage(world, store)      # demonstrations -> the model in ``store``

The demonstrations are legs of routes over the rooms graph (``DEMONSTRATION_ROUTES``: the 1.5, 1.2,
0.9 and 0.7 m doors), each from its start place, turned away from the door by the angle given so
that turning towards it is demonstrated too.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from ad_arch.errors import TeachingError
from ad_arch.memory import LongTermMemory
from ad_arch.refinement.persistence import skill_from_state, skill_to_state
from ad_arch.refinement.skill import application_key
from ad_arch.refinement.srv import ApplicationReport, refine_after_application
from ad_arch.refinement.teacher import TeacherView
from schemas.refinement import ApplicationRecord, DemonstrationRecord, RefinableSkillState
from schemas.robot import Pose2D
from simulator.world import SimWorld
from skills.door_learning import (
    NAME,
    PASSAGE_REFINEMENT,
    DoorPassLearned,
    PassageDemonstrator,
    PassageJudge,
    build_passage_model,
    clone_model_key,
)
from skills.route_planner import Leg, plan_route, rooms_graph, route_legs

from .teaching import SimTeacher, TeachingSession, WorldBackend, application_from_record

# (start place, goal place, heading of the start from facing the first waypoint)
DEMONSTRATION_ROUTES: tuple[tuple[str, str, float], ...] = (
    ("room_1", "room_4", 2.0),  # door_r1_r4, 1.5 m
    ("corridor_south", "room_2", 0.3),  # door_r2_corridor, 1.2 m
    ("corridor_east", "room_3", -2.0),  # door_r3_east, 0.9 m
    ("room_3", "room_4", -0.3),  # door_r3_r4, 0.7 m
)


def route_leg(start: str, goal: str) -> Leg:
    graph = rooms_graph()
    legs = route_legs(graph, plan_route(graph, start, goal).places)
    if len(legs) != 1:
        raise ValueError(f"{start} -> {goal}: a demonstration is one passage, this route has {len(legs)} legs")
    return legs[0]


def leg_params(leg: Leg, origin: Pose2D, max_actions: int) -> dict[str, Any]:
    """The learned skill's activation parameters for a leg (the hand-made skills' without gains)."""
    params = leg.passage_params(origin, {}, max_actions)
    del params["gains"]
    return params


def judge_for(leg: Leg, budget: int = PASSAGE_REFINEMENT.max_actions) -> PassageJudge:
    return PassageJudge(PassageDemonstrator(leg.waypoints, _opening(leg)), budget)


def _opening(leg: Leg) -> Any:
    from skills.door_passing import Opening

    if leg.opening is None:
        return None
    x, y, heading, width = leg.opening
    return Opening(x=x, y=y, heading=heading, width=width)


def teach_passage(world: SimWorld, routes: Sequence[tuple[str, str, float]] = DEMONSTRATION_ROUTES,
                  seed: int = 0) -> tuple[WorldBackend, RefinableSkillState, list[DemonstrationRecord]]:
    """The teacher demonstrates each route's passage; the model built from them goes to the backend's store."""
    backend = WorldBackend(world, DoorPassLearned, 0.1, seed=seed)
    records = []
    for start, goal, turned in routes:
        leg = route_leg(start, goal)
        here = rooms_graph().place(start)
        wx, wy = leg.waypoints[0]
        heading = math.atan2(wy - here.y, wx - here.x) + turned
        judge = judge_for(leg)
        session = TeachingSession(backend, NAME, judge, PASSAGE_REFINEMENT,
                                  base_params=leg_params(leg, Pose2D(x=0.0, y=0.0, theta=0.0), 600))
        record = session.demonstrate(Pose2D(x=here.x, y=here.y, theta=heading))
        if not record.reached_goal:
            raise TeachingError(f"the scripted teacher's demonstration {start} -> {goal} did not reach the goal")
        records.append(record)
    state = build_passage_model(records)
    backend.store.store(clone_model_key(NAME), state)
    return backend, state, records


@dataclass
class PassageFeedback:
    """Steps 9-13 after an application of the learned skill on a leg, from the scripted teacher."""

    store: LongTermMemory

    def refine(self, world: SimWorld, leg: Leg, activation_id: str) -> ApplicationReport | None:
        record = self.store.load(application_key(NAME), ApplicationRecord)
        if record is None or record.activation_id != activation_id:
            return None
        judge = judge_for(leg)

        def view() -> TeacherView:
            truth = world.truth()
            return TeacherView(world.time, Pose2D(x=truth.robot.x, y=truth.robot.y, theta=truth.robot.theta),
                               truth.v, world.bumper())

        refinable = skill_from_state(record.model)
        report = refine_after_application(refinable, application_from_record(record), SimTeacher(judge, view),
                                          PASSAGE_REFINEMENT)
        self.store.store(record.model_key, skill_to_state(refinable, record.model.situation, record.model.revision + 1))
        return report
