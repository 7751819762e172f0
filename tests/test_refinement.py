"""Tests of the skill-refinement core (Kaiser & Dillmann 1997) and of its Fig. 11."""

from __future__ import annotations

import math
from pathlib import Path

import cv2
import numpy as np
import pytest

from ad_arch.refinement.cloning import IntegrationAction, SkillEvaluation, clone_skill, plan_integration
from ad_arch.refinement.coordination import (
    FIG11_TEMPERATURE,
    INVERSE_READING_TEMPERATURE,
    CoordinationSkill,
    boltzmann_probabilities,
    fig11_learning_rate_sweep,
    fig11_skill_count_sweep,
    run_fig11,
    trials_to_find_optimal_skill,
)
from ad_arch.refinement.point_robot import (
    PointReachingTask,
    PointRobotEnvironment,
    build_reaching_skill,
    greedy_success_rate,
)
from ad_arch.refinement.region_list import (
    DEFAULT_OUTSIDE_LABEL,
    ExclusionStrategy,
    Hyperinterval,
    Region,
    RegionEditKind,
    RegionList,
    error_regions_from_demonstrations,
    termination_regions_from_demonstrations,
)
from ad_arch.refinement.skill_model import (
    AttributeRequirement,
    Context,
    ContextRequirements,
    Fact,
    Postconditions,
)
from ad_arch.refinement.srv import (
    ApplicationTrace,
    FinalStateLabel,
    FiredCriterion,
    RefinementConfig,
    RewardRange,
    SRVUnit,
    TerminationCause,
    apply_and_refine,
    discount_from_overall_evaluation,
    exploration_width_from_demonstration,
    srv_sigma,
)
from ad_arch.refinement.tdrbf import (
    ClusteringConfig,
    Demonstration,
    StreamingNetwork,
    TimeDelayRBFNetwork,
    delay_embedding,
)
from experiments.plots import new_figure, save
from experiments.refinement_figures import write_fig11

# ---- region lists ---------------------------------------------------------------------------


def unit_goal_list(max_growth: float = 0.3) -> RegionList:
    return RegionList([Region(Hyperinterval([0.0, 0.0], [1.0, 1.0]), "goal")], None, 0.1, max_growth)


def test_region_list_classifies_by_first_match() -> None:
    front = Region(Hyperinterval([0.4, 0.4], [0.6, 0.6]), None)
    regions = RegionList([front, Region(Hyperinterval([0.0, 0.0], [1.0, 1.0]), "goal")], None, 0.1, 0.0)
    assert regions.classify([0.5, 0.5]) is None
    assert regions.classify([0.2, 0.2]) == "goal"
    assert regions.classify([2.0, 2.0]) is None


def test_inclusion_grows_a_nearby_region() -> None:
    regions = unit_goal_list()
    edit = regions.include([1.2, 0.5], "goal")
    assert edit.kind is RegionEditKind.GREW
    assert len(regions.regions) == 1
    assert regions.classify([1.2, 0.5]) == "goal"
    assert regions.classify([1.1, 0.9]) == "goal"
    assert regions.classify([1.3, 0.5]) is None


def test_inclusion_far_away_inserts_a_region_of_the_set_half_width() -> None:
    regions = unit_goal_list()
    edit = regions.include([3.0, 3.0], "goal")
    assert edit.kind is RegionEditKind.INSERTED
    assert edit.index == 1
    assert regions.classify([3.09, 2.91]) == "goal"
    assert regions.classify([3.2, 3.0]) is None
    assert regions.classify([0.5, 0.5]) == "goal"


def test_inclusion_of_a_shadowed_state_inserts_in_front_of_the_shadowing_region() -> None:
    regions = RegionList(
        [Region(Hyperinterval([0.0, 0.0], [1.0, 1.0]), None), Region(Hyperinterval([-5.0, -5.0], [5.0, 5.0]), "goal")],
        None,
        0.1,
        0.3,
    )
    edit = regions.include([0.5, 0.5], "goal")
    assert (edit.kind, edit.index) == (RegionEditKind.INSERTED, 0)
    assert regions.classify([0.5, 0.5]) == "goal"
    assert regions.classify([0.8, 0.8]) is None


