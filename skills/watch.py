"""watch: keeps the target in the image centre with pan/tilt rates learned online (Sec. 4.1, 6-7).

Sensorimotor on the turret, stepped on each centre object_center publishes; watch activates
object_center itself (data flow, Fig. 9) with a tag, and acts only on centres that carry it:
object_center's data object still holds the last centre of its previous activation. The
network maps the target's offset, divided by
half the image width (so that sigma_rbf = 0.2 is 32 px on a 320 px image), to (pan, tilt)
rates in rad/s. Reinforcement is eq. 10 of the pixel error of eq. 11, computed on the same
normalised offset: k = 4 per (half width)^2, i.e. 4 / 160^2 px^-2 at 320 px.
"""

from __future__ import annotations

import math
import uuid

import numpy as np
from pydantic import Field

from ad_arch import Level, SkillKind, from_skill, register
from ad_arch.learning.network import NetworkParams, watch_network_params
from ad_arch.learning.skill import FloatArray, LearningParams, LearningSkill, Observation
from schemas.robot import TurretVelocityCommand
from schemas.vision import ObjectCenter, TargetColour
from skills.object_center import ObjectCenterParams


class WatchParams(LearningParams):
    colour: TargetColour = TargetColour.RED
    max_rate: float = Field(default=1.5, gt=0.0, le=1.5, description="pan and tilt rate limit, rad/s")
    tag: str = Field(default="", max_length=64, description="object_center's tag (default: a fresh one)")


@register
class Watch(LearningSkill):
    name = "watch"
    level = Level.AUTOMATIC
    kind = SkillKind.SENSORIMOTOR
    params = WatchParams
    inputs = {"target": from_skill("object_center", "center", ObjectCenter, trigger=True)}
    actuators = {"turret": TurretVelocityCommand}
    trigger = "target"

    def on_activate(self, params: WatchParams) -> None:
        self.max_rate = params.max_rate
        self.tag = params.tag or uuid.uuid4().hex[:12]
        super().on_activate(params)
        self.activate("object_center", ObjectCenterParams(colour=params.colour, tag=self.tag))

    def network_params(self, seed: int) -> NetworkParams:
        return watch_network_params(seed)

    def observe(self, target: ObjectCenter | None) -> Observation | None:
        if target is None or target.tag != self.tag:
            return None
        if not target.found or target.x is None or target.y is None:
            return Observation(x=None, stamp=target.stamp)
        half_width = target.image_width / 2.0
        x = np.array([target.x, target.y]) / half_width
        return Observation(x=x, error=math.hypot(target.x, target.y), reward_error=float(np.hypot(*x)),
                           stamp=target.stamp)

    def command(self, values: FloatArray) -> TurretVelocityCommand:
        return TurretVelocityCommand(pan_rate=float(values[0]), tilt_rate=float(values[1]))

    def limits(self) -> FloatArray:
        return np.array([self.max_rate, self.max_rate])
