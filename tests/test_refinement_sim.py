"""Skill refinement in the runtime and the simulator (Kaiser & Dillmann 1997).

Unit tests drive the skills' hooks in this process (``simulator.inprocess.WorldSkillRunner``); the integration tests
run the docking skill, the passage skills, the coordinator, the sequencer and the route planner as
real processes against the real simulator process and long-term memory, on free ports
(``ad_arch.testing.System``), and wait on reports, samples and memory records, never on sleeps.
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from ad_arch.geometry import compose
from ad_arch.memory import MemoryClient
from ad_arch.refinement.integration import RouteCoordination, Selection, Variant, edge_evaluation
from ad_arch.refinement.persistence import skill_from_state, skill_to_state
from ad_arch.refinement.region_list import error_regions_from_demonstrations, termination_regions_from_demonstrations
from ad_arch.refinement.skill import application_key, model_key
from ad_arch.refinement.skill_model import RefinableSkill, SkillIdentity
from ad_arch.refinement.srv import (
    ApplicationTrace,
    FinalStateLabel,
    FiredCriterion,
    OnlineApplication,
    RewardRange,
    TerminationCause,
)
from ad_arch.refinement.tdrbf import TimeDelayRBFNetwork
from ad_arch.testing import InProcessMemory, System, ad_command
from experiments.door_teaching import PassageFeedback, teach_passage
from experiments.refinement_figures import DockingTargets, run_table1, write_table1
from experiments.routes import TOUR, WorldRoutes
from experiments.teaching import (
    InteractiveTeacher,
    TeachingSession,
    WorldBackend,
    ZenohBackend,
    format_table1,
    trial_verdict,
)
from schemas import decode_as, encode
from schemas.control import SkillState
from schemas.refinement import (
    ApplicationRecord,
    CoordinationState,
    EdgeEvaluation,
    RefinableSkillState,
    RoutePlan,
    SkillEffects,
)
from schemas.robot import Pose2D
from simulator.inprocess import WorldSkillRunner
from simulator.remote import SimRemote
from simulator.world import SimConfig, SimWorld
from skills.coordinator import STATE_KEY, activation_for, make_coordination, origin_after_teleport
from skills.docking import (
    CONTROL_HZ,
    DOCKING_WORLD_DOCK,
    DOCKING_WORLD_RECESS,
    Docking,
    build_docking_model,
    dock_offsets,
    docking_context,
    docking_task,
    recess_fix,
)
from skills.door_passing import PASSAGE_SKILLS, DoorPassOdometry, DoorPassSonar
from skills.route_planner import plan_route, rooms_graph, route_legs, with_reference_durations

SIM = [sys.executable, "-m", "simulator", "--camera-hz", "0"]


# ---- the pure parts added for the runtime ------------------------------------------------------


def tiny_skill() -> RefinableSkill:
    states = np.array([[0.0], [1.0], [2.0]])
    control = TimeDelayRBFNetwork([[0.0], [1.0]], [0.5, 0.5], [[[0.0], [1.0]]], [1.0], 0.3, 0.3, normalised=True)
    evaluation = TimeDelayRBFNetwork([[0.0], [1.0]], [0.5, 0.5], [[[0.2], [0.4]]], [1.0], 0.3, 0.3)
    return RefinableSkill(
        identity=SkillIdentity("tiny", "line"),
        control=control,
        evaluation=evaluation,
        error_regions=error_regions_from_demonstrations(states, 0.5, 0.1, 0.1),
        termination_regions=termination_regions_from_demonstrations(states[-1:], 0.1, 0.1, 0.1),
        exploration_width=np.array([0.5]),
    )


def test_normalised_network_blends_the_outputs_of_neighbouring_clusters() -> None:
    weights = [[[0.0], [1.0]]]
    plain = TimeDelayRBFNetwork([[0.0], [1.0]], [0.5, 0.5], weights, [1.0], 0.3, 0.3)
    blended = TimeDelayRBFNetwork([[0.0], [1.0]], [0.5, 0.5], weights, [1.0], 0.3, 0.3, normalised=True)
    assert blended.output([[0.5]])[0] == pytest.approx(0.5)
    assert plain.output([[0.5]])[0] == pytest.approx(math.exp(-1.0))  # the plain sum sags between them
    assert blended.output([[0.25]])[0] == pytest.approx(1.0 / (1.0 + math.exp(2.0)))
    assert blended.is_new_situation([5.0]) and plain.is_new_situation([5.0])


def test_online_application_checks_criteria_after_acting_and_records_what_was_executed() -> None:
    skill = tiny_skill()
    online = OnlineApplication(skill, max_actions=10, rewards=RewardRange(), adapt=True, explore=False,
                               rng=np.random.default_rng(0))
    first = online.decide([2.0])  # inside t_s, but nothing has been done yet
    assert first.cause is None and first.action is not None
    online.executed(np.array([0.25]))
    new = online.decide([5.0], advice=lambda x: np.array([-1.0]))
    assert new.cause is TerminationCause.ERROR_CRITERION  # outside the demonstrated space
    application = online.application()
    np.testing.assert_array_equal(application.trace.actions, [[0.25]])
    assert application.trace.states.shape == (2, 1)
    with pytest.raises(ValueError, match="already ended"):
        online.decide([0.0])


def test_online_application_inserts_a_cluster_with_the_advice_and_aborts_without_the_last_action() -> None:
    skill = tiny_skill()
    skill.error_regions = error_regions_from_demonstrations([[-10.0], [10.0]], 0.0, 0.1, 0.1)
    online = OnlineApplication(skill, 10, RewardRange(), adapt=True, explore=True, rng=np.random.default_rng(0))
    decision = online.decide([4.0], advice=lambda x: np.array([0.7]))
    assert decision.control_cluster_inserted and decision.evaluation_cluster_inserted
    assert skill.control.cluster_count == 3 and skill.control.weights[0, 2, 0] == 0.7
    assert decision.sigma is not None and decision.sigma[0] > 0.0
    online.abort()
    application = online.application()
    assert application.cause is TerminationCause.TEACHER_ABORT
    assert application.trace.actions.shape == (0, 1) and application.trace.states.shape == (1, 1)
    greedy = OnlineApplication(tiny_skill(), 10, RewardRange(), adapt=False, explore=False,
                               rng=np.random.default_rng(0))
    assert greedy.decide([4.0]).cause is TerminationCause.UNKNOWN_SITUATION


def test_a_skill_state_survives_the_wire_exactly() -> None:
    skill = tiny_skill()
    state = skill_to_state(skill, ["position"], revision=3)
    back = skill_from_state(decode_as(encode(state), RefinableSkillState))
    np.testing.assert_array_equal(back.control.weights, skill.control.weights)
    assert back.control.normalised and not back.evaluation.normalised
    assert back.termination_regions.classify([2.0]) == "goal"
    with pytest.raises(ValueError, match="names 2 components"):
        skill_to_state(skill, ["a", "b"])


# ---- the docking skill in this process ---------------------------------------------------------


@pytest.fixture(scope="module")
def docking_world() -> SimWorld:
    with SimWorld(SimConfig(world="docking", seed=0)) as world:
        yield world


def test_docking_demonstrations_select_the_sonars_that_matter(docking_world: SimWorld) -> None:
    task = docking_task()
    backend = WorldBackend(docking_world, Docking, 1.0 / CONTROL_HZ)
    session = TeachingSession(backend, "docking", task.judge, task.refinement, task.base_params)
    demos = [session.demonstrate(start) for start in task.demonstration_starts]
    assert all(d.reached_goal for d in demos) and all(60 < len(d.actions) < 160 for d in demos)
    model = build_docking_model(demos, task.learning)
    selected = set(model.selection.selected)
    assert 10 <= len(selected) <= 20
    assert not selected & {10, 11, 12, 13, 14}  # the rear sonars mostly see nothing
    assert {0, 6, 18} <= selected  # ahead and to the sides, towards the recess walls
    assert model.state.situation[-3:] == ["dock_along", "dock_lateral", "dock_heading"]
    with pytest.raises(ValueError, match="judged it did not dock"):
        build_docking_model([demos[0].model_copy(update={"reached_goal": False})], task.learning)


@pytest.mark.parametrize(("dock_offset", "error"), [
    ((-1.4, 0.3, 0.25), (0.04, -0.06, 0.04)),  # in the room, facing the dock: the wall the recess opens in
    ((-0.3, -0.05, -0.1), (-0.02, 0.05, 0.04)),  # entering the recess
    ((0.0, 0.03, 0.08), (0.02, -0.08, -0.05)),  # docked
])
def test_the_recess_walls_fix_the_offsets_that_odometry_got_wrong(
        docking_world: SimWorld, dock_offset: tuple[float, float, float], error: tuple[float, float, float]) -> None:
    """Odometry that is centimetres off (as after an approach: up to 9 cm across) is corrected from
    the sonars' echoes off the dock's walls to within the dock's tolerance and better."""
    dock = DOCKING_WORLD_DOCK
    x, y, theta = compose(dock, Pose2D(x=dock_offset[0], y=dock_offset[1], theta=dock_offset[2]))
    docking_world.reset(0, "front")
    docking_world.place_robot(x, y, theta)
    truth = np.array(dock_offset)
    estimate = truth + np.array(error)
    fix = recess_fix(docking_world.ranges().tolist(), (estimate[0], estimate[1], estimate[2]), DOCKING_WORLD_RECESS)
    assert fix is not None
    off = np.abs(np.array(fix) - truth)
    assert off[0] < 0.01 and off[1] < 0.01 and off[2] < 0.03, off
    # In the far corner of the room the dock's wall is out of the sonars' range: no fix.
    far = Pose2D(x=2.5, y=-2.5, theta=-math.pi / 2)
    docking_world.place_robot(far.x, far.y, far.theta)
    assert recess_fix(docking_world.ranges().tolist(), dock_offsets(far, dock), DOCKING_WORLD_RECESS) is None


