"""route_planner: plans a route over the rooms world's connectivity graph and has the deliberative
sequencer execute it, one coordination skill per edge (K&D 1997, section 4.1; Fig. 7).

Deliberative. Activated with a start place, a goal place and the map pose where the odometry
started, it plans the route with the fewest edges, publishes it (``route``), and activates
``deliberative_sequencer`` with one step per leg, each running ``coordinator`` (deliberative) for
the leg's context; the sequencer runs them one at a time, so no two deliberative skills run side
by side. The route succeeds when the last leg does and fails with the first leg that fails.

Legs and their contexts. The graph puts a door node between the two places a door joins, a corner
node between the two corridors, and a DOCKING edge between room 4 and the dock. A door-passing
leg takes the robot from one place through the door to the other (both DOOR_PASSING edges of the
door node, one traversal), so its context is the door (``door_r1_r4``); a turn leg likewise goes
through the corner (``corridor_corner``); a docking leg is an approach to 1.5 m in front of the
dock (context ``dock_approach``, a passage) and the docking proper (context ``dock``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from pydantic import Field

from ad_arch import Level, Params, Skill, SkillKind, register
from ad_arch.client import ActivationHandle
from ad_arch.errors import CompositionError
from ad_arch.geometry import wrap_angle
from ad_arch.sequencing import SequenceParams
from schemas.composition import SequenceStep, SkillActivation
from schemas.control import SkillState
from schemas.maps import ConnectivityGraph, EdgeSkill, PlaceKind, load_site_map
from schemas.refinement import ContextFact, RoutePlan
from schemas.robot import Pose2D

from .door_passing import Opening, Waypoint

DOOR_APPROACH = 1.4  # m before the door centre: from here the robot heads straight for the door
DOOR_ENTRY = 0.7  # m before the door centre, on the near side
DOOR_EXIT = 0.9  # m beyond it, on the far side
CORNER_EXIT = 1.5  # m from the corner's centre into the next corridor
DOCK_FRONT = 1.5  # m from the recess mouth: where the docking leg starts
DOCK_RECESS_TO_POSE = 0.35  # m from the mouth to the docked pose


@dataclass(frozen=True)
class Leg:
    """One leg of a route: its context (an edge), the kind of skill it needs, where it goes."""

    context: str
    kind: str
    origin: str
    destination: str
    waypoints: tuple[tuple[float, float], ...]
    opening: tuple[float, float, float, float] | None = None
    dock: tuple[float, float, float] | None = None
    reference_duration: float = 10.0

    def facts(self) -> list[ContextFact]:
        return [ContextFact(obj="robot", attribute="place", value=self.origin),
                ContextFact(obj="route", attribute="next", value=self.destination),
                ContextFact(obj="edge", attribute="kind", value=self.kind)]

    def passage_params(self, origin: Pose2D, gains: dict[str, float], max_actions: int) -> dict[str, Any]:
        opening = None
        if self.opening is not None:
            x, y, heading, width = self.opening
            opening = Opening(x=x, y=y, heading=heading, width=width).model_dump()
        return {
            "odometry_origin": origin.model_dump(),
            "waypoints": [Waypoint(x=x, y=y).model_dump() for x, y in self.waypoints],
            "opening": opening,
            "destination": self.destination,
            "gains": gains,
            "context": [f.model_dump() for f in self.facts()],
            "context_name": self.context,
            "max_actions": max_actions,
        }


def rooms_graph() -> ConnectivityGraph:
    """The rooms world's connectivity graph, from its site map."""
    graph = load_site_map("rooms").graph
    if graph is None:
        raise ValueError("the rooms site map has no connectivity graph")
    return graph


def plan_route(graph: ConnectivityGraph, start: str, goal: str) -> RoutePlan:
    """The route with the fewest edges, and the context of each of its legs."""
    for name, place in (("start", start), ("goal", goal)):
        kind = graph.place(place).kind
        if kind in (PlaceKind.DOOR, PlaceKind.CORNER):
            raise ValueError(f"{name}: {place!r} is a {kind.value}; a route starts and ends in a room, a corridor or "
                             "the dock")
    path = graph.shortest_path(start, goal)
    if path is None:
        raise ValueError(f"no route from {start!r} to {goal!r} in the connectivity graph")
    contexts = [leg.context for leg in route_legs(graph, path)]
    return RoutePlan(start=start, goal=goal, places=list(path), contexts=contexts)


