"""Tuned proportional controllers with the learning skills' names and data objects, for the benchmark.

They take the place of ``watch`` and ``orientation`` in a pipeline (not registered: they are
only run by ``InProcessPipeline(skills={...})``) and publish the same ``learning`` record, so
the same cycles measure both. Watch: pan rate ``-gain * atan(x / f)`` and tilt rate
``-gain * atan(y / f)`` (f the focal length in px), limited to the turret's 1.5 rad/s;
orientation: angular velocity ``gain * pan`` limited to 1.0 rad/s (the learning skill's limit).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import ClassVar

import numpy as np
from pydantic import Field

from ad_arch.learning.messages import LearningStep
from ad_arch.skill import Params, Skill, from_sensor, from_skill
from schemas import Message
from schemas.control import Level, SkillKind
from schemas.robot import BaseVelocityCommand, TurretState, TurretVelocityCommand
from schemas.vision import ObjectCenter
from skills.object_center import ObjectCenterParams

WATCH_GAINS = (2.0, 4.0, 6.0, 8.0, 10.0, 12.0, 15.0)  # rad/s per rad of bearing
ORIENTATION_GAINS = (1.0, 2.0, 3.0, 4.0, 6.0, 8.0, 10.0)  # rad/s per rad


class ProportionalParams(Params):
    gain: float = Field(gt=0.0)
    camera_fovy_deg: float = Field(default=45.0, gt=0.0, lt=180.0)


def _record(skill: str, stamp: float, error: float | None, action: Sequence[float]) -> LearningStep:
    # observation None means "target lost" to the cycles; otherwise it only has to be present.
    return LearningStep(skill=skill, stamp=stamp, observation=None if error is None else [error], error=error,
                        reinforcement=None, action=list(action), recommended=list(action), sigma=0.0,
                        network_size=0, learning=False)


class ProportionalWatch(Skill):
    name = "watch"
    level = Level.AUTOMATIC
    kind = SkillKind.SENSORIMOTOR
    params = ProportionalParams
    inputs = {"target": from_skill("object_center", "center", ObjectCenter, trigger=True)}
    actuators = {"turret": TurretVelocityCommand}
    outputs: ClassVar[dict[str, type[Message]]] = {"learning": LearningStep}
    trigger = "target"
    max_rate = 1.5

    def on_activate(self, params: ProportionalParams) -> None:
        self.config = params
        self.activate("object_center", ObjectCenterParams())

    def step(self, target: ObjectCenter | None) -> dict[str, Message] | None:
        if target is None:
            return None
        if not target.found or target.x is None or target.y is None:
            return {"turret": TurretVelocityCommand(pan_rate=0.0, tilt_rate=0.0),
                    "learning": _record(self.name, target.stamp, None, [0.0, 0.0])}
        focal = (target.image_height / 2.0) / math.tan(math.radians(self.config.camera_fovy_deg) / 2.0)
        rates = np.clip([-self.config.gain * math.atan(target.x / focal),
                         -self.config.gain * math.atan(target.y / focal)],
                        -self.max_rate, self.max_rate)
        record = _record(self.name, target.stamp, math.hypot(target.x, target.y), [float(r) for r in rates])
        return {"turret": TurretVelocityCommand(pan_rate=float(rates[0]), tilt_rate=float(rates[1])),
                "learning": record}


class ProportionalOrientation(Skill):
    name = "orientation"
    level = Level.AUTOMATIC
    kind = SkillKind.SENSORIMOTOR
    params = ProportionalParams
    inputs = {"turret": from_sensor("turret", TurretState, trigger=True)}
    actuators = {"base": BaseVelocityCommand}
    outputs: ClassVar[dict[str, type[Message]]] = {"learning": LearningStep}
    trigger = "turret"
    max_rate = 1.0

    def on_activate(self, params: ProportionalParams) -> None:
        self.config = params

    def step(self, turret: TurretState | None) -> dict[str, Message] | None:
        if turret is None:
            return None
        omega = float(np.clip(self.config.gain * turret.pan, -self.max_rate, self.max_rate))
        return {"base": BaseVelocityCommand(v=0.0, omega=omega),
                "learning": _record(self.name, turret.stamp, -turret.pan, [omega])}
