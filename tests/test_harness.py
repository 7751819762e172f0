"""ad_arch.testing.SkillHarness: a skill's hooks in this process, with the server's rules (no zenoh)."""

from __future__ import annotations

from typing import Any

import pytest
from pydantic import Field

from ad_arch import Level, Params, Skill, SkillKind, SkillState
from ad_arch.client import activation_values
from ad_arch.composition import ComplexSkill, WeightedSum
from ad_arch.contract import invalid_params_reason
from ad_arch.errors import ActivationRefused, HarnessError, InvalidParameters, MemoryError_, SkillContractError
from ad_arch.skill import Outcome, from_sensor
from ad_arch.testing import InProcessMemory, ManualClock, SkillHarness
from schemas import Message
from schemas.composition import ChildWeight, FusionDecision, FusionTiming
from schemas.control import ChildLost
from schemas.robot import BaseVelocityCommand, BumperState, Odometry, Pose2D
from skills.ticker import Ticker  # importing the module registers the ticker in this process


class DriveParams(Params):
    speed: float = Field(default=0.2, gt=0.0, le=0.5)
    stop_at: float = Field(default=1.0, gt=0.0)


class Passed(Message):
    x: float


class Drive(Skill):
    """Drives ahead until odometry says it passed ``stop_at``; the bumper fails it."""

    name = "drive"
    kind = SkillKind.SENSORIMOTOR
    params = DriveParams
    inputs = {"odometry": from_sensor("odometry", Odometry, trigger=True), "bumper": from_sensor("bumper", BumperState)}
    actuators = {"base": BaseVelocityCommand}
    outputs = {"stamp": Pose2D}
    events = {"passed": Passed}
    trigger = "odometry"

    def __init__(self) -> None:
        self.seen: list[tuple[float | None, bool | None]] = []
        self.deactivated = 0
        self.stored_at: str | None = None

    def on_activate(self, params: DriveParams) -> None:
        self.config = params
        last = self.memory.load("skills/drive/last", Pose2D)
        self.start = last.x if last is not None else 0.0

    def step(self, odometry: Odometry | None, bumper: BumperState | None) -> dict[str, Message] | None:
        self.seen.append((odometry.x if odometry else None, bumper.pressed if bumper else None))
        if odometry is None:
            return None
        if bumper is not None and bumper.pressed:
            self.fail("bumper pressed", error=odometry.x)
        elif odometry.x >= self.config.stop_at:
            self.emit("passed", Passed(x=odometry.x))
            self.succeed(error=odometry.x - self.config.stop_at, detail="there")
        self.report(progress=min(1.0, odometry.x / self.config.stop_at), detail="driving")
        return {"base": BaseVelocityCommand(v=self.config.speed, omega=0.0),
                "stamp": Pose2D(x=odometry.x, y=self.now(), theta=0.0)}

    def on_deactivate(self) -> Outcome | None:
        self.deactivated += 1
        self.memory.store("skills/drive/last", Pose2D(x=self.seen[-1][0] or 0.0, y=0.0, theta=0.0))
        return None


def odometry(x: float) -> Odometry:
    return Odometry(stamp=0.0, x=x, y=0.0, theta=0.0, v=0.0, omega=0.0)


def test_activation_parameters_are_validated_as_the_server_validates_them() -> None:
    with SkillHarness(Drive) as h:
        with pytest.raises(ActivationRefused) as refused:
            h.activate({"speed": 2.0})
        assert refused.value.skill == "drive" and "speed" in refused.value.reason
        try:
            DriveParams.model_validate({"speed": 2.0})
        except Exception as exc:  # the server's reason, word for word
            assert refused.value.reason == invalid_params_reason(Drive, exc)
        assert h.state is SkillState.IDLE and not h.reports
        with pytest.raises(ActivationRefused, match="stop_at"):
            h.activate(DriveParams.model_construct(speed=0.2, stop_at=-1.0))  # a model is checked too
        reply = h.activate(DriveParams(speed=0.3))
        assert reply.accepted and h.state is SkillState.ACTIVE and h.params == DriveParams(speed=0.3)
        assert h.reports[-1].detail == "activated by harness" and h.reports[-1].activation_id == reply.activation_id


