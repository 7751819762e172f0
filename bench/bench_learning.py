"""Learning quality of watch, orientation and approach over many seeds, in the MuJoCo pipeline.

    python bench/bench_learning.py                 # 20 seeds, the real processes in lockstep mode
    python bench/bench_learning.py --in-process    # the same skill classes in this process (faster)
    python bench/bench_learning.py --seeds 5 --json out/bench_learning.json
    python bench/bench_learning.py --in-process --first-seed 8642   # another block of 20 seeds

Per seed, from a new network (experiments.training.cycles defines cycles and success):

- watch: ``--watch-cycles`` learning cycles from the paper's start; the cycle it is *learned* at
  is the first of 3 consecutive successes (centred within 10 px and held 5 steps, reached within
  10 actions); its final steps are those of a greedy cycle (no exploration) from the same start.
  Then ``--new-start-cycles`` learning cycles from random starts (every ``--paper-every``-th from the
  paper's start again: ``new_start_schedule``), and greedy cycles from the
  paper's start (not forgotten?) and from ``--new-starts`` held-out random starts (the same for
  every seed);
- orientation: ``--orientation-cycles`` learning cycles from -0.61 rad (watch greedy beside it,
  on that seed's network), learned and final steps as for watch (aligned within 0.03 rad, held
  5 steps, reached within 30 actions).

The reference is a proportional controller tuned by a sweep over its gain, from the same starts
(watch: pan/tilt rate = -gain * bearing; orientation: angular velocity = gain * pan, with the
proportional watch beside it), run in this process against the same SimWorld: the in-process
pipeline gives the same cycles as the processes (tests/test_approach.py checks it bit for bit).

Approach: from ``--approach-starts`` random starts of the simulator (target in view, 1.2-4.5 m
away, 0.25-1.6 m high) with the shipped weights. It counts when it ends reached and the true
plan distance is within 0.3 m of the goal distance the skill defines (``goal_distance`` of the
true target height: 1.0 m, farther for low targets the robot's body would hide).

Prints a table; not a test.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import statistics
import sys
import tempfile
import time
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import asdict, dataclass, field
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

from ad_arch.learning.messages import NetworkSource
from ad_arch.learning.skill import memory_key
from ad_arch.memory import MemoryClient
from ad_arch.testing import System
from experiments.training.baselines import (
    ORIENTATION_GAINS,
    WATCH_GAINS,
    ProportionalOrientation,
    ProportionalParams,
    ProportionalWatch,
)
from experiments.training.cycles import (
    NEW_START_CYCLES,
    NEW_START_PAPER_EVERY,
    CycleResult,
    evaluate_orientation,
    evaluate_watch,
    first_learned_cycle,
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

HELD_OUT_SEED = 90_000
APPROACH_SEED = 70_000
APPROACH_TOLERANCE_M = 0.3

@dataclass(frozen=True)
class Targets:
    """Issue 18's targets over a block of seeds."""

    watch_by: int = 6  # learned by this cycle ...
    watch_learned: float = 0.95  # ... in at least this fraction of seeds
    steps_ratio: float = 1.5  # greedy steps at most this times the P controller's ...
    steps_within: float = 0.8  # ... in at least this fraction of seeds ...
    median_ratio: float = 1.3  # ... and the median ratio at most this
    kept: float = 1.0  # paper start still centred after new-start training
    new_starts: float = 0.95  # held-out new starts centred within the success budget (10 steps)
    orientation_by: int = 4
    orientation_learned: float = 0.95
    approach: float = 0.95


TARGETS = Targets()


@dataclass
class SeedResult:
    seed: int
    watch_learned: int | None
    watch_cycles: list[str]
    watch_steps: int | None
    watch_nodes: int
    kept_original: bool
    new_starts_centred: int
    new_start_steps: list[int | None]
    orientation_learned: int | None
    orientation_cycles: list[str]
    orientation_steps: int | None
    orientation_nodes: int
    seconds: float


@dataclass
class Baseline:
    watch_gain: float
    watch_steps: int
    watch_new_start_steps: list[int | None]
    orientation_gain: float
    orientation_steps: int


@dataclass
class ApproachRow:
    start_seed: int
    reached: bool
    detail: str
    true_distance: float | None
    goal: float
    within: bool
    duration: float


