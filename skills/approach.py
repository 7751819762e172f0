"""approach: goes towards the visual target and stops in front of it (Sec. 4, Fig. 9, Fig. 14).

A complex skill made by data flow: it claims the base and the turret, then activates watch
(which activates object_center) and orientation. watch keeps the target centred with the
turret, orientation turns the body towards where the turret looks, and approach adds the
forward speed: the base command is orientation's angular velocity plus approach's own forward
speed (output addition, weights 1 on those channels), the turret command is watch's. Both go
out as soon as a child's command arrives (timing ``child_command``), so watch's and
orientation's commands do not wait for approach's own 20 Hz tick.

Distance without ground truth: the target is a ball of known radius R (0.10 m), so its
apparent radius r px gives the camera's range to its centre, ``f R / r`` with
``f = (H / 2) / tan(fovy / 2)``. r is the larger of sqrt(area / pi) and half the blob's width,
which stays right while the robot's own top hides the ball's lower part. The line of sight's
elevation (tilt minus the centre's bearing below the optical axis) turns the range into the
plan distance and the target's height; the camera's 5 cm lead on the turret axis makes it the
distance from the robot's centre. It is only measured while the ball is not cut by the image
border.

Where it stops (the goal): ``stop_distance`` (1.0 m), or farther for a target so low that the
robot's body would hide it before then: the body clears lines of sight down to
``body_clearance_deg`` (25 deg) below the horizontal, so the whole ball stays in view from
``0.05 + (camera_height - (h - R)) / tan(clearance) + 0.05`` m (the last 5 cm a margin).

Forward speed: ``max_speed * clip(error / slow_distance, -1, 1)`` with error = distance minus
goal, scaled down to 0 as the body-turret angle grows to ``align_angle`` and as the target's offset
grows to ``centre_band`` of the image width (first centre and turn, then drive), and 0 once
within ``arrive_tolerance``. Ends succeeded once within ``arrive_tolerance`` of the goal and aligned for
``arrive_hold`` s (final error: the distance error, m); failed when the target is lost for
``lost_timeout`` s, on a bumper contact, or after ``timeout`` s.

Every child is required (the weighted sums' default): if watch or orientation stops, stops
responding or sends nothing for the rule's ``timeout``, the framework stops the base and the
turret at once and approach fails naming it. object_center is no child of approach but its
``target`` feeds the forward speed: once a target has come, no new one for
``target_timeout`` s ends approach failed with ``object_center stopped responding``, rather than
driving on a stale target (it stops driving after ``target_hold``, 0.15 s). The turret and bumper
streams declare ``stale_after`` (0.5 s): if the simulator (the robot's sensor server) stops, approach
fails naming the stale stream, and its stop goes out on the base and the turret.
"""

from __future__ import annotations

import math
import uuid
from dataclasses import dataclass

from pydantic import Field

from ad_arch import Level, Outcome, Params, SkillKind, SkillState, from_sensor, from_skill, register
from ad_arch.composition import Combination, ComplexSkill, WeightedSum
from ad_arch.learning.messages import NetworkSource
from schemas.composition import ChildWeight, FusionTiming
from schemas.robot import BaseVelocityCommand, BumperState, TurretState, TurretVelocityCommand
from schemas.vision import ApproachPhase, ApproachStatus, ObjectCenter, TargetColour
from skills.orientation import OrientationParams, body_turret_angle
from skills.watch import WatchParams

CAMERA_AHEAD_OF_AXIS_M = 0.05  # the B21-like robot's optical centre leads the turret axis by this much
VIEW_MARGIN_M = 0.05
# The turret (50 Hz) and bumper (20 Hz) streams silent this long: the robot's sensor server has
# stopped, and approach fails rather than drive on where the turret and the bumper were. As long
# as the heartbeat's timeout: a loaded machine's simulator was seen silent for 0.34 s.
SENSOR_STALE_S = 0.5


