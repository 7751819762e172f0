"""The passage skill learned from demonstrations (``skills.door_learning``), in this process against
a real MuJoCo world: taught through two doors, it passes a third it was not shown."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from ad_arch.refinement.persistence import skill_from_state
from experiments.door_teaching import leg_params, route_leg, teach_passage
from schemas.control import SkillState
from schemas.refinement import RefinableSkillState
from schemas.robot import Pose2D
from simulator.inprocess import WorldSkillRunner
from simulator.world import SimConfig, SimWorld
from skills.coordinator import origin_after_teleport
from skills.door_learning import SITUATION, DoorPassLearned, build_passage_model
from skills.route_planner import rooms_graph


def test_a_passage_skill_taught_through_two_doors_passes_a_door_it_was_not_shown() -> None:
    with SimWorld(SimConfig(world="rooms", seed=0, start="corridor")) as world:
        backend, state, records = teach_passage(
            world, (("room_1", "room_4", 2.0), ("room_3", "room_4", -0.3)))
        assert [len(r.actions) for r in records] and all(r.reached_goal for r in records)
        skill_model = skill_from_state(state)
        assert state.situation == list(SITUATION) and skill_model.control.cluster_count > 10
        # t_s and e_s are region lists built from the demonstrations, not hand-made functions.
        assert skill_model.termination_regions.regions and skill_model.error_regions.regions

        leg = route_leg("room_2", "corridor_east")  # through door_r2_east, 1.0 m: not demonstrated
        start = rooms_graph().place("room_2")
        world.place_robot(start.x, start.y, 0.5)
        odometry = world.odometry()
        origin = origin_after_teleport(Pose2D(x=start.x, y=start.y, theta=0.5),
                                       (odometry.x, odometry.y, odometry.theta))
        skill = DoorPassLearned()
        skill.model_store = backend.store
        params = {**leg_params(leg, origin, 600), "refine": True, "seed": 0}
        result = WorldSkillRunner(world, 0.1).run(skill, skill.params.model_validate(params), max_duration=60.0)
        assert result.outcome.state is SkillState.SUCCEEDED, result.outcome.detail
        assert "goal reached" in result.outcome.detail  # t_s fired by itself
        truth = world.truth().robot
        assert math.hypot(truth.x - leg.waypoints[-1][0], truth.y - leg.waypoints[-1][1]) < 0.3
        assert not world.bumper()


def test_passage_demonstrations_must_record_the_passage_situation() -> None:
    with pytest.raises(ValueError, match="demonstrations: pass at least one"):
        build_passage_model([])


def test_the_door_passing_figure_has_a_panel_per_door(tmp_path: Path) -> None:
    from experiments.refinement_figures import format_doors, write_doors
    from experiments.routes import Attempt

    attempts = [Attempt(1, "door_r3_r4", "door_pass_sonar", "door_pass_sonar", True, 20.0, 0.4, True),
                Attempt(1, "door_r3_r4", "door_pass_odometry", "door_pass_odometry", False, 3.0, 0.0, True),
                Attempt(2, "corridor_corner", "door_pass_learned@corridor_corner", "door_pass_learned", True, 9.0,
                        0.8, True)]
    path = write_doors(attempts, tmp_path / "doors.png")
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    table = format_doors(attempts)
    assert "door_r3_r4 (0.7 m)" in table and "0/1" in table and "1/1" in table


def test_a_clone_of_the_learned_skill_starts_from_a_copy_of_its_model_and_keeps_its_own() -> None:
    from ad_arch.testing import InProcessMemory
    from skills.door_learning import clone_model_key, ensure_clone_model

    store = InProcessMemory(writer="test")
    original = tiny_state()
    store.store(clone_model_key("door_pass_learned"), original)
    key = ensure_clone_model(store, "door_pass_learned@door_r3_r4")
    assert key != clone_model_key("door_pass_learned")
    assert store.load(key, RefinableSkillState) == original
    refined = original.model_copy(update={"revision": original.revision + 1})
    store.store(key, refined)
    assert ensure_clone_model(store, "door_pass_learned@door_r3_r4") == key
    assert store.load(key, RefinableSkillState) == refined  # not copied over again
    assert store.load(clone_model_key("door_pass_learned"), RefinableSkillState) == original


def tiny_state() -> RefinableSkillState:
    from ad_arch.refinement.persistence import skill_to_state
    from ad_arch.refinement.region_list import (
        error_regions_from_demonstrations,
        termination_regions_from_demonstrations,
    )
    from ad_arch.refinement.skill_model import RefinableSkill, SkillIdentity
    from ad_arch.refinement.tdrbf import TimeDelayRBFNetwork

    states = np.zeros((2, 5))
    network = TimeDelayRBFNetwork([np.zeros(5)], [0.5], [[[0.0, 0.0]]], [1.0] * 5, 0.3, 0.3, normalised=True)
    critic = TimeDelayRBFNetwork([np.zeros(5)], [0.5], [[[0.5]]], [1.0] * 5, 0.3, 0.3)
    skill = RefinableSkill(SkillIdentity("door_pass_learned", "rooms"), network, critic,
                           error_regions_from_demonstrations(states, 0.5, 0.1, 0.1),
                           termination_regions_from_demonstrations(states[-1:], 0.1, 0.1, 0.1), np.ones(2))
    return skill_to_state(skill, list(SITUATION))
