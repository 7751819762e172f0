"""navigate: goto_goal and avoid_obstacles combined on the base (a complex skill, Fig. 8).

navigate claims the base, then activates goto_goal and avoid_obstacles, which find the base
held by their activator and leave their commands in their data objects (sections 3.2-3.3 of
the AD paper). It combines them by output addition (``method = weighted_sum``, weights per
child and, optionally, per channel ``v``/``omega``) or by arbitration (``priority``: the
highest priority with a fresh command wins; avoid_obstacles then sends nothing when clear).
Every decision is its data object ``fusion_base``.

The weighted sum of the children's largest commands must stay within the base's limits
(``robot_max_speed``, ``robot_max_turn_rate``: those of ``sim/ctl/info``), since the base
refuses a command beyond them; activation is refused otherwise, with the numbers.

It succeeds when goto_goal does and fails when goto_goal fails or is lost. Both children are
required by default (a weighted sum's default; in the priority rule goto_goal is marked
required): if one stops, stops responding or goes silent beyond ``timeout``, navigate stops the
base at once and fails naming it (the framework's ``required_child_lost`` event), so a hung
avoid_obstacles cannot let goto_goal drive on into an obstacle. Only with avoid_obstacles
marked ``required: false`` in the weights does navigate go on with goto_goal alone, and say so
in a report (and the framework's ``child_lost`` event).
"""

from __future__ import annotations

import difflib

from pydantic import Field, ValidationError, model_validator

from ad_arch import Level, Params, SkillKind, SkillState, register
from ad_arch.client import ActivationHandle
from ad_arch.composition import Combination, ComplexSkill, Priority, WeightedSum
from schemas.composition import ChildPriority, ChildWeight, FusionMethod, FusionTiming
from schemas.robot import BaseVelocityCommand
from skills.avoid_obstacles import AvoidObstaclesParams, WhenClear
from skills.goto_goal import GotoGoalParams

GOAL, AVOID = "goto_goal", "avoid_obstacles"
CHILDREN = (GOAL, AVOID)
CHANNELS = ("v", "omega")
# Summing floats that are exactly at a limit must not count as beyond it.
LIMIT_SLACK = 1e-9


def _default_weights() -> list[ChildWeight]:
    return [ChildWeight(child=GOAL, weight=1.0), ChildWeight(child=AVOID, weight=1.0)]


def _default_priorities() -> list[ChildPriority]:
    return [ChildPriority(child=AVOID, priority=2), ChildPriority(child=GOAL, priority=1, required=True)]


