"""A refinable skill to and from its message form (``schemas.refinement.RefinableSkillState``).

Long-term memory stores messages, so a skill model is converted on the way in and out. The
conversion is exact (floats survive msgpack unchanged), so a model that is stored and loaded
behaves exactly as before.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ad_arch.refinement.region_list import Hyperinterval, Region, RegionList
from ad_arch.refinement.skill_model import (
    AttributeRequirement,
    ContextRequirements,
    Fact,
    Postconditions,
    RefinableSkill,
    SkillIdentity,
)
from ad_arch.refinement.tdrbf import TimeDelayRBFNetwork
from schemas.refinement import (
    ContextFact,
    RBFNetworkState,
    RefinableSkillState,
    RegionListState,
    RegionState,
    RequirementState,
    SkillIdentityState,
)


def network_to_state(network: TimeDelayRBFNetwork) -> RBFNetworkState:
    return RBFNetworkState(
        centres=network.centres.tolist(),
        widths=network.widths.tolist(),
        weights=network.weights.tolist(),
        input_scale=network.input_scale.tolist(),
        insertion_threshold=network.insertion_threshold,
        overlap_threshold=network.overlap_threshold,
        normalised=network.normalised,
    )


def network_from_state(state: RBFNetworkState) -> TimeDelayRBFNetwork:
    return TimeDelayRBFNetwork(
        centres=state.centres,
        widths=state.widths,
        weights=state.weights,
        input_scale=state.input_scale,
        insertion_threshold=state.insertion_threshold,
        overlap_threshold=state.overlap_threshold,
        normalised=state.normalised,
    )


def regions_to_state(regions: RegionList) -> RegionListState:
    return RegionListState(
        regions=[
            RegionState(lower=r.box.lower.tolist(), upper=r.box.upper.tolist(), label=r.label) for r in regions.regions
        ],
        default_label=regions.default_label,
        new_region_half_width=regions.new_region_half_width.tolist(),
        max_growth=regions.max_growth.tolist(),
    )


def regions_from_state(state: RegionListState) -> RegionList:
    return RegionList(
        [Region(Hyperinterval(np.asarray(r.lower), np.asarray(r.upper)), r.label) for r in state.regions],
        state.default_label,
        np.asarray(state.new_region_half_width),
        np.asarray(state.max_growth),
    )


def identity_to_state(identity: SkillIdentity) -> SkillIdentityState:
    origin = identity.cloned_from
    return SkillIdentityState(
        name=identity.name,
        context=identity.context,
        cloned_from=None if origin is None else identity_to_state(origin),
    )


def identity_from_state(state: SkillIdentityState) -> SkillIdentity:
    origin = state.cloned_from
    return SkillIdentity(state.name, state.context, None if origin is None else identity_from_state(origin))


def skill_to_state(skill: RefinableSkill, situation: Sequence[str], revision: int = 0) -> RefinableSkillState:
    """The skill as a message; ``situation`` names the components of x(t) in order."""
    if len(situation) != skill.control.input_dimension:
        raise ValueError(
            f"situation: names {len(situation)} components but the skill takes {skill.control.input_dimension}; "
            "name every component of x(t)"
        )
    return RefinableSkillState(
        identity=identity_to_state(skill.identity),
        situation=list(situation),
        control=network_to_state(skill.control),
        evaluation=network_to_state(skill.evaluation),
        error_regions=regions_to_state(skill.error_regions),
        termination_regions=regions_to_state(skill.termination_regions),
        exploration_width=skill.exploration_width.tolist(),
        applicability=[
            RequirementState(obj=r.obj, attribute=r.attribute, allowed=sorted(r.allowed, key=repr))
            for r in skill.applicability.requirements
        ],
        effects=[ContextFact(obj=f.obj, attribute=f.attribute, value=f.value) for f in skill.effects.effects],
        revision=revision,
    )


def skill_from_state(state: RefinableSkillState) -> RefinableSkill:
    return RefinableSkill(
        identity=identity_from_state(state.identity),
        control=network_from_state(state.control),
        evaluation=network_from_state(state.evaluation),
        error_regions=regions_from_state(state.error_regions),
        termination_regions=regions_from_state(state.termination_regions),
        exploration_width=np.asarray(state.exploration_width, dtype=np.float64),
        applicability=ContextRequirements(
            tuple(AttributeRequirement(r.obj, r.attribute, frozenset(r.allowed)) for r in state.applicability)
        ),
        effects=Postconditions(tuple(Fact(f.obj, f.attribute, f.value) for f in state.effects)),
    )
