"""The navigation skills' step() in-process (``SkillHarness``), and the combiner they rely on (no processes,
no zenoh)."""

from __future__ import annotations

import math

import pytest
from pydantic import ValidationError

from ad_arch import SkillState
from ad_arch.composition import Combiner, Priority, WeightedSum
from ad_arch.reflex import ReflexEvent
from ad_arch.testing import SkillHarness
from schemas.composition import ChildPriority, ChildWeight, FusionTiming, InputUse
from schemas.robot import BaseVelocityCommand, BumperState, Odometry, RangeScan
from skills.avoid_obstacles import AvoidObstacles, AvoidObstaclesParams, WhenClear
from skills.back_off import BackOff, BackOffParams
from skills.goto_goal import GotoGoal, GotoGoalParams
from skills.navigate import NavigateParams
from skills.stop_reflex import StopReflex, StopReflexParams
from skills.turn_to_goal import TurnToGoal, TurnToGoalParams

SONARS = 24


def odometry(x: float = 0.0, y: float = 0.0, theta: float = 0.0) -> Odometry:
    return Odometry(stamp=0.0, x=x, y=y, theta=theta, v=0.0, omega=0.0)


def scan(**echoes: float) -> RangeScan:
    """Every sonar at its maximum range but those named ``s<index>`` (index i at i * 15 deg, CCW)."""
    ranges = [5.0] * SONARS
    for name, reading in echoes.items():
        ranges[int(name[1:])] = reading
    return RangeScan(stamp=0.0, angle_min=0.0, angle_increment=2 * math.pi / SONARS, min_range=0.0, max_range=5.0,
                     ranges=ranges)


def test_goto_goal_turns_toward_the_goal_drives_and_succeeds_within_tolerance() -> None:
    with SkillHarness(GotoGoal) as h:
        h.activate(GotoGoalParams(x=2.0, y=0.0, tolerance=0.1))
        ahead = h.step(odometry=odometry(), bumper=None)
        assert ahead == {"base": BaseVelocityCommand(v=0.5, omega=0.0)}
        assert h.reports[-1].error == pytest.approx(2.0) and h.reports[-1].progress == 0.0
        h.step(odometry=odometry(theta=-math.pi / 2))  # the goal is now to the robot's left
        left = h.actuator_commands["base"][-1]
        assert isinstance(left, BaseVelocityCommand) and left.omega > 0.0 and left.v == pytest.approx(0.0, abs=1e-9)
        h.step(odometry=odometry(x=1.95))
        assert h.finish is not None and h.finish.state is SkillState.SUCCEEDED
        assert h.finish.error == pytest.approx(0.05)


def test_goto_goal_fails_when_blocked_and_reports_the_distance_on_deactivation() -> None:
    with SkillHarness(GotoGoal) as h:
        h.activate(GotoGoalParams(x=2.0, y=0.0))
        h.step(odometry=odometry(x=0.5), bumper=None)
        final = h.deactivate()
        assert final.final and final.state is SkillState.IDLE and final.error == pytest.approx(1.5)
        assert "not reached: 1.500 m" in final.detail
        h.activate(GotoGoalParams(x=2.0, y=0.0))
        h.step(odometry=odometry(x=0.5), bumper=BumperState(stamp=0.0, pressed=True))
        assert h.finish is not None and h.finish.state is SkillState.FAILED and "bumper is pressed" in h.finish.detail


def test_turn_to_goal_turns_the_short_way_and_succeeds_when_facing() -> None:
    with SkillHarness(TurnToGoal) as h:
        h.activate(TurnToGoalParams(x=0.0, y=-1.0))
        right = h.step(odometry=odometry())["base"]
        assert isinstance(right, BaseVelocityCommand) and right.v == 0.0 and right.omega == -1.0
        near = h.step(odometry=odometry(theta=-math.pi / 2 + 0.06))["base"]
        assert isinstance(near, BaseVelocityCommand)
        assert near.omega == pytest.approx(-0.15), "no slower than the minimum turn rate"
        h.step(odometry=odometry(theta=-math.pi / 2 + 0.01))
        assert h.finish is not None and h.finish.state is SkillState.SUCCEEDED
    with pytest.raises(ValidationError, match=r"min_turn_rate 2.0 is above max_turn_rate 1.0"):
        TurnToGoalParams(x=1.0, y=0.0, min_turn_rate=2.0)


def test_back_off_reverses_its_distance() -> None:
    with SkillHarness(BackOff) as h:
        h.activate(BackOffParams(distance=0.3, speed=0.2))
        assert h.step(odometry=odometry(x=1.0)) == {"base": BaseVelocityCommand(v=-0.2, omega=0.0)}
        h.step(odometry=odometry(x=0.75))
        assert h.finish is None
        h.step(odometry=odometry(x=0.69))
        assert h.finish is not None and h.finish.state is SkillState.SUCCEEDED


