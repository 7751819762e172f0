"""Required and optional children of a complex skill's combination rule: the combiner's logic
(pure, by hand-fed commands and clock values), then the approach system losing a required child."""

from __future__ import annotations

import pytest
from pydantic import ValidationError

from ad_arch.composition import Combiner, Priority, WeightedSum
from schemas.composition import ChildLossCause, ChildPriority, ChildWeight, InputUse
from schemas.robot import BaseVelocityCommand


def cmd(v: float, omega: float = 0.0) -> BaseVelocityCommand:
    return BaseVelocityCommand(v=v, omega=omega)


def weighted(**kwargs: object) -> Combiner:
    rule = WeightedSum(weights=[ChildWeight(child="a", weight=1.0),
                                ChildWeight(child="b", weight=1.0, required=bool(kwargs.pop("b_required", True))),
                                ChildWeight(child="owner", weight=1.0)], timeout=0.15, silence=0.15,
                       **kwargs)  # type: ignore[arg-type]
    return Combiner("base", BaseVelocityCommand, rule, "owner")


def test_weighted_sum_children_are_required_by_default_and_a_silent_one_halts_it() -> None:
    combiner = weighted()
    combiner.offer("a", cmd(0.2), 0.0)
    combiner.offer("b", cmd(0.1), 0.0)
    assert combiner.select(0.1).command.v == pytest.approx(0.3)
    combiner.offer("b", cmd(0.1), 0.1)
    silent = combiner.select(0.2)  # a's command is 0.2 s old, beyond the 0.15 s timeout
    assert [(loss.child, loss.cause) for loss in silent.losses] == [("a", ChildLossCause.SILENT)]
    assert silent.losses[0].reason == "a stopped responding (no command for 0.20 s)"
    assert silent.halted and silent.command.v == 0.0 and silent.uses["a"][0] is InputUse.LOST
    decision = combiner.decision(silent)
    assert "required child lost: a stopped responding" in decision.detail
    # halted for good, and the loss is reported once
    combiner.offer("a", cmd(0.2), 0.25)
    combiner.offer("b", cmd(0.1), 0.25)
    later = combiner.select(0.3)
    assert later.losses == () and later.halted and later.command.v == 0.0


def test_a_child_that_never_commanded_is_missing_not_lost_and_the_owner_is_never_lost() -> None:
    combiner = weighted()
    combiner.offer("owner", cmd(0.1), 0.0)
    selection = combiner.select(5.0)
    assert selection.losses == () and not selection.halted
    assert selection.uses["a"][0] is InputUse.MISSING and selection.uses["owner"][0] is InputUse.STALE


def test_an_optional_child_going_silent_is_only_left_out() -> None:
    combiner = weighted(b_required=False)
    combiner.offer("a", cmd(0.2), 0.0)
    combiner.offer("b", cmd(0.1), 0.0)
    combiner.offer("a", cmd(0.2), 0.2)
    selection = combiner.select(0.25)
    assert selection.losses == () and not selection.halted
    assert selection.uses["b"][0] is InputUse.STALE and selection.command.v == pytest.approx(0.2)
    assert combiner.child_stopped("b", "b failed: crashed") is None


def test_a_required_child_stopping_halts_at_once() -> None:
    combiner = weighted()
    combiner.offer("a", cmd(0.2), 0.0)
    loss = combiner.child_stopped("a", "a failed: a is not responding")
    assert loss is not None and (loss.child, loss.cause) == ("a", ChildLossCause.STOPPED)
    assert combiner.halted == "a failed: a is not responding"
    assert combiner.select(0.01).command.v == 0.0


def test_a_fallback_goes_on_alone() -> None:
    combiner = weighted(fallback="b")
    combiner.offer("a", cmd(0.2), 0.0)
    combiner.offer("b", cmd(0.1), 0.0)
    loss = combiner.child_stopped("a", "a failed")
    assert loss is not None and combiner.halted is None
    selection = combiner.select(0.05)
    assert not selection.halted and selection.command.v == pytest.approx(0.1)
    assert "going on with b alone: a lost" in combiner.decision(selection).detail


def test_a_fallback_must_be_a_child_of_the_rule() -> None:
    with pytest.raises(ValidationError, match="fallback 'c' is not a child of this rule"):
        WeightedSum(weights=[ChildWeight(child="a", weight=1.0)], fallback="c")


def priority(required: bool = False) -> Combiner:
    rule = Priority(priorities=[ChildPriority(child="avoid", priority=2),
                                ChildPriority(child="goal", priority=1, required=required)], timeout=0.15,
                    silence=0.15)
    return Combiner("base", BaseVelocityCommand, rule, "owner")


def test_priority_children_are_optional_unless_marked_and_all_gone_halts() -> None:
    combiner = priority()
    combiner.offer("avoid", cmd(-0.1), 0.0)
    combiner.offer("goal", cmd(0.3), 0.0)
    assert combiner.select(0.3).losses == ()  # both stale: arbitration sends the stop, but goes on
    assert combiner.child_stopped("avoid", "avoid failed") is None
    gone = combiner.child_stopped("goal", "goal failed")
    assert gone is not None and gone.cause is ChildLossCause.ALL_INPUTS_GONE and combiner.halted

    marked = priority(required=True)
    marked.offer("goal", cmd(0.3), 0.0)
    losses = marked.select(0.2).losses
    assert [loss.child for loss in losses] == ["goal"] and marked.halted


def test_a_required_child_running_late_is_named_before_it_is_lost() -> None:
    combiner = weighted()
    combiner.offer("a", cmd(0.2), 0.0)
    combiner.offer("b", cmd(0.1), 0.05)
    assert combiner.late(0.07) is None
    assert combiner.late(0.1) == "a late (no command for 0.10 s)"  # past half the 0.15 s timeout
    combiner.offer("a", cmd(0.2), 0.1)
    assert combiner.late(0.12) is None, "caught up"


def test_silence_defaults_to_twice_the_timeout() -> None:
    rule = WeightedSum(weights=[ChildWeight(child="a", weight=1.0)], timeout=0.3)
    assert rule.silence_limit == pytest.approx(0.6)
    combiner = Combiner("base", BaseVelocityCommand, rule, "owner")
    combiner.offer("a", cmd(0.2), 0.0)
    assert combiner.select(0.5).losses == () and combiner.select(0.61).losses[0].child == "a"
