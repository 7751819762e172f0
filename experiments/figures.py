"""``ad figures``: the paper's Figs. 12-14 from real runs of the pipeline.

    ad figures --out docs/img              # processes, simulator in lockstep mode (about a minute)
    ad figures --out docs/img --in-process # the same skill classes in this process

Fig. 12 (``fig12_watch.png``): the target's trajectory in the image over the learning cycles of
watch from the paper's start, and, after a few more cycles from random starts, greedy runs from
the paper's start and from new starts. Fig. 13 (``fig13_orientation.png``): the body-turret angle
against the learning steps of each orientation cycle. Fig. 14 (``fig14_approach.png``): the
approach from the sim's ``approach`` start with the shipped weights, from odometry and from truth.
"""

from __future__ import annotations

import argparse
import math
import sys
import tempfile
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING, Any

from ad_arch.cli import add_json_argument, print_json, progress
from ad_arch.learning.messages import NetworkSource
from ad_arch.testing import System
from experiments.plots import GREY, new_figure, save, writable_folder
from experiments.training.cycles import (
    NEW_START_CYCLES,
    CycleOutcome,
    CycleResult,
    evaluate_watch,
    new_start_schedule,
    train_orientation,
    train_watch,
)
from experiments.training.episodes import ApproachResult, run_approach
from experiments.training.harness import InProcessPipeline
from experiments.training.launch import ALL_SKILLS, start_training_system
from experiments.training.lockstep import LockstepPipeline
from experiments.training.pipeline import Pipeline
from skills.approach import ApproachParams, goal_distance

if TYPE_CHECKING:
    from matplotlib.axes import Axes

IMAGE_SIZE = (320, 240)
NEW_START_SEEDS = (500, 501, 502)  # the simulator's random start: three other positions in the image
WATCH_PANELS = 7


def _describe(result: CycleResult, goal: str = "centred") -> str:
    if result.outcome is CycleOutcome.DONE:
        return f"{goal} in {result.steps_to_reach} steps"
    if result.outcome is CycleOutcome.LOST:
        return f"lost after {result.steps} steps"
    return f"not {goal} in {result.steps} steps"


def _image_panel(axes: Axes, title: str) -> None:
    width, height = IMAGE_SIZE
    axes.set(title=title, xlabel="x (px)", ylabel="y (px)", xlim=(-width / 2, width / 2),
             ylim=(-height / 2, height / 2))
    axes.grid(True, alpha=0.3)
    # The image centre, drawn over the traces.
    axes.plot([0.0], [0.0], marker="+", markersize=12, markeredgewidth=2, color=GREY, linestyle="none", zorder=3)


def _image_trace(axes: Axes, result: CycleResult, label: str | None = None) -> None:
    xs = [p[0] for p in result.trace]
    ys = [-p[1] for p in result.trace]  # image y points down; the plot's y up
    if xs:
        (line,) = axes.plot(xs, ys, marker="o", markersize=3, label=label)
        # The start: a square in the line's colour, outlined in black.
        axes.plot(xs[:1], ys[:1], marker="s", markersize=8, color=line.get_color(), markeredgecolor="black",
                  markeredgewidth=2, linestyle="none")


