"""What a training or evaluation run needs of the system it drives, one control period at a time.

Two implementations: :class:`~experiments.training.lockstep.LockstepPipeline` drives the real
processes through the simulator's ``step`` service, and
:class:`~experiments.training.harness.InProcessPipeline` runs the same skill classes in this process
against a ``SimWorld``. In both, a step advances the simulation by one control period, every
sensor is sampled at its end, and the step returns once every active skill has acted on it.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, Protocol

from ad_arch.learning.messages import LearningStep
from ad_arch.skill import Params
from schemas.control import SkillReport
from schemas.robot import GroundTruth, Odometry
from schemas.vision import ApproachStatus, ObjectCenter

DEFAULT_CONTROL_HZ = 10.0


@dataclass
class Tick:
    """The system after one control period."""

    time: float
    learning: dict[str, LearningStep] = field(default_factory=dict)
    center: ObjectCenter | None = None
    approach: ApproachStatus | None = None
    truth: GroundTruth | None = None
    odometry: Odometry | None = None
    # Skills that ended on their own during this step (succeeded or failed), with their final report.
    finished: dict[str, SkillReport] = field(default_factory=dict)


class Pipeline(Protocol):
    @property
    def period(self) -> float:
        """Seconds of simulated time per step."""
        ...

    def reset(self, seed: int, start: str) -> None:
        """A new episode of the simulation from the named start."""
        ...

    def activate(self, skill: str, params: Params | Mapping[str, Any]) -> None: ...

    def deactivate(self, skill: str) -> SkillReport:
        """Deactivate (the final report); a skill that already ended returns its final report."""
        ...

    def step(self) -> Tick: ...

    def settle(self) -> Tick:
        """The system now, without advancing: once every active skill has acted on the latest
        samples (after an activation, the samples of the reset)."""
        ...

    def close(self) -> None: ...
