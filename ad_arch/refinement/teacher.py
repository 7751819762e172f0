"""The teacher as a refinable task sees it (Kaiser & Dillmann 1997, section 3.1).

A scripted teacher watches the robot as a person would: its true pose, its speed and whether it
bumped (a :class:`TeacherView`), never what the skill senses. What is specific to a task — when
its goal is reached or an error made, when to stop the robot, how to demonstrate it, what to
advise in a new situation, how good an application was overall — is the task's
:class:`TaskJudge`; a skill module implements one for its task (docking's is
``skills.docking.DockingJudge``), and a teaching session (``experiments.teaching``) asks it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

from ad_arch.refinement.arrays import FloatArray
from schemas.robot import Pose2D


@dataclass(frozen=True)
class TeacherView:
    """What a teacher watching the robot sees: where it really is, how fast it goes, if it bumped."""

    time: float
    pose: Pose2D
    speed: float
    bumper: bool


class TaskJudge(Protocol):
    """The task-specific part of a scripted teacher."""

    def is_goal(self, view: TeacherView) -> bool: ...

    def is_error(self, view: TeacherView) -> bool: ...

    def should_abort(self, view: TeacherView) -> bool:
        """Stop the robot now (the goal is reached and it stands, or it hit something)."""
        ...

    def demonstrate(self, view: TeacherView) -> FloatArray | None:
        """The teacher's action while demonstrating; None once the demonstration is over."""
        ...

    def advise(self, view: TeacherView) -> FloatArray | None:
        """The action the teacher suggests for a new situation (step 2), or None."""
        ...

    def overall_evaluation(self, actions: int, reached_goal: bool) -> float | None:
        """r_start, the general evaluation of an application (step 10), or None."""
        ...