@dataclass
class Report:
    mode: str
    first_seed: int = 0
    seeds: list[SeedResult] = field(default_factory=list)
    baseline: Baseline | None = None
    approach: list[ApproachRow] = field(default_factory=list)


def _short(result: CycleResult) -> str:
    """``done:3/5`` (first reached after 3 actions, for good after 5), ``lost:7``, ``timeout:60``."""
    if result.steps_to_goal is None:
        return f"{result.outcome.value}:{result.steps}"
    return f"{result.outcome.value}:{result.steps_to_reach}/{result.steps_to_goal}"


def _within_budget(result: CycleResult) -> bool:
    return result.success


def forget_networks(memory: MemoryClient) -> None:
    for skill in ("watch", "orientation"):
        # Deleting a record that was never written fails in MemoryStore; only delete what is there.
        if memory.record(memory_key(skill)) is not None:
            memory.delete(memory_key(skill))


def bench_seed(pipeline: Pipeline, memory: MemoryClient, seed: int, args: argparse.Namespace) -> SeedResult:
    started = time.monotonic()
    forget_networks(memory)
    watch = train_watch(pipeline, cycles=args.watch_cycles, seed=seed)
    greedy = evaluate_watch(pipeline, seed=seed)
    train_watch(pipeline, cycles=args.new_start_cycles, seed=seed + 10_000,
                start=new_start_schedule(args.new_start_cycles, args.paper_every), network=NetworkSource.REMEMBERED)
    kept = evaluate_watch(pipeline, seed=seed)
    new = [evaluate_watch(pipeline, seed=HELD_OUT_SEED + k, start="random") for k in range(args.new_starts)]
    turning = train_orientation(pipeline, cycles=args.orientation_cycles, seed=seed)
    turned = evaluate_orientation(pipeline, seed=seed)
    return SeedResult(
        seed=seed, watch_learned=first_learned_cycle(watch), watch_cycles=[_short(r) for r in watch],
        watch_steps=greedy.steps_to_goal, watch_nodes=kept.network_size, kept_original=_within_budget(kept),
        new_starts_centred=sum(_within_budget(r) for r in new), new_start_steps=[r.steps_to_goal for r in new],
        orientation_learned=first_learned_cycle(turning), orientation_cycles=[_short(r) for r in turning],
        orientation_steps=turned.steps_to_goal, orientation_nodes=turning[-1].network_size,
        seconds=time.monotonic() - started)


def _best(results: dict[float, CycleResult]) -> tuple[float, int]:
    done = {gain: r.steps_to_goal for gain, r in results.items() if r.steps_to_goal is not None}
    if not done:
        raise RuntimeError("no proportional gain reached the goal; widen the gain sweep")
    gain = min(done, key=lambda g: (done[g], g))
    return gain, int(done[gain])


def bench_baseline(args: argparse.Namespace) -> Baseline:
    """The proportional controllers, best gain from the same starts (in this process)."""
    with InProcessPipeline(skills={"watch": ProportionalWatch, "orientation": ProportionalOrientation}) as pipeline:
        watch = {g: evaluate_watch(pipeline, seed=0, params=ProportionalParams(gain=g)) for g in WATCH_GAINS}
        watch_gain, watch_steps = _best(watch)
        new = [evaluate_watch(pipeline, seed=HELD_OUT_SEED + k, start="random",
                              params=ProportionalParams(gain=watch_gain)).steps_to_goal for k in range(args.new_starts)]
        turning = {g: evaluate_orientation(pipeline, seed=0, params=ProportionalParams(gain=g),
                                           watch_params=ProportionalParams(gain=watch_gain))
                   for g in ORIENTATION_GAINS}
        orientation_gain, orientation_steps = _best(turning)
    return Baseline(watch_gain, watch_steps, new, orientation_gain, orientation_steps)


def bench_approach(pipeline: Pipeline, memory: MemoryClient, args: argparse.Namespace) -> list[ApproachRow]:
    rows = []
    params = ApproachParams(network=NetworkSource.SHIPPED)
    for k in range(args.approach_starts):
        result: ApproachResult = run_approach(pipeline, params, seed=APPROACH_SEED + k, start="random")
        goal = goal_distance(result.target[2], params)
        within = (result.reached and result.true_distance is not None
                  and abs(result.true_distance - goal) <= APPROACH_TOLERANCE_M)
        rows.append(ApproachRow(APPROACH_SEED + k, result.reached, result.report.detail, result.true_distance, goal,
                                within, result.duration))
        _progress(f"approach {k + 1}/{args.approach_starts}: {'ok' if within else 'MISSED'} ({result.report.detail})")
    return rows


