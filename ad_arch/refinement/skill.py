"""Skills whose behaviour is a skill model s = (C_s, r_s, e_s, t_s) plus A_s and E_s (Kaiser &
Dillmann 1997, section 2; Figs. 2 and 3), wired into the framework's hooks.

    class Docking(RefinedSkill):
        name = "docking"
        inputs = {"ranges": from_sensor("ranges", RangeScan), ...}
        actuators = {"base": BaseVelocityCommand}
        rate_hz = 10.0

        def situation(self, components, ranges, odometry, **_) -> FloatArray | None: ...
        def command(self, action) -> BaseVelocityCommand: ...

What the base classes do, so that a subclass only maps inputs to x(t) and u(t) to a command:

- ``on_activate``: the model is built or loaded, and A_s is checked against the symbolic
  context in the parameters (``context``); a context where A_s does not hold refuses the
  activation with A_s's reason.
- ``step``: x(t) from the inputs; once the skill has acted, e_s is checked first (a label:
  an ``error_detected`` event, an error report and a failed final report naming the label),
  then t_s (a ``goal_reached`` event carrying E_s, the ``effects`` data object, a report "goal
  reached" and a succeeded final report); otherwise the action C_s(x(t)) goes to the actuator.
  A skill that runs out of its action budget fails with the reason.
- ``on_deactivate``: a requester's deactivation during an application is the teacher stopping
  the robot (section 3.1, rule 1).

:class:`ModelledSkill` runs a fixed :class:`~ad_arch.refinement.skill_model.SkillModel` (hand-made
controllers, e.g. door passing). :class:`RefinedSkill` runs a
:class:`~ad_arch.refinement.skill_model.RefinableSkill` kept in long-term memory and refines it on
line: steps 1-8 of section 3.1 (:class:`~ad_arch.refinement.srv.OnlineApplication`: new clusters
for new situations, with the teacher's advice when there is one, and SRV exploration). At the end
of an application it stores the model, with the clusters it inserted, and an
:class:`~schemas.refinement.ApplicationRecord`; the teacher's feedback and steps 9-13 are the
teaching session's (``experiments.teaching``), which stores the refined model for the next activation.
In ``mode=demonstrate`` it executes the teacher's advice (a joystick on ``sensors/teacher_advice``)
and records a :class:`~schemas.refinement.DemonstrationRecord`.

Memory paths, for skill ``NAME`` (``model_key`` defaults to the first):

    skills/NAME/model                 the RefinableSkillState
    skills/NAME/last_application      the ApplicationRecord of the last application
    skills/NAME/last_demonstration    the DemonstrationRecord of the last demonstration

The model and the records go to the skill's long-term memory (``Skill.memory``: the memory
process, or the in-process one of :class:`ad_arch.testing.SkillHarness`), or to ``model_store``
when a caller sets one (a teaching session's own memory). ``simulator.inprocess`` runs these skills
against a SimWorld in this process, for the benchmark and the teaching sessions.
"""

from __future__ import annotations

import enum
import logging
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np
from pydantic import Field

from schemas import Message
from schemas.refinement import (
    ApplicationCause,
    ApplicationRecord,
    ContextFact,
    CriterionFired,
    DemonstrationRecord,
    RefinableSkillState,
    SkillEffects,
    TeacherAdvice,
)

from ..errors import MemoryError_, RemoteError, SkillContractError, SkillModelMissing, SkillNotApplicable
from ..memory import LongTermMemory
from ..skill import Outcome, Params, Skill
from .arrays import FloatArray
from .persistence import skill_from_state, skill_to_state
from .skill_model import Context, Fact, SkillModel
from .srv import OnlineApplication, RewardRange, TerminationCause

log = logging.getLogger("ad.refined")

ADVICE_SENSOR = "teacher_advice"
MEMORY_TIMEOUT_S = 3.0


def model_key(skill: str) -> str:
    return f"skills/{skill}/model"


def application_key(skill: str) -> str:
    return f"skills/{skill}/last_application"


def demonstration_key(skill: str) -> str:
    return f"skills/{skill}/last_demonstration"