def test_docking_refuses_activation_where_a_s_does_not_hold(docking_world: SimWorld) -> None:
    task = docking_task()
    backend = WorldBackend(docking_world, Docking, 1.0 / CONTROL_HZ)
    session = TeachingSession(backend, "docking", task.judge, task.refinement, task.base_params)
    demos = [session.demonstrate(start) for start in task.demonstration_starts]
    store = InProcessMemory()
    store.store(model_key("docking"), build_docking_model(demos, task.learning).state)
    skill = Docking()
    skill.model_store = store
    origin = task.trial_starts[0]
    params = Docking.params.model_validate({
        "odometry_origin": origin.model_dump(), "dock": task.judge.dock_pose.model_dump(),
        "context": [{"obj": "route", "attribute": "next", "value": "room_1"}]})
    result = WorldSkillRunner(docking_world, 0.1).run(skill, params, max_duration=5.0)
    assert result.outcome.state is SkillState.FAILED
    assert "not applicable" in result.outcome.detail and "route:next is 'room_1'" in result.outcome.detail
    missing = Docking()
    missing.model_store = InProcessMemory()
    params = params.model_copy(update={"context": Docking.params.model_validate(
        {"odometry_origin": origin.model_dump(), "context": docking_context()}).context})
    result = WorldSkillRunner(docking_world, 0.1).run(missing, params, max_duration=5.0)
    assert "no skill model" in result.outcome.detail and "ad teach docking" in result.outcome.detail