class ApproachParams(Params):
    stop_distance: float = Field(default=1.0, gt=0.3, le=5.0, description="m from the robot's centre to the target's")
    target_radius: float = Field(default=0.10, gt=0.0, description="the target ball's radius, m")
    camera_fovy_deg: float = Field(default=45.0, gt=0.0, lt=180.0, description="the camera's vertical field of view")
    camera_height: float = Field(default=1.07, gt=0.0, description="m, the camera above the floor")
    body_clearance_deg: float = Field(default=25.0, gt=0.0, lt=90.0,
                                      description="steepest downward line of sight the robot's own top leaves clear")
    max_speed: float = Field(default=0.4, gt=0.0, le=0.8, description="m/s")
    slow_distance: float = Field(default=0.6, gt=0.0, description="m of distance error over which the speed ramps down")
    align_angle: float = Field(default=0.35, gt=0.0, description="rad of body-turret angle at which driving stops")
    centre_band: float = Field(default=0.25, gt=0.0, le=0.5,
                               description="fraction of the image width off centre at which driving stops")
    arrive_tolerance: float = Field(default=0.05, gt=0.0, description="m")
    arrive_hold: float = Field(default=0.5, ge=0.0, description="s at the stop distance before succeeding")
    lost_timeout: float = Field(default=2.0, gt=0.0, description="s without seeing the target before failing")
    target_hold: float = Field(default=0.15, gt=0.0,
                               description="s without a new target from object_center before the forward speed is 0")
    target_timeout: float = Field(default=0.5, gt=0.0,
                                  description="s without a new target from object_center before failing")
    child_timeout: float = Field(default=0.3, gt=0.0,
                                 description="s without a command from watch or orientation before failing")
    timeout: float = Field(default=60.0, gt=0.0, description="s before giving up")
    colour: TargetColour = TargetColour.RED
    learn: bool = Field(default=False, description="let watch and orientation go on learning while approaching")
    network: NetworkSource = Field(default=NetworkSource.REMEMBERED,
                                   description="where watch and orientation take their networks from")


@dataclass(frozen=True)
class TargetEstimate:
    distance: float  # m, plan distance from the robot's centre to the target's
    height: float  # m, of the target's centre above the floor


def estimate_target(target: ObjectCenter, turret: TurretState, params: ApproachParams) -> TargetEstimate | None:
    """Where the target is, from its apparent size; None unless it is seen clear of the image border."""
    if not target.found or target.touches_border or target.radius is None or target.y is None:
        return None
    focal = (target.image_height / 2.0) / math.tan(math.radians(params.camera_fovy_deg) / 2.0)
    radius = max(target.radius, (target.width or 0) / 2.0)
    camera_range = focal * params.target_radius / radius
    elevation = turret.tilt - math.atan(target.y / focal)
    return TargetEstimate(distance=camera_range * math.cos(elevation) + CAMERA_AHEAD_OF_AXIS_M,
                          height=params.camera_height + camera_range * math.sin(elevation))


def goal_distance(target_height: float, params: ApproachParams) -> float:
    """The stop distance, or the nearest distance from which the whole target is still in view."""
    drop = params.camera_height - (target_height - params.target_radius)
    nearest = CAMERA_AHEAD_OF_AXIS_M + drop / math.tan(math.radians(params.body_clearance_deg)) + VIEW_MARGIN_M
    return max(params.stop_distance, nearest)


