"""``run_approach_demo``: the paper's Fig. 14 on a running system (``ad approach-demo``).

    ad approach-demo --out docs/img/fig14_approach.png

It needs the simulator, the skills object_center, watch, orientation and approach, and,
optionally, long-term memory (for learned weights; without it the shipped ones are used),
all on the robot named by AD_ROBOT / the zenoh options. It resets the simulator to the
``approach`` start, activates approach, follows the odometry and the ground truth until the
final report, prints the result and writes the trajectory figure. In lockstep mode it drives
the simulator itself (experiments.training.lockstep); in realtime or fast mode it only watches.
"""

from __future__ import annotations

import argparse
import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ad_arch.cli import add_json_argument, print_json, progress
from ad_arch.client import Client
from ad_arch.errors import RequestTimeout
from ad_arch.wire import subscribe_typed
from ad_arch.zenoh_config import ZenohOptions, add_zenoh_arguments
from experiments.training.episodes import ApproachResult, run_approach, target_distance
from experiments.training.lockstep import LockstepPipeline
from schemas.control import SkillReport
from schemas.robot import GroundTruth, Odometry
from schemas.sim import SimMode
from simulator.remote import SimRemote
from simulator.worlds.visual_target import STARTS as VISUAL_TARGET_STARTS
from skills.approach import ApproachParams, goal_distance

DEFAULT_FIGURE = Path("docs/img/fig14_approach.png")


class _Trajectory:
    """Odometry and ground truth as they are published."""

    def __init__(self, client: Client) -> None:
        self.odometry: list[tuple[float, float]] = []
        self.truth: list[GroundTruth] = []
        self._lock = threading.Lock()
        self._subs = [
            subscribe_typed(client.session, client.keys.sensor("odometry"), Odometry, self._on_odometry),
            subscribe_typed(client.session, client.keys.sim_truth(), GroundTruth, self._on_truth)]

    def _on_odometry(self, key: str, odometry: Odometry) -> None:
        with self._lock:
            self.odometry.append((odometry.x, odometry.y))

    def _on_truth(self, key: str, truth: GroundTruth) -> None:
        with self._lock:
            self.truth.append(truth)

    def close(self) -> None:
        for sub in self._subs:
            sub.undeclare()


def _watch_free_running(client: Client, sim: SimRemote, params: ApproachParams, *, seed: int, start: str,
                        timeout: float) -> ApproachResult:
    sim.reset(seed=seed, start=start)
    trajectory = _Trajectory(client)
    try:
        handle = client.activate("approach", params, timeout=5.0)
        try:
            report: SkillReport = handle.wait(timeout=timeout)
        except RequestTimeout:
            report = handle.deactivate(reason="the demo timed out")
        handle.close()
    finally:
        trajectory.close()
    truth = trajectory.truth
    first, last = (truth[0], truth[-1]) if truth else (None, None)
    target = next(((o.x, o.y, o.z) for o in (last.objects if last else []) if o.name == "target"),
                  (math.nan,) * 3)
    return ApproachResult(
        start=start, seed=seed, report=report, duration=(last.stamp - first.stamp) if first and last else 0.0,
        true_distance=target_distance(last) if last else None, stop_distance=params.stop_distance,
        odometry=tuple(trajectory.odometry), truth=tuple((t.robot.x, t.robot.y) for t in truth), target=target,
        start_pose=(first.robot.x, first.robot.y, first.robot.theta) if first else (math.nan,) * 3)


@dataclass(frozen=True)
class ApproachDemoResult:
    """One approach of the demo, with its goal, its wall time and the figure written."""

    result: ApproachResult
    goal_distance: float  # m, where the approach should stop (NaN if the target was not seen)
    wall_seconds: float
    figure: Path | None

    @property
    def reached(self) -> bool:
        return self.result.reached

    def summary(self) -> dict[str, Any]:
        """What ``--json`` prints: the outcome, the final distance against the goal, the durations."""
        r = self.result
        return {"reached": r.reached, "state": r.report.state, "detail": r.report.detail,
                "final_distance": r.true_distance, "goal_distance": self.goal_distance,
                "skill_error": r.report.error, "sim_seconds": r.duration, "wall_seconds": self.wall_seconds,
                "start": r.start, "seed": r.seed, "figure": self.figure}


def run_approach_demo(client: Client | None = None, *, out: Path | None = DEFAULT_FIGURE, start: str = "approach",
                      seed: int = 0, timeout: float = 90.0, params: ApproachParams | None = None,
                      show: Callable[[str], None] = print) -> ApproachDemoResult:
    """Approach from ``start`` on the running system; says the result, writes the figure to ``out``."""
    from experiments.figures import approach_figure

    own = client is None
    client = client or Client.connect(ZenohOptions.from_env())
    params = params or ApproachParams()
    try:
        sim = SimRemote.for_client(client)
        info = sim.info()
        show(f"simulator: world {info.world}, {info.mode.value} mode; approach from the {start!r} start")
        started = time.monotonic()
        if info.mode is SimMode.LOCKSTEP:
            pipeline = LockstepPipeline(client)
            try:
                result = run_approach(pipeline, params, seed=seed, start=start, max_duration=timeout)
            finally:
                pipeline.close()
        else:
            result = _watch_free_running(client, sim, params, seed=seed, start=start, timeout=timeout)
        wall = time.monotonic() - started
    finally:
        if own:
            client.close()
    goal = goal_distance(result.target[2], params) if math.isfinite(result.target[2]) else math.nan
    distance = f"{result.true_distance:.2f} m" if result.true_distance is not None else "unknown"
    show(f"approach {'reached the target' if result.reached else 'did not reach the target'}: "
         f"{result.report.state.value}, {result.report.detail}")
    show(f"final distance {distance} (goal {goal:.2f} m; the skill's own error "
         f"{result.report.error if result.report.error is not None else float('nan'):+.2f} m), "
         f"{result.duration:.1f} s of sim time, {wall:.1f} s of wall time")
    figure = approach_figure(result, out) if out is not None else None
    if figure is not None:
        show(f"trajectory (odometry and truth): {figure}")
    return ApproachDemoResult(result, goal, wall, figure)


def add_approach_demo_arguments(subparsers: Any) -> argparse.ArgumentParser:
    parser: argparse.ArgumentParser = subparsers.add_parser(
        "approach-demo", help="approach the target on the running system (Fig. 14)",
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", type=Path, default=DEFAULT_FIGURE, help=f"the figure (default {DEFAULT_FIGURE})")
    parser.add_argument("--start", default="approach", choices=VISUAL_TARGET_STARTS,
                        help="simulator start (default approach)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--timeout", type=float, default=90.0, help="seconds before giving up")
    add_json_argument(parser, "reached, state, detail, final_distance and goal_distance (m), sim_seconds, "
                              "wall_seconds, figure")
    add_zenoh_arguments(parser)
    parser.set_defaults(handler=run_approach_demo_command)
    return parser


def run_approach_demo_command(args: argparse.Namespace) -> int:
    from experiments.plots import writable_png

    writable_png(args.out)
    with Client.connect(ZenohOptions.from_args(args)) as client:
        demo = run_approach_demo(client, out=args.out, start=args.start, seed=args.seed, timeout=args.timeout,
                                 show=progress(args.json))
    if args.json:
        print_json(demo.summary())
    return 0 if demo.reached else 1
