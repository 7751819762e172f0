"""Learning cycles of Sec. 7 of the paper, on any :class:`~experiments.training.pipeline.Pipeline`.

Watch: a cycle starts with the target at the start's position in the image (the sim's
``paper`` start puts it at (243, 82) px of 640x480, i.e. (121.5, 41) px of 320x240) and ends
when the target leaves the image (lost), or reaches the centre and stays there (done: within
``tolerance`` px for ``hold_steps`` consecutive steps), or after ``max_steps`` actions (timeout).

Orientation: a cycle starts with the body at -0.61 rad from the turret (the sim's
``orientation`` start) and watch keeping the target centred; it ends when the body is aligned
with the turret (within ``tolerance`` rad for ``hold_steps`` steps), or the target is lost, or
the angle passes ``lost_error``, or after ``max_steps``.

A cycle is a *success* when it ends done and first reached the goal within ``budget``
actions; a skill is *learned* at the first of three consecutive successes. ``steps_to_goal``
counts the actions until the goal was reached for good (the start of the final held run):
the benchmark compares it, for greedy cycles, with a tuned proportional controller.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

from ad_arch.errors import ADError
from ad_arch.learning.messages import LearningStep, NetworkSource
from ad_arch.skill import Params
from experiments.training.pipeline import Pipeline, Tick

LEARNED_STREAK = 3


class CycleOutcome(str, enum.Enum):
    DONE = "done"
    LOST = "lost"
    TIMEOUT = "timeout"


@dataclass(frozen=True)
class CycleRule:
    """When a cycle ends and when it counts as a success, in the skill's error units."""

    tolerance: float
    hold_steps: int
    max_steps: int
    budget: int
    lost_error: float | None = None

    def __post_init__(self) -> None:
        if not (math.isfinite(self.tolerance) and self.tolerance > 0.0):
            raise ValueError(f"tolerance must be finite and positive, got {self.tolerance}")
        if not 1 <= self.hold_steps <= self.max_steps:
            raise ValueError(f"need 1 <= hold_steps <= max_steps, got {self.hold_steps} and {self.max_steps}")
        if not 1 <= self.budget <= self.max_steps:
            raise ValueError(f"need 1 <= budget <= max_steps, got {self.budget} and {self.max_steps}")


def watch_rule(image_width: int = 320) -> CycleRule:
    """Centred: within 1/32 of the image width (10 px at 320 px) for 5 steps; success: first
    within it after at most 10 actions (1 s at 10 Hz; the tuned P controller needs 3)."""
    return CycleRule(tolerance=image_width / 32.0, hold_steps=5, max_steps=60, budget=10)


ORIENTATION_RULE = CycleRule(tolerance=0.03, hold_steps=5, max_steps=80, budget=30, lost_error=1.6)
"""Aligned: within 0.03 rad for 5 steps; success: first within it after at most 30 actions
(3 s at 10 Hz; the tuned P controller needs 10)."""


@dataclass(frozen=True)
class CycleResult:
    skill: str
    index: int  # 1-based
    start: str
    seed: int
    outcome: CycleOutcome
    steps: int  # actions whose result was observed
    steps_to_goal: int | None  # actions until the error entered the tolerance for good (done cycles)
    steps_to_reach: int | None  # actions until the error first entered the tolerance (done cycles)
    success: bool  # done, and first reached the goal within the budget
    mean_reinforcement: float | None
    reinforcements: tuple[float, ...]  # the cycle's reinforcements, in order (eq. 10)
    network_size: int
    errors: tuple[float | None, ...]  # per observation, from the start; None when the target was lost
    trace: tuple[tuple[float, ...], ...]  # watch: (x, y) px of the target; orientation: (angle rad,)
    truth: tuple[tuple[float, float, float], ...] = ()  # robot pose (x, y, theta) per observation


class CycleError(ADError):
    """A cycle could not be run: a skill did not answer a step, or ended on its own."""


def first_learned_cycle(results: Sequence[CycleResult], streak: int = LEARNED_STREAK) -> int | None:
    """1-based index of the first of ``streak`` consecutive successful cycles, or None."""
    run = 0
    for position, result in enumerate(results):
        run = run + 1 if result.success else 0
        if run == streak:
            return position - streak + 2
    return None


def _record(tick: Tick, skill: str) -> LearningStep:
    record = tick.learning.get(skill)
    if record is None:
        raise CycleError(f"{skill} did not act on the observation at t={tick.time:.3f} s; is it active and "
                         "are its inputs published (see its status and the simulator's rates)?")
    return record


