"""The figures of Kaiser & Dillmann 1997 reproduced here, as PNG files.

    ad refinement-figures fig11  [--out docs/img/fig11_coordination.png] [--runs 100]
    ad refinement-figures table1 [--out docs/img/table1_docking.png] [--seeds 5]
    ad refinement-figures doors  [--out docs/img/doors_coordination.png] [--seed 0]

(``ad figures`` already draws the AD paper's Figs. 12-14; :func:`write_refinement_figure` is the
one call an ``ad figures fig11`` / ``ad figures table1`` would make.)

Fig. 11 is computed by :func:`ad_arch.refinement.coordination.run_fig11` and drawn by
:func:`write_fig11`. Table 1 runs the docking experiment in this process against a SimWorld
(``experiments.teaching.WorldBackend``: the docking skill's own hooks, the scripted teacher,
memory in a dictionary): two demonstrations, then four applications with refinement from
different starts, repeated for several seeds of the exploration noise; the PNG shows the
insertions per trial of the first seed and the success rate per trial over all seeds.
"""

from __future__ import annotations

import argparse
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ad_arch.cli import add_json_argument, print_json, progress, whole_number
from ad_arch.errors import ConfigError
from ad_arch.refinement.coordination import Fig11Result, run_fig11
from experiments.plots import new_figure, save, writable_png
from schemas.refinement import RefinementTrial

DEFAULT_FIG11 = Path("docs/img/fig11_coordination.png")
DEFAULT_TABLE1 = Path("docs/img/table1_docking.png")
DEFAULT_DOORS = Path("docs/img/doors_coordination.png")


@dataclass(frozen=True)
class Table1Result:
    """Every seed's trials, the sensors selected from the demonstrations, and the model's size."""

    trials: tuple[tuple[RefinementTrial, ...], ...]
    selected_sonars: tuple[int, ...]
    control_clusters: int
    evaluation_clusters: int
    demonstration_actions: tuple[int, ...]

    @property
    def trial_count(self) -> int:
        return len(self.trials[0])

    def rate(self, attribute: str) -> list[float]:
        return [sum(bool(getattr(seed[t], attribute)) for seed in self.trials) / len(self.trials)
                for t in range(self.trial_count)]

    def mean(self, attribute: str) -> list[float]:
        return [sum(float(getattr(seed[t], attribute)) for seed in self.trials) / len(self.trials)
                for t in range(self.trial_count)]


def run_table1(seeds: int = 5, world_seed: int = 0, first_seed: int = 0, localise: bool = True) -> Table1Result:
    """The docking experiment of section 3.1.1, in this process (see the module docstring), for the
    exploration seeds ``first_seed`` .. ``first_seed + seeds - 1``; ``localise=False``: the skill
    on odometry alone, without the fix from the recess walls."""
    from experiments.teaching import TeachingSession, WorldBackend
    from simulator.world import SimConfig, SimWorld
    from skills.docking import CONTROL_HZ, Docking, build_docking_model, docking_task

    if seeds < 1:
        raise ConfigError(f"seeds: run at least one, got {seeds}")
    task = docking_task(localise=localise)
    everything: list[tuple[RefinementTrial, ...]] = []
    built = None
    demonstrations: tuple[int, ...] = ()
    with SimWorld(SimConfig(world=task.world, seed=world_seed)) as world:
        for seed in range(first_seed, first_seed + seeds):
            backend = WorldBackend(world, Docking, 1.0 / CONTROL_HZ, seed=world_seed)
            session = TeachingSession(backend, "docking", task.judge, task.refinement, task.base_params)
            demos = [session.demonstrate(start) for start in task.demonstration_starts]
            model = build_docking_model(demos, task.learning, context=task.world)
            backend.store.store(task.model_key, model.state)
            if built is None:
                built = model
                demonstrations = tuple(len(d.actions) for d in demos)
            for index, start in enumerate(task.trial_starts):
                session.apply(start, seed=seed * 100 + index)
            everything.append(tuple(t.row for t in session.trials))
    assert built is not None
    return Table1Result(tuple(everything), built.selection.selected, len(built.state.control.centres),
                        len(built.state.evaluation.centres), demonstrations)