def test_table1_in_process_docking_succeeds_from_the_second_trial(tmp_path: Path) -> None:
    result = run_table1(seeds=1)
    rows = result.trials[0]
    assert DockingTargets.of(rows).met
    assert [r.goal_reached for r in rows] == [True, True, True, True]
    assert rows[0].termination_regions_added >= 1 and not rows[0].success  # t_s had to be extended
    assert all(r.success for r in rows[1:])
    assert rows[-1].control_clusters_inserted < rows[0].control_clusters_inserted
    image = cv2.imread(str(write_table1(result, tmp_path / "table1.png")))
    assert image is not None and image.shape == (520, 1300, 3)
    assert "Success  0    1    1    1" in format_table1(rows)
    assert trial_verdict(rows[0]) == "goal reached, but t_s did not fire there; t_s was extended to it"
    assert trial_verdict(rows[1]) == "goal reached, and t_s said so"
    assert trial_verdict(rows[1].model_copy(update={"goal_reached": False})) == "t_s fired short of the goal"


def test_teacher_feedback_from_the_terminal() -> None:
    answers = iter(["x", "y", "g", "", "n", "?", "2", "0.5"])
    said: list[str] = []
    teacher = InteractiveTeacher(ask=lambda _: next(answers), say=said.append)
    assert teacher.criterion_fired_correctly(FiredCriterion.TERMINATION, np.zeros(1))
    assert said == ["please answer one of y/n"]
    assert teacher.classify_final_state(np.zeros(1)) is FinalStateLabel.GOAL
    trace = ApplicationTrace(np.zeros((2, 1)), np.zeros((1, 1)), np.zeros(1))
    assert teacher.overall_evaluation(trace, True) is None
    assert teacher.criterion_fired_correctly(FiredCriterion.ERROR, np.zeros(1)) is False
    assert teacher.classify_final_state(np.zeros(1)) is None
    assert teacher.overall_evaluation(trace, True) == 0.5
    assert "give a number in 0..1" in said[-1]


