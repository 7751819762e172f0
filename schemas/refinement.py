"""Messages of hierarchical skill refinement (Kaiser & Dillmann 1997): skill models, contexts,
teaching, coordination and routes.

A skill model travels and persists as a :class:`RefinableSkillState` (C_s and r_s as RBF
networks, t_s and e_s as region lists, gamma_r, A_s, E_s); long-term memory keeps one under
``skills/<skill>/model`` (a clone under ``skills/<skill>/clones/<context>``). The symbolic
context the coordination level works on is a list of :class:`ContextFact`. A running refined
skill publishes its post-conditions E_s as :class:`SkillEffects` when its t_s fires, and
stores the record of each application as an :class:`ApplicationRecord` for the teacher.
"""

from __future__ import annotations

import enum
import math

from pydantic import Field, model_validator

from .base import Message

FactValue = bool | int | float | str


class ContextFact(Message):
    """One object-attribute-value pair (o : a, w) of the symbolic context."""

    obj: str = Field(min_length=1)
    attribute: str = Field(min_length=1)
    value: FactValue


class RequirementState(Message):
    """Part of A_s: ``obj:attribute`` must take one of ``allowed``."""

    obj: str = Field(min_length=1)
    attribute: str = Field(min_length=1)
    allowed: list[FactValue] = Field(min_length=1)


class RBFNetworkState(Message):
    """A time-delay RBF network: centres (n x inputs), widths (n), weights ((d + 1) x n x outputs)."""

    centres: list[list[float]] = Field(min_length=1)
    widths: list[float] = Field(min_length=1)
    weights: list[list[list[float]]] = Field(min_length=1)
    input_scale: list[float] = Field(min_length=1)
    insertion_threshold: float = Field(gt=0.0, lt=1.0)
    overlap_threshold: float = Field(gt=0.0, lt=1.0)
    normalised: bool = False

    @model_validator(mode="after")
    def _shapes_agree(self) -> RBFNetworkState:
        clusters, inputs = len(self.centres), len(self.centres[0])
        if any(len(row) != inputs for row in self.centres):
            raise ValueError("centres: every centre must have the same number of components")
        if len(self.widths) != clusters:
            raise ValueError(f"widths: {len(self.widths)} widths for {clusters} clusters")
        if len(self.input_scale) != inputs:
            raise ValueError(f"input_scale: {len(self.input_scale)} entries for {inputs} inputs")
        if any(len(lag) != clusters for lag in self.weights):
            raise ValueError(f"weights: every lag must hold one row per cluster ({clusters})")
        return self


class RegionState(Message):
    lower: list[float] = Field(min_length=1)
    upper: list[float] = Field(min_length=1)
    label: str | None = None


class RegionListState(Message):
    regions: list[RegionState] = Field(min_length=1)
    default_label: str | None = None
    new_region_half_width: list[float] = Field(min_length=1)
    max_growth: list[float] = Field(min_length=1)


class SkillIdentityState(Message):
    name: str = Field(min_length=1)
    context: str = Field(min_length=1)
    cloned_from: SkillIdentityState | None = None


class RefinableSkillState(Message):
    """A refinable skill as stored in long-term memory.

    ``situation`` names the components of x(t) in order (e.g. ``range_00``, ``dock_lateral``),
    so that the skill that loads the model builds the same situation it was learned on.
    """

    identity: SkillIdentityState
    situation: list[str] = Field(min_length=1)
    control: RBFNetworkState
    evaluation: RBFNetworkState
    error_regions: RegionListState
    termination_regions: RegionListState
    exploration_width: list[float] = Field(min_length=1)
    applicability: list[RequirementState] = Field(default_factory=list)
    effects: list[ContextFact] = Field(default_factory=list)
    revision: int = Field(default=0, ge=0, description="how many refinements the model has been through")

    @model_validator(mode="after")
    def _dimensions_agree(self) -> RefinableSkillState:
        inputs = len(self.situation)
        for name, network in (("control", self.control), ("evaluation", self.evaluation)):
            if len(network.input_scale) != inputs:
                raise ValueError(f"{name}: takes {len(network.input_scale)} inputs but the situation has {inputs}")
        return self


class SkillEffects(Message):
    """E_s: the facts that hold after the skill reached its goal (published when t_s fires)."""

    skill: str
    context: str
    stamp: float
    effects: list[ContextFact] = Field(default_factory=list)


class CriterionFired(Message):
    """e_s fired: the error condition ``label`` holds in the situation the skill observed."""

    skill: str
    criterion: str
    label: str
    stamp: float


class TeacherAdvice(Message):
    """The teacher's action for the robot's current situation, like a joystick.

    Read by a refined skill when it demonstrates (it executes the advice) and when it meets a
    new situation during refinement (the advice becomes the new cluster's action, step 2).
    """

    stamp: float
    action: list[float] = Field(min_length=1)

    @model_validator(mode="after")
    def _finite(self) -> TeacherAdvice:
        if not all(math.isfinite(a) for a in self.action):
            raise ValueError("action: every component must be finite")
        return self


class ApplicationCause(str, enum.Enum):
    TERMINATION_CRITERION = "termination_criterion"
    ERROR_CRITERION = "error_criterion"
    TEACHER_ABORT = "teacher_abort"
    ACTION_LIMIT = "action_limit"
    UNKNOWN_SITUATION = "unknown_situation"