@dataclass(frozen=True)
class DockingTargets:
    """Issue 18's targets for one run of the docking trials: the dock reached in every trial, t_s
    firing by itself in at least 2 of trials 2-4, and fewer C_s and r_s insertions in the last
    trial than in the first."""

    docked_every_trial: bool
    successes_after_first: int
    insertions_fall: bool

    @classmethod
    def of(cls, rows: Sequence[RefinementTrial]) -> DockingTargets:
        return cls(
            docked_every_trial=all(r.goal_reached for r in rows),
            successes_after_first=sum(r.success for r in rows[1:]),
            insertions_fall=(rows[-1].control_clusters_inserted < rows[0].control_clusters_inserted
                             and rows[-1].evaluation_clusters_inserted < rows[0].evaluation_clusters_inserted),
        )

    @property
    def met(self) -> bool:
        return self.docked_every_trial and self.successes_after_first >= 2 and self.insertions_fall

    def describe(self) -> str:
        return (f"docked in every trial: {'yes' if self.docked_every_trial else 'NO'}; "
                f"t_s by itself in {self.successes_after_first} of trials 2-4 (target >= 2); "
                f"insertions fall by the last trial: {'yes' if self.insertions_fall else 'NO'}; "
                f"{'met' if self.met else 'NOT met'}")


def run_docking_processes(log_dir: Path, world_seed: int = 0, localise: bool = True,
                          run_timeout: float = 60.0) -> tuple[RefinementTrial, ...]:
    """The docking experiment with real processes: the simulator (realtime), long-term memory and
    the docking skill, each its own process on a router of free ports; the teaching session here
    over zenoh (``experiments.teaching.ZenohBackend``). Two demonstrations, then the four trials."""
    import sys

    from ad_arch.testing import System, ad_command
    from experiments.teaching import TeachingSession, ZenohBackend
    from simulator.remote import SimRemote
    from skills.docking import docking_task

    task = docking_task(localise=localise)
    with System(log_dir=log_dir) as system:
        sim = system.start("sim", [sys.executable, "-m", "simulator", "--camera-hz", "0", "--world", task.world,
                                   "--start", "front", "--seed", str(world_seed)])
        system.wait_alive(system.keys.alive_sim(), sim)
        memory = system.start("memory", ad_command("memory", "--dir", str(log_dir / "memory")))
        system.wait_alive(f"{system.keys.prefix}/alive/memory", memory)
        system.start_skill("docking", env={"AD_CLOCK": "sim"})
        backend = ZenohBackend(system.client, SimRemote.for_client(system.client), "docking", seed=world_seed)
        try:
            session = TeachingSession(backend, "docking", task.judge, task.refinement, task.base_params,
                                      run_timeout=run_timeout)
            demos = [session.demonstrate(start) for start in task.demonstration_starts]
            backend.store.store(task.model_key, task.build(demos))
            for index, start in enumerate(task.trial_starts):
                session.apply(start, seed=index)
        finally:
            backend.close()
    return tuple(t.row for t in session.trials)