def test_exclusion_inserts_an_unlabelled_region_in_front() -> None:
    regions = unit_goal_list()
    edit = regions.exclude([0.5, 0.5])
    assert (edit.kind, edit.index, edit.label) == (RegionEditKind.INSERTED, 0, None)
    assert regions.classify([0.5, 0.5]) is None
    assert regions.classify([0.58, 0.42]) is None
    assert regions.classify([0.8, 0.8]) == "goal"
    assert regions.include([0.5, 0.5], "goal").kind is RegionEditKind.INSERTED
    assert regions.classify([0.5, 0.5]) == "goal"


def test_exclusion_by_splitting_cuts_across_the_longest_side() -> None:
    regions = RegionList([Region(Hyperinterval([0.0, 0.0], [1.0, 0.2]), "goal")], None, 0.1, 0.0)
    edit = regions.exclude([0.5, 0.1], ExclusionStrategy.SPLIT)
    assert edit.kind is RegionEditKind.SPLIT
    boxes = [(r.box.lower.tolist(), r.box.upper.tolist()) for r in regions.regions]
    assert boxes == [([0.0, 0.0], [0.4, 0.2]), ([0.6, 0.0], [1.0, 0.2])]
    assert regions.classify([0.5, 0.1]) is None
    assert regions.classify([0.3, 0.1]) == "goal"
    assert regions.classify([0.7, 0.1]) == "goal"


def test_split_falls_back_to_insertion_when_a_region_behind_would_still_label_the_state() -> None:
    regions = RegionList(
        [Region(Hyperinterval([0.0, 0.0], [1.0, 1.0]), "goal"), Region(Hyperinterval([0.0, 0.0], [2.0, 2.0]), "goal")],
        None,
        0.1,
        0.0,
    )
    assert regions.exclude([0.5, 0.5], ExclusionStrategy.SPLIT).kind is RegionEditKind.INSERTED
    assert regions.classify([0.5, 0.5]) is None


def test_error_regions_from_demonstration_flag_the_unvisited_space() -> None:
    errors = error_regions_from_demonstrations([[0.0, 0.0], [1.0, 1.0], [0.5, 0.2]], 0.0, 0.1, 0.3)
    assert errors.classify([0.5, 0.5]) is None
    assert errors.classify([1.5, 0.5]) == DEFAULT_OUTSIDE_LABEL
    assert errors.exclude([1.2, 0.5]).kind is RegionEditKind.GREW
    assert errors.classify([1.2, 0.9]) is None
    assert errors.include([0.5, 0.5], "collision").kind is RegionEditKind.INSERTED
    assert errors.classify([0.5, 0.5]) == "collision"


def test_termination_regions_span_the_final_states_with_a_margin() -> None:
    goal = termination_regions_from_demonstrations([[1.0, 2.0]], 0.5, 0.1, 0.0)
    assert goal.classify([1.4, 1.6]) == "goal"
    assert goal.classify([1.6, 2.0]) is None


def test_region_list_rejects_bad_input() -> None:
    with pytest.raises(ValueError, match="lower must not exceed upper"):
        Hyperinterval([1.0], [0.0])
    with pytest.raises(ValueError, match="state: expected 2 components"):
        unit_goal_list().classify([0.5])
    with pytest.raises(ValueError, match="new_region_half_width"):
        RegionList([Region(Hyperinterval([0.0], [1.0]), "goal")], None, -0.1, 0.0)


# ---- RBF networks with time delays ----------------------------------------------------------


def two_cluster_network(input_scale: tuple[float, float] = (1.0, 1.0)) -> TimeDelayRBFNetwork:
    return TimeDelayRBFNetwork(
        centres=[[0.0, 0.0], [1.0, 0.0]],
        widths=[0.5, 0.5],
        weights=[[[1.0], [2.0]]],
        input_scale=input_scale,
        insertion_threshold=0.2,
        overlap_threshold=0.3,
    )


