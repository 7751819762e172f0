"""One approach from a start, on any pipeline: the result and both trajectories (odometry, truth)."""

from __future__ import annotations

import math
from dataclasses import dataclass

from experiments.training.pipeline import Pipeline
from schemas.control import SkillReport, SkillState
from schemas.robot import GroundTruth
from skills.approach import ApproachParams


@dataclass(frozen=True)
class ApproachResult:
    start: str
    seed: int
    report: SkillReport  # the approach's final report
    duration: float  # s of simulated time until the final report
    true_distance: float | None  # m, plan distance robot centre - target centre at the end (ground truth)
    stop_distance: float
    odometry: tuple[tuple[float, float], ...]  # (x, y) m, relative to the start pose
    truth: tuple[tuple[float, float], ...]  # (x, y) m, world frame
    target: tuple[float, float, float]  # world (x, y, z) of the target's centre
    start_pose: tuple[float, float, float]  # world (x, y, theta) of the robot at the start

    @property
    def reached(self) -> bool:
        return self.report.state is SkillState.SUCCEEDED

    @property
    def true_error(self) -> float | None:
        """|true distance - stop distance| in m."""
        return None if self.true_distance is None else abs(self.true_distance - self.stop_distance)


def target_distance(truth: GroundTruth, target: str = "target") -> float | None:
    for placed in truth.objects:
        if placed.name == target:
            return math.hypot(placed.x - truth.robot.x, placed.y - truth.robot.y)
    return None


def run_approach(pipeline: Pipeline, params: ApproachParams, *, seed: int, start: str,
                 max_duration: float = 90.0) -> ApproachResult:
    """Activate approach from ``start`` and step until it ends (or ``max_duration`` s, then deactivate)."""
    pipeline.reset(seed, start)
    pipeline.activate("approach", params)
    odometry: list[tuple[float, float]] = []
    truth: list[tuple[float, float]] = []
    first_truth: GroundTruth | None = None
    last_truth: GroundTruth | None = None
    report: SkillReport | None = None
    started: float | None = None
    elapsed = 0.0
    while elapsed < max_duration:
        tick = pipeline.settle() if started is None else pipeline.step()
        started = tick.time if started is None else started
        elapsed = tick.time - started
        if tick.odometry is not None:
            odometry.append((tick.odometry.x, tick.odometry.y))
        if tick.truth is not None:
            first_truth = first_truth or tick.truth
            last_truth = tick.truth
            truth.append((tick.truth.robot.x, tick.truth.robot.y))
        if "approach" in tick.finished:
            report = tick.finished["approach"]
            break
    if report is None:
        report = pipeline.deactivate("approach")
    target = next(((o.x, o.y, o.z) for o in (last_truth.objects if last_truth else []) if o.name == "target"),
                  (math.nan, math.nan, math.nan))
    robot = first_truth.robot if first_truth is not None else None
    return ApproachResult(
        start=start, seed=seed, report=report, duration=elapsed,
        true_distance=target_distance(last_truth) if last_truth is not None else None,
        stop_distance=params.stop_distance, odometry=tuple(odometry), truth=tuple(truth),
        target=target, start_pose=(robot.x, robot.y, robot.theta) if robot else (math.nan,) * 3)