# ---- passages, coordination and routes ---------------------------------------------------------


def test_route_plan_over_the_connectivity_graph() -> None:
    graph = rooms_graph()
    plan = plan_route(graph, "corridor_south", "room_4")
    assert plan.places == ["corridor_south", "door_r1_corridor", "room_1", "door_r1_r4", "room_4"]
    assert plan.contexts == ["door_r1_corridor", "door_r1_r4"]
    docking = route_legs(graph, plan_route(graph, "room_1", "dock").places)
    assert [leg.context for leg in docking] == ["door_r1_r4", "dock_approach", "dock"]
    assert docking[-1].kind == "docking" and docking[-1].dock is not None
    door = route_legs(graph, plan.places)[0]
    assert door.waypoints[2] == pytest.approx((-3.5, -3.0)) and door.waypoints[-1][1] > door.waypoints[0][1]
    with pytest.raises(ValueError, match="is a door"):
        plan_route(graph, "door_r1_r4", "room_1")
    assert plan_route(graph, "corridor_south", "room_3").contexts == ["corridor_corner", "door_r3_east"]


def test_passage_skill_publishes_its_post_conditions_and_stops_before_a_frame() -> None:
    graph = rooms_graph()
    leg = route_legs(graph, plan_route(graph, "corridor_south", "room_2").places)[0]
    with SimWorld(SimConfig(world="rooms", seed=0, start="corridor")) as world:
        start = world.truth().robot
        origin = Pose2D(x=start.x, y=start.y, theta=start.theta)
        params = DoorPassSonar.params.model_validate(leg.passage_params(origin, {}, 900))
        result = WorldSkillRunner(world, 0.1).run(DoorPassSonar(), params, max_duration=60.0)
        assert result.outcome.state is SkillState.SUCCEEDED, result.outcome.detail
        goal = [event.payload for event in result.events if event.name == "goal_reached"]
        assert isinstance(goal[0], SkillEffects) and goal[0].effects[0].value == "room_2"
        assert isinstance(result.outputs["effects"], SkillEffects)
        # Facing the wall 3 cm away: e_s stops the robot before it touches anything.
        world.reset(0, "corridor")
        world.place_robot(-5.0, -3.35, math.pi / 2)
        params = DoorPassOdometry.params.model_validate(leg.passage_params(
            Pose2D(x=-5.0, y=-3.35, theta=math.pi / 2), {"min_clearance": 0.2}, 900))
        result = WorldSkillRunner(world, 0.1).run(DoorPassOdometry(), params, max_duration=20.0)
        assert result.outcome.state is SkillState.FAILED and "too_close" in result.outcome.detail
        assert [event.name for event in result.events] == ["error_detected"]
    with pytest.raises(ValueError, match="unknown"):
        DoorPassSonar.default_gains.updated({"sped": 1.0})


def variants() -> tuple[Variant, Variant]:
    return (Variant("fast", "door_pass_odometry", "door", {"speed": 0.6, "door_speed": 0.6}),
            Variant("careful", "door_pass_sonar", "door", {"speed": 0.3, "door_speed": 0.2, "centring": 3.0}))


def coordination(**overrides: object) -> RouteCoordination:
    fast, careful = variants()
    return RouteCoordination(
        base_variants={"door_passing": [fast, careful]},
        adaptable_gains={"door_pass_odometry": {"speed": 0.1, "door_speed": 0.1},
                         "door_pass_sonar": {"speed": 0.1, "door_speed": 0.1, "centring": 0.5}},
        **overrides)


