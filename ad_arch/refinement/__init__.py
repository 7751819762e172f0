"""Hierarchical skill refinement after Kaiser & Dillmann (1997), as a library.

Modules, one concept each:

* :mod:`~ad_arch.refinement.skill_model`: s = (C_s, r_s, e_s, t_s) and the extended model with
  A_s and E_s.
* :mod:`~ad_arch.refinement.region_list`: ordered labelled hyperintervals for t_s and e_s.
* :mod:`~ad_arch.refinement.tdrbf`: RBF networks with time delays for C_s and r_s.
* :mod:`~ad_arch.refinement.srv`: SRV exploration and the 13-step application-and-refinement
  procedure with a teacher.
* :mod:`~ad_arch.refinement.coordination`: Q(C, s), Boltzmann selection, Fig. 11.
* :mod:`~ad_arch.refinement.cloning`: cloning skills and the 6-step integration procedure.
* :mod:`~ad_arch.refinement.point_robot`: a toy reaching task to exercise the procedure.
* :mod:`~ad_arch.refinement.integration`: Q(C, s) over the contexts of a route, variants and
  clones, and the 6-step procedure driven application by application.
* :mod:`~ad_arch.refinement.persistence`: a refinable skill to and from its message form.
* :mod:`~ad_arch.refinement.teacher`: what a teacher sees (``TeacherView``) and what a task tells
  it (``TaskJudge``: goal, error, when to stop, how to demonstrate and advise).
* :mod:`~ad_arch.refinement.arrays`: ``FloatArray`` and the checks of the procedures' inputs.
* :mod:`~ad_arch.refinement.skill`: ``ModelledSkill`` and ``RefinedSkill``, skills whose hooks run
  these models (the runtime side).
The models and procedures are pure logic (numpy only); ``skill`` runs them in a skill's hooks.
The papers' experiments built on them live above the framework: the teacher's sessions in
``experiments.teaching``, Table 1 and Fig. 11 in ``experiments.refinement_figures``.
"""

from ad_arch.refinement.cloning import (
    IntegrationAction,
    IntegrationDecision,
    SkillEvaluation,
    clone_skill,
    plan_integration,
)
from ad_arch.refinement.coordination import (
    FIG11_TEMPERATURE,
    CoordinationSkill,
    boltzmann_probabilities,
    run_fig11,
    simple_q_update,
    watkins_q_update,
)
from ad_arch.refinement.region_list import (
    ExclusionStrategy,
    Hyperinterval,
    Region,
    RegionList,
    error_regions_from_demonstrations,
    termination_regions_from_demonstrations,
)
from ad_arch.refinement.skill_model import (
    AttributeRequirement,
    Context,
    ContextRequirements,
    Fact,
    LocalSkillModel,
    Postconditions,
    RefinableSkill,
    SkillIdentity,
    SkillModel,
    Verdict,
)
from ad_arch.refinement.srv import (
    Application,
    ApplicationReport,
    FinalStateLabel,
    OnlineApplication,
    RefinementConfig,
    ScriptedTeacher,
    SRVUnit,
    Teacher,
    TerminationCause,
    apply_and_refine,
    apply_skill,
    refine_after_application,
)
from ad_arch.refinement.tdrbf import ClusteringConfig, Demonstration, StreamingNetwork, TimeDelayRBFNetwork

__all__ = [
    "FIG11_TEMPERATURE",
    "Application",
    "ApplicationReport",
    "AttributeRequirement",
    "ClusteringConfig",
    "Context",
    "ContextRequirements",
    "CoordinationSkill",
    "Demonstration",
    "ExclusionStrategy",
    "Fact",
    "FinalStateLabel",
    "Hyperinterval",
    "IntegrationAction",
    "IntegrationDecision",
    "LocalSkillModel",
    "OnlineApplication",
    "Postconditions",
    "RefinableSkill",
    "RefinementConfig",
    "Region",
    "RegionList",
    "SRVUnit",
    "ScriptedTeacher",
    "SkillEvaluation",
    "SkillIdentity",
    "SkillModel",
    "StreamingNetwork",
    "Teacher",
    "TerminationCause",
    "TimeDelayRBFNetwork",
    "Verdict",
    "apply_and_refine",
    "apply_skill",
    "boltzmann_probabilities",
    "clone_skill",
    "error_regions_from_demonstrations",
    "plan_integration",
    "refine_after_application",
    "run_fig11",
    "simple_q_update",
    "termination_regions_from_demonstrations",
    "watkins_q_update",
]
