"""orientation: turns the body to align it with the turret, at a rate learned online (Sec. 4.2, 6-7).

Sensorimotor on the base, stepped on each sample of the turret's encoders. The body-turret
angle is minus the pan angle (pan > 0: the turret looks left of the body, so the body must turn
left); the network maps it, divided by pi/2 rad, to the body's angular velocity in rad/s (the
base command's ``v`` stays 0). Reinforcement is eq. 10 of the angle of eq. 12 in rad, with
k = 4 rad^-2. While the body turns, watch (run beside it) keeps the target centred by turning
the turret back, which is what makes the angle fall.
"""

from __future__ import annotations

import math

import numpy as np
from pydantic import Field

from ad_arch import Level, SkillKind, from_sensor, register
from ad_arch.learning.network import NetworkParams, orientation_network_params
from ad_arch.learning.skill import FloatArray, LearningParams, LearningSkill, Observation
from schemas.robot import BaseVelocityCommand, TurretState

INPUT_SCALE_RAD = math.pi / 2.0


class OrientationParams(LearningParams):
    max_rate: float = Field(default=1.0, gt=0.0, le=2.0, description="body angular velocity limit, rad/s")


def body_turret_angle(turret: TurretState) -> float:
    """Body heading minus turret heading, in rad (eq. 12's angle)."""
    return -turret.pan


@register
class Orientation(LearningSkill):
    name = "orientation"
    level = Level.AUTOMATIC
    kind = SkillKind.SENSORIMOTOR
    params = OrientationParams
    inputs = {"turret": from_sensor("turret", TurretState, trigger=True)}
    actuators = {"base": BaseVelocityCommand}
    trigger = "turret"

    def on_activate(self, params: OrientationParams) -> None:
        self.max_rate = params.max_rate
        super().on_activate(params)

    def network_params(self, seed: int) -> NetworkParams:
        return orientation_network_params(seed)

    def observe(self, turret: TurretState | None) -> Observation | None:
        if turret is None:
            return None
        angle = body_turret_angle(turret)
        return Observation(x=np.array([angle / INPUT_SCALE_RAD]), error=angle, reward_error=angle, stamp=turret.stamp)

    def command(self, values: FloatArray) -> BaseVelocityCommand:
        return BaseVelocityCommand(v=0.0, omega=float(values[0]))

    def limits(self) -> FloatArray:
        return np.array([self.max_rate])
