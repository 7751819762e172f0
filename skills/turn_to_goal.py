"""turn_to_goal: turns the base on the spot until it faces a point of the odometry frame.

Sensorimotor on the base, stepped on each odometry sample; the error it reports is the heading
error (rad). It succeeds once the heading error is within ``tolerance``.
"""

from __future__ import annotations

import math

from pydantic import Field, model_validator

from ad_arch import Level, Outcome, Params, Skill, SkillKind, SkillState, from_sensor, register
from ad_arch.geometry import bearing
from schemas.robot import BaseVelocityCommand, Odometry

REPORT_PERIOD_S = 0.2
# Closer than this the bearing of the goal means nothing: the robot is on it.
AT_GOAL_M = 0.01


class TurnToGoalParams(Params):
    x: float = Field(description="goal x in the odometry frame, m")
    y: float = Field(description="goal y in the odometry frame, m")
    tolerance: float = Field(default=0.05, gt=0.0, le=0.5, description="success within this heading error, rad")
    max_turn_rate: float = Field(default=1.0, gt=0.0, le=2.0, description="rad/s")
    min_turn_rate: float = Field(default=0.15, gt=0.0, le=2.0,
                                 description="slowest turn while not facing the goal, rad/s (overcomes friction)")
    turn_gain: float = Field(default=2.0, gt=0.0, description="turn rate per radian of heading error, 1/s")

    @model_validator(mode="after")
    def _rates_in_order(self) -> TurnToGoalParams:
        if self.min_turn_rate > self.max_turn_rate:
            raise ValueError(f"min_turn_rate {self.min_turn_rate} is above max_turn_rate {self.max_turn_rate}; "
                             "lower min_turn_rate or raise max_turn_rate")
        return self


@register
class TurnToGoal(Skill):
    name = "turn_to_goal"
    level = Level.AUTOMATIC
    kind = SkillKind.SENSORIMOTOR
    params = TurnToGoalParams
    inputs = {"odometry": from_sensor("odometry", Odometry, trigger=True)}
    actuators = {"base": BaseVelocityCommand}
    trigger = "odometry"

    def on_activate(self, params: TurnToGoalParams) -> None:
        self.goal = params
        self.error: float | None = None
        self.reported_at = -math.inf

    def step(self, odometry: Odometry | None) -> BaseVelocityCommand | None:
        if odometry is None:
            return None
        goal = self.goal
        to_goal = bearing(odometry, goal.x, goal.y)
        self.error = abs(to_goal.heading_error)
        if to_goal.distance < AT_GOAL_M or self.error <= goal.tolerance:
            self.succeed(error=self.error, detail=f"facing ({goal.x:.2f}, {goal.y:.2f}) within {self.error:.3f} rad")
            return BaseVelocityCommand(v=0.0, omega=0.0)
        if self.now() - self.reported_at >= REPORT_PERIOD_S:
            self.reported_at = self.now()
            self.report(progress=max(0.0, 1.0 - self.error / math.pi), error=self.error)
        rate = min(goal.max_turn_rate, max(goal.min_turn_rate, goal.turn_gain * self.error))
        return BaseVelocityCommand(v=0.0, omega=math.copysign(rate, to_goal.heading_error))

    def on_deactivate(self) -> Outcome:
        if self.error is None:
            return Outcome(SkillState.IDLE, detail="deactivated before any odometry arrived")
        facing = self.error <= self.goal.tolerance
        return Outcome(SkillState.IDLE, error=self.error,
                       detail=f"{'facing' if facing else 'not facing'} the goal: {self.error:.3f} rad off")