def _unit(dx: float, dy: float) -> tuple[float, float]:
    length = math.hypot(dx, dy)
    return dx / length, dy / length


def route_legs(graph: ConnectivityGraph, places: tuple[str, ...] | list[str]) -> list[Leg]:
    legs: list[Leg] = []
    i = 0
    while i < len(places) - 1:
        here, nxt = graph.place(places[i]), graph.place(places[i + 1])
        skills = dict(graph.neighbours(here.name))
        if nxt.name not in skills:
            raise ValueError(f"places: {here.name!r} and {nxt.name!r} are not joined by an edge")
        if nxt.kind is PlaceKind.DOOR or nxt.kind is PlaceKind.CORNER:
            if i + 2 >= len(places):
                raise ValueError(f"places: the route ends in {nxt.name!r}; end it in the place beyond")
            beyond = graph.place(places[i + 2])
            if nxt.kind is PlaceKind.DOOR:
                assert nxt.heading is not None and nxt.width is not None
                ux, uy = math.cos(nxt.heading), math.sin(nxt.heading)
                side = 1.0 if ux * (beyond.x - nxt.x) + uy * (beyond.y - nxt.y) > 0 else -1.0
                points: tuple[tuple[float, float], ...] = (
                    (nxt.x - side * DOOR_APPROACH * ux, nxt.y - side * DOOR_APPROACH * uy),
                    (nxt.x - side * DOOR_ENTRY * ux, nxt.y - side * DOOR_ENTRY * uy), (nxt.x, nxt.y),
                    (nxt.x + side * DOOR_EXIT * ux, nxt.y + side * DOOR_EXIT * uy))
                legs.append(Leg(nxt.name, EdgeSkill.DOOR_PASSING.value, here.name, beyond.name, points,
                                (nxt.x, nxt.y, nxt.heading, nxt.width)))
            else:
                ux, uy = _unit(beyond.x - nxt.x, beyond.y - nxt.y)
                points = ((nxt.x, nxt.y), (nxt.x + CORNER_EXIT * ux, nxt.y + CORNER_EXIT * uy))
                legs.append(Leg(nxt.name, EdgeSkill.TURN.value, here.name, beyond.name, points))
            i += 2
        elif nxt.kind is PlaceKind.DOCK:
            assert nxt.heading is not None
            ux, uy = math.cos(nxt.heading), math.sin(nxt.heading)
            mouth = DOCK_RECESS_TO_POSE
            front = ((nxt.x - (mouth + DOCK_FRONT + 0.5) * ux, nxt.y - (mouth + DOCK_FRONT + 0.5) * uy),
                     (nxt.x - (mouth + DOCK_FRONT) * ux, nxt.y - (mouth + DOCK_FRONT) * uy))
            legs.append(Leg("dock_approach", EdgeSkill.TURN.value, here.name, "dock_front", front))
            into = ((nxt.x - (mouth + 0.4) * ux, nxt.y - (mouth + 0.4) * uy), (nxt.x - 0.02 * ux, nxt.y - 0.02 * uy))
            legs.append(Leg("dock", EdgeSkill.DOCKING.value, "dock_front", nxt.name, into,
                            (nxt.x - mouth * ux, nxt.y - mouth * uy, nxt.heading, 0.8),
                            (nxt.x, nxt.y, nxt.heading)))
            i += 1
        else:
            raise ValueError(f"places: no leg kind for the edge {here.name!r} -> {nxt.name!r} "
                             f"({skills[nxt.name].value})")
    return legs


REFERENCE_SPEED = 0.3  # m/s: door_pass_sonar's speed, which scores about 0.5
REFERENCE_TURN_RATE = 1.0  # rad/s: door_pass_sonar's fastest turn on the spot