def test_gaussian_memberships() -> None:
    network = two_cluster_network()
    np.testing.assert_allclose(network.activations([0.0, 0.0]), [1.0, math.exp(-4.0)])
    np.testing.assert_allclose(network.output([[0.0, 0.0]]), [1.0 + 2.0 * math.exp(-4.0)])


def test_new_situation_gets_a_cluster_whose_width_sets_the_overlap_to_delta_t() -> None:
    network = two_cluster_network()
    assert not network.is_new_situation([0.2, 0.0])
    assert network.is_new_situation([3.0, 0.0])
    index = network.insert_cluster([3.0, 0.0])
    assert index == 2
    expected_width = 2.0 / math.sqrt(-math.log(0.3))
    assert network.widths[2] == pytest.approx(expected_width, rel=1e-12)
    # The new cluster's membership at the nearest old centre is exactly delta_t.
    assert network.activations([1.0, 0.0])[2] == pytest.approx(0.3, rel=1e-12)
    # Without an action from the user, the nearest old cluster's action is copied.
    assert network.weights[0, 2, 0] == 2.0
    assert not network.is_new_situation([3.0, 0.0])


def test_inserted_cluster_takes_the_given_action_and_scaled_distance() -> None:
    network = two_cluster_network(input_scale=(2.0, 1.0))
    network.insert_cluster([4.0, 0.0], output=[5.0])
    assert network.widths[2] == pytest.approx(1.5 / math.sqrt(-math.log(0.3)), rel=1e-12)
    assert network.weights[0, 2, 0] == 5.0
    with pytest.raises(ValueError, match="coincides with the centre"):
        network.insert_cluster([0.0, 0.0])


def test_time_delay_output_adds_delayed_memberships() -> None:
    network = TimeDelayRBFNetwork(
        centres=[[0.0], [1.0]],
        widths=[1.0, 1.0],
        weights=[[[1.0], [2.0]], [[0.5], [-1.0]]],
        input_scale=[1.0],
        insertion_threshold=0.2,
        overlap_threshold=0.3,
    )
    now, before = 0.2, 0.9

    def memberships(x: float) -> np.ndarray:
        return np.exp(-(np.array([x, x - 1.0]) ** 2))

    expected = memberships(now) @ [1.0, 2.0] + memberships(before) @ [0.5, -1.0]
    np.testing.assert_allclose(network.output([[now], [before]]), [expected])
    np.testing.assert_allclose(network.output([[now]]), [memberships(now) @ [1.0, 2.0]])
    sequence = np.array([[before], [now], [0.4]])
    streaming = StreamingNetwork(network)
    streamed = np.stack([streaming(x) for x in sequence])
    np.testing.assert_allclose(streamed, network.output_sequence(sequence))


def test_delay_embedding_stacks_current_and_past_samples() -> None:
    embedded = delay_embedding([[0.0], [1.0], [2.0], [3.0]], dead_time=0, depth=1)
    np.testing.assert_array_equal(embedded, [[1.0, 0.0], [2.0, 1.0], [3.0, 2.0]])
    np.testing.assert_array_equal(delay_embedding([[0.0], [1.0], [2.0]], dead_time=1, depth=1), [[1.0, 0.0]])


def overlap_config(epochs: int) -> ClusteringConfig:
    return ClusteringConfig(
        cluster_radius=0.9,
        output_tolerance=0.1,
        insertion_threshold=0.7,
        overlap_threshold=0.3,
        similar_overlap=0.6,
        hidden_delays=0,
        training_epochs=epochs,
    )


def test_supervised_clustering_lets_clusters_with_similar_outputs_overlap_more() -> None:
    demo = Demonstration(inputs=[[0.0], [1.0], [3.0], [4.0]], targets=[[0.0], [0.0], [0.0], [1.0]])
    network = TimeDelayRBFNetwork.from_demonstrations([demo], overlap_config(0), input_scale=[1.0])
    assert network.cluster_count == 4
    widths = network.widths
    assert widths[0] == pytest.approx(1.0 / math.sqrt(-math.log(0.6)))
    assert widths[3] == pytest.approx(1.0 / math.sqrt(-math.log(0.3)))
    assert widths[0] > widths[3]


