"""Learning watch and orientation through the real pipeline, and running approach (Sec. 7 of the paper).

- :mod:`.cycles`: the paper's learning cycles on any pipeline, and when a skill counts as learned;
- :mod:`.lockstep`: the processes, driven step by step through the simulator's lockstep mode;
- :mod:`.harness`: the same skill classes in this process against a SimWorld (for the benchmark);
- :mod:`.episodes`: one approach, with its odometry and true trajectories;
- :mod:`.cli`: ``ad train`` (``add_train_arguments``);
- :mod:`.demo`: ``run_approach_demo`` on a running system (``ad approach-demo``).
"""

from experiments.training.cli import add_train_arguments, run_train
from experiments.training.cycles import (
    NEW_START_CYCLES,
    NEW_START_PAPER_EVERY,
    ORIENTATION_RULE,
    CycleOutcome,
    CycleResult,
    CycleRule,
    evaluate_orientation,
    evaluate_watch,
    first_learned_cycle,
    new_start_schedule,
    train_orientation,
    train_watch,
    watch_rule,
)
from experiments.training.demo import add_approach_demo_arguments, run_approach_demo
from experiments.training.episodes import ApproachResult, run_approach
from experiments.training.harness import InProcessPipeline
from experiments.training.lockstep import LockstepPipeline
from experiments.training.pipeline import Pipeline, Tick

__all__ = [
    "NEW_START_CYCLES",
    "NEW_START_PAPER_EVERY",
    "ORIENTATION_RULE",
    "ApproachResult",
    "CycleOutcome",
    "CycleResult",
    "CycleRule",
    "InProcessPipeline",
    "LockstepPipeline",
    "Pipeline",
    "Tick",
    "add_approach_demo_arguments",
    "add_train_arguments",
    "evaluate_orientation",
    "evaluate_watch",
    "first_learned_cycle",
    "new_start_schedule",
    "run_approach",
    "run_approach_demo",
    "run_train",
    "train_orientation",
    "train_watch",
    "watch_rule",
]