class ApplicationRecord(Message):
    """One application of a refined skill (steps 1-8): enough for the teacher to refine it.

    ``states`` holds x(0..T+1) (one more than the actions, unless aborted before the last
    action's effect was seen), ``actions`` the executed u(0..T), ``predicted_rewards`` r_hat(0..T).
    ``model`` is the skill as it was at the end, with the clusters inserted on the way.
    """

    skill: str
    activation_id: str
    model_key: str
    cause: ApplicationCause
    states: list[list[float]] = Field(min_length=1)
    actions: list[list[float]] = Field(default_factory=list)
    predicted_rewards: list[float] = Field(default_factory=list)
    control_clusters_inserted: int = Field(ge=0)
    evaluation_clusters_inserted: int = Field(ge=0)
    saturated_actions: int = Field(default=0, ge=0, description="actions limited to the actuator's range")
    model: RefinableSkillState

    @model_validator(mode="after")
    def _lengths_agree(self) -> ApplicationRecord:
        if len(self.predicted_rewards) != len(self.actions):
            raise ValueError("predicted_rewards: one prediction per action")
        if len(self.states) < len(self.actions):
            raise ValueError("states: at least one situation per action")
        return self


class DemonstrationRecord(Message):
    """A demonstration: situations x(0..T) with every candidate input, and the teacher's u(0..T)."""

    skill: str
    situation: list[str] = Field(min_length=1)
    activation_id: str = ""
    states: list[list[float]] = Field(min_length=1)
    actions: list[list[float]] = Field(min_length=1)
    reached_goal: bool | None = Field(default=None, description="the teacher's verdict; None until judged")

    @model_validator(mode="after")
    def _lengths_agree(self) -> DemonstrationRecord:
        if len(self.states) != len(self.actions) + 1:
            raise ValueError(
                f"states: a demonstration of {len(self.actions)} actions has {len(self.actions) + 1} situations "
                f"(the last is the final state), got {len(self.states)}"
            )
        return self


class RefinementTrial(Message):
    """One row of the Table 1 analogue: what an application and its refinement changed."""

    trial: int = Field(ge=1)
    control_clusters_inserted: int = Field(ge=0)
    evaluation_clusters_inserted: int = Field(ge=0)
    termination_regions_added: int = Field(ge=0)
    error_region_edits: int = Field(ge=0)
    goal_reached: bool
    terminated_by_skill: bool
    actions: int = Field(ge=0)
    cause: ApplicationCause

    @property
    def success(self) -> bool:
        """The robot reached the goal and the skill's own t_s said so."""
        return self.goal_reached and self.terminated_by_skill


# ---- coordination and integration (sections 3.2 and 4.1) ------------------------------------


class SkillVariant(Message):
    """A candidate elementary skill for a context: a skill process with its adaptable gains.

    A clone (section 4.1, step 3) is a variant with ``cloned_from`` set; its gains are adapted
    in its own context, leaving the original's untouched.
    """

    name: str = Field(min_length=1)
    skill: str = Field(min_length=1)
    context: str | None = None
    cloned_from: str | None = None
    gains: dict[str, float] = Field(default_factory=dict)
    adaptations: int = Field(default=0, ge=0)
    predicted_evaluation: float = 0.0


class QEntry(Message):
    context: str = Field(min_length=1)
    variant: str = Field(min_length=1)
    q: float
    applications: int = Field(default=0, ge=0)
    mean_evaluation: float | None = None


class EdgeEvaluation(Message):
    """r_{C,s}: how one application of a variant in a context went."""

    context: str
    variant: str
    skill: str
    evaluation: float
    succeeded: bool
    duration: float = Field(ge=0.0)
    detail: str = ""
    fallback: bool = Field(default=False, description="a retry that finished the leg after another variant failed, "
                                                      "from where that one stopped; it does not update Q(C, s)")


class IntegrationStep(str, enum.Enum):
    KEEP = "keep"
    CLONE_AND_ADAPT = "clone_and_adapt"
    ADAPT = "adapt"


class IntegrationRecord(Message):
    """The 6-step decision taken for a context once the coordination settled there."""

    context: str
    step: IntegrationStep
    variant: str
    evaluation_here: float | None = None
    source_context: str | None = None
    evaluation_there: float | None = None
    new_variant: str | None = None
    detail: str = ""


class CoordinationState(Message):
    """The coordination skill's long-term memory: Q(C, s), the variants and the decisions."""

    temperature: float = Field(gt=0.0)
    learning_rate: float = Field(gt=0.0, le=1.0)
    discount: float = Field(ge=0.0, le=1.0)
    q: list[QEntry] = Field(default_factory=list)
    variants: list[SkillVariant] = Field(default_factory=list)
    assignments: dict[str, str] = Field(default_factory=dict, description="context -> assigned variant")
    decisions: list[IntegrationRecord] = Field(default_factory=list)
    evaluations: list[EdgeEvaluation] = Field(default_factory=list)


class RoutePlan(Message):
    """The places of a route and the context (edge) of each leg, in order."""

    start: str
    goal: str
    places: list[str] = Field(min_length=1)
    contexts: list[str] = Field(default_factory=list)