def feed(c: RouteCoordination, context: str, rewards: dict[str, float], rng: np.random.Generator,
         times: int) -> list[str]:
    chosen = []
    for _ in range(times):
        selection = c.select(context, "door_passing", rng)
        reward = rewards[selection.variant.skill]
        c.record(context, selection, EdgeEvaluation(context=context, variant=selection.variant.name,
                                                    skill=selection.variant.skill, evaluation=reward,
                                                    succeeded=reward > 0, duration=1.0))
        if c.integrate(context, "door_passing") is not None:
            chosen.append(c.decisions[-1].step.value)
    return chosen


def test_coordination_keeps_a_good_skill_and_clones_one_that_works_elsewhere() -> None:
    c = coordination()
    rng = np.random.default_rng(0)
    assert feed(c, "wide", {"door_pass_odometry": 0.95, "door_pass_sonar": 0.7}, rng, 60) == ["keep"]
    assert c.assignments["wide"] == "fast" and c.settled("wide", "door_passing")
    careful = c.variant("careful")
    c.record("wide", Selection(careful, dict(careful.gains), 0.1),
             EdgeEvaluation(context="wide", variant="careful", skill=careful.skill, evaluation=0.7, succeeded=True,
                            duration=1.0))
    # Here the careful one is best but too slow, and it did well enough in "wide": clone it there.
    steps = feed(c, "narrow", {"door_pass_odometry": 0.1, "door_pass_sonar": 0.45}, rng, 80)
    assert steps and steps[0] == "clone_and_adapt"
    decision = next(d for d in c.decisions if d.context == "narrow")
    assert decision.variant == "careful" and decision.source_context == "wide"
    clone = decision.new_variant
    assert clone == "careful@narrow" and c.clones[clone].cloned_from == "careful"
    assert c.clones[clone].adaptations > 0
    assert c.variant("careful").gains == {"speed": 0.3, "door_speed": 0.2, "centring": 3.0}  # original untouched
    state = c.to_state()
    again = coordination()
    again.load_state(decode_as(encode(state), CoordinationState))
    assert again.q == c.q and set(again.clones) == set(c.clones)


def test_coordination_adapts_a_skill_that_is_poor_everywhere_and_applies_watkins() -> None:
    c = coordination()
    rng = np.random.default_rng(1)
    steps = feed(c, "only", {"door_pass_odometry": 0.0, "door_pass_sonar": 0.3}, rng, 60)
    assert steps[0] == "adapt"
    careful = c.variant("careful")
    assert careful.adaptations > 0
    # While adapted, its gains are explored around their mean (SRV); with a reward that does not
    # depend on them there is nothing to learn, and the mean stays.
    explored = [c.select("only", "door_passing", rng) for _ in range(20)]
    assert any(s.explored is not None and s.gains != careful.gains for s in explored if s.variant is careful)
    w = coordination(rule="watkins", discount=0.5, learning_rate=0.5)
    w.ensure_context("next", "door_passing", rng)
    w.q["next"] = {"fast": 0.8, "careful": 0.2}
    w.ensure_context("here", "door_passing", rng)
    w.q["here"]["fast"] = 0.4
    fast = w.variant("fast")
    q = w.record("here", Selection(fast, dict(fast.gains), 1.0),
                 EdgeEvaluation(context="here", variant="fast", skill=fast.skill, evaluation=0.6, succeeded=True,
                                duration=1.0), next_context="next")
    assert q == pytest.approx(0.5 * 0.4 + 0.5 * (0.6 + 0.5 * 0.8))
    assert edge_evaluation(False, 3.0, 10.0) == 0.0
    assert edge_evaluation(True, 5.0, 10.0) == 1.0 and edge_evaluation(True, 10.0, 10.0) == 0.5
    with pytest.raises(ValueError, match="reference_duration"):
        edge_evaluation(True, 1.0, 0.0)


