"""goto_goal: drives the base to a point of the odometry frame (the paper's gotogoal, section 3.1).

Sensorimotor on the base, stepped on each odometry sample. It turns toward the goal, drives when
roughly facing it and slows down near it. It reports its progress and its error (the distance
to the goal, m), succeeds within ``tolerance``, and, when deactivated before that, reports
whether the goal was reached and the final distance. It fails when the bumper is pressed, so
that a sequence can fall back. Positions are odometry's (where the robot started is (0, 0),
facing +x), never ground truth.
"""

from __future__ import annotations

import math

from pydantic import Field

from ad_arch import Level, Outcome, Params, Skill, SkillKind, SkillState, from_sensor, register
from ad_arch.geometry import bearing, limited
from schemas.robot import BaseVelocityCommand, BumperState, Odometry

REPORT_PERIOD_S = 0.2


class GotoGoalParams(Params):
    x: float = Field(description="goal x in the odometry frame, m")
    y: float = Field(description="goal y in the odometry frame, m")
    tolerance: float = Field(default=0.15, gt=0.0, le=2.0, description="success within this distance, m")
    max_speed: float = Field(default=0.5, gt=0.0, le=0.8, description="forward speed limit, m/s")
    max_turn_rate: float = Field(default=1.2, gt=0.0, le=2.0, description="turn rate limit, rad/s")
    speed_gain: float = Field(default=1.0, gt=0.0, description="forward speed per metre to go, 1/s")
    turn_gain: float = Field(default=2.0, gt=0.0, description="turn rate per radian of heading error, 1/s")


@register
class GotoGoal(Skill):
    name = "goto_goal"
    level = Level.AUTOMATIC
    kind = SkillKind.SENSORIMOTOR
    params = GotoGoalParams
    inputs = {"odometry": from_sensor("odometry", Odometry, trigger=True),
              "bumper": from_sensor("bumper", BumperState)}
    actuators = {"base": BaseVelocityCommand}
    trigger = "odometry"

    def on_activate(self, params: GotoGoalParams) -> None:
        self.goal = params
        self.start_distance: float | None = None
        self.distance: float | None = None
        self.reported_at = -math.inf

    def step(self, odometry: Odometry | None, bumper: BumperState | None) -> BaseVelocityCommand | None:
        if odometry is None:
            return None
        goal = self.goal
        to_goal = bearing(odometry, goal.x, goal.y)
        self.distance = to_goal.distance
        if self.start_distance is None:
            self.start_distance = max(to_goal.distance, goal.tolerance)
        if to_goal.distance <= goal.tolerance:
            self.succeed(error=to_goal.distance, detail=f"reached ({goal.x:.2f}, {goal.y:.2f}), "
                                                        f"{to_goal.distance:.3f} m from it")
            return BaseVelocityCommand(v=0.0, omega=0.0)
        if bumper is not None and bumper.pressed:
            self.fail(f"blocked: the bumper is pressed {to_goal.distance:.2f} m short of ({goal.x:.2f}, {goal.y:.2f})",
                      error=to_goal.distance)
            return BaseVelocityCommand(v=0.0, omega=0.0)
        if self.now() - self.reported_at >= REPORT_PERIOD_S:
            self.reported_at = self.now()
            self.report(progress=max(0.0, 1.0 - to_goal.distance / self.start_distance), error=to_goal.distance)
        omega = limited(goal.turn_gain * to_goal.heading_error, goal.max_turn_rate)
        # Forward only while roughly facing the goal: turning on the spot first avoids wide arcs.
        facing = max(0.0, math.cos(to_goal.heading_error)) ** 2
        v = min(goal.max_speed, goal.speed_gain * to_goal.distance) * facing
        return BaseVelocityCommand(v=v, omega=omega)

    def on_deactivate(self) -> Outcome:
        if self.distance is None:
            return Outcome(SkillState.IDLE, detail="deactivated before any odometry arrived")
        reached = self.distance <= self.goal.tolerance
        return Outcome(SkillState.IDLE, error=self.distance,
                       detail=f"goal {'reached' if reached else 'not reached'}: {self.distance:.3f} m from "
                              f"({self.goal.x:.2f}, {self.goal.y:.2f})")