def write_table1(result: Table1Result, path: str | Path = DEFAULT_TABLE1) -> Path:
    """Seed 0's insertions per trial as grouped bars; the means and rates over all seeds as lines."""
    trials = list(range(1, result.trial_count + 1))
    first = result.trials[0]
    figure = new_figure(1300, 520)
    figure.suptitle(f"Docking, Table 1 analogue ({len(result.trials)} seeds; "
                    f"{len(result.selected_sonars)} of 24 sonars selected)", fontsize="x-large", fontweight="bold")
    left, right = figure.subplots(1, 2)
    left.set(title="Seed 0: inserted per trial", xlabel="trial", ylabel="count")
    bars = [("$C_s$ clusters", [r.control_clusters_inserted for r in first]),
            ("$r_s$ clusters", [r.evaluation_clusters_inserted for r in first]),
            ("$t_s$ regions", [r.termination_regions_added for r in first]),
            ("success", [int(r.success) for r in first])]
    for offset, (label, heights) in zip((-0.3, -0.1, 0.1, 0.3), bars, strict=True):
        left.bar([t + offset for t in trials], heights, width=0.2, label=label, edgecolor="black", linewidth=0.8)
    right.set(title="All seeds: mean insertions and success rate", xlabel="trial", ylabel="mean / rate")
    lines = [("$C_s$ clusters (mean)", "o", result.mean("control_clusters_inserted")),
             ("$r_s$ clusters (mean)", "s", result.mean("evaluation_clusters_inserted")),
             ("success rate × 10", "^", [10.0 * r for r in result.rate("success")]),
             ("goal reached × 10", "D", [10.0 * r for r in result.rate("goal_reached")])]
    for label, marker, values in lines:
        right.plot(trials, values, marker=marker, label=label)
    for axes in (left, right):
        axes.set_xticks(trials, [f"T{t}" for t in trials])
        axes.grid(True, alpha=0.3)
    left.legend(loc="best")
    # The rates sit at the top once learned: room above them for the legend, so it hides no line.
    top = max(max(values) for _, _, values in lines) or 1.0
    right.set_ylim(-0.05 * top, 1.35 * top)
    right.legend(loc="upper center", ncols=2)
    return save(figure, path)


def write_fig11(result: Fig11Result, path: str | Path = DEFAULT_FIG11) -> Path:
    """Fig. 11 side by side: trials against alpha per number of skills; trials against the number
    of skills (alpha = 1), on log axes."""
    figure = new_figure(1400, 560)
    figure.suptitle(f"Trials until $P(s_\\mathrm{{opt}}) > 0.9$ ({result.runs} runs per point, "
                    f"T = {result.temperature:g})", fontsize="x-large", fontweight="bold")
    left, right = figure.subplots(1, 2)
    left.set(title="Influence of the learning rate", xlabel="learning rate α", ylabel="number of trials")
    for n in sorted({p.skill_count for p in result.learning_rate_sweep}):
        points = [p for p in result.learning_rate_sweep if p.skill_count == n]
        left.plot([p.learning_rate for p in points], [p.mean_trials for p in points], marker="o",
                  label=f"{n} skills available")
    by_count = result.skill_count_sweep
    right.set(title="Influence of the number of skills (α = 1)", xlabel="number of available skills",
              ylabel="number of trials", xscale="log", yscale="log")
    right.plot([p.skill_count for p in by_count], [p.mean_trials for p in by_count], marker="s",
               label="number of trials")
    for axes in (left, right):
        axes.grid(True, alpha=0.3)
        axes.legend(loc="best")
    return save(figure, path)


def format_table1_result(result: Table1Result) -> str:
    from experiments.teaching import format_table1

    summary = (f"demonstrations: {list(result.demonstration_actions)} actions; sonars selected "
               f"{len(result.selected_sonars)} of 24 {list(result.selected_sonars)}; "
               f"C_s {result.control_clusters} clusters, r_s {result.evaluation_clusters} clusters")
    lines = [
        summary,
        "seed 0:",
        format_table1(result.trials[0]),
        f"over {len(result.trials)} seeds:",
        "  mean C_s inserted  " + " ".join(f"{v:5.1f}" for v in result.mean("control_clusters_inserted")),
        "  mean r_s inserted  " + " ".join(f"{v:5.1f}" for v in result.mean("evaluation_clusters_inserted")),
        "  mean t_s added     " + " ".join(f"{v:5.1f}" for v in result.mean("termination_regions_added")),
        "  goal reached rate  " + " ".join(f"{v:5.2f}" for v in result.rate("goal_reached")),
        "  success rate       " + " ".join(f"{v:5.2f}" for v in result.rate("success")),
    ]
    return "\n".join(lines)


# ---- door passing over route executions -----------------------------------------------------------


