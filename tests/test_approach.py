"""Learning and approach through the real pipeline: processes, the simulator in lockstep mode.

One system for the module: a router, the simulator (lockstep), long-term memory and the skills
object_center, watch, orientation and approach, each its own process. Every step waits on the
skills' records for that instant (experiments.training.lockstep), never on sleeps. The approach runs
on the weights shipped in skills/weights/ (``network=shipped``). The scenario test runs the same
approach with the simulator in real time.
"""

from __future__ import annotations

import math
import queue
from collections.abc import Iterator
from pathlib import Path

import pytest

from ad_arch.learning.messages import NetworkOrigin, NetworkSource, NetworkSummary
from ad_arch.learning.network import NetworkState
from ad_arch.learning.skill import memory_key
from ad_arch.memory import MemoryClient
from ad_arch.testing import System
from ad_arch.wire import decode_sample_as
from experiments.training import InProcessPipeline, LockstepPipeline, run_approach, train_watch
from experiments.training.launch import ALL_SKILLS, start_memory, start_simulator, start_skills, start_training_system
from schemas.control import SkillState
from schemas.robot import GroundTruth, TurretState
from schemas.sim import LatencyReport
from schemas.vision import ApproachPhase, ObjectCenter, TargetColour
from skills.approach import ApproachParams, estimate_target, goal_distance

TRAINING_SEED = 4
TRAINING_CYCLES = 5
APPROACH_TOLERANCE_M = 0.3
SHIPPED = ApproachParams(network=NetworkSource.SHIPPED)


@pytest.fixture(scope="module")
def lockstep(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[System, LockstepPipeline]]:
    logs = tmp_path_factory.mktemp("logs")
    with System(log_dir=logs) as system:
        start_training_system(system, memory_dir=tmp_path_factory.mktemp("memory"), skills=ALL_SKILLS)
        pipeline = LockstepPipeline(system.client)
        try:
            yield system, pipeline
        finally:
            pipeline.close()


# ------------------------------------------------------------------ the approach's geometry, in-process


def centre_at(y: float, radius: float, *, width: int | None = None) -> ObjectCenter:
    return ObjectCenter(stamp=0.0, frame=0, image_width=320, image_height=240, colour=TargetColour.RED, found=True,
                        x=0.0, y=y, radius=radius, area=math.pi * radius**2, width=width or int(2 * radius),
                        height=int(2 * radius))


def test_distance_comes_from_the_apparent_size_and_the_line_of_sight() -> None:
    focal = 120.0 / math.tan(math.radians(22.5))
    level = TurretState(stamp=0.0, pan=0.0, tilt=0.0, pan_rate=0.0, tilt_rate=0.0)
    seen = estimate_target(centre_at(0.0, focal * 0.10 / 2.0), level, ApproachParams())
    assert seen is not None and seen.distance == pytest.approx(2.05) and seen.height == pytest.approx(1.07)
    down = TurretState(stamp=0.0, pan=0.0, tilt=-0.3, pan_rate=0.0, tilt_rate=0.0)
    low = estimate_target(centre_at(0.0, focal * 0.10 / 2.0), down, ApproachParams())
    assert low is not None and low.distance == pytest.approx(2.0 * math.cos(0.3) + 0.05)
    assert low.height == pytest.approx(1.07 - 2.0 * math.sin(0.3))
    # The robot's own top hides the ball's lower half: the width still gives its size.
    hidden = estimate_target(centre_at(0.0, 10.0, width=40), level, ApproachParams())
    assert hidden is not None and hidden.distance == pytest.approx(focal * 0.10 / 20.0 + 0.05)


def test_the_goal_is_the_stop_distance_unless_the_body_would_hide_the_target() -> None:
    params = ApproachParams()
    assert goal_distance(0.75, params) == pytest.approx(1.0, abs=0.01)
    assert goal_distance(1.4, params) == params.stop_distance
    assert goal_distance(0.25, params) == pytest.approx(0.1 + (1.07 - 0.15) / math.tan(math.radians(25.0)))


# ------------------------------------------------------------------ learning through the processes


def test_short_training_improves_reward_stores_the_network_and_matches_the_in_process_run(
        lockstep: tuple[System, LockstepPipeline]) -> None:
    system, pipeline = lockstep
    results = train_watch(pipeline, cycles=TRAINING_CYCLES, seed=TRAINING_SEED)
    # The reward of the first steps from the paper's start: how fast the target nears the centre.
    early = [sum(r.reinforcements[:5]) / 5 for r in results]
    assert early[-1] > early[0] + 0.3 and sum(early[-2:]) / 2 > early[0] + 0.3, early
    assert results[-1].steps_to_reach is not None and results[-1].steps_to_reach <= 10, results[-1]
    memory = MemoryClient(system.client.session, system.keys, writer="test")
    stored = memory.load(memory_key("watch"), NetworkState)
    assert stored is not None and len(stored.centres) == results[-1].network_size

    # The same skill classes in this process go through exactly the same cycles.
    with InProcessPipeline() as in_process:
        again = train_watch(in_process, cycles=2, seed=TRAINING_SEED)
    assert [r.errors for r in again] == [r.errors for r in results[:2]]