def test_gradient_descent_fits_the_demonstration() -> None:
    inputs = np.linspace(0.0, 2.0, 21)[:, None]
    demo = Demonstration(inputs=inputs, targets=np.sin(2.0 * inputs))
    untrained = TimeDelayRBFNetwork.from_demonstrations(
        [demo], overlap_config(0).model_copy(update={"cluster_radius": 0.15})
    )
    trained = TimeDelayRBFNetwork.from_demonstrations(
        [demo], overlap_config(500).model_copy(update={"cluster_radius": 0.15})
    )
    error_before = np.mean((untrained.output_sequence(inputs) - demo.targets) ** 2)
    error_after = np.mean((trained.output_sequence(inputs) - demo.targets) ** 2)
    assert error_after < 0.2 * error_before
    assert error_after < 1e-3


def test_clustering_config_rejects_inconsistent_overlaps_and_unknown_fields() -> None:
    with pytest.raises(ValueError, match="similar_overlap"):
        overlap_config(0).model_validate({**overlap_config(0).model_dump(), "similar_overlap": 0.1})
    with pytest.raises(ValueError, match="extra"):
        ClusteringConfig.model_validate({**overlap_config(0).model_dump(), "sigma": 1.0})


# ---- skill model ----------------------------------------------------------------------------


def test_skill_model_wires_applicability_criteria_and_postconditions() -> None:
    task = PointReachingTask()
    skill = build_reaching_skill(task)
    skill.applicability = ContextRequirements((AttributeRequirement("door", "state", frozenset({"open"})),))
    skill.effects = Postconditions((Fact("robot", "location", "docked"),))
    model = skill.model()
    closed = Context.of([Fact("door", "state", "closed")])
    verdict = model.applicable(closed)
    assert not verdict.ok
    assert "door:state is 'closed'" in verdict.reason
    assert not model.applicable(Context.of([])).ok
    assert model.applicable(Context.of([Fact("door", "state", "open")])).ok
    assert model.error([0.8, 0.0]) is None
    assert model.error([0.0, 3.0]) == DEFAULT_OUTSIDE_LABEL
    assert model.terminated(task.demonstrate(0.0)[0][-1])
    assert not model.terminated([1.0, 0.0])
    model.begin_application()
    np.testing.assert_allclose(model.action([1.0, 0.0]), skill.control.output([[1.0, 0.0]]))
    after = model.postconditions().apply(Context.of([Fact("robot", "location", "hall")]))
    assert after.value_of("robot", "location") == "docked"
    with pytest.raises(ValueError, match="two values"):
        Context.of([Fact("door", "state", "open"), Fact("door", "state", "closed")])


# ---- coordination ---------------------------------------------------------------------------


def test_boltzmann_probabilities_against_hand_computed_values() -> None:
    q = [0.2, 0.5, 0.9]
    expected = np.exp([2.0, 5.0, 9.0]) / np.exp([2.0, 5.0, 9.0]).sum()
    np.testing.assert_allclose(boltzmann_probabilities(q, 0.1), expected)
    assert boltzmann_probabilities(q, 0.1).sum() == pytest.approx(1.0)


def test_printed_temperature_cannot_reach_the_convergence_criterion() -> None:
    # With Q in [0, 1] the best case is Q_opt = 1 and every other Q = 0.
    best_case = boltzmann_probabilities([1.0, 0.0, 0.0, 0.0, 0.0], 50.0)[0]
    assert best_case == pytest.approx(math.exp(0.02) / (math.exp(0.02) + 4.0))
    assert best_case < 0.21