@register
class Approach(ComplexSkill):
    name = "approach"
    level = Level.AUTOMATIC
    kind = SkillKind.SENSORIMOTOR
    params = ApproachParams
    inputs = {"target": from_skill("object_center", "center", ObjectCenter),
              "turret": from_sensor("turret", TurretState, stale_after=SENSOR_STALE_S),
              "bumper": from_sensor("bumper", BumperState, stale_after=SENSOR_STALE_S)}
    actuators = {"base": BaseVelocityCommand, "turret": TurretVelocityCommand}
    outputs = {"status": ApproachStatus}
    rate_hz = 20.0

    def combination(self, actuator: str, params: Params) -> Combination:
        assert isinstance(params, ApproachParams)
        timeout = params.child_timeout
        if actuator == "base":
            return WeightedSum(weights=[
                ChildWeight(child="orientation", channel="omega", weight=1.0),
                ChildWeight(child="orientation", channel="v", weight=0.0),
                ChildWeight(child=self.name, channel="v", weight=1.0),
                ChildWeight(child=self.name, channel="omega", weight=0.0)], timing=FusionTiming.CHILD_COMMAND,
                timeout=timeout)
        return WeightedSum(weights=[ChildWeight(child="watch", weight=1.0)], timing=FusionTiming.CHILD_COMMAND,
                           timeout=timeout)

    def on_activate(self, params: ApproachParams) -> None:
        self.config = params
        self.started: float | None = None
        self.last_seen: float | None = None
        self.arrived_since: float | None = None
        self.error: float | None = None
        self.last_target: ObjectCenter | None = None
        self.target_since: float | None = None
        self.tag = uuid.uuid4().hex[:12]
        self.activate("watch", WatchParams(learn=params.learn, network=params.network, colour=params.colour,
                                           tag=self.tag))
        self.activate("orientation", OrientationParams(learn=params.learn, network=params.network))

    def step(self, target: ObjectCenter | None, turret: TurretState | None,
             bumper: BumperState | None) -> dict[str, BaseVelocityCommand | ApproachStatus]:
        config, now = self.config, self.now()
        self.started = now if self.started is None else self.started
        if target is not None and target.tag != self.tag:
            target = None  # left in the data object by an earlier activation
        if target is not None and target is not self.last_target:
            self.last_target, self.target_since = target, now
        target_age = now - self.target_since if self.target_since is not None else 0.0
        if target_age > config.target_timeout:
            self.fail(f"object_center stopped responding (no new target for {target_age:.2f} s)", error=self.error)
            return {"base": BaseVelocityCommand(v=0.0, omega=0.0)}
        if target_age > config.target_hold:
            target = None  # too old to drive on
        if target is not None and target.found:
            self.last_seen = now
        lost_for = now - (self.last_seen if self.last_seen is not None else self.started)
        angle = body_turret_angle(turret) if turret is not None else None
        seen = estimate_target(target, turret, config) if target is not None and turret is not None else None
        goal = goal_distance(seen.height, config) if seen is not None else None
        error = seen.distance - goal if seen is not None and goal is not None else None
        self.error = error if error is not None else self.error
        speed, phase = 0.0, ApproachPhase.CENTRING
        if lost_for > 0.0:
            phase = ApproachPhase.LOST
        elif error is not None and angle is not None:
            assert target is not None and target.x is not None
            gate = (max(0.0, 1.0 - abs(angle) / config.align_angle)
                    * max(0.0, 1.0 - abs(target.x) / (config.centre_band * target.image_width)))
            arrived = abs(error) <= config.arrive_tolerance and gate > 0.0
            if not arrived:
                speed = config.max_speed * max(-1.0, min(1.0, error / config.slow_distance)) * gate
            self.arrived_since = (self.arrived_since if self.arrived_since is not None else now) if arrived else None
            phase = ApproachPhase.ARRIVED if arrived else (ApproachPhase.DRIVING if gate > 0.0 else phase)
        self._judge(now, lost_for, bumper)
        status = ApproachStatus(stamp=now, phase=phase, distance=seen.distance if seen else None,
                                target_height=seen.height if seen else None, goal=goal, distance_error=error,
                                body_turret_angle=angle, forward_speed=speed, lost_for=lost_for)
        return {"base": BaseVelocityCommand(v=speed, omega=0.0), "status": status}

    def on_child_stopped(self, child: str, state: SkillState, detail: str) -> None:
        self.fail(f"child {child!r} stopped during the approach: {state.value} {detail}".strip())

    def _judge(self, now: float, lost_for: float, bumper: BumperState | None) -> None:
        config = self.config
        if bumper is not None and bumper.pressed:
            self.fail("bumper pressed: the robot touched something", error=self.error)
        elif lost_for > config.lost_timeout:
            self.fail(f"target lost for {lost_for:.1f} s (more than lost_timeout={config.lost_timeout:g} s)",
                      error=self.error)
        elif now - (self.started or now) > config.timeout:
            self.fail(f"timeout: not at the stop distance after {config.timeout:g} s", error=self.error)
        elif self.arrived_since is not None and now - self.arrived_since >= config.arrive_hold:
            self.succeed(error=self.error, detail=f"reached: {self.error or 0.0:+.2f} m from the goal distance")

    def on_deactivate(self) -> Outcome:
        detail = "deactivated before reaching the target"
        return Outcome(SkillState.IDLE, error=self.error, detail=detail)
