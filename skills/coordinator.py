"""coordinator: on one edge of a route, picks an elementary skill by its Q value and learns from how
it went (K&D 1997, sections 3.2 and 4.1), keeping Q(C, s) and its clones in long-term memory.

Deliberative; activated by the deliberative sequencer with one leg of a route (see
``skills.route_planner``). On activation it loads its state from long-term memory
(``skills/coordinator/state``: Q values, variants with their gains, clones, assignments, the
6-step decisions), draws a variant for the leg's context from the Boltzmann distribution of its
Q values (:class:`~ad_arch.refinement.integration.RouteCoordination`) and activates that skill
with the leg. When the skill ends, the evaluation r (1.5 - t / t_ref within [0.1, 1] on success,
0 on failure; t_ref is the leg's length at 0.3 m/s and its turns at 1 rad/s) updates Q(C, s)
(simple rule, or Watkins' with the next leg's context), the 6-step procedure runs for C, and the
state goes back to memory. A failed
attempt is evaluated and then retried once with the best other candidate, from where the robot
stopped; the coordinator fails if that fails too. The retry's evaluation is kept but does not
update Q: it started where another skill stopped, not where the leg starts.

Candidates per kind of edge: door passing and turns: ``door_pass_odometry`` and
``door_pass_sonar``, and with ``learned`` ``door_pass_learned`` (its clones get their own model in
memory, copied from the original's when first used); docking: ``docking`` (the learned skill, applied as it is) and
``door_pass_sonar`` (into the recess as through a door).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from pydantic import Field

from ad_arch import Level, Params, Skill, SkillKind, register
from ad_arch.client import ActivationHandle
from ad_arch.errors import ActivationRefused, ADError, MemoryError_, RemoteError, RequestTimeout
from ad_arch.memory import LongTermMemory as ModelStore
from ad_arch.refinement.integration import RouteCoordination, Selection, Variant, edge_evaluation
from schemas import Message
from schemas.control import SkillState
from schemas.refinement import CoordinationState, EdgeEvaluation, IntegrationRecord
from schemas.robot import Pose2D

from .door_learning import NAME as LEARNED
from .door_learning import clone_model_key, ensure_clone_model
from .door_passing import DoorPassOdometry, DoorPassSonar
from .localisation import origin_for
from .route_planner import Leg, leg_from_params

STATE_KEY = "skills/coordinator/state"
DOCKING_BUDGET = 300


def make_coordination(rule: str = "simple", learning_rate: float = 1.0, sufficient: float = 0.6,
                      learned: bool = False, transfer: bool = True) -> RouteCoordination:
    """The candidates of the rooms world and the gains a coordination may adapt (gamma_r each);
    ``learned`` adds the passage skill learned from demonstrations (``door_pass_learned``) for
    doors and the corner; with ``transfer`` a candidate new in a door starts at its mean
    evaluation in the other doors (``RouteCoordination.transfer``)."""
    odometry = Variant("door_pass_odometry", "door_pass_odometry", "passage", DoorPassOdometry.default_gains.as_dict())
    sonar = Variant("door_pass_sonar", "door_pass_sonar", "passage", DoorPassSonar.default_gains.as_dict())
    docking = Variant("docking", "docking", "docking", {})
    passages: list[Variant] = [odometry, sonar]
    if learned:
        passages.append(Variant(LEARNED, LEARNED, "learned_passage", {}))
    return RouteCoordination(
        base_variants={"door_passing": passages, "turn": passages, "docking": [docking, sonar]},
        adaptable_gains={
            "door_pass_odometry": {"speed": 0.15, "door_speed": 0.2},
            "door_pass_sonar": {"speed": 0.15, "door_speed": 0.1, "centring": 1.0},
        },
        rule=rule,
        learning_rate=learning_rate,
        transfer=transfer,
        sufficient=sufficient,
    )


def activation_for(leg: Leg, selection: Selection, origin: Pose2D, seed: int = 0) -> tuple[str, dict[str, Any], float]:
    """The skill to activate for the leg, its parameters, and how long it may take (s)."""
    skill = selection.variant.skill
    budget = max(60.0, 4.0 * leg.reference_duration)
    if skill == LEARNED:
        # A clone of the learned skill is the same skill with its own model (refined on line).
        params = leg.passage_params(origin, {}, int(budget * 10))
        del params["gains"]
        params.update(refine=True, seed=seed, model_key=clone_model_key(selection.variant.name))
        return skill, params, budget
    if skill == "docking":
        assert leg.dock is not None
        x, y, theta = leg.dock
        params = {"odometry_origin": origin.model_dump(), "dock": Pose2D(x=x, y=y, theta=theta).model_dump(),
                  "refine": False, "max_actions": DOCKING_BUDGET,
                  "context": [f.model_dump() for f in leg.facts()], "context_name": leg.context}
        return skill, params, budget
    return skill, leg.passage_params(origin, selection.gains, int(budget * 10)), budget


def evaluation_for(leg: Leg, selection: Selection, succeeded: bool, duration: float, detail: str,
                   fallback: bool = False) -> EdgeEvaluation:
    return EdgeEvaluation(context=leg.context, variant=selection.variant.name, skill=selection.variant.skill,
                          evaluation=edge_evaluation(succeeded, duration, leg.reference_duration),
                          succeeded=succeeded, duration=duration, detail=detail, fallback=fallback)


def fallback_for(coordination: RouteCoordination, leg: Leg, failed: str) -> Selection | None:
    """The best other candidate by Q, to finish a leg a variant failed (at its own gains)."""
    others = [v for v in coordination.candidates(leg.context, leg.kind) if v.name != failed]
    if not others:
        return None
    row = coordination.q[leg.context]
    best = max(others, key=lambda v: row.get(v.name, 0.0))
    return Selection(best, dict(best.gains), coordination.probabilities(leg.context, leg.kind).get(best.name, 0.0))


@dataclass
class LegOutcome:
    attempts: list[EdgeEvaluation] = field(default_factory=list)
    decisions: list[IntegrationRecord] = field(default_factory=list)

    @property
    def succeeded(self) -> bool:
        return bool(self.attempts) and self.attempts[-1].succeeded


def conclude(coordination: RouteCoordination, leg: Leg, selection: Selection, evaluation: EdgeEvaluation,
             next_context: str | None, outcome: LegOutcome) -> None:
    """Record an attempt (Q update, adaptation) and run the 6-step procedure for its context; a
    fallback is recorded only (``RouteCoordination.record``)."""
    coordination.record(leg.context, selection, evaluation, next_context)
    outcome.attempts.append(evaluation)
    if evaluation.fallback:
        return
    decision = coordination.integrate(leg.context, leg.kind)
    if decision is not None:
        outcome.decisions.append(decision)


class CoordinatorParams(Params):
    context: str = Field(min_length=1)
    kind: str = Field(min_length=1)
    origin: str = Field(min_length=1)
    destination: str = Field(min_length=1)
    waypoints: list[list[float]] = Field(min_length=1)
    opening: list[float] | None = None
    dock: list[float] | None = None
    reference_duration: float = Field(gt=0.0)
    next_context: str | None = None
    odometry_origin: Pose2D
    seed: int = Field(default=0, ge=0)
    retry: bool = Field(default=True, description="after a failed attempt, finish the leg with the best other skill")
    rule: str = Field(default="simple", pattern="^(simple|watkins)$")
    learned: bool = Field(default=False, description="door_pass_learned is a candidate too (its model in memory)")
    memory_key: str = Field(default=STATE_KEY)


@register
class Coordinator(Skill):
    name = "coordinator"
    level = Level.DELIBERATIVE
    kind = SkillKind.DELIBERATIVE
    params = CoordinatorParams
    outputs = {"evaluation": EdgeEvaluation, "state": CoordinationState}
    rate_hz = 10.0

    def __init__(self) -> None:
        self.coordination: RouteCoordination | None = None
        self.handle: ActivationHandle | None = None
        self.selection: Selection | None = None
        self.leg: Leg | None = None
        self.outcome = LegOutcome()
        self.model_store: ModelStore | None = None
        self._published: list[Any] = []

    def on_activate(self, params: CoordinatorParams) -> None:
        self.config = params
        self.leg = leg_from_params(params)
        self.rng = np.random.default_rng(params.seed)
        self.coordination = make_coordination(rule=params.rule, learned=params.learned)
        try:
            stored = self.memory.load(params.memory_key, CoordinationState)
        except (MemoryError_, RemoteError) as exc:
            self.log.warning("coordination state not loaded (%s); starting from random Q values", exc)
            stored = None
        if stored is not None:
            self.coordination.load_state(stored)
        self.outcome = LegOutcome()
        self.retried = False
        self._start(self.coordination.select(self.leg.context, self.leg.kind, self.rng))

    def _start(self, selection: Selection) -> None:
        assert self.leg is not None
        skill, params, budget = activation_for(self.leg, selection, self.config.odometry_origin, self.config.seed)
        if skill == LEARNED:
            ensure_clone_model(self.memory, selection.variant.name)
        self.selection = selection
        self.started = self.now()
        self.budget = budget
        self.report(detail=f"{self.leg.context}: {selection.variant.name} (P = {selection.probability:.2f})")
        self.handle = self.activate(skill, params, timeout=5.0)

    def step(self) -> dict[str, Message] | None:
        handle, leg, selection, coordination = self.handle, self.leg, self.selection, self.coordination
        if handle is None or leg is None or selection is None or coordination is None:
            return None
        final = handle.final
        if final is None:
            if self.now() - self.started > self.budget:
                self.deactivate(handle.skill)
            return None
        self.handle = None
        duration = self.now() - self.started
        evaluation = evaluation_for(leg, selection, final.state is SkillState.SUCCEEDED, duration, final.detail,
                                    fallback=self.retried)
        conclude(coordination, leg, selection, evaluation, self.config.next_context, self.outcome)
        state = coordination.to_state()
        try:
            self.memory.store(self.config.memory_key, state)
        except (MemoryError_, RemoteError, RequestTimeout) as exc:
            self.log.warning("coordination state not stored (%s)", exc)
        outputs: dict[str, Message] = {"evaluation": evaluation, "state": state}
        if evaluation.succeeded:
            self.succeed(detail=f"{leg.context} by {selection.variant.name}: r = {evaluation.evaluation:.2f}")
            return outputs
        fallback = fallback_for(coordination, leg, selection.variant.name) if self.config.retry else None
        if fallback is None or self.retried:
            self.fail(f"{leg.context}: {selection.variant.name} failed ({final.detail})")
            return outputs
        self.retried = True
        try:
            self._start(fallback)
        except (ActivationRefused, ADError) as exc:
            self.fail(f"{leg.context}: fallback {fallback.variant.name} could not start: {exc}")
        return outputs

    def on_child_stopped(self, child: str, state: SkillState, detail: str) -> None:
        pass  # the child's final report is read in step()

    def on_deactivate(self) -> None:
        self.handle = None


def origin_after_teleport(pose: Pose2D, odometry: tuple[float, float, float]) -> Pose2D:
    """The odometry origin that puts the current odometry reading at ``pose`` on the map."""
    x, y, theta = origin_for((pose.x, pose.y, pose.theta), odometry)
    return Pose2D(x=x, y=y, theta=theta)