def test_simple_and_watkins_updates_against_hand_computed_values() -> None:
    coordination = CoordinationSkill(["laser", "sonar"], FIG11_TEMPERATURE)
    coordination.add_context("corridor", [0.4, 0.3])
    coordination.add_context("room", [0.8, 0.2])
    assert coordination.simple_update("room", "sonar", 1.0, 0.25) == pytest.approx(0.75 * 0.2 + 0.25 * 1.0)
    assert coordination.watkins_update("corridor", "laser", 0.5, "room", 0.5, 0.9) == pytest.approx(
        0.5 * 0.4 + 0.5 * (0.5 + 0.9 * 0.8)
    )
    assert coordination.watkins_update("corridor", "sonar", 0.5, None, 0.5, 0.9) == pytest.approx(0.5 * 0.3 + 0.5 * 0.5)
    with pytest.raises(ValueError, match="did you mean 'room'"):
        coordination.probabilities("rooms")
    with pytest.raises(ValueError, match="learning_rate"):
        coordination.simple_update("room", "laser", 1.0, 0.0)


def test_coordination_learner_converges_to_the_optimal_skill() -> None:
    rng = np.random.default_rng(7)
    skills = ["s0", "s1", "s2", "s3", "s4"]
    coordination = CoordinationSkill(skills, FIG11_TEMPERATURE)
    coordination.add_random_context("dock", rng)
    trials = 0
    while coordination.probability("dock", "s0") <= 0.9 and trials < 5000:
        skill = coordination.select("dock", rng)
        reward = rng.uniform(0.9, 1.0) if skill == "s0" else rng.uniform(0.0, 1.0)
        coordination.simple_update("dock", skill, reward, 0.5)
        trials += 1
    assert coordination.probability("dock", "s0") > 0.9, f"not converged after {trials} trials"
    assert coordination.best("dock") == "s0"

    trials, converged = trials_to_find_optimal_skill(7, 0.5, 100, np.random.default_rng(1))
    assert converged.all()
    assert 5 < trials.mean() < 500


def test_fig11_shape_fewer_trials_with_higher_rate_and_more_with_more_skills() -> None:
    by_rate = fig11_learning_rate_sweep(learning_rates=(0.1, 1.0), skill_counts=(9,), runs=100)
    assert all(p.unconverged_runs == 0 for p in by_rate)
    assert by_rate[0].mean_trials > 3 * by_rate[1].mean_trials
    by_count = fig11_skill_count_sweep(skill_counts=(2, 10, 50), runs=100)
    means = [p.mean_trials for p in by_count]
    assert means[0] < means[1] < means[2]


def test_inverse_temperature_reading_locks_out_the_optimal_skill_in_some_runs() -> None:
    _, converged = trials_to_find_optimal_skill(
        5, 0.1, 100, np.random.default_rng(0), temperature=INVERSE_READING_TEMPERATURE, max_trials=5000
    )
    assert not converged.all()


def test_write_fig11_writes_a_two_panel_png(tmp_path: Path) -> None:
    result = run_fig11(runs=5)
    image = cv2.imread(str(write_fig11(result, tmp_path / "fig11.png")))
    assert image is not None and image.shape == (560, 1400, 3)
    assert len(result.learning_rate_sweep) == 30


# ---- cloning and integration ----------------------------------------------------------------


def test_adapting_a_clone_leaves_the_original_unchanged() -> None:
    original = build_reaching_skill(PointReachingTask())
    weights, clusters = original.control.weights, original.control.cluster_count
    goal_regions = len(original.termination_regions.regions)
    clone = clone_skill(original, "room_b")
    assert clone.identity.context == "room_b"
    assert clone.identity.cloned_from == original.identity
    clone.control.insert_cluster([5.0, 5.0], output=[1.0, 1.0])
    clone.control.adapt_towards([[1.0, 0.0]], [0.5, 0.5], 1.0)
    clone.termination_regions.include([1.0, 1.0], "goal")
    assert original.control.cluster_count == clusters
    np.testing.assert_array_equal(original.control.weights, weights)
    assert len(original.termination_regions.regions) == goal_regions
    assert original.termination_regions.classify([1.0, 1.0]) is None
    np.testing.assert_allclose(clone.control.output([[1.0, 0.0]]), [0.5, 0.5])


