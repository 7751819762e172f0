"""Kaiser & Dillmann 1997 reproduced: Table 1, Fig. 11, and how fast the route coordination settles.

    python bench/bench_refinement.py                  # Table 1, Fig. 11 and the routes
    python bench/bench_refinement.py table1 --seeds 5 --first-seed 0
    python bench/bench_refinement.py docking-processes --process-runs 5 [--odometry-only]
    python bench/bench_refinement.py fig11 --runs 100
    python bench/bench_refinement.py routes --loops 8 --seeds 3

Those three run in this process, for speed: Table 1 and the routes drive the skills' own hooks
against a SimWorld (``simulator.inprocess.WorldSkillRunner``) instead of the simulator and skill
processes (the integration tests run those over zenoh); Fig. 11 is the simulated learner of the
paper. Table 1 prints, per exploration seed, whether issue 18's docking targets are met.

docking-processes (not in ``all``: about a minute per run): the docking experiment with real
processes (the realtime simulator, long-term memory and the docking skill), ``--process-runs`` times;
each run's Table 1 row and whether the targets are met: the dock reached in every trial, t_s
firing by itself in at least 2 of trials 2-4, fewer C_s and r_s insertions in trial 4 than in
trial 1. ``--odometry-only`` runs the skill without the localisation at the dock, as before
issue 18. The load average is printed with it: the process runs' timing depends on it.

routes: a tour of eight routes over the rooms world (each of the six doors once, the corridor
corner both ways) is driven ``--loops`` times. The candidates are the hand-made passage skills and
(unless ``--no-learned``) ``door_pass_learned``, which the scripted teacher first demonstrates
through four doors and then refines after each use. First each candidate skill drives every tour alone
(``--probe-loops``), which gives its mean evaluation per door; the best of them is s_opt. Then the
coordination skill drives the tours, choosing by its Q values, and the bench prints, per door, the
number of route executions after which P(s_opt | door) first exceeded 0.9 and whether it still
did at the end (where the 6-step procedure cloned s_opt for a door, the clone replaced it there and
is s_opt's candidate in that door), the 6-step decisions, and the Q values; and whether the target is met: per door,
settled within the 64 route executions and still settled at the end in 2 of 3 seeds.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections import defaultdict
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ad_arch.refinement.coordination import run_fig11
from ad_arch.refinement.integration import RouteCoordination
from experiments.refinement_figures import (
    DEFAULT_FIG11,
    DEFAULT_TABLE1,
    DockingTargets,
    format_fig11,
    format_table1_result,
    run_docking_processes,
    run_table1,
    write_fig11,
    write_table1,
)
from experiments.routes import TOUR
from schemas.refinement import RefinementTrial

ROOT = Path(__file__).resolve().parent.parent
TARGET_SEEDS = 2  # of every 3 seeds, each door settles on s_opt and is still settled at the end


@dataclass
class Settling:
    context: str
    best: str
    first_settled: int | None
    settled_at_end: bool
    best_probability_at_end: float


def _tours(coordination: RouteCoordination, loops: int, seed: int,
           on_route: Callable[[int], None] | None = None) -> tuple[dict[tuple[str, str], list[float]], int]:
    from experiments.routes import run_tours

    evaluations: dict[tuple[str, str], list[float]] = defaultdict(list)
    attempts = run_tours(coordination, loops, seed, on_route)
    for attempt in attempts:
        if attempt.first:
            evaluations[(attempt.context, attempt.variant)].append(attempt.evaluation)
    return evaluations, max((a.execution for a in attempts), default=0)


def probe_best(loops: int, learned: bool = True) -> dict[str, tuple[str, dict[str, float]]]:
    """Each candidate alone: its mean evaluation per context, and the best candidate there."""
    from skills.coordinator import make_coordination

    means: dict[str, dict[str, float]] = defaultdict(dict)
    template = make_coordination(learned=learned)
    for candidate in template.base_variants["door_passing"]:
        coordination = RouteCoordination(base_variants={"door_passing": [candidate], "turn": [candidate]},
                                         adaptable_gains=template.adaptable_gains, integration=False)
        evaluations, _ = _tours(coordination, loops, seed=0)
        for (context, variant), values in evaluations.items():
            means[context][variant] = float(np.mean(values))
    return {context: (max(row, key=lambda n: row[n]), row) for context, row in means.items()}


def settle(loops: int, seed: int, best: dict[str, str], learned: bool = True,
           learning_rate: float | None = None, initial_q: float | None = None, transfer: bool = True,
           ) -> tuple[list[Settling], RouteCoordination, int]:
    from skills.coordinator import make_coordination

    coordination = make_coordination(learned=learned)
    if learning_rate is not None:
        coordination.learning_rate = learning_rate
    coordination.initial_q = initial_q
    coordination.transfer = transfer
    first: dict[str, int] = {}

    def check(executions: int) -> None:
        for context, kind in coordination._kinds.items():
            if context not in best or context in first or context not in coordination.q:
                continue
            if coordination.probabilities(context, kind).get(coordination.standing_for(context, best[context]),
                                                             0.0) > 0.9:
                first[context] = executions

    _, executions = _tours(coordination, loops, seed, check)
    rows = []
    for context, kind in sorted(coordination._kinds.items()):
        if context not in best:
            continue
        probability = coordination.probabilities(context, kind).get(
            coordination.standing_for(context, best[context]), 0.0)
        rows.append(Settling(context, best[context], first.get(context), probability > 0.9, probability))
    return rows, coordination, executions


def routes(loops: int, probe_loops: int, seeds: int, first_seed: int = 0, learned: bool = True,
           learning_rate: float | None = None, initial_q: float | None = None, transfer: bool = True) -> bool:
    """Print the settling table; True when every door meets the target (see the module docstring)."""
    started = time.time()
    probed = probe_best(probe_loops, learned)
    print(f"candidates alone ({probe_loops} tours each), mean evaluation per door:")
    for context, (winner, row) in sorted(probed.items()):
        cells = "  ".join(f"{name} {value:.2f}" for name, value in sorted(row.items()))
        print(f"  {context:18s} {cells}   best: {winner}")
    best = {context: winner for context, (winner, _) in probed.items()}
    print(f"\ncoordination over {loops} tours ({loops * len(TOUR)} route executions) x {seeds} seeds; "
          "route executions until P(s_opt | door) > 0.9 (end: still > 0.9 after the last route):")
    per_context: dict[str, list[int | None]] = defaultdict(list)
    at_end: dict[str, list[bool]] = defaultdict(list)
    last: RouteCoordination | None = None
    for seed in range(first_seed, first_seed + seeds):
        rows, coordination, _ = settle(loops, seed, best, learned, learning_rate, initial_q, transfer)
        last = coordination
        for row in rows:
            per_context[row.context].append(row.first_settled)
            at_end[row.context].append(row.settled_at_end)
        decisions = ", ".join(f"{d.context}: {d.step.value} {d.variant}"
                              + (f" -> {d.new_variant}" if d.new_variant else "")
                              for d in coordination.decisions) or "none"
        print(f"  seed {seed}: decisions {decisions}")
    met_everywhere = True
    for context in sorted(per_context):
        values = per_context[context]
        settled = [v for v in values if v is not None]
        mean = f"{np.mean(settled):.1f}" if settled else "-"
        held = sum(1 for v, end in zip(values, at_end[context], strict=True) if v is not None and end)
        met = held >= TARGET_SEEDS * len(values) / 3
        met_everywhere &= met
        print(f"  {context:18s} s_opt {best[context]:20s} settled after {values} (mean {mean}); "
              f"still settled at the end in {sum(at_end[context])}/{len(values)}; "
              f"target {'met' if met else 'NOT met'}")
    if last is not None:
        print("\nQ values of the last seed:")
        for context, row in sorted(last.q.items()):
            print(f"  {context:18s} " + "  ".join(f"{n} {q:.2f}" for n, q in sorted(row.items())))
    print(f"target (per door: P(s_opt) > 0.9 within {loops * len(TOUR)} route executions and still at the end, "
          f"in {TARGET_SEEDS} of 3 seeds): {'met' if met_everywhere else 'NOT met'}")
    print(f"(routes: {time.time() - started:.1f} s, seeds {first_seed}-{first_seed + seeds - 1})")
    return met_everywhere


def table1_rows(rows: Sequence[RefinementTrial]) -> str:
    def row(values: Sequence[int]) -> str:
        return " ".join(str(v) for v in values)
    return (f"C_s {row([r.control_clusters_inserted for r in rows])} | "
            f"r_s {row([r.evaluation_clusters_inserted for r in rows])} | "
            f"t_s {row([r.termination_regions_added for r in rows])} | "
            f"goal {row([int(r.goal_reached) for r in rows])} | success {row([int(r.success) for r in rows])}")


def docking_processes(runs: int, world_seed: int, localise: bool) -> None:
    import os
    import tempfile

    started = time.time()
    met = 0
    what = "with the localisation at the dock" if localise else "on odometry alone"
    print(f"docking with real processes, {what}, {runs} runs (world seed {world_seed}; "
          f"load average {os.getloadavg()[0]:.1f} at the start)")
    for index in range(runs):
        with tempfile.TemporaryDirectory(prefix="bench-docking-") as log_dir:
            rows = run_docking_processes(Path(log_dir), world_seed=world_seed, localise=localise)
        targets = DockingTargets.of(rows)
        met += targets.met
        print(f"  run {index + 1}: {table1_rows(rows)}\n         {targets.describe()}", flush=True)
    print(f"targets met in {met} of {runs} runs (target: every run); load average {os.getloadavg()[0]:.1f} "
          f"at the end ({time.time() - started:.0f} s)")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("part", nargs="?", choices=["all", "table1", "fig11", "routes", "docking-processes"],
                        default="all")
    parser.add_argument("--seeds", type=int, default=None, help="table1: 5; routes: 3")
    parser.add_argument("--first-seed", type=int, default=0,
                        help="table1: the first exploration seed; routes: the first seed of the coordination's")
    parser.add_argument("--world-seed", type=int, default=0,
                        help="table1, docking-processes: the world's seed (odometry errors, sonar noise)")
    parser.add_argument("--process-runs", type=int, default=5,
                        help="docking-processes: runs")
    parser.add_argument("--odometry-only", action="store_true",
                        help="table1, docking-processes: the docking skill without the localisation at the dock")
    parser.add_argument("--runs", type=int, default=100, help="fig11: runs per point")
    parser.add_argument("--loops", type=int, default=8, help="routes: tours with coordination")
    parser.add_argument("--probe-loops", type=int, default=5, help="routes: tours per candidate alone")
    parser.add_argument("--learning-rate", type=float, default=None,
                        help="routes: alpha of the coordination's Q updates (default: the coordinator's)")
    parser.add_argument("--initial-q", type=float, default=None,
                        help="routes: the Q value of a candidate new in a door (default: uniform in [0, 1])")
    parser.add_argument("--no-transfer", dest="transfer", action="store_false",
                        help="routes: a candidate new in a door starts at a random Q (the paper's), not at its mean "
                             "evaluation in the other doors")
    parser.add_argument("--no-learned", dest="learned", action="store_false",
                        help="routes: only the hand-made passage skills as candidates (no door_pass_learned)")
    parser.add_argument("--table1-png", type=Path, default=ROOT / DEFAULT_TABLE1)
    parser.add_argument("--fig11-png", type=Path, default=ROOT / DEFAULT_FIG11)
    args = parser.parse_args()
    if args.part in ("all", "table1"):
        started = time.time()
        result = run_table1(seeds=args.seeds or 5, world_seed=args.world_seed, first_seed=args.first_seed,
                            localise=not args.odometry_only)
        print(format_table1_result(result))
        for seed, rows in enumerate(result.trials, start=args.first_seed):
            print(f"  seed {seed}: {table1_rows(rows)}; {DockingTargets.of(rows).describe()}")
        print(f"wrote {write_table1(result, args.table1_png)} ({time.time() - started:.1f} s)\n")
    if args.part in ("all", "fig11"):
        started = time.time()
        fig = run_fig11(runs=args.runs)
        print(format_fig11(fig.learning_rate_sweep, fig.skill_count_sweep, fig.temperature))
        print(f"wrote {write_fig11(fig, args.fig11_png)} ({time.time() - started:.1f} s)\n")
    if args.part in ("all", "routes"):
        routes(args.loops, args.probe_loops, args.seeds or 3, args.first_seed, args.learned, args.learning_rate,
               args.initial_q, args.transfer)
    if args.part == "docking-processes":
        docking_processes(args.process_runs, args.world_seed, localise=not args.odometry_only)
    return 0


if __name__ == "__main__":
    sys.exit(main())
