"""The coordination level over a route (sections 3.2 and 4.1): Q(C, s) per context, Boltzmann
selection, and the 6-step procedure that keeps, clones-and-adapts or adapts the chosen skill.

A *variant* is a candidate elementary skill for a context: a skill (a process) with a set of
adaptable gains. Every context of a kind (door passing, turn, docking) starts with the base
variants of that kind; a clone made for a context (step 3) takes its original's place among that
context's candidates, and only there (step 6 assigns the clone, not the original, to C).

One application in context C goes:

1. :meth:`RouteCoordination.select` draws a variant from P(s | C) (Boltzmann, T of
   :data:`~ad_arch.refinement.coordination.FIG11_TEMPERATURE`); a variant being adapted also gets
   gains drawn around its own by SRV exploration (Gullapalli's unit on a constant feature, the
   method of section 3.1 applied to the gains).
2. The skill runs; its evaluation r in [0, 1] is :func:`edge_evaluation` of how it ended.
3. :meth:`RouteCoordination.record` updates Q(C, s) with the simple rule or Watkins' rule
   (C* = the next context of the route), and the SRV unit of an adapted variant.
4. :meth:`RouteCoordination.integrate` runs the 6-step procedure for C once the coordination has
   settled there (P(s_best | C) > 0.9, the convergence criterion of Fig. 11) and has not yet
   decided for C: r_{C,s} is the mean of s's last evaluations in C, r_{D,s} the same in other
   contexts. KEEP assigns s to C. CLONE_AND_ADAPT makes a clone of s for C, with s's gains, which
   replaces s in C and takes over Q(C, s), and adapts it; ADAPT adapts s itself (every context
   sees the change). Once an
   adapted variant has had ``adaptation_budget`` applications its adaptation ends, and C may be
   decided again.

Readings: evaluations are means over the last ``evaluation_window`` applications (the paper's
r_{C,s} is one number per skill and context); "sufficiently high" is one threshold for C and D.
A clone is the skill of C from step 3 on (steps 5 and 6 go on "using the clone" and assign it to
C), so in C it replaces its original: one candidate, not two with the same Q, which would halve
the probability of the skill the coordination had settled on. Where s_opt has a clone for C, the
clone is s_opt's candidate there (:meth:`RouteCoordination.standing_for`).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from ad_arch.refinement.cloning import IntegrationAction, SkillEvaluation, plan_integration
from ad_arch.refinement.coordination import (
    CONVERGENCE_PROBABILITY,
    FIG11_TEMPERATURE,
    boltzmann_probabilities,
    simple_q_update,
    watkins_q_update,
)
from ad_arch.refinement.srv import RewardRange, SRVAction, SRVUnit
from schemas.refinement import (
    CoordinationState,
    EdgeEvaluation,
    IntegrationRecord,
    IntegrationStep,
    QEntry,
    SkillVariant,
)


def edge_evaluation(succeeded: bool, duration: float, reference_duration: float) -> float:
    """r for one traversal: 1.5 - duration / reference within [0.1, 1] when the skill reached its
    goal, 0 when it failed; faster is better, and any success beats a failure.

    The reference is the leg's length at 0.3 m/s and its turns at 1 rad/s, so a skill that keeps
    0.6 m/s (and turns faster) scores about 1 and one that keeps 0.3 m/s about 0.5, whichever way
    round the leg goes: a gap the Boltzmann selection at T = 0.1 can settle on (P(s_opt) > 0.9
    between two skills needs Q values T ln 9 = 0.22 apart).
    """
    if reference_duration <= 0.0 or not math.isfinite(reference_duration):
        raise ValueError(f"reference_duration: must be a positive number of seconds, got {reference_duration}")
    if not math.isfinite(duration) or duration < 0.0:
        raise ValueError(f"duration: must be a non-negative number of seconds, got {duration}")
    if not succeeded:
        return 0.0
    return min(1.0, max(0.1, 1.5 - duration / reference_duration))


@dataclass
class Variant:
    name: str
    skill: str
    kind: str
    gains: dict[str, float]
    context: str | None = None
    cloned_from: str | None = None
    adapting: bool = False
    adaptations: int = 0
    unit: SRVUnit | None = None

    def message(self) -> SkillVariant:
        return SkillVariant(name=self.name, skill=self.skill, context=self.context, cloned_from=self.cloned_from,
                            gains=dict(self.gains), adaptations=self.adaptations,
                            predicted_evaluation=0.0 if self.unit is None else float(self.unit.reward_weights[0]))


@dataclass(frozen=True)
class Selection:
    variant: Variant
    gains: dict[str, float]
    probability: float
    explored: tuple[float, ...] | None = None


@dataclass
class RouteCoordination:
    """Q(C, s), the variants and the 6-step decisions for the contexts of a route graph.

    Args:
        base_variants: the candidates of each kind of context, by kind.
        adaptable_gains: per skill, the gains an adaptation may change and their exploration
            width gamma_r (section 3.1: the largest change worth trying).
    """

    base_variants: Mapping[str, Sequence[Variant]]
    adaptable_gains: Mapping[str, Mapping[str, float]]
    temperature: float = FIG11_TEMPERATURE
    learning_rate: float = 0.5
    discount: float = 0.0
    rule: str = "simple"
    sufficient: float = 0.6
    evaluation_window: int = 5
    adaptation_budget: int = 8
    adaptation_rate: float = 0.5
    integration: bool = True
    initial_q: float | None = None
    transfer: bool = False
    q: dict[str, dict[str, float]] = field(default_factory=dict)
    applications: dict[str, dict[str, int]] = field(default_factory=dict)
    history: dict[tuple[str, str], list[float]] = field(default_factory=dict)
    clones: dict[str, Variant] = field(default_factory=dict)
    assignments: dict[str, str] = field(default_factory=dict)
    decisions: list[IntegrationRecord] = field(default_factory=list)
    evaluations: list[EdgeEvaluation] = field(default_factory=list)
    _kinds: dict[str, str] = field(default_factory=dict)
    _pending: tuple[str, SRVAction] | None = field(default=None, repr=False)

    def __post_init__(self) -> None:
        if self.initial_q is not None and not 0.0 <= self.initial_q <= 1.0:
            raise ValueError(f"initial_q: Q values lie in [0, 1], got {self.initial_q}")
        if self.rule not in ("simple", "watkins"):
            raise ValueError(f"rule: {self.rule!r} is not 'simple' or 'watkins'")
        for kind, variants in self.base_variants.items():
            if len(variants) < 1:
                raise ValueError(f"base_variants: kind {kind!r} has no candidate skill")
        self._variants: dict[str, Variant] = {}
        for variants in self.base_variants.values():
            for variant in variants:
                existing = self._variants.get(variant.name)
                if existing is not None and existing is not variant:
                    raise ValueError(f"base_variants: two variants are named {variant.name!r}")
                self._variants[variant.name] = variant

    # ---- candidates and Q ---------------------------------------------------------------------

    def variant(self, name: str) -> Variant:
        if name in self.clones:
            return self.clones[name]
        if name not in self._variants:
            raise ValueError(f"variant: {name!r} is unknown; known: {sorted([*self._variants, *self.clones])}")
        return self._variants[name]

    def candidates(self, context: str, kind: str) -> list[Variant]:
        if kind not in self.base_variants:
            raise ValueError(f"kind: no candidate skills for {kind!r}; kinds: {sorted(self.base_variants)}")
        self._kinds.setdefault(context, kind)
        clones = [c for c in self.clones.values() if c.context == context]
        replaced = {c.cloned_from for c in clones}
        return [*(v for v in self.base_variants[kind] if v.name not in replaced), *clones]

    def standing_for(self, context: str, name: str) -> str:
        """The candidate that stands for variant ``name`` in the context: its clone for the context
        if step 3 made one (which replaced it there), else the variant itself."""
        for clone in self.clones.values():
            if clone.context == context and clone.cloned_from == name:
                return clone.name
        return name

    def ensure_context(self, context: str, kind: str, rng: np.random.Generator) -> dict[str, float]:
        """Q values for the context, new ones uniform in [0, 1] (the paper's random initialisation),
        or ``initial_q`` when it is set; with ``transfer``, a skill already evaluated in other
        contexts starts at its mean evaluation there (r_{D,s}), and until it has been evaluated in
        this context its Q here follows that mean (so a random start drawn before the skill had
        been used anywhere does not lock it out once it has done well elsewhere)."""
        row = self.q.setdefault(context, {})
        for variant in self.candidates(context, kind):
            untried = not self.history.get((context, variant.name))
            if variant.name in row and not (self.transfer and untried):
                continue
            elsewhere = [v for (ctx, name), values in self.history.items()
                         if name == variant.name and ctx != context for v in values] if self.transfer else []
            if elsewhere:
                row[variant.name] = float(np.mean(elsewhere))
            elif variant.name not in row:
                row[variant.name] = float(rng.uniform(0.0, 1.0)) if self.initial_q is None else self.initial_q
        return row

    def probabilities(self, context: str, kind: str) -> dict[str, float]:
        row = self.q.get(context)
        if row is None:
            raise ValueError(f"context: {context!r} has no Q values yet")
        names = [v.name for v in self.candidates(context, kind) if v.name in row]
        values = boltzmann_probabilities([row[n] for n in names], self.temperature)
        return dict(zip(names, (float(p) for p in values), strict=True))

    def best(self, context: str, kind: str) -> tuple[str, float]:
        probabilities = self.probabilities(context, kind)
        name = max(probabilities, key=lambda n: self.q[context][n])
        return name, probabilities[name]

    def settled(self, context: str, kind: str) -> bool:
        return self.best(context, kind)[1] > CONVERGENCE_PROBABILITY

    # ---- one application ------------------------------------------------------------------------

    def select(self, context: str, kind: str, rng: np.random.Generator) -> Selection:
        self.ensure_context(context, kind, rng)
        probabilities = self.probabilities(context, kind)
        names = list(probabilities)
        chosen = names[int(rng.choice(len(names), p=np.asarray([probabilities[n] for n in names])))]
        variant = self.variant(chosen)
        gains = dict(variant.gains)
        explored: tuple[float, ...] | None = None
        if variant.adapting and variant.unit is not None:
            taken = variant.unit.act(np.ones(1), rng)
            keys = sorted(self.adaptable_gains.get(variant.skill, {}))
            lower = 0.05
            drawn = [max(lower, float(v)) for v in taken.action]
            gains.update(dict(zip(keys, drawn, strict=True)))
            explored = tuple(drawn)
            self._pending = (variant.name, taken)
        return Selection(variant, gains, probabilities[chosen], explored)

    def record(self, context: str, selection: Selection, evaluation: EdgeEvaluation,
               next_context: str | None = None) -> float:
        """Update Q(C, s) (and an adapted variant's gains) with the evaluation; return the new Q.

        A fallback's evaluation (``evaluation.fallback``) is kept with the others but updates
        neither Q(C, s) nor r_{C,s}: it was not drawn from P(s | C), and it started where another
        skill stopped (often against the door frame), not where the leg starts.
        """
        if not 0.0 <= evaluation.evaluation <= 1.0:
            raise ValueError(f"evaluation: r must lie in [0, 1], got {evaluation.evaluation}")
        name = selection.variant.name
        row = self.q[context]
        if evaluation.fallback:
            self.evaluations.append(evaluation)
            return row[name]
        if self.rule == "watkins":
            best_next = max(self.q.get(next_context, {}).values(), default=0.0) if next_context else 0.0
            row[name] = watkins_q_update(row[name], evaluation.evaluation, best_next, self.learning_rate,
                                         self.discount)
        else:
            row[name] = float(simple_q_update(row[name], evaluation.evaluation, self.learning_rate))
        counts = self.applications.setdefault(context, {})
        counts[name] = counts.get(name, 0) + 1
        self.history.setdefault((context, name), []).append(evaluation.evaluation)
        self.evaluations.append(evaluation)
        variant = selection.variant
        pending = self._pending
        if variant.adapting and variant.unit is not None and pending is not None and pending[0] == name:
            variant.unit.update(np.ones(1), pending[1], evaluation.evaluation)
            keys = sorted(self.adaptable_gains.get(variant.skill, {}))
            mean = variant.unit.mean_weights[0]
            variant.gains.update({k: max(0.05, float(m)) for k, m in zip(keys, mean, strict=True)})
            variant.adaptations += 1
            if variant.adaptations >= self.adaptation_budget:
                variant.adapting = False
            self._pending = None
        return row[name]

    # ---- the 6-step procedure ----------------------------------------------------------------

    def _mean(self, context: str, name: str) -> float | None:
        values = self.history.get((context, name))
        if not values:
            return None
        return float(np.mean(values[-self.evaluation_window:]))

    def integrate(self, context: str, kind: str) -> IntegrationRecord | None:
        """Steps 1-6 for C, once the coordination settled there and nothing is being adapted."""
        if not self.integration or context in self.assignments or context not in self.q:
            return None
        if not self.settled(context, kind):
            return None
        candidates = self.candidates(context, kind)
        if any(v.adapting for v in candidates):
            return None
        names = [v.name for v in candidates]
        evaluations: list[SkillEvaluation] = []
        for (ctx, name), values in self.history.items():
            if name in names and values:
                mean = self._mean(ctx, name)
                assert mean is not None
                evaluations.append(SkillEvaluation(name, ctx, mean))
        settled_on, _ = self.best(context, kind)
        # Step 1 ranks by r_{C,s}; the settled variant comes first so that a tie keeps it.
        ordered = [settled_on, *(n for n in names if n != settled_on)]
        decision = plan_integration(context, ordered, evaluations, self.sufficient)
        record = IntegrationRecord(
            context=context,
            step=IntegrationStep(decision.action.value),
            variant=decision.skill,
            evaluation_here=decision.evaluation_here,
            source_context=decision.source_context,
            evaluation_there=decision.evaluation_there,
        )
        if decision.action is IntegrationAction.KEEP:
            self.assignments[context] = decision.skill
        elif decision.action is IntegrationAction.CLONE_AND_ADAPT:
            clone = self._clone(self.variant(decision.skill), context)
            # The clone replaces its original in C (steps 5 and 6 go on with the clone) and
            # starts where the original stood there.
            self.q[context][clone.name] = self.q[context].pop(decision.skill, 0.5)
            record = record.model_copy(update={"new_variant": clone.name, "detail": self._adaptation_note(clone)})
        else:
            variant = self.variant(decision.skill)
            self._start_adapting(variant)
            record = record.model_copy(update={"detail": self._adaptation_note(variant)})
        self.decisions.append(record)
        return record

    def _clone(self, source: Variant, context: str) -> Variant:
        name = f"{source.name}@{context}"
        if name in self.clones:
            raise ValueError(f"a clone {name!r} already exists for {context!r}")
        clone = Variant(name=name, skill=source.skill, kind=source.kind, gains=dict(source.gains), context=context,
                        cloned_from=source.name)
        self._start_adapting(clone)
        self.clones[name] = clone
        return clone

    def _adaptation_note(self, variant: Variant) -> str:
        if variant.adapting:
            return f"adapting {sorted(self.adaptable_gains[variant.skill])} by SRV exploration"
        return (f"{variant.skill} has no gains to adapt here; its refinement needs a teacher "
                f"(`ad teach {variant.skill}`)")

    def _start_adapting(self, variant: Variant) -> None:
        widths = self.adaptable_gains.get(variant.skill)
        if not widths:
            # A learned skill (docking) is adapted by refinement with a teacher, not by the coordinator.
            variant.adapting = False
            return
        keys = sorted(widths)
        unit = SRVUnit(
            feature_dimension=1,
            exploration_width=[widths[k] for k in keys],
            rewards=RewardRange(0.0, 1.0),
            mean_rate=self.adaptation_rate * min(widths.values()),
            reward_rate=0.3,
            initial_mean_weights=np.asarray([[variant.gains[k] for k in keys]]),
        )
        history = [v for (ctx, n), values in self.history.items() if n == variant.name for v in values]
        unit.reward_weights[0] = float(np.mean(history)) if history else 0.5
        variant.unit = unit
        variant.adapting = True
        variant.adaptations = 0

    # ---- persistence ------------------------------------------------------------------------------

    def to_state(self, keep_evaluations: int = 200) -> CoordinationState:
        entries = [
            QEntry(context=context, variant=name, q=value, applications=self.applications.get(context, {}).get(name, 0),
                   mean_evaluation=self._mean(context, name))
            for context, row in self.q.items() for name, value in row.items()
        ]
        variants = [v.message() for v in [*self._variants.values(), *self.clones.values()]]
        return CoordinationState(
            temperature=self.temperature, learning_rate=self.learning_rate, discount=self.discount,
            q=entries, variants=variants, assignments=dict(self.assignments), decisions=list(self.decisions),
            evaluations=self.evaluations[-keep_evaluations:],
        )

    def load_state(self, state: CoordinationState) -> None:
        """Take Q values, learned gains, clones, assignments and decisions from long-term memory."""
        for message in state.variants:
            if message.cloned_from is None:
                if message.name in self._variants:
                    self._variants[message.name].gains.update(message.gains)
                continue
            source = self.variant(message.cloned_from)
            clone = Variant(name=message.name, skill=message.skill, kind=source.kind, gains=dict(message.gains),
                            context=message.context, cloned_from=message.cloned_from,
                            adaptations=message.adaptations)
            self.clones[message.name] = clone
        for entry in state.q:
            self.q.setdefault(entry.context, {})[entry.variant] = entry.q
            self.applications.setdefault(entry.context, {})[entry.variant] = entry.applications
        for evaluation in state.evaluations:
            if evaluation.fallback:
                continue
            self.history.setdefault((evaluation.context, evaluation.variant), []).append(evaluation.evaluation)
        self.evaluations = list(state.evaluations)
        self.assignments = dict(state.assignments)
        self.decisions = list(state.decisions)
