"""Cloning skills and synchronising refinement across levels (section 4.1).

The learning control procedure, with r_{C,s} the evaluation of skill s in global context C:

1. For the current context C, find the skill yielding the highest r_{C,s}.
2. If r_{C,s} is sufficiently high, do not adapt; go to 6.
3. If r_{C,s} is too low but r_{D,s} is sufficiently high in a different context D (the skill
   already works elsewhere), clone the skill and go to 5 with the clone.
4. If r_{C,s} is too low and low or unknown in every other context, go to 5.
5. Permanently adapt the skill (section 3.1).
6. Assign the skill to C.

:func:`plan_integration` is steps 1-4 and 6 as a pure decision; the caller carries out the
adaptation of step 5 (e.g. with :func:`ad_arch.refinement.srv.apply_and_refine`) and the
cloning with :func:`clone_skill`.

Ambiguities resolved here: step 1 ranks only skills evaluated in C; if none is, the candidate
is the skill with the best evaluation in any other context (the most promising one to clone),
and failing that the first candidate. Ties go to the earlier candidate. "Sufficiently high"
is one threshold for both C and D.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Sequence
from dataclasses import dataclass, replace
from enum import Enum

from ad_arch.refinement.skill_model import RefinableSkill, SkillIdentity


def clone_skill(skill: RefinableSkill, context: str, name: str | None = None) -> RefinableSkill:
    """An independent deep copy of the skill for another global context, ready to be adapted.

    The clone's identity records where it came from; adapting it leaves the original untouched.
    """
    identity = SkillIdentity(
        name=name if name is not None else f"{skill.identity.name}@{context}",
        context=context,
        cloned_from=skill.identity,
    )
    if identity.name == skill.identity.name and context == skill.identity.context:
        raise ValueError(
            f"name: the clone needs an identity different from the original's ({skill.identity.name} in {context})"
        )
    clone = copy.deepcopy(skill)
    return replace(clone, identity=identity)


@dataclass(frozen=True)
class SkillEvaluation:
    """r_{C,s}: the evaluation obtained for applying skill ``skill`` in context ``context``."""

    skill: str
    context: str
    evaluation: float

    def __post_init__(self) -> None:
        if not math.isfinite(self.evaluation):
            raise ValueError(f"evaluation: r for {self.skill} in {self.context} must be finite, got {self.evaluation}")


class IntegrationAction(Enum):
    KEEP = "keep"
    """Step 2: the skill is good enough in C; assign it without adaptation."""
    CLONE_AND_ADAPT = "clone_and_adapt"
    """Step 3: clone the skill that works in ``source_context``, adapt the clone, assign it to C."""
    ADAPT = "adapt"
    """Step 4: adapt the skill itself, then assign it to C."""


@dataclass(frozen=True)
class IntegrationDecision:
    action: IntegrationAction
    skill: str
    assign_to: str
    evaluation_here: float | None
    source_context: str | None = None
    evaluation_there: float | None = None


def plan_integration(
    context: str,
    candidates: Sequence[str],
    evaluations: Sequence[SkillEvaluation],
    sufficient: float,
) -> IntegrationDecision:
    """Decide keep / clone-and-adapt / adapt for context C and the skill to assign to it."""
    if not candidates:
        raise ValueError("candidates: pass the skills of the required class that could be used in the context")
    if len(set(candidates)) != len(candidates):
        raise ValueError(f"candidates: names must be unique, got {list(candidates)}")
    if not math.isfinite(sufficient):
        raise ValueError(f"sufficient: the threshold must be finite, got {sufficient}")
    known = set(candidates)
    for item in evaluations:
        if item.skill not in known:
            raise ValueError(f"evaluations: {item.skill!r} is not among the candidates {list(candidates)}")

    def best_here(skill: str) -> float | None:
        values = [e.evaluation for e in evaluations if e.skill == skill and e.context == context]
        return max(values) if values else None

    def best_elsewhere(skill: str) -> SkillEvaluation | None:
        others = [e for e in evaluations if e.skill == skill and e.context != context]
        return max(others, key=lambda e: e.evaluation) if others else None

    # max() keeps the first of equal values, so ties go to the earlier candidate.
    rated_here = [(skill, value) for skill in candidates if (value := best_here(skill)) is not None]
    if rated_here:
        chosen = max(rated_here, key=lambda pair: pair[1])[0]
    else:
        rated_elsewhere = [(skill, e.evaluation) for skill in candidates if (e := best_elsewhere(skill)) is not None]
        chosen = max(rated_elsewhere, key=lambda pair: pair[1])[0] if rated_elsewhere else candidates[0]

    evaluation_here = best_here(chosen)
    if evaluation_here is not None and evaluation_here >= sufficient:
        return IntegrationDecision(IntegrationAction.KEEP, chosen, context, evaluation_here)
    there = best_elsewhere(chosen)
    if there is not None and there.evaluation >= sufficient:
        return IntegrationDecision(
            IntegrationAction.CLONE_AND_ADAPT, chosen, context, evaluation_here, there.context, there.evaluation
        )
    return IntegrationDecision(
        IntegrationAction.ADAPT,
        chosen,
        context,
        evaluation_here,
        None if there is None else there.context,
        None if there is None else there.evaluation,
    )
