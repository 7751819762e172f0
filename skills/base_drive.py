"""The robot's base as the actuator of a modelled skill: the action u(t) is ``(v, omega)``.

Docking and the passage skills (hand-made and learned) all drive the base this way, so the
mapping from an action to a :class:`BaseVelocityCommand` and its bounds, the robot's top
speeds from its description, live here once.
"""

from __future__ import annotations

import numpy as np

from ad_arch.refinement.arrays import FloatArray
from ad_arch.refinement.skill import bounded
from schemas import Message
from schemas.robot import BaseVelocityCommand
from schemas.robot_description import load_robot_description

_ROBOT = load_robot_description()
ACTION_BOUNDS = np.array([_ROBOT.max_linear_speed, _ROBOT.max_angular_speed])


class DrivesBase:
    """Mixin, listed before the skill's base class: ``command`` and ``limit`` for a ``(v, omega)`` action."""

    def command(self, action: FloatArray) -> Message:
        return BaseVelocityCommand(v=float(action[0]), omega=float(action[1]))

    def limit(self, action: FloatArray) -> FloatArray:
        return bounded(action, ACTION_BOUNDS)