def test_integration_keeps_a_good_skill() -> None:
    decision = plan_integration(
        "C", ["s1", "s2"], [SkillEvaluation("s1", "C", 0.9), SkillEvaluation("s2", "C", 0.5)], sufficient=0.8
    )
    assert (decision.action, decision.skill, decision.assign_to) == (IntegrationAction.KEEP, "s1", "C")


def test_integration_clones_a_skill_that_works_elsewhere() -> None:
    evaluations = [SkillEvaluation("s1", "C", 0.3), SkillEvaluation("s1", "D", 0.95), SkillEvaluation("s2", "C", 0.1)]
    decision = plan_integration("C", ["s1", "s2"], evaluations, sufficient=0.8)
    assert (decision.action, decision.skill, decision.source_context) == (IntegrationAction.CLONE_AND_ADAPT, "s1", "D")


def test_integration_adapts_when_the_skill_is_poor_everywhere() -> None:
    evaluations = [SkillEvaluation("s1", "C", 0.3), SkillEvaluation("s1", "D", 0.4)]
    assert plan_integration("C", ["s1"], evaluations, sufficient=0.8).action is IntegrationAction.ADAPT
    assert plan_integration("C", ["s1", "s2"], [], sufficient=0.8).skill == "s1"


def test_integration_without_evaluations_in_the_context_clones_the_best_elsewhere() -> None:
    evaluations = [SkillEvaluation("s1", "D", 0.5), SkillEvaluation("s2", "E", 0.9)]
    decision = plan_integration("C", ["s1", "s2"], evaluations, sufficient=0.8)
    assert (decision.action, decision.skill, decision.source_context) == (IntegrationAction.CLONE_AND_ADAPT, "s2", "E")
    with pytest.raises(ValueError, match="not among the candidates"):
        plan_integration("C", ["s1"], [SkillEvaluation("s9", "C", 1.0)], sufficient=0.8)


# ---- SRV and the application-and-refinement procedure ---------------------------------------


def test_exploration_width_and_sigma() -> None:
    np.testing.assert_allclose(exploration_width_from_demonstration([[0.0, 1.0], [0.5, -1.0], [0.2, 0.0]]), [0.5, 2.0])
    rewards = RewardRange(-1.0, 1.0)
    np.testing.assert_allclose(srv_sigma(0.0, rewards, np.array([0.4])), [0.2])
    np.testing.assert_allclose(srv_sigma(-1.0, rewards, np.array([0.4])), [0.4])
    np.testing.assert_allclose(srv_sigma(1.0, rewards, np.array([0.4])), [0.0])
    np.testing.assert_allclose(srv_sigma(1.3, rewards, np.array([0.4])), [0.0])


def test_discount_from_the_overall_evaluation() -> None:
    assert discount_from_overall_evaluation(0.5, 1.0, 4) == pytest.approx(0.5**0.25)
    assert discount_from_overall_evaluation(-0.25, -1.0, 2) == pytest.approx(0.5)
    with pytest.raises(ValueError, match="sign of r_final"):
        discount_from_overall_evaluation(0.5, -1.0, 3)


def test_srv_unit_improves_expected_reward_on_a_1d_task() -> None:
    targets = np.array([0.3, 0.5, 0.7])

    def reward(action: float, context: int) -> float:
        return float(np.exp(-((action - targets[context]) ** 2) / (2 * 0.15**2)))

    def expected_reward(unit: SRVUnit) -> float:
        return float(np.mean([reward(float(unit.mean(np.eye(3)[c])[0]), c) for c in range(3)]))

    for seed in range(3):
        rng = np.random.default_rng(seed)
        unit = SRVUnit(3, [0.5], RewardRange(0.0, 1.0), mean_rate=0.05, reward_rate=0.1)
        before = expected_reward(unit)
        for _ in range(3000):
            context = int(rng.integers(3))
            features = np.eye(3)[context]
            taken = unit.act(features, rng)
            unit.update(features, taken, reward(float(taken.action[0]), context))
        assert before < 0.2
        assert expected_reward(unit) > 0.9


