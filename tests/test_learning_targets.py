"""Scenario: watch and orientation learned on the MuJoCo simulator meet issue 18's targets on a few
fixed seeds (the benchmark, bench/bench_learning.py, measures them over blocks of 20 seeds).

The skills' own classes run in this process (InProcessPipeline): the same cycles as the
processes in the simulator's lockstep mode, bit for bit (tests/test_approach.py checks it). Per
seed: the paper's 10 watch cycles, then the benchmark's new-start schedule, then orientation's 8
cycles with that watch greedy beside it. The reference is the proportional watch at the gain the
benchmark's sweep picks (8 rad/s per rad), from the same start. On both seeds the learning before
issue 18's second round took 5 greedy steps from the paper's start (the limit is 4).
"""

from __future__ import annotations

import pytest

from ad_arch.learning.messages import NetworkSource
from ad_arch.learning.skill import memory_key
from ad_arch.memory import MemoryClient
from experiments.training import (
    NEW_START_CYCLES,
    InProcessPipeline,
    evaluate_watch,
    first_learned_cycle,
    new_start_schedule,
    train_orientation,
    train_watch,
)
from experiments.training.baselines import ProportionalParams, ProportionalWatch

SEEDS = (121, 122)  # tuning seeds of issue 18 (not in the benchmark's blocks)
HELD_OUT = (90_000, 90_002, 90_004)  # the benchmark's held-out random starts
WATCH_BY, ORIENTATION_BY, STEPS_RATIO = 6, 4, 1.5


@pytest.fixture(scope="module")
def proportional_steps() -> int:
    with InProcessPipeline(skills={"watch": ProportionalWatch}) as pipeline:
        steps = evaluate_watch(pipeline, seed=0, params=ProportionalParams(gain=8.0)).steps_to_goal
    assert steps is not None
    return steps


@pytest.mark.parametrize("seed", SEEDS)
def test_watch_and_orientation_are_learned_and_watch_centres_new_starts_without_forgetting(
        seed: int, proportional_steps: int) -> None:
    with InProcessPipeline() as pipeline:
        memory = MemoryClient(pipeline.session, pipeline.keys, writer="test")
        learning = train_watch(pipeline, cycles=10, seed=seed)
        learned = first_learned_cycle(learning)
        assert learned is not None and learned <= WATCH_BY, [r.outcome for r in learning]
        greedy = evaluate_watch(pipeline, seed=seed)
        assert greedy.steps_to_goal is not None and greedy.steps_to_goal <= STEPS_RATIO * proportional_steps, greedy

        train_watch(pipeline, cycles=NEW_START_CYCLES, seed=seed + 10_000, start=new_start_schedule(),
                    network=NetworkSource.REMEMBERED)
        kept = evaluate_watch(pipeline, seed=seed)
        assert kept.success, kept
        for held_out in HELD_OUT:
            new = evaluate_watch(pipeline, seed=held_out, start="random")
            assert new.success, (held_out, new.trace)

        turning = train_orientation(pipeline, cycles=8, seed=seed)
        learned = first_learned_cycle(turning)
        assert learned is not None and learned <= ORIENTATION_BY, [(r.outcome, r.steps_to_reach) for r in turning]
        assert memory.record(memory_key("orientation")) is not None


def test_the_new_start_schedule_rehearses_the_paper_start() -> None:
    assert new_start_schedule(8, 4) == ["random"] * 3 + ["paper"] + ["random"] * 3 + ["paper"]
    assert new_start_schedule(3, 0) == ["random"] * 3
    with pytest.raises(ValueError, match="paper_every"):
        new_start_schedule(3, -1)