@pytest.mark.parametrize("skill", ["door_pass_sonar", "door_pass_odometry"])
def test_a_passage_that_starts_against_the_door_frame_moves_clear_and_completes(skill: str) -> None:
    """Where a failed attempt left the robot: in the 1.2 m door, 3-8 cm from a frame, skewed. The
    fallback starts there; it moves away from the frame, skips the waypoints it is already past,
    and finishes the leg. (Before the recovery move, 9 of 48 such starts failed for the sonar skill.)"""
    graph = rooms_graph()
    plan = plan_route(graph, "room_2", "corridor_south")
    variant = next(v for v in make_coordination().candidates("door_r2_corridor", "door_passing") if v.skill == skill)
    door_x, door_y = 1.5, -3.0  # door_r2_corridor on the map
    with SimWorld(SimConfig(world="rooms", seed=0, start="corridor")) as world:
        runner = WorldSkillRunner(world, 1.0 / CONTROL_HZ)
        for dx, dy, dtheta in ((-0.30, 0.0, 0.0), (0.30, 0.0, 0.0), (0.25, 0.0, 0.4), (0.30, -0.3, 0.4)):
            x, y, theta = door_x + dx, door_y + dy, -math.pi / 2 + dtheta
            world.place_robot(x, y, theta)
            truth = world.truth().robot
            assert math.hypot(truth.x - x, truth.y - y) < 1e-6, "the start pose must be free"
            odometry = world.odometry()
            origin = origin_after_teleport(Pose2D(x=x, y=y, theta=theta), (odometry.x, odometry.y, odometry.theta))
            leg = with_reference_durations(route_legs(graph, plan.places), (x, y))[0]
            name, params, budget = activation_for(leg, Selection(variant, dict(variant.gains), 1.0), origin)
            passage = PASSAGE_SKILLS[name]()
            result = runner.run(passage, passage.params.model_validate(params), max_duration=budget)
            assert result.outcome.state is SkillState.SUCCEEDED, (dx, dy, dtheta, result.outcome.detail)


def test_a_clone_replaces_its_original_in_its_context_and_keeps_the_coordination_settled() -> None:
    """Step 3 clones s for C and steps 5-6 go on with the clone: in C the clone stands for s (one
    candidate with s's Q, not two that halve P(s)); elsewhere s is unchanged."""
    c = coordination(learning_rate=1.0)
    rng = np.random.default_rng(0)
    fast = c.variant("fast")
    c.ensure_context("wide", "door_passing", rng)
    c.record("wide", Selection(fast, dict(fast.gains), 1.0), EdgeEvaluation(
        context="wide", variant="fast", skill=fast.skill, evaluation=0.95, succeeded=True, duration=1.0))
    c.ensure_context("narrow", "door_passing", rng)
    c.q["narrow"]["careful"] = 0.3
    # fast failed once in "narrow" and then passed: settled on it, but r_{C,fast} = 0.47 is too low.
    for value in (0.0, 0.95):
        c.record("narrow", Selection(fast, dict(fast.gains), 1.0), EdgeEvaluation(
            context="narrow", variant="fast", skill=fast.skill, evaluation=value, succeeded=value > 0,
            duration=1.0))
    decision = c.integrate("narrow", "door_passing")
    assert decision is not None and decision.step.value == "clone_and_adapt" and decision.new_variant == "fast@narrow"
    assert [v.name for v in c.candidates("narrow", "door_passing")] == ["careful", "fast@narrow"]
    assert c.standing_for("narrow", "fast") == "fast@narrow" and c.standing_for("wide", "fast") == "fast"
    assert c.probabilities("narrow", "door_passing")["fast@narrow"] > 0.9
    assert "fast" in c.probabilities("wide", "door_passing")