def test_avoid_obstacles_repels_from_what_is_in_the_path_only() -> None:
    def command(h: SkillHarness, ranges: RangeScan) -> BaseVelocityCommand:
        sent = h.step(ranges=ranges)["base"]
        assert isinstance(sent, BaseVelocityCommand)
        return sent

    with SkillHarness(AvoidObstacles) as h:
        h.activate(AvoidObstaclesParams())
        assert command(h, scan()) == BaseVelocityCommand(v=0.0, omega=0.0)
        assert command(h, scan(s6=0.3, s18=0.3)) == BaseVelocityCommand(v=0.0, omega=0.0), "abeam is not in the path"
        dead_ahead = command(h, scan(s0=0.25))
        assert dead_ahead == BaseVelocityCommand(v=-0.4, omega=1.0), "full strength, ties turn left"
        left_front = command(h, scan(s0=0.6, s1=0.5))
        assert left_front.omega == -1.0 and -0.4 < left_front.v < 0.0
        right_front = command(h, scan(s0=0.6, s23=0.5))
        assert right_front.omega == 1.0
        grazing = command(h, scan(s2=0.45))  # 30 deg left: 0.36 m off the axis, at the path's edge
        assert -0.05 < grazing.v < 0.0, "an edge only slows the robot"
    with SkillHarness(AvoidObstacles) as quiet:
        quiet.activate(AvoidObstaclesParams(when_clear=WhenClear.NONE))
        assert quiet.step(ranges=scan()) == {}
    with pytest.raises(ValidationError, match=r"full_distance 1.0 m must be below influence 0.8 m"):
        AvoidObstaclesParams(full_distance=1.0)


def test_stop_reflex_fires_ahead_holds_until_clear_and_follows_the_stimulus() -> None:
    with SkillHarness(StopReflex) as h:
        h.activate(StopReflexParams())
        assert h.step(ranges=scan(s0=0.5)) == {}, "not yet below the stop distance"
        assert h.step(ranges=scan(s6=0.1)) == {}, "beside the robot is not ahead"
        near = h.step(ranges=scan(s0=0.4))["base"]
        nearer = h.step(ranges=scan(s0=0.25))["base"]
        assert isinstance(near, BaseVelocityCommand) and isinstance(nearer, BaseVelocityCommand)
        assert nearer.v < near.v < 0.0 and near.omega == 0.0, "the nearer, the faster back"
        assert h.step(ranges=scan(s0=0.5)) != {}, "keeps hold below the release distance"
        assert h.step(ranges=scan(s0=0.6)) == {}
        assert [event.name for event in h.events] == ["reflex_on", "reflex_off"]
        on = h.events[0].payload
        assert isinstance(on, ReflexEvent) and on.stimulus == pytest.approx(0.4) and 0.0 < on.intensity < 1.0
    with pytest.raises(ValidationError, match="full_distance < stop_distance <= release_distance"):
        StopReflexParams(stop_distance=0.6, release_distance=0.5)


def test_navigate_params_build_the_rule_they_describe() -> None:
    summed = NavigateParams(x=1.0, y=0.0, weights=[ChildWeight(child="goto_goal", weight=1.0),
                                                   ChildWeight(child="avoid_obstacles", weight=1.0),
                                                   ChildWeight(child="avoid_obstacles", channel="omega", weight=0.5)])
    rule = summed.rule()
    assert isinstance(rule, WeightedSum) and rule.timing is FusionTiming.CHILD_COMMAND
    assert (rule.weight("avoid_obstacles", "omega"), rule.weight("avoid_obstacles", "v")) == (0.5, 1.0)
    arbitrated = NavigateParams(x=1.0, y=0.0, method="priority", timing="rate").rule()
    assert isinstance(arbitrated, Priority) and arbitrated.priority("avoid_obstacles") == 2
    with pytest.raises(ValidationError, match="on every channel is given twice"):
        NavigateParams(x=1.0, y=0.0, weights=[ChildWeight(child="goto_goal", weight=1.0)] * 2)


def test_a_combiner_selects_before_it_describes() -> None:
    rule = WeightedSum(weights=[ChildWeight(child="a", weight=1.0), ChildWeight(child="b", weight=0.5)],
                       timeout=0.3, timing=FusionTiming.CHILD_COMMAND)
    combiner = Combiner("base", BaseVelocityCommand, rule, "owner")
    assert combiner.on_child_command
    combiner.offer("a", BaseVelocityCommand(v=0.2, omega=0.1), 0.0)
    combiner.offer("b", BaseVelocityCommand(v=-0.2, omega=0.4), 0.0)
    selection = combiner.select(0.1)
    command = selection.command
    assert isinstance(command, BaseVelocityCommand) and command.sender == "owner"
    assert (command.v, command.omega) == (pytest.approx(0.1), pytest.approx(0.3))
    decision = combiner.decision(selection)
    assert [i.use for i in decision.inputs] == [InputUse.USED, InputUse.USED] and decision.stamp == 0.1
    late = combiner.select(0.35)  # both older than the timeout
    assert late.command == BaseVelocityCommand(v=0.0, omega=0.0, sender="owner") and not late.fresh
    assert "no fresh command" in combiner.decision(late).detail
    priority = Combiner("base", BaseVelocityCommand, Priority(priorities=[ChildPriority(child="a", priority=1)]), "o")
    assert not priority.on_child_command
