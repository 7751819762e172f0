"""avoid_obstacles: a repulsive base command from what the sonar ring sees in the robot's path.

Sensorimotor on the base, stepped on each range scan. The robot's path is the corridor ahead of
it as wide as it is plus a margin (``path_half_width`` each side of its forward axis). An echo
in the path closer than ``influence`` (m from the skin) repels with a strength rising from 0 at
``influence`` to 1 at ``full_distance``, and blocks the path the more the nearer it is to the
forward axis; the one blocking most sets how fast the robot backs off, up to ``max_speed``
(``v`` < 0, never > 0: it does not push the robot toward what it cannot see). An obstacle
grazing the path's edge thus only slows the robot while it turns away.
While anything is in the path within ``influence`` it turns away at ``max_turn_rate``, from the
side the echoes in the path mostly come from. Echoes outside the path count for nothing, so the
robot passes along a wall or an obstacle once it no longer heads into it.

Added to a goal-seeking command (``navigate``) this slides the robot around an obstacle's edge:
turning away at full rate as soon as the obstacle is in the path (rather than more the closer it
is) is what keeps the sum from settling in front of the obstacle, where a goal-seeking turn and
a growing repulsion would cancel out; the goal-seeking skill's turn rate must be the smaller.

With nothing in the path the command is zero, or, with ``when_clear = none``, nothing at all:
under arbitration (Priority) a zero would win over the other children.
"""

from __future__ import annotations

import enum
import math

from pydantic import Field, model_validator

from ad_arch import Level, Params, Skill, SkillKind, from_sensor, register
from schemas.robot import BaseVelocityCommand, RangeScan


class WhenClear(str, enum.Enum):
    ZERO = "zero"  # a zero command (output addition: adds nothing)
    NONE = "none"  # no command (arbitration: leaves the actuator to the others)


class AvoidObstaclesParams(Params):
    influence: float = Field(default=0.8, gt=0.0, le=5.0, description="echoes closer than this repel, m from the skin")
    full_distance: float = Field(default=0.25, ge=0.0, le=5.0, description="an echo this close repels fully, m")
    path_half_width: float = Field(default=0.4, gt=0.0, le=5.0,
                                   description="echoes this close to the forward axis are in the path, m")
    skin_radius: float = Field(default=0.26, ge=0.0, le=2.0,
                               description="the sonar ring's radius (ranges start there), m")
    max_speed: float = Field(default=0.4, gt=0.0, le=0.8, description="fastest backing off, m/s")
    max_turn_rate: float = Field(default=1.0, gt=0.0, le=2.0, description="fastest turning away, rad/s")
    # Dead ahead of a symmetric obstacle the sides cancel out: turn left then, rather than not at all.
    tie_angle: float = Field(default=math.radians(5.0), ge=0.0, le=math.pi / 2,
                             description="echoes centred this close to dead ahead turn the robot left, rad")
    when_clear: WhenClear = WhenClear.ZERO

    @model_validator(mode="after")
    def _distances_in_order(self) -> AvoidObstaclesParams:
        if self.full_distance >= self.influence:
            raise ValueError(f"full_distance {self.full_distance} m must be below influence {self.influence} m")
        return self


@register
class AvoidObstacles(Skill):
    name = "avoid_obstacles"
    level = Level.AUTOMATIC
    kind = SkillKind.SENSORIMOTOR
    params = AvoidObstaclesParams
    inputs = {"ranges": from_sensor("ranges", RangeScan, trigger=True)}
    actuators = {"base": BaseVelocityCommand}
    trigger = "ranges"

    def on_activate(self, params: AvoidObstaclesParams) -> None:
        self.config = params

    def step(self, ranges: RangeScan | None) -> BaseVelocityCommand | None:
        if ranges is None:
            return None
        config = self.config
        blocking = 0.0
        total = 0.0
        sideways = 0.0  # sum of the strengths times the sine of each echo's bearing: > 0 from the left
        span = config.influence - config.full_distance
        for index, reading in enumerate(ranges.ranges):
            angle = ranges.angle_min + index * ranges.angle_increment
            reach = reading + config.skin_radius  # from the robot's axis
            lateral = abs(reach * math.sin(angle))
            if reading >= config.influence or reach * math.cos(angle) <= 0.0 or lateral >= config.path_half_width:
                continue
            strength = min(1.0, (config.influence - reading) / span)
            blocking = max(blocking, strength * (1.0 - lateral / config.path_half_width))
            total += strength
            sideways += strength * math.sin(angle)
        if total == 0.0:
            return BaseVelocityCommand(v=0.0, omega=0.0) if config.when_clear is WhenClear.ZERO else None
        away = -1.0 if sideways / total > math.sin(config.tie_angle) else 1.0
        return BaseVelocityCommand(v=-config.max_speed * blocking, omega=away * config.max_turn_rate)