def test_inputs_keep_their_latest_value_and_are_checked_by_name_and_type() -> None:
    with SkillHarness(Drive) as h:
        h.activate()
        h.step()
        h.step(odometry=odometry(0.1))
        h.step(bumper=BumperState(stamp=0.0, pressed=False))
        h.feed(odometry=odometry(0.2))
        h.step()
        assert h.skill.seen == [(None, None), (0.1, None), (0.1, False), (0.2, False)]
        with pytest.raises(HarnessError, match="no input 'ranges'"):
            h.step(ranges=odometry(0.3))
        with pytest.raises(HarnessError, match="takes BumperState"):
            h.feed(bumper=odometry(0.3))
    with pytest.raises(HarnessError, match="not active"):
        SkillHarness(Drive).step(odometry=odometry(0.0))


def test_outputs_commands_reports_and_events_are_captured_in_order() -> None:
    clock = ManualClock(10.0)
    with SkillHarness(Drive, clock=clock) as h:
        h.activate({"speed": 0.25, "stop_at": 0.5})
        sent = h.step(odometry=odometry(0.2))
        assert sent["base"] == BaseVelocityCommand(v=0.25, omega=0.0)
        assert clock.advance(0.1) == pytest.approx(10.1)
        h.step(odometry=odometry(0.3))
        assert [p.y for p in h.outputs["stamp"]] == [10.0, pytest.approx(10.1)]
        assert len(h.actuator_commands["base"]) == 2 and h.outputs["base"] == h.actuator_commands["base"]
        assert [(r.seq, r.state, r.progress, r.detail) for r in h.reports] == [
            (1, SkillState.ACTIVE, None, "activated by harness"),
            (2, SkillState.ACTIVE, pytest.approx(0.4), "driving"),
            (3, SkillState.ACTIVE, pytest.approx(0.6), "driving")]
        assert h.reports[2].stamp == pytest.approx(10.1) and not h.events
        clock.set(3.0)
        h.step(odometry=odometry(0.6))
        event = h.events[-1]
        assert (event.name, event.source, event.seq, event.stamp) == ("passed", "drive", 1, 3.0)
        assert event.payload == Passed(x=0.6)


def test_finish_ends_the_activation_once_the_step_returns() -> None:
    with SkillHarness(Drive) as h:
        h.activate({"stop_at": 0.5})
        sent = h.step(odometry=odometry(0.7))
        assert sent["base"].v == 0.2, "what the finishing step returned is still sent"
        assert h.finish == Outcome(SkillState.SUCCEEDED, pytest.approx(0.2), "there")
        final = h.final_report
        assert final is not None and final.final and final.state is SkillState.SUCCEEDED and final.detail == "there"
        assert h.state is SkillState.SUCCEEDED and h.skill.deactivated == 1
        assert h.deactivate() is final, "a skill that ended answers with its final report"
        with pytest.raises(HarnessError, match="not active"):
            h.step()
        h.activate()
        assert h.finish is None and h.final_report is None
        h.step(bumper=BumperState(stamp=0.0, pressed=True))
        assert h.final_report is not None and h.final_report.state is SkillState.FAILED
        h.activate()
        stopped = h.deactivate("test over")
        assert stopped.state is SkillState.IDLE and stopped.detail == "deactivated by harness: test over"