def _result(skill: str, index: int, start: str, seed: int, outcome: CycleOutcome, records: list[LearningStep],
            trace: list[tuple[float, ...]], truth: list[tuple[float, float, float]], rule: CycleRule,
            held: int) -> CycleResult:
    done = outcome is CycleOutcome.DONE
    steps_to_goal = len(records) - held if done else None
    reached = next((k for k, r in enumerate(records) if r.error is not None and abs(r.error) <= rule.tolerance), None)
    rewards = [r.reinforcement for r in records if r.reinforcement is not None]
    return CycleResult(
        skill=skill, index=index, start=start, seed=seed, outcome=outcome, steps=len(records) - 1,
        steps_to_goal=steps_to_goal, steps_to_reach=reached if done else None,
        success=done and reached is not None and reached <= rule.budget,
        mean_reinforcement=sum(rewards) / len(rewards) if rewards else None, reinforcements=tuple(rewards),
        network_size=records[-1].network_size if records else 0,
        errors=tuple(r.error for r in records), trace=tuple(trace), truth=tuple(truth))


def _pose(tick: Tick) -> tuple[float, float, float]:
    if tick.truth is None:
        return (math.nan, math.nan, math.nan)
    robot = tick.truth.robot
    return (robot.x, robot.y, robot.theta)


def run_watch_cycle(pipeline: Pipeline, params: Params, *, index: int, seed: int, start: str,
                    rule: CycleRule) -> CycleResult:
    pipeline.reset(seed, start)
    pipeline.activate("watch", params)
    records: list[LearningStep] = []
    trace: list[tuple[float, ...]] = []
    truth: list[tuple[float, float, float]] = []
    held, outcome = 0, CycleOutcome.TIMEOUT
    try:
        for step in range(rule.max_steps + 1):
            tick = pipeline.settle() if step == 0 else pipeline.step()
            record = _record(tick, "watch")
            records.append(record)
            truth.append(_pose(tick))
            if record.observation is None or record.error is None:
                outcome = CycleOutcome.LOST
                break
            if tick.center is not None and tick.center.x is not None and tick.center.y is not None:
                trace.append((tick.center.x, tick.center.y))
            held = held + 1 if record.error <= rule.tolerance else 0
            if held >= rule.hold_steps:
                outcome = CycleOutcome.DONE
                break
    finally:
        pipeline.deactivate("watch")
    return _result("watch", index, start, seed, outcome, records, trace, truth, rule, held)


def run_orientation_cycle(pipeline: Pipeline, params: Params, watch_params: Params, *, index: int, seed: int,
                          start: str, rule: CycleRule) -> CycleResult:
    pipeline.reset(seed, start)
    pipeline.activate("watch", watch_params)
    records: list[LearningStep] = []
    trace: list[tuple[float, ...]] = []
    truth: list[tuple[float, float, float]] = []
    held, outcome = 0, CycleOutcome.TIMEOUT
    try:
        pipeline.activate("orientation", params)
        try:
            for step in range(rule.max_steps + 1):
                tick = pipeline.settle() if step == 0 else pipeline.step()
                record = _record(tick, "orientation")
                records.append(record)
                truth.append(_pose(tick))
                watch = tick.learning.get("watch")
                angle = record.error
                if angle is None or (watch is not None and watch.observation is None):
                    outcome = CycleOutcome.LOST
                    break
                trace.append((angle,))
                if rule.lost_error is not None and abs(angle) > rule.lost_error:
                    outcome = CycleOutcome.LOST
                    break
                held = held + 1 if abs(angle) <= rule.tolerance else 0
                if held >= rule.hold_steps:
                    outcome = CycleOutcome.DONE
                    break
        finally:
            pipeline.deactivate("orientation")
    finally:
        pipeline.deactivate("watch")
    return _result("orientation", index, start, seed, outcome, records, trace, truth, rule, held)


Progress = Callable[[CycleResult, int], None]


def cycle_seed(seed: int, index: int) -> int:
    """The simulator's seed for cycle ``index`` of a run with ``seed`` (random starts differ per cycle)."""
    return seed * 1000 + index