def test_refinement_driver_improves_success_on_the_point_robot_task() -> None:
    task = PointReachingTask()
    config = RefinementConfig(max_actions=25, control_rate=0.3, critic_rate=0.3, discount=task.discount)
    test_starts = np.linspace(-45.0, 45.0, 15)
    early, late, greedy = [], [], []
    for seed in range(4):
        skill = build_reaching_skill(task)
        assert greedy_success_rate(skill, task, test_starts, config.max_actions) == 0.0
        rng = np.random.default_rng(seed)
        environment = PointRobotEnvironment(task, rng)
        reports = [apply_and_refine(skill, environment, task.teacher(), config, rng) for _ in range(100)]
        early.append(np.mean([r.reached_goal for r in reports[:20]]))
        late.append(np.mean([r.reached_goal for r in reports[-20:]]))
        greedy.append(greedy_success_rate(skill, task, test_starts, config.max_actions))
        assert sum(r.control_updates for r in reports) > 0
        assert any(r.termination_edits for r in reports), "the teacher should have extended t_s"
        assert any(r.error_edits for r in reports), "the teacher should have corrected e_s"
    assert np.mean(late) > np.mean(early) + 0.15
    assert np.mean(greedy) > 0.6


class SilentTeacher:
    """Aborts at once and cannot classify the final state: no feedback reaches C_s or r_s."""

    def __init__(self, label: FinalStateLabel | None) -> None:
        self.label = label

    def aborts(self, state: np.ndarray, actions_taken: int) -> bool:
        return True

    def criterion_fired_correctly(self, criterion: FiredCriterion, state: np.ndarray) -> bool:
        return True

    def classify_final_state(self, state: np.ndarray) -> FinalStateLabel | None:
        return self.label

    def suggest_action(self, state: np.ndarray) -> np.ndarray | None:
        return None

    def overall_evaluation(self, trace: ApplicationTrace, reached_goal: bool) -> float | None:
        return None


def test_teacher_feedback_rules_after_an_abort() -> None:
    task = PointReachingTask()
    config = RefinementConfig(max_actions=25, control_rate=0.3, critic_rate=0.3, discount=task.discount)

    skill = build_reaching_skill(task)
    weights = skill.control.weights
    report = apply_and_refine(
        skill,
        PointRobotEnvironment(task, np.random.default_rng(0), 0.0),
        SilentTeacher(None),
        config,
        np.random.default_rng(0),
    )
    assert report.cause is TerminationCause.TEACHER_ABORT
    assert report.actions_taken == 1
    assert report.final_reinforcement is None
    np.testing.assert_array_equal(skill.control.weights, weights)

    report = apply_and_refine(
        skill,
        PointRobotEnvironment(task, np.random.default_rng(0), 0.0),
        SilentTeacher(FinalStateLabel.GOAL),
        config,
        np.random.default_rng(0),
    )
    final_state = report.trace.states[-1]
    assert report.reached_goal and report.final_reinforcement == 1.0
    assert skill.termination_regions.classify(final_state) == "goal"
    assert report.control_updates >= 0


class DisagreeingTeacher(SilentTeacher):
    """Never aborts and says every criterion fired wrongly; classifies the final state as given."""

    def aborts(self, state: np.ndarray, actions_taken: int) -> bool:
        return False

    def criterion_fired_correctly(self, criterion: FiredCriterion, state: np.ndarray) -> bool:
        return False


