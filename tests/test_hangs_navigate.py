"""Hang drill on navigate: avoid_obstacles SIGSTOPped while it steers the robot round the crate.
Its loss stops the robot at once (it is a required child of the weighted sum), navigate fails
naming it, the robot never touches the crate, and after SIGCONT navigate gets past the crate again."""

from __future__ import annotations

import itertools
import math
import signal
import time
from collections.abc import Iterator

import pytest

from ad_arch.testing import System
from experiments.composition_demo import (
    FUSION_CRATE,
    FUSION_GOAL,
    FUSION_ROBOT,
    Recorder,
    crate_clearance,
    fusion,
    odometry_point,
    set_scene,
    start_robot,
    watching,
)
from schemas.composition import FusionDecision, InputUse
from schemas.control import SkillState

SKILLS = ("goto_goal", "avoid_obstacles", "navigate")

pytestmark = pytest.mark.scenario


@pytest.fixture
def system(tmp_path) -> Iterator[System]:  # type: ignore[no-untyped-def]
    with System(log_dir=tmp_path) as running:
        yield running


def steering(decision: FusionDecision) -> bool:
    """avoid_obstacles' command is in the sum and turns the robot."""
    return any(i.child == "avoid_obstacles" and i.use is InputUse.USED
               and any(c.channel == "omega" and abs(c.value) > 0.05 for c in i.command) for i in decision.inputs)


def test_a_hung_avoid_obstacles_in_front_of_the_crate_stops_the_robot_short_of_it(system: System) -> None:
    sim = start_robot(system, SKILLS)
    avoid = system.processes["avoid_obstacles"]
    set_scene(sim, FUSION_ROBOT, FUSION_CRATE)
    goal = odometry_point(FUSION_ROBOT, FUSION_GOAL)
    decisions = Recorder(system.client.session, system.keys.data("navigate", "fusion_base"), FusionDecision)
    with watching(system) as (truth, bumper):
        handle = system.client.activate("navigate", {"x": goal[0], "y": goal[1]})
        decisions.wait_for(steering, timeout=30.0, what="a decision where avoid_obstacles steers")
        try:
            stop_stamp = truth.samples[-1].stamp
            avoid.signal(signal.SIGSTOP)
            t_stop = time.monotonic()
            final = handle.wait(timeout=5.0)
            t_report = time.monotonic() - t_stop
            truth.wait_for(lambda t: t.stamp > stop_stamp + 1.5, after=len(truth) - 1, timeout=10.0,
                           what="truth 1.5 s after the stop")
        finally:
            avoid.signal(signal.SIGCONT)
        after = [t for t in truth.samples if t.stamp >= stop_stamp]
        moving = [b for a, b in itertools.pairwise(after)
                  if math.hypot(b.robot.x - a.robot.x, b.robot.y - a.robot.y) > 5e-4]
        still = (moving[-1].stamp - stop_stamp) if moving else 0.0
        closest = min(crate_clearance(t) for t in truth.samples)
        pressed = any(b.pressed for b in bumper.samples)
    decisions.close()
    handle.close()
    print(f"\navoid_obstacles: SIGSTOP -> robot still {still * 1000:.0f} ms (sim time), -> navigate's failed "
          f"report {t_report * 1000:.0f} ms: {final.detail}; closest to the crate {closest:.3f} m")
    assert final.state is SkillState.FAILED and "avoid_obstacles" in final.detail, final
    assert not pressed and closest > 0.0, f"the robot touched the crate (clearance {closest:.3f} m)"
    assert still <= 0.5, f"the robot moved until {still:.3f} s after avoid_obstacles was stopped"
    # resumed: it returns to idle, and navigate gets past the crate again
    system.wait_alive(system.keys.alive_skill("avoid_obstacles"), avoid)
    deadline = time.monotonic() + 15.0
    while True:
        statuses = {s.skill: s.state for s in system.client.list_skills(timeout=1.0)}
        if set(SKILLS) <= set(statuses) and SkillState.ACTIVE not in (statuses[s] for s in SKILLS):
            break
        assert time.monotonic() < deadline, f"skills not back and idle after SIGCONT: {statuses}"
        time.sleep(0.1)  # readiness-ok: polling the statuses
    again = fusion(system, sim)
    assert again.final.state is SkillState.SUCCEEDED and not again.bumper_pressed, again.final.detail
