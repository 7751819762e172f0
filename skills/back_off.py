"""back_off: reverses the base a short distance (a fallback when the way ahead is blocked).

Sensorimotor on the base, stepped on each odometry sample; it succeeds once odometry says it
has backed ``distance`` metres from where it was activated.
"""

from __future__ import annotations

import math

from pydantic import Field

from ad_arch import Level, Params, Skill, SkillKind, from_sensor, register
from schemas.robot import BaseVelocityCommand, Odometry


class BackOffParams(Params):
    distance: float = Field(default=0.3, gt=0.0, le=2.0, description="how far to reverse, m")
    speed: float = Field(default=0.2, gt=0.0, le=0.8, description="reversing speed, m/s")


@register
class BackOff(Skill):
    name = "back_off"
    level = Level.AUTOMATIC
    kind = SkillKind.SENSORIMOTOR
    params = BackOffParams
    inputs = {"odometry": from_sensor("odometry", Odometry, trigger=True)}
    actuators = {"base": BaseVelocityCommand}
    trigger = "odometry"

    def on_activate(self, params: BackOffParams) -> None:
        self.config = params
        self.start: Odometry | None = None

    def step(self, odometry: Odometry | None) -> BaseVelocityCommand | None:
        if odometry is None:
            return None
        if self.start is None:
            self.start = odometry
        backed = math.hypot(odometry.x - self.start.x, odometry.y - self.start.y)
        if backed >= self.config.distance:
            self.succeed(error=0.0, detail=f"backed off {backed:.2f} m")
            return BaseVelocityCommand(v=0.0, omega=0.0)
        return BaseVelocityCommand(v=-self.config.speed, omega=0.0)