def test_teacher_feedback_rules_after_a_wrong_termination() -> None:
    task = PointReachingTask()
    config = RefinementConfig(
        max_actions=25, control_rate=0.3, critic_rate=0.3, discount=task.discount, exploration_enabled=False
    )
    for label, reinforcement in ((FinalStateLabel.ERROR, -1.0), (FinalStateLabel.NEITHER, -1.0), (None, None)):
        skill = build_reaching_skill(task)
        first_step = task.start(0.0) + skill.control.output([task.start(0.0)])
        skill.termination_regions.include(first_step, "goal")
        report = apply_and_refine(
            skill,
            PointRobotEnvironment(task, np.random.default_rng(0), 0.0),
            DisagreeingTeacher(label),
            config,
            np.random.default_rng(0),
        )
        assert report.cause is TerminationCause.TERMINATION_CRITERION
        assert report.actions_taken == 1
        # The wrongly firing criterion no longer covers the state ...
        assert skill.termination_regions.classify(report.trace.states[-1]) is None
        assert [e.label for e in report.termination_edits] == [None]
        # ... the teacher's classification is taught to the other criterion ...
        expected_error = "taught_error" if label is FinalStateLabel.ERROR else None
        assert skill.error_regions.classify(report.trace.states[-1]) == expected_error
        # ... and is the additional feedback for C_s and r_s.
        assert report.final_reinforcement == reinforcement
        assert not report.reached_goal


def test_refinement_config_rejects_bad_values() -> None:
    with pytest.raises(ValueError, match="control_rate"):
        RefinementConfig(max_actions=10, control_rate=1.5, critic_rate=0.3, discount=0.9)
    with pytest.raises(ValueError, match="minimum < maximum"):
        RefinementConfig(max_actions=10, control_rate=0.5, critic_rate=0.3, discount=0.9, reward_minimum=1.0)


# ---- the figures' frame ----------------------------------------------------------------------


def test_a_figure_is_written_as_a_png_of_its_pixel_size(tmp_path: Path) -> None:
    figure = new_figure(640, 480)
    axes = figure.add_subplot()
    axes.plot(np.arange(50.0), np.sin(np.arange(50.0) / 8.0), label="odometry")
    axes.legend()
    image = cv2.imread(str(save(figure, tmp_path / "nested" / "figure.png")))
    assert image is not None and image.shape == (480, 640, 3)
    non_white = np.any(image < 250, axis=2).mean()
    assert 0.01 < non_white < 0.5


def test_the_figures_frame_rejects_bad_input(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="too small"):
        new_figure(50, 400)
    with pytest.raises(ValueError, match=r"\.png"):
        save(new_figure(200, 200), tmp_path / "figure.jpg")
    assert not (tmp_path / "figure.jpg").exists()


def test_route_coordination_starts_new_q_values_at_random_or_at_the_given_value() -> None:
    from ad_arch.refinement.integration import RouteCoordination, Variant

    variants = {"door": [Variant("a", "a", "door", {}), Variant("b", "b", "door", {})]}
    rng = np.random.default_rng(0)
    paper = RouteCoordination(base_variants=variants, adaptable_gains={}).ensure_context("C", "door", rng)
    assert len(set(paper.values())) == 2 and all(0.0 <= q <= 1.0 for q in paper.values())
    optimistic = RouteCoordination(base_variants=variants, adaptable_gains={}, initial_q=1.0)
    assert optimistic.ensure_context("C", "door", rng) == {"a": 1.0, "b": 1.0}
    with pytest.raises(ValueError, match="initial_q"):
        RouteCoordination(base_variants=variants, adaptable_gains={}, initial_q=1.5)


def test_with_transfer_a_skill_new_in_a_context_starts_at_its_evaluations_elsewhere() -> None:
    from ad_arch.refinement.integration import RouteCoordination, Selection, Variant
    from schemas.refinement import EdgeEvaluation

    variants = {"door": [Variant("a", "a", "door", {}), Variant("b", "b", "door", {})]}
    rng = np.random.default_rng(0)
    c = RouteCoordination(base_variants=variants, adaptable_gains={}, transfer=True)
    c.ensure_context("C", "door", rng)
    for value in (0.8, 0.6):
        c.record("C", Selection(c.variant("a"), {}, 1.0), EdgeEvaluation(
            context="C", variant="a", skill="a", evaluation=value, succeeded=True, duration=1.0))
    row = c.ensure_context("D", "door", rng)
    assert row["a"] == pytest.approx(0.7)  # what a earned in C
    assert 0.0 <= row["b"] <= 1.0 and row["b"] != pytest.approx(0.7)  # never evaluated: random