def test_a_restarted_watch_reloads_its_network_from_long_term_memory(lockstep: tuple[System, LockstepPipeline]) -> None:
    system, pipeline = lockstep
    memory = MemoryClient(system.client.session, system.keys, writer="test")
    if memory.record(memory_key("watch")) is None:
        train_watch(pipeline, cycles=1, seed=TRAINING_SEED)
    stored = memory.load(memory_key("watch"), NetworkState)
    assert stored is not None
    system.processes["watch"].stop()
    system.wait_gone(system.keys.alive_skill("watch"))
    start_skills(system, ["watch"], sim_clock=True, names={"watch": "watch-restarted"})
    summaries: queue.Queue[NetworkSummary] = queue.Queue()
    sub = system.client.session.declare_subscriber(
        system.keys.data("watch", "network"), lambda s: summaries.put(decode_sample_as(s, NetworkSummary)))
    try:
        pipeline.reset(TRAINING_SEED, "paper")
        pipeline.activate("watch", {"learn": False})
        summary = summaries.get(timeout=10)
        assert summary.origin is NetworkOrigin.MEMORY and summary.size == len(stored.centres)
        pipeline.deactivate("watch")
    finally:
        sub.undeclare()


# ------------------------------------------------------------------ approach through the processes


def test_approach_reaches_the_target_with_the_shipped_weights(lockstep: tuple[System, LockstepPipeline]) -> None:
    system, pipeline = lockstep
    result = run_approach(pipeline, SHIPPED, seed=0, start="approach")
    assert result.reached, result.report
    assert result.report.error is not None and abs(result.report.error) <= 0.1
    goal = goal_distance(result.target[2], SHIPPED)
    assert result.true_distance is not None and abs(result.true_distance - goal) <= APPROACH_TOLERANCE_M
    start, end = result.truth[0], result.truth[-1]
    assert math.hypot(end[0] - start[0], end[1] - start[1]) > 1.5  # it drove, from 3.1 m to about 1 m
    drift = math.hypot(result.odometry[-1][0] - end[0], result.odometry[-1][1] - end[1])
    assert drift < 0.2  # odometry (start at the origin, heading 0) follows the truth
    # Every turret command came from a frame: the simulator knows which, and how long each hop took.
    latency = next(decode_sample_as(a.ok, LatencyReport) for a in system.client.session.get(
        system.keys.sim_latency(), timeout=5.0) if a.ok is not None)
    turret = next(p for p in latency.paths if p.actuator == "turret"
                  and p.path == ["sim", "object_center", "watch", "approach", "sim"])
    assert turret.count > 0
    assert [h.hop for h in turret.hops] == [
        "render end -> sim sent", "sim sent -> object_center received", "object_center received -> object_center sent",
        "object_center sent -> watch received", "watch received -> watch sent", "watch sent -> approach received",
        "approach received -> approach sent", "approach sent -> sim received", "sim received -> sim applied"]
    assert turret.total.median >= max(h.median for h in turret.hops)


def test_approach_fails_with_the_reason_when_the_target_is_lost(lockstep: tuple[System, LockstepPipeline]) -> None:
    _, pipeline = lockstep
    pipeline.reset(0, "approach")
    pipeline.activate("approach", SHIPPED.model_copy(update={"lost_timeout": 0.5}))
    pipeline.settle()
    pipeline.sim.move_object("target", x=-3.5, y=-3.5)  # behind the robot
    for _ in range(30):
        tick = pipeline.step()
        if "approach" in tick.finished:
            break
    report = tick.finished["approach"]
    assert report.state is SkillState.FAILED and "target lost" in report.detail
    assert tick.approach is None or tick.approach.phase is ApproachPhase.LOST


def test_approach_gives_up_at_its_timeout(lockstep: tuple[System, LockstepPipeline]) -> None:
    _, pipeline = lockstep
    pipeline.reset(0, "approach")
    pipeline.activate("approach", SHIPPED.model_copy(update={"timeout": 1.0}))
    pipeline.settle()
    for _ in range(30):
        tick = pipeline.step()
        if "approach" in tick.finished:
            break
    report = tick.finished["approach"]
    assert report.state is SkillState.FAILED and "timeout" in report.detail


# ------------------------------------------------------------------ in real time


@pytest.mark.scenario
def test_approach_in_real_time_reaches_the_target(tmp_path: Path) -> None:
    """The simulator paced by the wall clock, skills on the wall clock, no memory: shipped weights."""
    with System(log_dir=tmp_path) as system:
        start_simulator(system, lockstep=False, start="approach")
        start_memory(system, tmp_path / "memory")
        start_skills(system, ALL_SKILLS, sim_clock=False)
        truth: queue.Queue[GroundTruth] = queue.Queue()
        sub = system.client.session.declare_subscriber(
            system.keys.sim_truth(), lambda s: truth.put(decode_sample_as(s, GroundTruth)))
        handle = system.client.activate("approach", SHIPPED)
        final = handle.wait(timeout=60)
        sub.undeclare()
        assert final.state is SkillState.SUCCEEDED, final
        last = None
        while not truth.empty():
            last = truth.get()
        assert last is not None
        target = next(o for o in last.objects if o.name == "target")
        distance = math.hypot(target.x - last.robot.x, target.y - last.robot.y)
        assert abs(distance - goal_distance(target.z, SHIPPED)) <= APPROACH_TOLERANCE_M


def test_the_approach_demo_prints_the_result_and_writes_the_trajectory_figure(
        lockstep: tuple[System, LockstepPipeline], tmp_path: Path) -> None:
    from experiments.training.demo import run_approach_demo

    system, _ = lockstep
    lines: list[str] = []
    figure = tmp_path / "fig14.png"
    result = run_approach_demo(system.client, out=figure, params=SHIPPED, show=lines.append)
    assert result.reached and figure.stat().st_size > 10_000
    text = "\n".join(lines)
    assert "reached the target" in text and "final distance" in text and "s of sim time" in text
