"""A toy 2-D point-robot reaching task for exercising skill refinement without a simulator.

The robot is a point p in the plane that moves by its action, p(t+1) = p(t) + u(t). The goal
is the disc of radius ``goal_radius`` around the origin; leaving the square workspace is the
real error. Starts lie on a circle of radius ``start_radius``.

The demonstrator drives with u = -gain * p: it always gets there, but slowly (about 28 actions
from the start circle with the default gain), so a skill learned from it does not reach the
goal within a budget of 25 actions. Refinement must find faster actions by exploration, and
must extend t_s and e_s where the demonstration's regions were too small: the demonstrations
only cover starts between -30 and +30 degrees, while the task starts anywhere between -45 and
+45 degrees.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from ad_arch.refinement.arrays import FloatArray, as_vector
from ad_arch.refinement.region_list import error_regions_from_demonstrations, termination_regions_from_demonstrations
from ad_arch.refinement.skill_model import RefinableSkill, SkillIdentity
from ad_arch.refinement.srv import (
    ScriptedTeacher,
    TerminationCause,
    apply_skill,
    demonstration_reinforcement,
    exploration_width_from_demonstration,
)
from ad_arch.refinement.tdrbf import ClusteringConfig, Demonstration, TimeDelayRBFNetwork


@dataclass(frozen=True)
class PointReachingTask:
    goal_radius: float = 0.2
    workspace_half_size: float = 2.0
    start_radius: float = 1.5
    start_angle_range_deg: tuple[float, float] = (-45.0, 45.0)
    demonstration_angles_deg: tuple[float, ...] = (-30.0, 0.0, 30.0)
    demonstrator_gain: float = 0.08
    discount: float = 0.95

    def __post_init__(self) -> None:
        if not 0.0 < self.goal_radius < self.start_radius < self.workspace_half_size:
            raise ValueError(
                "goal_radius, start_radius, workspace_half_size: need 0 < goal_radius < start_radius < "
                f"workspace_half_size, got {self.goal_radius}, {self.start_radius}, {self.workspace_half_size}"
            )
        if not 0.0 < self.demonstrator_gain < 1.0:
            raise ValueError(f"demonstrator_gain: must lie in (0, 1) to converge, got {self.demonstrator_gain}")

    def is_goal(self, state: FloatArray) -> bool:
        return float(np.linalg.norm(state)) < self.goal_radius

    def is_error(self, state: FloatArray) -> bool:
        return bool(np.any(np.abs(state) > self.workspace_half_size))

    def start(self, angle_deg: float) -> FloatArray:
        angle = np.deg2rad(angle_deg)
        start: FloatArray = self.start_radius * np.array([np.cos(angle), np.sin(angle)])
        return start

    def demonstrate(self, angle_deg: float) -> tuple[FloatArray, FloatArray]:
        """The demonstrator's states x(0..T+1) and actions u(0..T) from one start."""
        states = [self.start(angle_deg)]
        actions: list[FloatArray] = []
        while not self.is_goal(states[-1]):
            actions.append(-self.demonstrator_gain * states[-1])
            states.append(states[-1] + actions[-1])
        return np.stack(states), np.stack(actions)

    def teacher(self) -> ScriptedTeacher:
        """Ground-truth feedback; the teacher stops the robot in a goal or a real error state."""
        return ScriptedTeacher(
            is_goal=self.is_goal,
            is_error=self.is_error,
            should_abort=lambda state: self.is_goal(state) or self.is_error(state),
        )


class PointRobotEnvironment:
    """The task's dynamics; each reset starts at a random angle, or at ``fixed_start_deg``."""

    def __init__(self, task: PointReachingTask, rng: np.random.Generator, fixed_start_deg: float | None = None) -> None:
        self.task = task
        self._rng = rng
        self._fixed_start = fixed_start_deg
        self._position = task.start(0.0)

    def reset(self) -> FloatArray:
        low, high = self.task.start_angle_range_deg
        angle = self._fixed_start if self._fixed_start is not None else float(self._rng.uniform(low, high))
        self._position = self.task.start(angle)
        return self._position.copy()

    def step(self, action: npt.ArrayLike) -> FloatArray:
        self._position = self._position + as_vector(action, "action", 2)
        return self._position.copy()


CONTROL_CLUSTERING = ClusteringConfig(
    cluster_radius=0.25,
    output_tolerance=0.03,
    insertion_threshold=0.2,
    overlap_threshold=0.3,
    similar_overlap=0.6,
    hidden_delays=0,
    training_epochs=300,
)
EVALUATION_CLUSTERING = CONTROL_CLUSTERING.model_copy(update={"output_tolerance": 0.1})


def build_reaching_skill(task: PointReachingTask) -> RefinableSkill:
    """C_s, r_s, t_s and e_s from the task's demonstrations (the skill before any refinement)."""
    traces = [task.demonstrate(angle) for angle in task.demonstration_angles_deg]
    control_demos = [Demonstration(states[:-1], actions) for states, actions in traces]
    evaluation_demos = [
        Demonstration(states[:-1], demonstration_reinforcement(actions.shape[0], task.discount)[:, None])
        for states, actions in traces
    ]
    unit_scale = np.ones(2)
    return RefinableSkill(
        identity=SkillIdentity("reach", "plane"),
        control=TimeDelayRBFNetwork.from_demonstrations(control_demos, CONTROL_CLUSTERING, unit_scale),
        evaluation=TimeDelayRBFNetwork.from_demonstrations(evaluation_demos, EVALUATION_CLUSTERING, unit_scale),
        error_regions=error_regions_from_demonstrations(
            np.concatenate([states for states, _ in traces]), margin=0.1, new_region_half_width=0.2, max_growth=0.3
        ),
        termination_regions=termination_regions_from_demonstrations(
            np.stack([states[-1] for states, _ in traces]), margin=0.05, new_region_half_width=0.1, max_growth=0.1
        ),
        exploration_width=exploration_width_from_demonstration(np.concatenate([actions for _, actions in traces])),
    )


def greedy_success_rate(
    skill: RefinableSkill, task: PointReachingTask, start_angles_deg: Sequence[float], max_actions: int
) -> float:
    """Fraction of starts from which the unperturbed skill stops by its own t_s inside the real goal."""
    successes = 0
    for angle in start_angles_deg:
        environment = PointRobotEnvironment(task, np.random.default_rng(0), fixed_start_deg=angle)
        trace, cause = apply_skill(skill, environment, max_actions)
        successes += cause is TerminationCause.TERMINATION_CRITERION and task.is_goal(trace.states[-1])
    return successes / len(start_angles_deg)