def test_the_route_coordination_settles_on_the_best_skill_in_the_narrowest_door() -> None:
    """The bench's routes in process (``experiments.routes``, the coordination's seed 0), cut down to
    one door: the tour's first three routes, then its fourth, through the 0.7 m door (door_r3_r4),
    eight times, the robot carried back to where the third ended before each, with the three
    passage skills (the learned one taught first). On the first visit the learned skill fails in the
    opening and door_pass_odometry, the fallback, fails from where it stopped. Before, that
    failure counted: it made the 6-step procedure clone door_pass_odometry for the door (r_{C,s} = 0
    there, 0.97 elsewhere) at Q = 0 beside the original, and in the bench's seed 0 the clone, once it
    had passed, took half of P(s_opt). Now the fallback's evaluation does not update Q, the skill is
    kept, and the coordination settles on it. door_pass_odometry is s_opt there (alone, over five
    tours: r = 0.96, door_pass_sonar 0.40, door_pass_learned 0.27)."""
    door, best = "door_r3_r4", "door_pass_odometry"
    c = make_coordination(learned=True)
    rng = np.random.default_rng(0)
    probabilities: list[float] = []
    first: list[EdgeEvaluation] = []
    with SimWorld(SimConfig(world="rooms", seed=0, start="corridor")) as world:
        backend, _, _ = teach_passage(world, seed=0)
        world.reset(0, "corridor")
        routes = WorldRoutes(world, c, model_store=backend.store, feedback=PassageFeedback(backend.store))
        for start, goal in TOUR[:3]:
            routes.run(start, goal, rng)
        there = world.truth().robot
        for visit in range(8):
            if visit:
                world.set_base_velocity(0.0, 0.0)
                world.place_robot(there.x, there.y, there.theta)
            run = routes.run(*TOUR[3], rng)
            if visit == 0:
                first = run.legs[0][1].attempts
            probabilities.append(c.probabilities(door, "door_passing").get(c.standing_for(door, best), 0.0))
    assert [(a.variant, a.succeeded, a.fallback) for a in first] == [
        ("door_pass_learned", False, False), (best, False, True)], first
    decisions = [(d.step.value, d.variant, d.new_variant) for d in c.decisions if d.context == door]
    assert c.standing_for(door, best) == best and ("keep", best, None) in decisions, decisions
    assert max(probabilities) > 0.9 and probabilities[-1] > 0.9, probabilities


def test_a_route_in_process_completes_and_learns_q_values() -> None:
    c = make_coordination()
    with SimWorld(SimConfig(world="rooms", seed=0, start="corridor")) as world:
        run = WorldRoutes(world, c).run("corridor_south", "room_2", np.random.default_rng(0))
    assert run.legs and run.legs[0][0].context == "door_r2_corridor"
    assert any(a.succeeded for a in run.legs[0][1].attempts)
    assert set(c.q["door_r2_corridor"]) == {"door_pass_odometry", "door_pass_sonar"}


# ---- real processes ---------------------------------------------------------------------------------


def start_memory(system: System, tmp_path: Path) -> None:
    memory = system.start("memory", ad_command("memory", "--dir", str(tmp_path / "memory")))
    system.wait_alive(f"{system.keys.prefix}/alive/memory", memory)


def test_docking_improves_over_trials_with_real_processes(tmp_path: Path) -> None:
    with System(log_dir=tmp_path) as system:
        sim = system.start("sim", [*SIM, "--world", "docking", "--start", "front"])
        system.wait_alive(system.keys.alive_sim(), sim)
        start_memory(system, tmp_path)
        system.start_skill("docking", env={"AD_CLOCK": "sim"})
        task = docking_task()
        backend = ZenohBackend(system.client, SimRemote.for_client(system.client), "docking")
        try:
            session = TeachingSession(backend, "docking", task.judge, task.refinement, task.base_params,
                                      run_timeout=60.0)
            demos = [session.demonstrate(start) for start in task.demonstration_starts]
            assert all(d.reached_goal for d in demos)
            backend.store.store(task.model_key, task.build(demos))
            rows = [session.apply(start, seed=index).row for index, start in enumerate(task.trial_starts)]
        finally:
            backend.close()
        print(format_table1(rows))
        memory = MemoryClient(system.client.session, system.keys, "test")
        stored = memory.load(model_key("docking"), RefinableSkillState)
        assert stored is not None and stored.revision == len(rows)  # every trial refined the model
        record = memory.load(application_key("docking"), ApplicationRecord)
        assert record is not None and record.activation_id == session.trials[-1].outcome.activation_id
    # Issue 18's targets: the dock reached in every trial, t_s firing by itself in at least 2 of
    # trials 2-4, fewer C_s and r_s insertions in trial 4 than in trial 1. On odometry alone
    # (localise=False) t_s rarely fired by itself (docs/refinement.md, Docking);
    # `bench/bench_refinement.py docking-processes` runs five of these.
    targets = DockingTargets.of(rows)
    assert targets.met, f"{targets.describe()}\n{format_table1(rows)}"