def test_a_step_that_breaks_the_contract_fails_the_activation_and_raises() -> None:
    class Loud(Drive):
        name = "loud"

        def step(self, **inputs: Any) -> dict[str, Message] | None:
            self.emit("shouted")
            return None

    with SkillHarness(Loud) as h:
        h.activate()
        with pytest.raises(SkillContractError, match="undeclared event 'shouted'"):
            h.step()
        final = h.final_report
        assert final is not None and final.state is SkillState.FAILED
        assert final.detail.startswith("step raised SkillContractError: loud emitted undeclared event 'shouted'")

    class Wrong(Drive):
        name = "wrong"

        def step(self, **inputs: Any) -> dict[str, Message] | None:
            return {"base": Pose2D(x=0.0, y=0.0, theta=0.0)}

    with SkillHarness(Wrong) as h:
        h.activate()
        with pytest.raises(SkillContractError, match="returned Pose2D for output 'base'; expected BaseVelocityCommand"):
            h.step()


def test_memory_in_process_has_the_memory_clients_semantics() -> None:
    memory = InProcessMemory(writer="tester")
    assert memory.load("skills/drive/last", Pose2D) is None and memory.record("skills/drive/last") is None
    first = memory.store("skills/drive/last", Pose2D(x=1.0, y=0.0, theta=0.0))
    assert (first.version, first.writer, first.value_schema) == (1, "tester", Pose2D.schema_name)
    with SkillHarness(Drive, memory=memory) as h:
        h.activate()
        assert h.skill.start == 1.0
        h.step(odometry=odometry(0.4))
        h.deactivate()
    record = memory.record("skills/drive/last")
    assert record is not None and record.version == 2 and record.writer == "tester" and record.value == Pose2D(
        x=0.4, y=0.0, theta=0.0)
    loaded = memory.load("skills/drive/last", Pose2D)
    assert loaded is not None and loaded is not memory.load("skills/drive/last", Pose2D), "a copy, as over the wire"
    with pytest.raises(MemoryError_, match=r"holds ad.Pose2D, not ad.Odometry"):
        memory.load("skills/drive/last", Odometry)
    gone = memory.delete("skills/drive/last")
    assert gone.deleted and memory.record("skills/drive/last") is None and memory.paths() == []
    own = SkillHarness(Drive)
    assert isinstance(own.memory, InProcessMemory) and own.memory.writer == "drive"
    own.close()


class Parent(ComplexSkill):
    name = "parent"
    kind = SkillKind.SENSORIMOTOR
    level = Level.AUTOMATIC
    actuators = {"base": BaseVelocityCommand}
    rate_hz = 10.0

    def __init__(self) -> None:
        self.stopped: list[tuple[str, SkillState]] = []

    def combination(self, actuator: str, params: Params) -> WeightedSum:
        return WeightedSum(weights=[ChildWeight(child="drive", weight=0.5)], timing=FusionTiming.CHILD_COMMAND)

    def on_activate(self, params: Params) -> None:
        self.activate("drive", DriveParams(speed=0.4))

    def step(self, **inputs: Any) -> None:
        return None

    def on_child_stopped(self, child: str, state: SkillState, detail: str) -> None:
        self.stopped.append((child, state))
        self.fail(f"{child} stopped")


def test_children_are_recorded_and_told_when_they_stop() -> None:
    with SkillHarness(Parent) as h:
        h.activate()
        child = h.children["drive"]
        assert child.params == DriveParams(speed=0.4) and child.harness is None and child.final is None
        combined = h.child_command("drive", "base", BaseVelocityCommand(v=0.4, omega=0.2))
        assert combined["base"] == BaseVelocityCommand(v=0.2, omega=0.1, sender="parent")
        assert isinstance(combined["fusion_base"], FusionDecision) and h.outputs["fusion_base"]
        h.child_stopped("drive", SkillState.FAILED, "crashed")
        assert h.skill.stopped == [("drive", SkillState.FAILED)]
        assert [e.payload for e in h.events] == [ChildLost(child="drive", state=SkillState.FAILED, detail="crashed")]
        assert h.final_report is not None and h.final_report.detail == "drive stopped"