def context_of(facts: list[ContextFact]) -> Context:
    """The symbolic context of the activation parameters (at most one value per attribute)."""
    return Context.of(Fact(f.obj, f.attribute, f.value) for f in facts)


def effects_message(skill: str, context: str, stamp: float, model: SkillModel) -> SkillEffects:
    return SkillEffects(
        skill=skill,
        context=context,
        stamp=stamp,
        effects=[ContextFact(obj=f.obj, attribute=f.attribute, value=f.value) for f in model.postconditions().effects],
    )


# ---- decisions of one step --------------------------------------------------------------------


class _Ending(enum.Enum):
    GOAL = "goal"
    ERROR = "error"
    BUDGET = "budget"
    UNKNOWN = "unknown"


@dataclass(frozen=True)
class _Decision:
    action: FloatArray | None = None
    ending: _Ending | None = None
    label: str = ""


class ModelledParams(Params):
    context: list[ContextFact] = Field(
        default_factory=list, description="the symbolic context, checked against the skill's A_s"
    )
    context_name: str = Field(default="", description="the global context (e.g. a graph edge) this application is in")
    max_actions: int = Field(default=600, gt=0, description="the action budget of one application")


class ModelledSkill(Skill):
    """A skill that runs a skill model; see the module docstring for what the hooks do.

    A subclass declares one actuator and implements :meth:`skill_model`, :meth:`situation` and
    :meth:`command`; :meth:`limit` bounds an action to what the actuator accepts.
    """

    params: ClassVar[type[Params]] = ModelledParams
    # The length of u(t); the stop command is command(zeros(action_dimension)).
    action_dimension: ClassVar[int] = 2
    outputs: ClassVar[Mapping[str, type[Message]]] = {"effects": SkillEffects}
    events: ClassVar[Mapping[str, type[Message] | None]] = {
        "goal_reached": SkillEffects,
        "error_detected": CriterionFired,
    }

    def __init__(self) -> None:
        self.model: SkillModel | None = None
        self.actions_taken = 0
        self.saturated_actions = 0
        self.context_name = ""
        self.max_actions = 1

    # hooks for subclasses
    def skill_model(self, params: Any) -> SkillModel:
        raise NotImplementedError(f"skill {self.name!r} must implement skill_model(params)")

    def situation(self, **inputs: Any) -> FloatArray | None:
        """x(t) from the inputs; None while an input it needs has not arrived."""
        raise NotImplementedError(f"skill {self.name!r} must implement situation(**inputs)")

    def command(self, action: FloatArray) -> Message:
        raise NotImplementedError(f"skill {self.name!r} must implement command(action)")

    def limit(self, action: FloatArray) -> FloatArray:
        """The action bounded to the actuator's range; the default accepts anything."""
        return action

    # the framework's hooks
    @property
    def actuator(self) -> str:
        if len(self.actuators) != 1:
            raise SkillContractError(
                f"a modelled skill commands exactly one actuator; {self.name!r} declares {sorted(self.actuators)}"
            )
        return next(iter(self.actuators))

    def on_activate(self, params: Any) -> None:
        assert isinstance(params, ModelledParams)
        self.model = None
        model = self.skill_model(params)
        self._check_applicable(model, params)
        self.context_name = params.context_name
        self.max_actions = params.max_actions
        self.actions_taken = 0
        self.saturated_actions = 0
        model.begin_application()
        self.model = model

    def _check_applicable(self, model: SkillModel, params: ModelledParams) -> None:
        try:
            verdict = model.applicable(context_of(params.context))
        except ValueError as exc:
            raise SkillNotApplicable(f"{self.name}: the context in the parameters is invalid: {exc}") from exc
        if not verdict.ok:
            raise SkillNotApplicable(
                f"{self.name} is not applicable here (A_s): {verdict.reason}; activate it in a context where "
                "A_s holds, or pass the current context in `context`"
            )

    def decide(self, state: FloatArray, inputs: Mapping[str, Any]) -> _Decision:
        model = self.model
        assert model is not None
        if self.actions_taken > 0:
            label = model.error(state)
            if label is not None:
                return _Decision(ending=_Ending.ERROR, label=label)
            if model.terminated(state):
                return _Decision(ending=_Ending.GOAL)
        if self.actions_taken >= self.max_actions:
            return _Decision(ending=_Ending.BUDGET)
        return _Decision(action=model.action(state))

    def step(self, **inputs: Any) -> Message | Mapping[str, Message] | None:
        if self.model is None:
            return None
        state = self.observe(inputs)
        stop = self.command(np.zeros(self._action_dimension()))
        if state is None:
            return {self.actuator: stop}
        decision = self.decide(state, inputs)
        if decision.ending is None:
            assert decision.action is not None
            limited = self.limit(decision.action)
            if not np.array_equal(limited, decision.action):
                self.saturated_actions += 1
            self.executed(limited)
            self.actions_taken += 1
            return {self.actuator: self.command(limited)}
        return self._end(decision, stop)

    def observe(self, inputs: Mapping[str, Any]) -> FloatArray | None:
        return self.situation(**inputs)

    def executed(self, action: FloatArray) -> None:
        """Called with every action that goes to the actuator (after limiting)."""

    def _end(self, decision: _Decision, stop: Message) -> Mapping[str, Message]:
        assert self.model is not None
        if decision.ending is _Ending.GOAL:
            effects = effects_message(self.name, self.context_name, self.now(), self.model)
            described = ", ".join(f"{f.obj}:{f.attribute}={f.value!r}" for f in effects.effects) or "none"
            self.report(progress=1.0, detail=f"goal reached (t_s fired); post-conditions E_s: {described}")
            self.emit("goal_reached", effects)
            self.succeed(detail=f"goal reached after {self.actions_taken} actions")
            return {self.actuator: stop, "effects": effects}
        if decision.ending is _Ending.ERROR:
            self.report(detail=f"error criterion e_s fired: {decision.label}")
            self.emit("error_detected", CriterionFired(skill=self.name, criterion="error", label=decision.label,
                                                       stamp=self.now()))
            self.fail(f"e_s fired ({decision.label}) after {self.actions_taken} actions")
        elif decision.ending is _Ending.BUDGET:
            self.fail(f"action budget of {self.max_actions} spent without reaching the goal; raise max_actions "
                      "or refine the skill")
        else:
            self.fail("unknown situation: the network has no cluster for it and refinement is off "
                      "(activate with refine=true to extend it)")
        return {self.actuator: stop}

    def _action_dimension(self) -> int:
        return self.action_dimension

    def on_deactivate(self) -> Outcome | None:
        self.model = None
        return None