class NavigateParams(Params):
    x: float = Field(description="goal x in the odometry frame, m")
    y: float = Field(description="goal y in the odometry frame, m")
    tolerance: float = Field(default=0.15, gt=0.0, le=2.0, description="goto_goal succeeds within this, m")
    method: FusionMethod = FusionMethod.WEIGHTED_SUM
    weights: list[ChildWeight] = Field(default_factory=_default_weights, min_length=1,
                                       description="weighted_sum: weight per child (and per channel v/omega)")
    priorities: list[ChildPriority] = Field(default_factory=_default_priorities, min_length=1,
                                            description="priority: a distinct priority per child, higher wins")
    timeout: float = Field(default=0.3, gt=0.0, le=5.0, description="a child's command older than this is left out, s")
    timing: FusionTiming = Field(default=FusionTiming.CHILD_COMMAND,
                                 description="send on each child command (child_command) or only at the rate")
    max_speed: float = Field(default=0.4, gt=0.0, le=0.8, description="goto_goal's forward speed limit, m/s")
    max_turn_rate: float = Field(default=0.6, gt=0.0, le=2.0, description="goto_goal's turn rate limit, rad/s")
    avoid_speed: float = Field(default=0.4, gt=0.0, le=0.8, description="avoid_obstacles' backing-off limit, m/s")
    avoid_turn_rate: float = Field(default=1.2, gt=0.0, le=2.0, description="avoid_obstacles' turn rate limit, rad/s")
    influence: float = Field(default=0.8, gt=0.0, le=5.0, description="avoid_obstacles' reach, m from the skin")
    robot_max_speed: float = Field(default=0.8, gt=0.0, description="the base's |v| limit, m/s")
    robot_max_turn_rate: float = Field(default=2.0, gt=0.0, description="the base's |omega| limit, rad/s")

    @model_validator(mode="after")
    def _rule_is_valid(self) -> NavigateParams:
        named = [w.child for w in self.weights] if self.method is FusionMethod.WEIGHTED_SUM \
            else [p.child for p in self.priorities]
        for child in named:
            if child not in CHILDREN:
                close = difflib.get_close_matches(child, CHILDREN, n=1)
                hint = f" Did you mean {close[0]!r}?" if close else ""
                raise ValueError(f"{self.method.value} names {child!r}, which is not a child of navigate.{hint} "
                                 f"Children: {list(CHILDREN)}")
        rule = self.rule()
        if isinstance(rule, WeightedSum):
            self._check_weights(rule)
        else:
            missing = [child for child in CHILDREN if rule.priority(child) is None]
            if missing:
                raise ValueError(f"priority: no priority for {missing}; give every child of navigate "
                                 f"({list(CHILDREN)}) a distinct priority")
        return self

    def _check_weights(self, rule: WeightedSum) -> None:
        for entry in rule.weights:
            if entry.channel is not None and entry.channel not in CHANNELS:
                raise ValueError(f"weighted_sum: weight for {entry.child!r} names channel {entry.channel!r}; "
                                 f"BaseVelocityCommand has {list(CHANNELS)} (or leave channel out for both)")
        largest = {GOAL: {"v": self.max_speed, "omega": self.max_turn_rate},
                   AVOID: {"v": self.avoid_speed, "omega": self.avoid_turn_rate}}
        limits = {"v": ("robot_max_speed", self.robot_max_speed, "m/s"),
                  "omega": ("robot_max_turn_rate", self.robot_max_turn_rate, "rad/s")}
        for channel in CHANNELS:
            total = 0.0
            for child in CHILDREN:
                weight = rule.weight(child, channel)
                if weight is None:
                    raise ValueError(f"weighted_sum: no weight for {child!r} on channel {channel!r}; give it a "
                                     f"weight (0 leaves its {channel} out)")
                if weight < 0.0:
                    raise ValueError(f"weighted_sum: weight {weight:g} for {child!r} on {channel!r} is negative, "
                                     f"which turns its command around; use a weight >= 0")
                total += weight * largest[child][channel]
            field, limit, unit = limits[channel]
            if total > limit + LIMIT_SLACK:
                terms = " + ".join(f"{rule.weight(c, channel):g} x {largest[c][channel]:g}" for c in CHILDREN)
                raise ValueError(
                    f"weighted_sum: {channel} can reach {terms} = {total:g} {unit}, beyond the base's {limit:g} "
                    f"{unit} ({field}), and the base refuses such a command; lower the weights or the children's "
                    f"limits (max_speed, max_turn_rate, avoid_speed, avoid_turn_rate)")

    def rule(self) -> Combination:
        """The combination rule these parameters describe (ValueError with the reason if invalid)."""
        try:
            if self.method is FusionMethod.WEIGHTED_SUM:
                return WeightedSum(weights=self.weights, timeout=self.timeout, timing=self.timing)
            return Priority(priorities=self.priorities, timeout=self.timeout, timing=self.timing)
        except ValidationError as exc:
            reasons = "; ".join(str(error["msg"]).removeprefix("Value error, ") for error in exc.errors())
            raise ValueError(f"{self.method.value}: {reasons}") from None


@register
class Navigate(ComplexSkill):
    name = "navigate"
    level = Level.AUTOMATIC
    kind = SkillKind.SENSORIMOTOR
    params = NavigateParams
    actuators = {"base": BaseVelocityCommand}
    rate_hz = 20.0

    def combination(self, actuator: str, params: Params) -> Combination:
        assert isinstance(params, NavigateParams)
        return params.rule()

    def on_activate(self, params: NavigateParams) -> None:
        arbitrating = params.method is FusionMethod.PRIORITY
        avoid = AvoidObstaclesParams(influence=params.influence, max_speed=params.avoid_speed,
                                     max_turn_rate=params.avoid_turn_rate,
                                     when_clear=WhenClear.NONE if arbitrating else WhenClear.ZERO)
        goal = GotoGoalParams(x=params.x, y=params.y, tolerance=params.tolerance, max_speed=params.max_speed,
                              max_turn_rate=params.max_turn_rate)
        self.avoid: ActivationHandle = self.activate(AVOID, avoid)
        self.goal: ActivationHandle = self.activate(GOAL, goal)

    def step(self) -> None:
        return None

    def on_child_stopped(self, child: str, state: SkillState, detail: str) -> None:
        if child == AVOID:
            self.log.warning("avoid_obstacles stopped (%s: %s); going on with goto_goal alone", state.value, detail)
            self.report(detail=f"avoid_obstacles lost ({state.value}: {detail}); driving on goto_goal alone, "
                               "without obstacle avoidance")
            return
        error = self.goal.final.error if self.goal.final is not None else None
        if state is SkillState.SUCCEEDED:
            self.succeed(error=error, detail=f"goto_goal: {detail}")
        else:
            self.fail(f"goto_goal {state.value}: {detail}", error=error)
