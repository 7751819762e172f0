"""stop_reflex: something close ahead makes the robot stop and back off, whoever drives it.

A reflex (section 2.2 of the AD paper; ``ad_arch.reflex``) on the sonar ring. The stimulus is
the nearest echo in the forward sector (m from the skin). Below ``stop_distance`` the reflex
fires: it overrides the base with a reverse speed that grows from ``min_back_off_speed`` to
``back_off_speed`` as the echo comes from ``release_distance`` down to ``full_distance``
(intensity 0 to 1), and lets go once the echo is beyond ``release_distance``. The response is
recomputed from each scan, so its intensity and duration follow the stimulus; between
``stop_distance`` and ``release_distance`` it keeps hold, so that sonar noise at the threshold
does not make it flicker.
"""

from __future__ import annotations

import math

from pydantic import Field, model_validator

from ad_arch import Level, Params, SkillKind, from_sensor, register
from ad_arch.geometry import wrap_angle
from ad_arch.reflex import Reflex
from schemas.robot import BaseVelocityCommand, RangeScan


class StopReflexParams(Params):
    stop_distance: float = Field(default=0.45, gt=0.0, le=5.0, description="fires below this, m from the skin")
    release_distance: float = Field(default=0.55, gt=0.0, le=5.0, description="lets go beyond this, m")
    full_distance: float = Field(default=0.2, ge=0.0, le=5.0, description="full intensity at or inside this, m")
    back_off_speed: float = Field(default=0.3, ge=0.0, le=0.8, description="reverse speed at full intensity, m/s")
    min_back_off_speed: float = Field(default=0.08, ge=0.0, le=0.8,
                                      description="reverse speed at the lowest intensity, m/s; 0 only stops")
    half_angle: float = Field(default=math.radians(25.0), gt=0.0, le=math.pi / 2,
                              description="half-width of the forward sector, rad")

    @model_validator(mode="after")
    def _distances_in_order(self) -> StopReflexParams:
        if not self.full_distance < self.stop_distance <= self.release_distance:
            raise ValueError(
                f"need full_distance < stop_distance <= release_distance, got {self.full_distance} m, "
                f"{self.stop_distance} m, {self.release_distance} m")
        if self.min_back_off_speed > self.back_off_speed:
            raise ValueError(f"min_back_off_speed {self.min_back_off_speed} is above back_off_speed "
                             f"{self.back_off_speed}; lower it or raise back_off_speed")
        return self


@register
class StopReflex(Reflex):
    name = "stop_reflex"
    level = Level.AUTOMATIC
    kind = SkillKind.SENSORIMOTOR
    params = StopReflexParams
    inputs = {"ranges": from_sensor("ranges", RangeScan, trigger=True)}
    overrides = {"base": BaseVelocityCommand}
    trigger = "ranges"

    def on_activate(self, params: StopReflexParams) -> None:
        self.config = params

    def respond(self, ranges: RangeScan | None) -> tuple[float, float, dict[str, BaseVelocityCommand]] | None:
        if ranges is None:
            return None
        config = self.config
        ahead = [reading for index, reading in enumerate(ranges.ranges)
                 if abs(wrap_angle(ranges.angle_min + index * ranges.angle_increment)) <= config.half_angle]
        nearest = min(ahead, default=ranges.max_range)
        if nearest >= (config.release_distance if self._engaged else config.stop_distance):
            return None
        span = config.release_distance - config.full_distance
        intensity = min(1.0, (config.release_distance - nearest) / span)
        speed = config.min_back_off_speed + (config.back_off_speed - config.min_back_off_speed) * intensity
        return nearest, intensity, {"base": BaseVelocityCommand(v=-speed, omega=0.0)}
