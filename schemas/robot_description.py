"""The robot's description as data: the dimensions and limits that skills and the simulator share.

The simulator's robot model takes these values from the same description, so a skill's limits
and sonar geometry are the simulated robot's. Descriptions ship as package data,
``schemas/data/robots/<name>.json``; ``load_robot_description(name)`` reads and validates one.

Conventions as in ``schemas.robot``: SI units, angles in radians unless a name says ``_deg``.
Sonar ``i`` points ``i * sonar_spacing`` counter-clockwise from the base's forward axis and
measures from the skin (radius ``base_radius``) outwards.
"""

from __future__ import annotations

import json
import math
from functools import cache
from importlib import resources

from pydantic import Field, model_validator

from .base import Message

ROBOT_NAMES = ("b21",)
DEFAULT_ROBOT = "b21"


class RobotDescription(Message):
    """An RWI B21-like base with a pan-tilt camera turret and a ring of sonars."""

    name: str = Field(min_length=1)
    base_radius: float = Field(gt=0.0)  # m: the skin the sonars measure from
    bumper_radius: float = Field(gt=0.0)  # m
    wheel_radius: float = Field(gt=0.0)  # m
    wheel_track: float = Field(gt=0.0)  # m between the two wheel contact points
    sonar_count: int = Field(gt=0)
    max_linear_speed: float = Field(gt=0.0)  # m/s, |v|
    max_angular_speed: float = Field(gt=0.0)  # rad/s, |omega|
    pan_min: float
    pan_max: float
    tilt_min: float
    tilt_max: float
    max_pan_rate: float = Field(gt=0.0)  # rad/s
    max_tilt_rate: float = Field(gt=0.0)  # rad/s
    sonar_max_range: float = Field(gt=0.0)  # m; also the reading when no echo returns
    camera_fovy_deg: float = Field(gt=0.0, lt=180.0)  # vertical field of view

    @model_validator(mode="after")
    def _ranges(self) -> RobotDescription:
        if not (self.pan_min < self.pan_max and self.tilt_min < self.tilt_max):
            raise ValueError(f"robot {self.name!r}: give pan_min < pan_max and tilt_min < tilt_max")
        if self.bumper_radius < self.base_radius:
            raise ValueError(f"robot {self.name!r}: the bumper ({self.bumper_radius} m) must ring the base "
                             f"({self.base_radius} m)")
        return self

    @property
    def sonar_spacing(self) -> float:
        """Angle between neighbouring sonars (rad)."""
        return 2.0 * math.pi / self.sonar_count


@cache
def load_robot_description(name: str = DEFAULT_ROBOT) -> RobotDescription:
    """The shipped description of robot ``name`` (one of ``ROBOT_NAMES``), validated."""
    if name not in ROBOT_NAMES:
        raise ValueError(f"no robot description {name!r}; the shipped ones are {', '.join(ROBOT_NAMES)}")
    text = resources.files("schemas").joinpath("data", "robots", f"{name}.json").read_text(encoding="utf-8")
    return RobotDescription.model_validate(json.loads(text))
