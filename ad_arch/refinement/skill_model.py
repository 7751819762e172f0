"""The skill model of Kaiser & Dillmann 1997, sections 2.1-2.2 (Figs. 2 and 3).

The *local* model of a skill s is the quadruple s = (C_s, r_s, e_s, t_s):

* C_s, the control function, u(t) = C_s(x(t));
* r_s, the evaluation function, r_s(x(t)) in [r_min, r_max];
* e_s, the error criterion (boundary conditions on the state; here: a label or None);
* t_s, the termination criterion (the goal state; here: a label or None).

The *extended* (global) model adds the applicability predicate A_s, evaluated on the symbolic
context the coordination level uses, and the post-conditions E_s, the change the skill makes to
that context. The context is a set of object-attribute-value facts (o_k : a_k, w_k) as in
section 2.3.4, and A_s is a conjunction of "o : a takes a value in W" requirements.

How the runtime wires these (Fig. 3): activation checks :meth:`SkillModel.applicable`; while
running, :meth:`SkillModel.error` returning a label triggers an error report and
:meth:`SkillModel.terminated` the goal-reached report; on completion the runtime publishes
:meth:`SkillModel.postconditions`.

:class:`RefinableSkill` is the same model with the concrete parts the refinement procedure of
section 3.1 adapts: two time-delay RBF networks and two region lists.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import numpy as np
import numpy.typing as npt

from ad_arch.refinement.arrays import FloatArray, as_vector
from ad_arch.refinement.region_list import RegionList
from ad_arch.refinement.tdrbf import StreamingNetwork, TimeDelayRBFNetwork

FactValue = str | int | float | bool


@dataclass(frozen=True)
class Fact:
    """One object-attribute-value pair (o : a, w) of the symbolic context."""

    obj: str
    attribute: str
    value: FactValue


@dataclass(frozen=True)
class Context:
    """The symbolic state the coordination level works on: at most one value per (object, attribute)."""

    facts: frozenset[Fact]

    def __post_init__(self) -> None:
        seen: dict[tuple[str, str], FactValue] = {}
        for fact in self.facts:
            key = (fact.obj, fact.attribute)
            if key in seen:
                raise ValueError(
                    f"facts: {fact.obj}:{fact.attribute} has two values ({seen[key]!r} and {fact.value!r}); "
                    "give each object attribute one value"
                )
            seen[key] = fact.value

    @classmethod
    def of(cls, facts: Iterable[Fact]) -> Context:
        return cls(frozenset(facts))

    def value_of(self, obj: str, attribute: str) -> FactValue | None:
        for fact in self.facts:
            if fact.obj == obj and fact.attribute == attribute:
                return fact.value
        return None

    def updated(self, changes: Iterable[Fact]) -> Context:
        """The context after the changes: each changed attribute takes its new value."""
        changed = tuple(changes)
        replaced = {(fact.obj, fact.attribute) for fact in changed}
        kept = (fact for fact in self.facts if (fact.obj, fact.attribute) not in replaced)
        return Context(frozenset((*kept, *changed)))


@dataclass(frozen=True)
class Verdict:
    """The answer of an applicability check; ``reason`` says why not (or why, if ok)."""

    ok: bool
    reason: str


@dataclass(frozen=True)
class AttributeRequirement:
    """o : a must take a value in ``allowed`` (the set W of section 2.3.4)."""

    obj: str
    attribute: str
    allowed: frozenset[FactValue]

    def __post_init__(self) -> None:
        if not self.allowed:
            raise ValueError(
                f"allowed: the requirement on {self.obj}:{self.attribute} allows no value; give at least one"
            )


@dataclass(frozen=True)
class Postconditions:
    """E_s: the facts that hold in the context after a successful application."""

    effects: tuple[Fact, ...] = ()

    def apply(self, context: Context) -> Context:
        return context.updated(self.effects)


# ---- protocols for the parts ----------------------------------------------------------------


@runtime_checkable
class ControlFunction(Protocol):
    """C_s: the action for the current state; ``reset`` at the start of each application."""

    def reset(self) -> None: ...

    def __call__(self, state: npt.ArrayLike) -> FloatArray: ...


@runtime_checkable
class EvaluationFunction(Protocol):
    """r_s: the predicted evaluation of the current state."""

    def reset(self) -> None: ...

    def __call__(self, state: npt.ArrayLike) -> FloatArray: ...


@runtime_checkable
class StateCriterion(Protocol):
    """e_s or t_s: the label of the condition that holds in the state, or None if none does."""

    def __call__(self, state: npt.ArrayLike) -> str | None: ...


@runtime_checkable
class ApplicabilityCondition(Protocol):
    """A_s: may the skill be activated in this context, and if not, why."""

    def __call__(self, context: Context) -> Verdict: ...


@dataclass(frozen=True)
class ContextRequirements:
    """A_s as a conjunction of attribute requirements; no requirement means always applicable."""

    requirements: tuple[AttributeRequirement, ...] = ()

    def __call__(self, context: Context) -> Verdict:
        for requirement in self.requirements:
            value = context.value_of(requirement.obj, requirement.attribute)
            if value is None:
                return Verdict(False, f"{requirement.obj}:{requirement.attribute} is unknown in the context")
            if value not in requirement.allowed:
                allowed = sorted(repr(v) for v in requirement.allowed)
                return Verdict(
                    False,
                    f"{requirement.obj}:{requirement.attribute} is {value!r}, needs one of {', '.join(allowed)}",
                )
        return Verdict(True, "all applicability requirements hold")


# ---- the models -----------------------------------------------------------------------------


@dataclass(frozen=True)
class SkillIdentity:
    """Which skill this is, the global context it was made or cloned for, and its origin."""

    name: str
    context: str
    cloned_from: SkillIdentity | None = None

    def __post_init__(self) -> None:
        if not self.name:
            raise ValueError("name: a skill needs a non-empty name")
        if not self.context:
            raise ValueError("context: a skill needs the name of the global context it belongs to")


@dataclass
class LocalSkillModel:
    """s = (C_s, r_s, e_s, t_s)."""

    control: ControlFunction
    evaluation: EvaluationFunction
    error_criterion: StateCriterion
    termination_criterion: StateCriterion


@dataclass
class SkillModel:
    """The extended skill model: the local model plus A_s and E_s (Fig. 3)."""

    identity: SkillIdentity
    local: LocalSkillModel
    applicability: ApplicabilityCondition = field(default_factory=ContextRequirements)
    effects: Postconditions = field(default_factory=Postconditions)

    def applicable(self, context: Context) -> Verdict:
        return self.applicability(context)

    def begin_application(self) -> None:
        """Forget the input history of the previous application."""
        self.local.control.reset()
        self.local.evaluation.reset()

    def action(self, state: npt.ArrayLike) -> FloatArray:
        return self.local.control(state)

    def evaluate(self, state: npt.ArrayLike) -> float:
        return float(self.local.evaluation(state)[0])

    def error(self, state: npt.ArrayLike) -> str | None:
        """The label of the error condition that holds, or None if the state is fine."""
        return self.local.error_criterion(state)

    def terminated(self, state: npt.ArrayLike) -> bool:
        return self.local.termination_criterion(state) is not None

    def postconditions(self) -> Postconditions:
        return self.effects


@dataclass
class RefinableSkill:
    """A skill whose parts the refinement procedure adapts in place.

    ``control`` maps a situation to an action vector; ``evaluation`` maps it to one predicted
    reward; ``exploration_width`` is gamma_r per action component (see
    :func:`ad_arch.refinement.srv.exploration_width_from_demonstration`). :meth:`model` gives the
    runtime-facing :class:`SkillModel` that shares these parts, so refinement is visible to it
    at once.
    """

    identity: SkillIdentity
    control: TimeDelayRBFNetwork
    evaluation: TimeDelayRBFNetwork
    error_regions: RegionList
    termination_regions: RegionList
    exploration_width: FloatArray
    applicability: ContextRequirements = field(default_factory=ContextRequirements)
    effects: Postconditions = field(default_factory=Postconditions)

    def __post_init__(self) -> None:
        width = as_vector(self.exploration_width, "exploration_width", self.control.output_dimension)
        if np.any(width < 0.0):
            raise ValueError(f"exploration_width: must be >= 0 in every action component, got {width.tolist()}")
        self.exploration_width = width
        if self.evaluation.output_dimension != 1:
            raise ValueError(
                f"evaluation: r_s must have one output (the predicted reward), got {self.evaluation.output_dimension}"
            )
        if self.evaluation.input_dimension != self.control.input_dimension:
            raise ValueError(
                f"evaluation: takes {self.evaluation.input_dimension} inputs but control takes "
                f"{self.control.input_dimension}; both networks see the same situation x(t)"
            )
        for name, regions in (("error_regions", self.error_regions), ("termination_regions", self.termination_regions)):
            if regions.dimension != self.control.input_dimension:
                raise ValueError(
                    f"{name}: spans {regions.dimension} dimensions but the situation has {self.control.input_dimension}"
                )

    def model(self) -> SkillModel:
        return SkillModel(
            identity=self.identity,
            local=LocalSkillModel(
                control=StreamingNetwork(self.control),
                evaluation=StreamingNetwork(self.evaluation),
                error_criterion=self.error_regions,
                termination_criterion=self.termination_regions,
            ),
            applicability=self.applicability,
            effects=self.effects,
        )