def attempts_told(detail: str, memory: MemoryClient) -> str:
    """A failed route's detail and every attempt the coordinator recorded, for the failure message."""
    state = memory.load(STATE_KEY, CoordinationState)
    attempts = [f"{e.context} {e.variant}: {'ok' if e.succeeded else 'failed'} in {e.duration:.1f} s ({e.detail})"
                for e in (state.evaluations if state else [])]
    return "; ".join([detail, *attempts])


def test_routes_over_rooms_complete_and_their_q_values_persist_with_real_processes(tmp_path: Path) -> None:
    """Two route executions through the 1.2 m door, there and back; the second starts from the Q
    values the first left in long-term memory. (Routes of several legs accumulate odometry drift:
    in-process, corridor_south -> room_3 loses the 0.9 m door after the corner in 20 of 20 seeds.)

    Seed 1 draws the careful sonar skill first (Q starts at 0 for both, so each is drawn with
    p = 0.5). The fast odometry skill, drawn by seed 0, now and then touched the frame on a loaded
    machine (twice in CI, where the sonar fallback failed too); with the sonar skill first, 10 of
    10 routes completed with both cores kept busy. Which skill the coordination learns to prefer
    is the in-process tests' concern."""
    env = {"AD_CLOCK": "sim"}
    origin = {"x": -5.0, "y": -4.0, "theta": 0.0}  # the rooms world's corridor start
    with System(log_dir=tmp_path) as system:
        sim = system.start("sim", [*SIM, "--world", "rooms", "--start", "corridor"])
        system.wait_alive(system.keys.alive_sim(), sim)
        start_memory(system, tmp_path)
        for skill in ("door_pass_odometry", "door_pass_sonar", "coordinator", "deliberative_sequencer",
                      "route_planner"):
            system.start_skill(skill, env=env)
        memory = MemoryClient(system.client.session, system.keys, "test")
        there = system.client.activate("route_planner", {"start": "corridor_south", "goal": "room_2",
                                                         "odometry_origin": origin, "seed": 1}, timeout=10.0)
        final = there.wait(timeout=120.0)
        assert final.state is SkillState.SUCCEEDED, attempts_told(final.detail, memory)
        first = memory.load(STATE_KEY, CoordinationState)
        assert first is not None and {e.context for e in first.q} == {"door_r2_corridor"}
        route = system.client.get_as("route_planner/route", RoutePlan)
        assert route.places == ["corridor_south", "door_r2_corridor", "room_2"]
        back = system.client.activate("route_planner", {"start": "room_2", "goal": "corridor_south",
                                                        "odometry_origin": origin, "seed": 2}, timeout=10.0)
        final = back.wait(timeout=120.0)
        assert final.state is SkillState.SUCCEEDED, attempts_told(final.detail, memory)
        second = memory.load(STATE_KEY, CoordinationState)
        assert second is not None
    assert len(second.evaluations) > len(first.evaluations)
    applications = {e.variant: e.applications for e in second.q}
    assert sum(applications.values()) == len(second.evaluations) >= 2


def test_cli_entry_points_for_the_lead_to_wire(tmp_path: Path) -> None:
    import argparse

    from experiments.refinement_figures import add_refinement_figures_arguments
    from experiments.teaching import add_teach_arguments, cmd_teach

    parser = argparse.ArgumentParser(prog="ad")
    sub = parser.add_subparsers(dest="command", required=True)
    add_teach_arguments(sub)
    add_refinement_figures_arguments(sub)
    teach = parser.parse_args(["teach", "docking", "--demonstrations", "2", "--trials", "4"])
    assert teach.handler is cmd_teach and teach.demonstrations == 2 and teach.teacher == "scripted"
    out = str(tmp_path / "fig11.png")
    figures = parser.parse_args(["refinement-figures", "fig11", "--runs", "2", "--out", out])
    assert figures.handler(figures) == 0
    assert cv2.imread(str(tmp_path / "fig11.png")) is not None
    with pytest.raises(SystemExit):
        parser.parse_args(["teach", "door_pass_sonar"])