def _progress(text: str) -> None:
    sys.stderr.write(f"\r{text[:110]:<110}")
    sys.stderr.flush()


@contextmanager
def open_pipeline(in_process: bool) -> Iterator[tuple[Pipeline, MemoryClient]]:
    if in_process:
        with InProcessPipeline() as pipeline:
            yield pipeline, MemoryClient(pipeline.session, pipeline.keys, writer="bench")
        return
    with tempfile.TemporaryDirectory(prefix="bench-learning-") as memory_dir, System() as system:
        start_training_system(system, memory_dir=Path(memory_dir), skills=ALL_SKILLS)
        lockstep = LockstepPipeline(system.client)
        try:
            yield lockstep, MemoryClient(system.client.session, system.client.keys, writer="bench")
        finally:
            lockstep.close()


def _fraction(values: Sequence[bool]) -> float:
    return sum(values) / len(values) if values else math.nan


def _median(values: Sequence[float | int | None]) -> float:
    finite = [float(v) for v in values if v is not None]
    return statistics.median(finite) if finite else math.nan


def print_table(report: Report) -> None:
    seeds, base, t = report.seeds, report.baseline, TARGETS
    assert base is not None
    n = len(seeds)
    watch_by = _fraction([s.watch_learned is not None and s.watch_learned <= t.watch_by for s in seeds])
    orient_by = _fraction([s.orientation_learned is not None and s.orientation_learned <= t.orientation_by
                           for s in seeds])
    watch_ratio = _median([s.watch_steps for s in seeds]) / base.watch_steps
    orient_ratio = _median([s.orientation_steps for s in seeds]) / base.orientation_steps
    watch_ok = _fraction([s.watch_steps is not None and s.watch_steps <= t.steps_ratio * base.watch_steps
                          for s in seeds])
    orient_ok = _fraction([s.orientation_steps is not None
                           and s.orientation_steps <= t.steps_ratio * base.orientation_steps for s in seeds])
    kept = _fraction([s.kept_original for s in seeds])
    new_total = sum(len(s.new_start_steps) for s in seeds)
    new = sum(s.new_starts_centred for s in seeds) / new_total if new_total else math.nan
    within = _fraction([row.within for row in report.approach])
    errors = [abs(r.true_distance - r.goal) for r in report.approach if r.true_distance is not None]
    p_new = _median(base.watch_new_start_steps)

    def cycles(values: Sequence[int | None]) -> str:
        learned = [v for v in values if v is not None]
        text = f"median {statistics.median(learned):g}" if learned else "never"
        return f"{text}, {len(values) - len(learned)} of {len(values)} not learned"

    rows: list[tuple[str, str, str, str, bool | None]] = [
        ("watch: cycle learned (first of 3 successes)", cycles([s.watch_learned for s in seeds]),
         f"by cycle {t.watch_by} in {watch_by:.0%}", f">= {t.watch_learned:.0%} by cycle {t.watch_by}",
         watch_by >= t.watch_learned),
        ("watch: greedy steps to centre, paper start",
         f"median {_median([s.watch_steps for s in seeds]):g} (P gain {base.watch_gain:g}: {base.watch_steps})",
         f"ratio {watch_ratio:.2f}; <= {t.steps_ratio:g}x in {watch_ok:.0%}",
         f"ratio <= {t.median_ratio:g}; <= {t.steps_ratio:g}x in >= {t.steps_within:.0%}",
         watch_ratio <= t.median_ratio and watch_ok >= t.steps_within),
        ("watch: network size (nodes)", f"median {_median([s.watch_nodes for s in seeds]):g}",
         f"range {min(s.watch_nodes for s in seeds)}-{max(s.watch_nodes for s in seeds)}", "", None),
        ("watch: paper start after new-start training", f"centred in {kept:.0%} of seeds", "",
         f">= {t.kept:.0%}", kept >= t.kept),
        ("watch: held-out new starts centred within 10 steps", f"{new:.0%} of {new_total}",
         f"steps median {_median([v for s in seeds for v in s.new_start_steps]):g} (P {p_new:g})",
         f">= {t.new_starts:.0%}", new >= t.new_starts),
        ("orientation: cycle learned", cycles([s.orientation_learned for s in seeds]),
         f"by cycle {t.orientation_by} in {orient_by:.0%}",
         f">= {t.orientation_learned:.0%} by cycle {t.orientation_by}",
         orient_by >= t.orientation_learned),
        ("orientation: greedy steps to align, -0.61 rad",
         (f"median {_median([s.orientation_steps for s in seeds]):g} "
          f"(P gain {base.orientation_gain:g}: {base.orientation_steps})"),
         f"ratio {orient_ratio:.2f}; <= {t.steps_ratio:g}x in {orient_ok:.0%}", "", None),
        ("orientation: network size (nodes)", f"median {_median([s.orientation_nodes for s in seeds]):g}",
         f"range {min(s.orientation_nodes for s in seeds)}-{max(s.orientation_nodes for s in seeds)}", "", None),
    ]
    if report.approach:
        rows.append(("approach: ends within 0.3 m of its goal", f"{within:.0%} of {len(report.approach)} random starts",
                     f"|error| median {_median(errors):.2f} m, max {max(errors, default=math.nan):.2f} m",
                     f">= {t.approach:.0%}", within >= t.approach))
    last = seeds[-1].seed if seeds else report.first_seed
    print(f"\nbench_learning: {n} seeds ({report.first_seed}-{last}), {report.mode}; P controllers in-process\n")
    widths = [max(len(str(r[i])) for r in rows) for i in range(4)]
    header = ("measure", "result", "detail", "target")
    print("  ".join(h.ljust(w) for h, w in zip(header, widths, strict=True)) + "  met")
    for row in rows:
        met = "" if row[4] is None else ("yes" if row[4] else "NO")
        print("  ".join(str(c).ljust(w) for c, w in zip(row[:4], widths, strict=True)) + f"  {met}")
    judged = [row[4] for row in rows if row[4] is not None]
    print(f"\ntargets met: {sum(judged)} of {len(judged)}")
    print("\nper seed (watch cycles as outcome:steps; done:reached/for good):")
    for s in seeds:
        print(f"  seed {s.seed:>2}: watch learned {s.watch_learned}, {' '.join(s.watch_cycles)}"
              f" | greedy {s.watch_steps} | orientation learned {s.orientation_learned},"
              f" greedy {s.orientation_steps} | {s.seconds:.1f} s")


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seeds", type=int, default=20)
    parser.add_argument("--first-seed", type=int, default=0)
    parser.add_argument("--watch-cycles", type=int, default=10)
    parser.add_argument("--new-start-cycles", type=int, default=NEW_START_CYCLES)
    parser.add_argument("--paper-every", type=int, default=NEW_START_PAPER_EVERY,
                        help="every n-th new-start cycle from the paper's start (0: never)")
    parser.add_argument("--new-starts", type=int, default=5)
    parser.add_argument("--orientation-cycles", type=int, default=8)
    parser.add_argument("--approach-starts", type=int, default=20)
    parser.add_argument("--in-process", action="store_true", help="run the skill classes in this process")
    parser.add_argument("--json", type=Path, default=None, help="also write every number here")
    args = parser.parse_args(argv)
    report = Report(mode="in-process" if args.in_process else "processes, simulator in lockstep mode",
                    first_seed=args.first_seed)
    started = time.monotonic()
    report.baseline = bench_baseline(args)
    with open_pipeline(args.in_process) as (pipeline, memory):
        for seed in range(args.first_seed, args.first_seed + args.seeds):
            report.seeds.append(bench_seed(pipeline, memory, seed, args))
            last = report.seeds[-1]
            _progress(f"seed {seed}: watch learned {last.watch_learned}, "
                      f"orientation learned {last.orientation_learned}")
        report.approach = bench_approach(pipeline, memory, args)
    sys.stderr.write("\n")
    print_table(report)
    load = ", ".join(f"{value:.1f}" for value in os.getloadavg())
    print(f"\ntotal {time.monotonic() - started:.0f} s; load average {load} on {os.cpu_count()} cores")
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(asdict(report), indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