def watch_figure(learning: Sequence[CycleResult], greedy: Sequence[CycleResult], path: Path) -> Path:
    """Fig. 12: one panel per learning cycle (up to seven), and one of greedy runs after training."""
    panels = list(learning[:WATCH_PANELS])
    cols = 4
    rows = math.ceil((len(panels) + 1) / cols)
    figure = new_figure(1600, 440 * rows)
    figure.suptitle("Fig. 12: the target in the image while watch learns (x right, y up, px from the centre)",
                    fontsize="x-large", fontweight="bold")
    grid = figure.subplots(rows, cols, squeeze=False)
    for position, result in enumerate(panels):
        axes = grid[position // cols][position % cols]
        _image_panel(axes, f"cycle {result.index}: {_describe(result)}")
        _image_trace(axes, result)
    last = len(panels)
    axes = grid[last // cols][last % cols]
    _image_panel(axes, "after training: greedy, new starts")
    for result in greedy:
        name = "paper start" if result.start == "paper" else f"new start {result.seed}"
        _image_trace(axes, result, label=f"{name}: {_describe(result)}")
    if greedy:
        axes.legend(loc="best", fontsize="small")
    for unused in range(last + 1, rows * cols):
        grid[unused // cols][unused % cols].set_visible(False)
    return save(figure, path)


def orientation_figure(learning: Sequence[CycleResult], path: Path) -> Path:
    """Fig. 13: the body-turret angle against the learning steps, one line per cycle."""
    figure = new_figure(1000, 620)
    axes = figure.add_subplot()
    axes.set(title="Fig. 13: orientation learning, robot angle per cycle", xlabel="learning steps",
             ylabel="body − turret angle (rad)")
    axes.title.set_fontweight("bold")
    axes.grid(True, alpha=0.3)
    axes.axhline(0.0, color=GREY, linewidth=1)
    for result in learning:
        angles = [p[0] for p in result.trace]
        label = f"cycle {result.index}: {_describe(result, 'aligned')}"
        axes.plot(range(len(angles)), angles, linewidth=2, label=label)
    if learning:
        axes.legend(loc="best")
    return save(figure, path)


def approach_figure(result: ApproachResult, path: Path) -> Path:
    """Fig. 14: the approach in the world's X-Y, from odometry (in the start's frame) and from truth."""
    x0, y0, theta0 = result.start_pose
    cos, sin = math.cos(theta0), math.sin(theta0)
    odometry = [(x0 + cos * x - sin * y, y0 + sin * x + cos * y) for x, y in result.odometry]
    outcome = "reached" if result.reached else "failed"
    distance = f"{result.true_distance:.2f} m" if result.true_distance is not None else "? m"
    tx, ty, tz = result.target
    goal = goal_distance(tz, ApproachParams()) if math.isfinite(tz) else None
    figure = new_figure(900, 880)
    from matplotlib.patches import Circle  # matplotlib is there: new_figure required it

    axes = figure.add_subplot()
    axes.set(title=f"Fig. 14: approach, {outcome} in {result.duration:.1f} s", xlabel="X (m)", ylabel="Y (m)")
    axes.title.set_fontweight("bold")
    axes.grid(True, alpha=0.3)
    # Equal scales on both axes, so the goal circle looks round.
    axes.set_aspect("equal", adjustable="datalim")
    if result.truth:
        axes.plot(*zip(*result.truth, strict=True), linewidth=3, label="truth")
    if odometry:
        axes.plot(*zip(*odometry, strict=True), linewidth=2, label="odometry")
    if goal is not None:
        axes.add_patch(Circle((tx, ty), goal, fill=False, color=GREY, linewidth=1,
                              label=f"goal {goal:.2f} m, ended {distance}"))
    axes.plot([x0], [y0], marker="o", markersize=10, color="black", linestyle="none", label="robot start")
    axes.plot([tx], [ty], marker="x", markersize=12, markeredgewidth=2.5, color="#c80000", linestyle="none",
              label="target")
    axes.margins(0.05)
    axes.legend(loc="best")
    return save(figure, path)


@contextmanager
def _pipeline(in_process: bool, memory_dir: Path) -> Iterator[Pipeline]:
    if in_process:
        with InProcessPipeline(memory_dir=memory_dir) as pipeline:
            yield pipeline
        return
    with System() as system:
        start_training_system(system, memory_dir=memory_dir, skills=ALL_SKILLS)
        lockstep = LockstepPipeline(system.client)
        try:
            yield lockstep
        finally:
            lockstep.close()


def make_figures(out: Path, *, seed: int = 0, watch_cycles: int = 7, orientation_cycles: int = 6,
                 new_start_cycles: int = NEW_START_CYCLES, in_process: bool = False, log: Any = print) -> list[Path]:
    """Train from scratch (watch, then orientation), run approach with the shipped weights, write the PNGs."""
    writable_folder(out)
    with tempfile.TemporaryDirectory(prefix="ad-figures-memory-") as memory_dir, \
            _pipeline(in_process, Path(memory_dir)) as pipeline:
        log(f"watch: {watch_cycles} learning cycles from the paper's start")
        learning = train_watch(pipeline, cycles=watch_cycles, seed=seed)
        train_watch(pipeline, cycles=new_start_cycles, seed=seed + 1, start=new_start_schedule(new_start_cycles),
                    network=NetworkSource.REMEMBERED)
        greedy = [evaluate_watch(pipeline, seed=seed, start="paper")]
        greedy += [evaluate_watch(pipeline, seed=new, start="random") for new in NEW_START_SEEDS]
        log(f"orientation: {orientation_cycles} learning cycles from -0.61 rad")
        turning = train_orientation(pipeline, cycles=orientation_cycles, seed=seed)
        log("approach from the sim's approach start, shipped weights")
        approach = run_approach(pipeline, ApproachParams(network=NetworkSource.SHIPPED), seed=seed, start="approach")
    return [watch_figure(learning, greedy, out / "fig12_watch.png"),
            orientation_figure(turning, out / "fig13_orientation.png"),
            approach_figure(approach, out / "fig14_approach.png")]


def add_figures_arguments(subparsers: Any) -> argparse.ArgumentParser:
    parser: argparse.ArgumentParser = subparsers.add_parser(
        "figures", help="write the paper's Figs. 12-14 from real runs", description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", type=Path, default=Path("docs/img"), help="directory for the PNGs (default docs/img)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--in-process", action="store_true", help="run the skill classes in this process")
    add_json_argument(parser, "written (the PNGs' paths), seed")
    parser.set_defaults(handler=run_figures)
    return parser


def run_figures(args: argparse.Namespace) -> int:
    written = make_figures(args.out, seed=args.seed, in_process=args.in_process,
                           log=progress(args.json, stream=sys.stderr))
    if args.json:
        print_json({"written": written, "seed": args.seed})
    else:
        for path in written:
            print(path)
    return 0