def with_reference_durations(legs: list[Leg], start: tuple[float, float], heading: float | None = None,
                             speed: float = REFERENCE_SPEED, turn_rate: float = REFERENCE_TURN_RATE) -> list[Leg]:
    """Each leg's reference duration: its path from the previous leg's end at ``speed``, and its
    turns (from ``heading`` at the start, if known, and at each waypoint) at ``turn_rate``.

    Without the turns a leg that starts by turning round (the corner from corridor_east, 3 m with
    1.5 pi of turning) scored 0.3 lower than a long one (the corner from corridor_south, 10 m and
    pi) for the same skill driving the same way, so Q(C, s) at alpha = 1 jumped with the direction.
    """
    out: list[Leg] = []
    position = start
    for leg in legs:
        length = 0.0
        turning = 0.0
        for point in leg.waypoints:
            step = math.hypot(point[0] - position[0], point[1] - position[1])
            if step > 1e-9:
                direction = math.atan2(point[1] - position[1], point[0] - position[0])
                if heading is not None:
                    turning += abs(wrap_angle(direction - heading))
                heading = direction
            length += step
            position = point
        out.append(Leg(leg.context, leg.kind, leg.origin, leg.destination, leg.waypoints, leg.opening, leg.dock,
                       max(5.0, length / speed + turning / turn_rate)))
    return out


class RoutePlannerParams(Params):
    start: str = Field(min_length=1, description="the place the robot is in")
    goal: str = Field(min_length=1, description="the place to go to")
    odometry_origin: Pose2D = Field(description="map pose at which the odometry read (0, 0, 0)")
    seed: int = Field(default=0, ge=0, description="seed of the coordination's selections")


@register
class RoutePlanner(Skill):
    name = "route_planner"
    level = Level.DELIBERATIVE
    kind = SkillKind.DELIBERATIVE
    params = RoutePlannerParams
    outputs = {"route": RoutePlan}
    rate_hz = 5.0

    def __init__(self) -> None:
        self.plan: RoutePlan | None = None
        self.sequence: ActivationHandle | None = None

    def on_activate(self, params: RoutePlannerParams) -> None:
        graph = rooms_graph()
        try:
            self.plan = plan_route(graph, params.start, params.goal)
        except ValueError as exc:
            raise CompositionError(f"route_planner: {exc}") from exc
        legs = with_reference_durations(route_legs(graph, self.plan.places),
                                         (params.odometry_origin.x, params.odometry_origin.y),
                                         params.odometry_origin.theta)
        steps = []
        for index, leg in enumerate(legs):
            following = legs[index + 1].context if index + 1 < len(legs) else None
            coordination = SkillActivation(skill="coordinator", params=coordinator_params(
                leg, params.odometry_origin, following, params.seed + index))
            steps.append(SequenceStep(name=f"leg_{index}_{leg.context}", skills=[coordination],
                                      on_success="next" if index + 1 < len(legs) else "succeed", on_failure="fail"))
        self.report(detail=f"route {' -> '.join(self.plan.places)}: {len(legs)} legs")
        self.sequence = self.activate("deliberative_sequencer", SequenceParams(steps=steps), timeout=5.0)
        self._published = False

    def step(self) -> RoutePlan | None:
        sequence = self.sequence
        if sequence is not None and sequence.final is not None:
            final = sequence.final
            if final.state is SkillState.SUCCEEDED:
                self.succeed(detail=f"reached {self.plan.goal if self.plan else '?'}: {final.detail}")
            else:
                self.fail(f"route failed: {final.detail}")
            self.sequence = None
        if self.plan is not None and not self._published:
            self._published = True
            return self.plan
        return None

    def on_child_stopped(self, child: str, state: SkillState, detail: str) -> None:
        pass  # the sequencer's final report is read in step()

    def on_deactivate(self) -> None:
        self.sequence = None


def coordinator_params(leg: Leg, origin: Pose2D, next_context: str | None, seed: int) -> dict[str, Any]:
    return {
        "context": leg.context,
        "kind": leg.kind,
        "origin": leg.origin,
        "destination": leg.destination,
        "waypoints": [[x, y] for x, y in leg.waypoints],
        "opening": list(leg.opening) if leg.opening is not None else None,
        "dock": list(leg.dock) if leg.dock is not None else None,
        "reference_duration": leg.reference_duration,
        "next_context": next_context,
        "odometry_origin": origin.model_dump(),
        "seed": seed,
    }


def leg_from_params(params: Any) -> Leg:
    return Leg(
        context=params.context,
        kind=params.kind,
        origin=params.origin,
        destination=params.destination,
        waypoints=tuple((float(p[0]), float(p[1])) for p in params.waypoints),
        opening=None if params.opening is None else tuple(params.opening),
        dock=None if params.dock is None else tuple(params.dock),
        reference_duration=params.reference_duration,
    )