def train_cycles(run_cycle: Callable[[Params, int, int], CycleResult], make_params: Callable[[NetworkSource], Params],
                 *, cycles: int, seed: int, network: NetworkSource,
                 progress: Progress | None = None) -> list[CycleResult]:
    """``cycles`` learning cycles; the first takes its network from ``network``, the others from
    the network the previous cycle stored in long-term memory."""
    if cycles < 1:
        raise ValueError(f"cycles must be at least 1, got {cycles}")
    results = []
    for index in range(1, cycles + 1):
        source = network if index == 1 else NetworkSource.REMEMBERED
        result = run_cycle(make_params(source), index, cycle_seed(seed, index))
        results.append(result)
        if progress is not None:
            progress(result, cycles)
    return results


def _watch_params(source: NetworkSource, seed: int, learn: bool = True) -> Params:
    from skills.watch import WatchParams

    return WatchParams(learn=learn, network=source, seed=seed)


def _orientation_params(source: NetworkSource, seed: int, learn: bool = True) -> Params:
    from skills.orientation import OrientationParams

    return OrientationParams(learn=learn, network=source, seed=seed)


NEW_START_CYCLES = 40
NEW_START_PAPER_EVERY = 4


def new_start_schedule(cycles: int = NEW_START_CYCLES, paper_every: int = NEW_START_PAPER_EVERY) -> list[str]:
    """The starts of ``cycles`` cycles from random starts where every ``paper_every``-th (0: none)
    is the paper's start again, so that learning new starts rehearses the first one (without it
    the paper's start was no longer centred after the new starts in some seeds). 40 cycles by
    default: with 20 the far side of the image had too few visits (held-out starts centred in
    83 % against 91 % with 40, seeds 120-126)."""
    if paper_every < 0:
        raise ValueError(f"paper_every must be 0 (never) or positive, got {paper_every}")
    return ["paper" if paper_every and index % paper_every == 0 else "random" for index in range(1, cycles + 1)]


def train_watch(pipeline: Pipeline, *, cycles: int, seed: int, start: str | Sequence[str] = "paper",
                network: NetworkSource = NetworkSource.NEW, rule: CycleRule | None = None,
                progress: Progress | None = None) -> list[CycleResult]:
    """Watch learning cycles from ``start`` (one start for every cycle, or one per cycle: e.g.
    :func:`new_start_schedule`); a new network is seeded with ``seed``."""
    chosen = rule or watch_rule()
    starts = [start] * cycles if isinstance(start, str) else list(start)
    if len(starts) != cycles:
        raise ValueError(f"{len(starts)} starts given for {cycles} cycles")
    return train_cycles(
        lambda params, index, sim_seed: run_watch_cycle(pipeline, params, index=index, seed=sim_seed,
                                                        start=starts[index - 1], rule=chosen),
        lambda source: _watch_params(source, seed), cycles=cycles, seed=seed, network=network, progress=progress)


def train_orientation(pipeline: Pipeline, *, cycles: int, seed: int, start: str = "orientation",
                      network: NetworkSource = NetworkSource.NEW, rule: CycleRule = ORIENTATION_RULE,
                      progress: Progress | None = None) -> list[CycleResult]:
    """Orientation learning cycles from ``start``, with watch acting greedily on its remembered network."""
    watch = _watch_params(NetworkSource.REMEMBERED, seed, learn=False)
    return train_cycles(
        lambda params, index, sim_seed: run_orientation_cycle(pipeline, params, watch, index=index, seed=sim_seed,
                                                              start=start, rule=rule),
        lambda source: _orientation_params(source, seed), cycles=cycles, seed=seed, network=network,
        progress=progress)


def evaluate_watch(pipeline: Pipeline, *, seed: int, start: str = "paper", rule: CycleRule | None = None,
                   params: Params | None = None) -> CycleResult:
    """One greedy cycle (no exploration, no learning) of the remembered watch network."""
    return run_watch_cycle(pipeline, params or _watch_params(NetworkSource.REMEMBERED, seed, learn=False), index=0,
                           seed=seed, start=start, rule=rule or watch_rule())


def evaluate_orientation(pipeline: Pipeline, *, seed: int, start: str = "orientation",
                         rule: CycleRule = ORIENTATION_RULE, params: Params | None = None,
                         watch_params: Params | None = None) -> CycleResult:
    """One greedy cycle of the remembered orientation network, watch greedy beside it."""
    return run_orientation_cycle(pipeline, params or _orientation_params(NetworkSource.REMEMBERED, seed, learn=False),
                                 watch_params or _watch_params(NetworkSource.REMEMBERED, seed, learn=False), index=0,
                                 seed=seed, start=start, rule=rule)