# ---- refined skills -------------------------------------------------------------------------


class RefinedMode(str, enum.Enum):
    APPLY = "apply"
    DEMONSTRATE = "demonstrate"


class RefinedParams(ModelledParams):
    mode: RefinedMode = Field(default=RefinedMode.APPLY, description="apply the model, or record a demonstration")
    refine: bool = Field(
        default=True,
        description="steps 2, 5, 6 of section 3.1: insert clusters for new situations and explore (SRV); "
        "false: the network as it is, stopping at an unknown situation",
    )
    seed: int = Field(default=0, ge=0, description="seed of the exploration noise")
    model_key: str | None = Field(default=None, description="memory path of the model; default skills/<name>/model")
    advice_max_age: float = Field(default=0.5, gt=0.0, description="s; older teacher advice is ignored")


class RefinedSkill(ModelledSkill):
    """A modelled skill whose model is a refinable skill in long-term memory.

    A subclass declares an input named ``advice`` from the ``teacher_advice`` sensor
    (:data:`ADVICE_SENSOR`, schema :class:`TeacherAdvice`) next to its own, implements
    :meth:`situation` for the components the
    model names (``situation(components=[...], **inputs)``), :meth:`candidate_situation` (every
    component a demonstration records), :meth:`command` and :meth:`limit`.
    """

    params: ClassVar[type[Params]] = RefinedParams
    rewards: ClassVar[RewardRange] = RewardRange(-1.0, 1.0)

    def __init__(self) -> None:
        super().__init__()
        # Where the model and the records go instead of the host's memory (a teaching session's own).
        self.model_store: LongTermMemory | None = None
        self.refinable_state: RefinableSkillState | None = None
        self.online: OnlineApplication | None = None
        self.mode = RefinedMode.APPLY
        self.activation_params: RefinedParams | None = None
        self.demonstration: list[tuple[FloatArray, FloatArray]] = []
        self.final_demonstration_state: FloatArray | None = None
        self._components: list[str] = []
        self._latest_advice: TeacherAdvice | None = None
        self._demonstrating = False

    # hooks for subclasses
    def candidate_situation(self) -> list[str]:
        """Every component a demonstration records (the model later selects from them)."""
        raise NotImplementedError(f"skill {self.name!r} must implement candidate_situation()")

    def situation(self, components: list[str] | None = None, **inputs: Any) -> FloatArray | None:
        raise NotImplementedError(f"skill {self.name!r} must implement situation(components, **inputs)")

    # model
    def _store(self) -> LongTermMemory:
        return self.model_store if self.model_store is not None else self.memory

    def key(self) -> str:
        params = self.activation_params
        return params.model_key if params is not None and params.model_key else model_key(self.name)

    def skill_model(self, params: Any) -> SkillModel:
        assert isinstance(params, RefinedParams)
        key = params.model_key or model_key(self.name)
        try:
            state = self._store().load(key, RefinableSkillState, timeout=MEMORY_TIMEOUT_S)
        except (MemoryError_, RemoteError) as exc:
            raise SkillModelMissing(f"{self.name}: long-term memory did not give the model at {key!r}: {exc}") from exc
        if state is None:
            raise SkillModelMissing(
                f"{self.name}: no skill model at {key!r} in long-term memory; demonstrate the skill first "
                f"(`ad teach {self.name} --demonstrations 2`) or give the model_key of an existing one"
            )
        self.refinable_state = state
        refinable = skill_from_state(state)
        self.refinable = refinable
        return refinable.model()

    def on_activate(self, params: Any) -> None:
        assert isinstance(params, RefinedParams)
        self.activation_params = params
        self.mode = params.mode
        self.online = None
        self._latest_advice = None
        if params.mode is RefinedMode.DEMONSTRATE:
            self.model = None
            self.demonstration = []
            self.final_demonstration_state = None
            self._components = self.candidate_situation()
            self.context_name = params.context_name
            self.max_actions = params.max_actions
            self.actions_taken = 0
            self._demonstrating = True
            return
        self._demonstrating = False
        super().on_activate(params)
        assert self.refinable_state is not None
        self._components = list(self.refinable_state.situation)
        self.online = OnlineApplication(
            self.refinable,
            params.max_actions,
            self.rewards,
            adapt=params.refine,
            explore=params.refine,
            rng=np.random.default_rng(params.seed),
        )

    def _advice_now(self) -> TeacherAdvice | None:
        advice = self._latest_advice
        params = self.activation_params
        if advice is None or params is None:
            return None
        if self.now() - advice.stamp > params.advice_max_age:
            return None
        return advice

    def step(self, **inputs: Any) -> Message | Mapping[str, Message] | None:
        advice = inputs.get("advice")
        if isinstance(advice, TeacherAdvice):
            self._latest_advice = advice
        if self._demonstrating:
            return self._demonstrate(inputs)
        if self.model is None:
            return None
        return super().step(**inputs)

    def observe(self, inputs: Mapping[str, Any]) -> FloatArray | None:
        return self.situation(components=self._components, **inputs)

    def _demonstrate(self, inputs: Mapping[str, Any]) -> Mapping[str, Message]:
        stop = self.command(np.zeros(self._action_dimension()))
        state = self.situation(components=self._components, **inputs)
        if state is None:
            return {self.actuator: stop}
        advice = self._advice_now()
        if advice is None:
            # The teacher has let go of the joystick: the robot stands, and nothing is recorded.
            self.final_demonstration_state = state
            return {self.actuator: stop}
        action = np.asarray(advice.action, dtype=np.float64)
        limited = self.limit(action)
        self.demonstration.append((state, limited))
        self.final_demonstration_state = state
        self.actions_taken += 1
        if self.actions_taken >= self.max_actions:
            self.fail(f"demonstration longer than max_actions={self.max_actions}; raise it")
        return {self.actuator: self.command(limited)}

    def decide(self, state: FloatArray, inputs: Mapping[str, Any]) -> _Decision:
        online = self.online
        assert online is not None

        def advice_for(_: FloatArray) -> FloatArray | None:
            advice = self._advice_now()
            return None if advice is None else np.asarray(advice.action, dtype=np.float64)

        decision = online.decide(state, advice_for)
        if decision.cause is None:
            if decision.control_cluster_inserted:
                self.log.info("new situation: C_s cluster %d inserted", self.refinable.control.cluster_count)
            return _Decision(action=decision.action)
        if decision.cause is TerminationCause.TERMINATION_CRITERION:
            return _Decision(ending=_Ending.GOAL)
        if decision.cause is TerminationCause.ERROR_CRITERION:
            label = self.refinable.error_regions(state) or "error"
            return _Decision(ending=_Ending.ERROR, label=label)
        if decision.cause is TerminationCause.ACTION_LIMIT:
            return _Decision(ending=_Ending.BUDGET)
        return _Decision(ending=_Ending.UNKNOWN)

    def executed(self, action: FloatArray) -> None:
        if self.online is not None:
            self.online.executed(action)

    def on_deactivate(self) -> Outcome | None:
        try:
            if self._demonstrating:
                self._store_demonstration()
            elif self.online is not None:
                self._store_application()
        finally:
            self.online = None
            self.model = None
        return None

    def _store_demonstration(self) -> None:
        if not self.demonstration:
            log.warning("%s: the demonstration recorded no action; nothing stored", self.name)
            return
        final = self.final_demonstration_state
        assert final is not None
        states = [s.tolist() for s, _ in self.demonstration] + [final.tolist()]
        record = DemonstrationRecord(
            skill=self.name,
            situation=self._components,
            activation_id=self._activation_id(),
            states=states,
            actions=[a.tolist() for _, a in self.demonstration],
        )
        self._store().store(demonstration_key(self.name), record, timeout=MEMORY_TIMEOUT_S)

    def _activation_id(self) -> str:
        return self.activation_id or ""

    def _store_application(self) -> None:
        online = self.online
        assert online is not None and self.refinable_state is not None
        if online.cause is None:
            online.abort()  # deactivated by a requester: the teacher stopped the robot
        try:
            application = online.application()
        except ValueError as exc:
            log.warning("%s: no application to record (%s)", self.name, exc)
            return
        revision = self.refinable_state.revision
        state = skill_to_state(self.refinable, self._components, revision)
        params = self.activation_params
        assert params is not None
        if params.refine:
            # Clusters inserted for new situations are part of the skill from now on (steps 2, 5).
            self._store().store(self.key(), state, timeout=MEMORY_TIMEOUT_S)
        trace = application.trace
        record = ApplicationRecord(
            skill=self.name,
            activation_id=self._activation_id(),
            model_key=self.key(),
            cause=ApplicationCause(application.cause.value),
            states=trace.states.tolist(),
            actions=trace.actions.tolist(),
            predicted_rewards=trace.predicted_rewards.tolist(),
            control_clusters_inserted=application.control_clusters_inserted,
            evaluation_clusters_inserted=application.evaluation_clusters_inserted,
            saturated_actions=self.saturated_actions,
            model=state,
        )
        self._store().store(application_key(self.name), record, timeout=MEMORY_TIMEOUT_S)


def bounded(action: FloatArray, bounds: FloatArray) -> FloatArray:
    """The action with each component limited to +-bounds (the actuator refuses more)."""
    return np.asarray(np.clip(action, -bounds, bounds), dtype=np.float64)