def test_a_child_runner_runs_the_children_in_process() -> None:
    clock = ManualClock()
    children: dict[str, SkillHarness] = {}

    def run_child(parent: SkillHarness, skill: str, params: Any) -> SkillHarness:
        assert skill == "drive"
        child = SkillHarness(Drive, clock=clock, requester=parent.name)
        child.activate(params)
        child.on_output(lambda out, message: parent.child_command(skill, out, message) if out == "base" else None)
        children[skill] = child
        return child

    with SkillHarness(Parent, clock=clock, children=run_child) as h:
        h.activate()
        child = children["drive"]
        assert h.children["drive"].harness is child and child.reports[0].detail == "activated by parent"
        child.step(odometry=odometry(0.1))
        assert h.actuator_commands["base"] == [BaseVelocityCommand(v=0.2, omega=0.0, sender="parent")]
        final = h.deactivate()
        assert final.state is SkillState.IDLE and child.final_report is not None
        assert child.final_report.detail == "deactivated by parent: parent parent stopped"
        assert h.skill.stopped == [], "a child its parent released did not stop on its own"


class ActivatorParams(Params):
    child: str = "ticker"
    values: dict[str, Any] = Field(default_factory=dict)


class Activator(Skill):
    """Activates one child with a mapping of parameters, as a skill that does not import the child's model."""

    name = "activator"
    kind = SkillKind.PERCEPTIVE
    level = Level.AUTOMATIC
    params = ActivatorParams
    rate_hz = 10.0

    def on_activate(self, params: ActivatorParams) -> None:
        self.activate(params.child, params.values)

    def step(self) -> None:
        return None


def refusal_of(skill: str, values: dict[str, Any]) -> InvalidParameters:
    """What a client in this process raises for ``values`` (the ticker is registered here)."""
    with pytest.raises(InvalidParameters) as refused:
        activation_values(skill, values)
    return refused.value


def test_a_child_s_mapping_is_validated_in_process_as_the_server_s_client_validates_it() -> None:
    ran: list[str] = []

    def run_child(parent: SkillHarness, skill: str, params: Any) -> SkillHarness:
        ran.append(skill)
        child = SkillHarness(Ticker, clock=parent.clock, requester=parent.name)
        child.activate(params)
        return child

    expected = refusal_of("ticker", {"increment": 0})
    for runner in (None, run_child):
        with SkillHarness(Activator, children=runner) as h:
            with pytest.raises(ActivationRefused) as refused:
                h.activate({"values": {"increment": 0}})
            # The hook raised what the client raises over zenoh, and nothing was activated.
            assert refused.value.reason == f"on_activate raised InvalidParameters: {expected}"
            assert "increment" in refused.value.reason and not h.activations and not ran
            h.activate({"values": {"increment": 2}})
            assert h.children["ticker"].params == {"increment": 2}
            with pytest.raises(ActivationRefused, match=r"InvalidParameters: .*'ticker'.*no_such_field"):
                h.activate({"values": {"no_such_field": 1}})  # re-parameterised: the child is checked again
            assert h.children["ticker"].params == {"increment": 2} and len(h.activations) == 1
    assert ran == ["ticker"]
    with SkillHarness(Activator) as h:  # a child whose class is not loaded here validates its own
        h.activate({"child": "not_loaded_here", "values": {"anything": [1, 2]}})
        assert h.children["not_loaded_here"].params == {"anything": [1, 2]}


def test_a_registered_skill_refuses_a_mapping_as_a_client_in_this_process_does() -> None:
    with SkillHarness(Ticker) as h:
        with pytest.raises(InvalidParameters) as refused:
            h.activate({"increment": 0})
        expected = refusal_of("ticker", {"increment": 0})
        assert (refused.value.skill, refused.value.reason) == (expected.skill, expected.reason)
        assert h.state is SkillState.IDLE and not h.reports
        assert h.activate({"increment": 3}).accepted and h.params == Ticker.params(increment=3)