def run_doors(seed: int = 0, loops: int = 8) -> list[Any]:
    """The coordination over ``loops`` tours of the rooms world with the hand-made and the learned
    passage skills as candidates (``experiments.routes.run_tours``): every attempt."""
    from experiments.routes import run_tours
    from skills.coordinator import make_coordination

    return run_tours(make_coordination(learned=True), loops, seed)


def _door_widths() -> dict[str, float]:
    from skills.route_planner import rooms_graph

    return {p.name: p.width for p in rooms_graph().doors() if p.width is not None}


def format_doors(attempts: Sequence[Any]) -> str:
    """Per door and candidate: successes / attempts and the mean time of the successes."""
    lines = ["door (width)             candidate                          success   mean time (s)"]
    widths = _door_widths()
    for context in sorted({a.context for a in attempts}):
        for variant in sorted({a.variant for a in attempts if a.context == context}):
            mine = [a for a in attempts if a.context == context and a.variant == variant]
            times = [a.duration for a in mine if a.succeeded]
            width = f" ({widths[context]:.1f} m)" if context in widths else ""
            mean = f"{sum(times) / len(times):.1f}" if times else "-"
            lines.append(f"  {context + width:24s} {variant:34s} {sum(a.succeeded for a in mine):3d}/{len(mine):<3d}"
                         f"   {mean}")
    return "\n".join(lines)


def write_doors(attempts: Sequence[Any], path: str | Path = DEFAULT_DOORS, seed: int = 0) -> Path:
    """One panel per door: each attempt's time against the route execution, by candidate (filled:
    passed, a cross: failed, at the time it took to fail)."""
    widths = _door_widths()
    contexts = sorted({a.context for a in attempts}, key=lambda c: (-widths.get(c, 0.0), c))
    skills = sorted({a.skill for a in attempts})
    colours = {skill: f"C{i}" for i, skill in enumerate(skills)}
    columns = 4
    rows = (len(contexts) + columns - 1) // columns
    figure = new_figure(1800, 420 * rows + 80)
    figure.suptitle(f"Door passing over route executions: the coordination's attempts (seed {seed})",
                    fontsize="x-large", fontweight="bold")
    grid = figure.subplots(rows, columns, squeeze=False)
    for index, context in enumerate(contexts):
        axes = grid[index // columns][index % columns]
        width = f", {widths[context]:.1f} m" if context in widths else ""
        axes.set(title=f"{context}{width}", xlabel="route execution", ylabel="time (s)")
        for skill in skills:
            mine = [a for a in attempts if a.context == context and a.skill == skill]
            series = [("passed", [a for a in mine if a.succeeded and "@" not in a.variant], "o", 22, skill),
                      ("clone", [a for a in mine if a.succeeded and "@" in a.variant], "D", 36, f"{skill}@{context}"),
                      ("failed", [a for a in mine if not a.succeeded], "x", 40, f"{skill} failed")]
            for _, points, marker, size, label in series:
                if points:
                    axes.scatter([a.execution for a in points], [a.duration for a in points], color=colours[skill],
                                 s=size, marker=marker, label=label)
        axes.set_ylim(bottom=0.0, top=max((a.duration for a in attempts if a.context == context), default=1.0) * 1.3)
        axes.set_xlim(0, max((a.execution for a in attempts), default=1) + 1)
        axes.grid(True, alpha=0.3)
        axes.legend(loc="best", fontsize="x-small")
    for index in range(len(contexts), rows * columns):
        grid[index // columns][index % columns].set_axis_off()
    return save(figure, path)


# ---- the command line ----------------------------------------------------------------------------


@dataclass(frozen=True)
class DoorsResult:
    """Every attempt of the coordination over the tours, and its seed."""

    seed: int
    attempts: tuple[Any, ...]


@dataclass(frozen=True)
class WrittenFigure:
    """A figure written, and the numbers it was drawn from."""

    figure: str
    written: Path
    result: Fig11Result | Table1Result | DoorsResult


FIGURES = {"fig11": DEFAULT_FIG11, "table1": DEFAULT_TABLE1, "doors": DEFAULT_DOORS}


def write_refinement_figure(figure: str, out: Path | None = None, runs: int = 100, seeds: int = 5,
                            say: Callable[[str], None] = print, seed: int = 0) -> WrittenFigure:
    """Compute and write ``fig11``, ``table1`` or ``doors``, saying its numbers."""
    if figure not in FIGURES:
        raise ConfigError(f"figure: {figure!r} is not one of {sorted(FIGURES)}")
    path = writable_png(out or FIGURES[figure])
    if figure == "doors":
        attempts = run_doors(seed=seed)
        say(format_doors(attempts))
        return WrittenFigure(figure, write_doors(attempts, path, seed), DoorsResult(seed, tuple(attempts)))
    result: Fig11Result | Table1Result
    if figure == "fig11":
        if runs < 1:
            raise ConfigError(f"--runs {runs}: run at least one per point")
        result = run_fig11(runs=runs)
        say(format_fig11(result.learning_rate_sweep, result.skill_count_sweep, result.temperature))
        return WrittenFigure(figure, write_fig11(result, path), result)
    if seeds < 1:
        raise ConfigError(f"--seeds {seeds}: run at least one seed")
    result = run_table1(seeds=seeds)
    say(format_table1_result(result))
    return WrittenFigure(figure, write_table1(result, path), result)


def add_refinement_figures_arguments(subparsers: Any) -> argparse.ArgumentParser:
    """``ad refinement-figures fig11|table1`` (handler: :func:`cmd_refinement_figures`)."""
    parser: argparse.ArgumentParser = subparsers.add_parser(
        "refinement-figures", help="reproduce Fig. 11 and Table 1 of Kaiser & Dillmann 1997 as PNG",
        description="fig11: trials until P(s_opt) > 0.9 against alpha and the number of skills. table1: "
                    "docking refinement per trial, in this process against a SimWorld. doors: the coordination's "
                    "door passing over 64 route executions of the rooms world, per door and candidate.")
    parser.add_argument("figure", choices=["fig11", "table1", "doors"])
    parser.add_argument("--out", type=Path, default=None, help="PNG path (default docs/img/...)")
    parser.add_argument("--runs", type=whole_number(1), default=100, help="fig11: runs per point")
    parser.add_argument("--seeds", type=whole_number(1), default=5, help="table1: seeds of the exploration noise")
    parser.add_argument("--seed", type=whole_number(0), default=0, help="doors: seed of the coordination's selections")
    add_json_argument(parser, "figure, written (the PNG's path), result (fig11: learning_rate_sweep, "
                              "skill_count_sweep, temperature, runs; table1: trials per seed, selected_sonars, "
                              "control_clusters, evaluation_clusters, demonstration_actions; doors: seed, attempts)")
    parser.set_defaults(handler=cmd_refinement_figures)
    return parser


def cmd_refinement_figures(args: argparse.Namespace) -> int:
    say = progress(args.json)
    written = write_refinement_figure(args.figure, args.out, runs=args.runs, seeds=args.seeds, say=say,
                                      seed=args.seed)
    say(f"wrote {written.written}")
    if args.json:
        print_json(written)
    return 0


def format_fig11(by_rate: Sequence[Any], by_count: Sequence[Any], temperature: float) -> str:
    lines = [f"Fig. 11 (T = {temperature:g}): mean trials until P(s_opt | C) > 0.9"]
    for n in sorted({p.skill_count for p in by_rate}):
        points = [p for p in by_rate if p.skill_count == n]
        lines.append(f"  {n} skills, alpha " + " ".join(f"{p.learning_rate:.1f}:{p.mean_trials:.0f}" for p in points)
                     + ("" if all(p.unconverged_runs == 0 for p in points) else "  (some runs unconverged)"))
    lines.append("  alpha = 1, skills " + " ".join(f"{p.skill_count}:{p.mean_trials:.0f}" for p in by_count))
    return "\n".join(lines)
