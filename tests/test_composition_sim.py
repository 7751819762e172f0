"""Complex skills in the simulator: the three demonstrations, the faults, and the deliberative level.

Every part is a real process on a private router: the simulator (docking world, realtime) and the
skills. The demonstrations run as `ad demo` runs them, each with its own system. The fault tests
share one system (``robot``), set their scene through the simulator's services, and wait on
reports, events and samples, never on sleeps. Ground truth is read for the evaluation only.
"""

from __future__ import annotations

import math
import signal
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import pytest

from ad_arch.client import ActivationHandle
from ad_arch.errors import ActivationRefused, ADError, DemoFailed
from ad_arch.memory import MemoryClient
from ad_arch.processes import ManagedProcess
from ad_arch.testing import System, ad_command
from experiments.composition_demo import (
    EventLog,
    Recorder,
    run_fusion_demo,
    run_reflex_demo,
    run_sequence_demo,
    set_scene,
    start_robot,
)
from schemas import encode
from schemas.composition import FusionDecision, InputUse
from schemas.control import ChildLost, Event, SkillReport, SkillState
from schemas.robot import BaseVelocityCommand, GroundTruth, Pose2D
from schemas.sim import ClaimReleased, CommandRejected, RejectionCause, ReleaseCause, WatchdogStop
from simulator.remote import SimRemote

WAIT_S = 10.0
CRATE_AWAY = (-2.2, 2.2)  # the north-west corner: out of every path below
OPEN_START = (-2.0, -1.5, 0.0)  # facing east across the room
FAR_EAST = (4.0, 0.0)  # 4 m ahead in the odometry frame of OPEN_START: a goal that takes ~10 s
AT_REST_M = 0.003  # truth movement over 0.2 s that counts as stopped
NAVIGATION = ("goto_goal", "avoid_obstacles", "turn_to_goal", "back_off", "navigate", "sequencer")
PARENTS = ("navigate", "sequencer")


@dataclass
class Robot:
    """The shared system: the simulator and the navigation skills, restarted when a test kills one."""

    system: System
    sim: SimRemote
    processes: dict[str, ManagedProcess] = field(default_factory=dict)
    restarts: int = 0

    def kill(self, skill: str, sig: int = signal.SIGKILL) -> None:
        self.processes[skill].signal(sig)

    def ensure_running(self) -> None:
        """Restart what a test killed, and then the complex skills too. In CI, a parent's first
        activation of a child that had just come back once got no reply (cause not pinned down);
        a parent started after its children has not hit that."""
        live = set(self.system.client.live_skills())
        restarted = False
        for skill in NAVIGATION:  # children before the complex skills that use them
            process = self.processes.get(skill)
            running = process is not None and process.poll() is None
            if running and (skill in live or self._answers_status(skill)) and not (restarted and skill in PARENTS):
                continue
            restarted = True
            if process is not None:
                process.signal(signal.SIGKILL)
                process.wait(5.0)
                self.system.wait_gone(self.system.keys.alive_skill(skill))
            self.restarts += 1
            self.processes[skill] = self.system.start_skill(skill, name=f"{skill}-{self.restarts}")

    def _answers_status(self, skill: str) -> bool:
        try:
            self.system.client.status(skill)
        except ADError:
            return False
        return True

    def idle_everything(self) -> None:
        for status in self.system.client.list_skills():
            if status.state is SkillState.ACTIVE and not status.always_active:
                self.system.client.deactivate(status.skill, reason="test clean-up")


@pytest.fixture(scope="module")
def robot(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Robot]:
    with System(log_dir=tmp_path_factory.mktemp("composition")) as system:
        sim = start_robot(system, NAVIGATION)
        yield Robot(system, sim, {skill: system.processes[skill] for skill in NAVIGATION})


@pytest.fixture
def ready(robot: Robot) -> Iterator[Robot]:
    """Every navigation skill running and idle."""
    robot.ensure_running()
    robot.idle_everything()
    yield robot
    robot.idle_everything()


@pytest.fixture
def scene(ready: Robot) -> Robot:
    """... and a new episode: the robot at rest at OPEN_START, the crate out of the way."""
    set_scene(ready.sim, OPEN_START, CRATE_AWAY)
    return ready


def sim_events(system: System) -> Recorder[Event]:
    return Recorder(system.client.session, system.keys.sim_events(), Event)


def settled(system: System, timeout: float = WAIT_S) -> GroundTruth:
    """The first ground-truth sample after which the robot moved less than AT_REST_M in 0.2 s."""
    truth = Recorder(system.client.session, system.keys.sim_truth(), GroundTruth)
    try:
        earlier = truth.wait_for(lambda _: True, what="truth sample")
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            later = truth.wait_for(lambda t, after=earlier.stamp + 0.2 - 1e-9: t.stamp >= after,
                                   after=len(truth) - 1, what="truth sample")
            if math.hypot(later.robot.x - earlier.robot.x, later.robot.y - earlier.robot.y) < AT_REST_M:
                return later
            earlier = later
        raise AssertionError(f"the robot did not come to rest within {timeout} s")
    finally:
        truth.close()


def used(decision: FusionDecision, child: str) -> InputUse:
    return next(i.use for i in decision.inputs if i.child == child)


def navigating(robot: Robot, goal: tuple[float, float] = FAR_EAST,
               params: dict[str, object] | None = None) -> tuple[ActivationHandle, Recorder[FusionDecision]]:
    """navigate toward ``goal``, once both children's commands are being combined."""
    system = robot.system
    decisions = Recorder(system.client.session, system.keys.data("navigate", "fusion_base"), FusionDecision)
    handle = system.client.activate("navigate", {"x": goal[0], "y": goal[1], **(params or {})})
    decisions.wait_for(lambda d: used(d, "goto_goal") is InputUse.USED and used(d, "avoid_obstacles") is InputUse.USED,
                       what="a decision using both children")
    return handle, decisions


# ------------------------------------------------------------------ the demonstrations


@pytest.mark.scenario
def test_fusion_demo_reaches_the_goal_past_the_crate(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert run_fusion_demo(log_dir=tmp_path).ok, capsys.readouterr().out
    out = capsys.readouterr().out
    assert "navigate succeeded" in out and "avoid_obstacles' command was added" in out
    assert "bumper never pressed" in out and "fusion demo: OK" in out


@pytest.mark.scenario
def test_sequence_demo_turns_goes_and_falls_back(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert run_sequence_demo(log_dir=tmp_path).ok, capsys.readouterr().out
    out = capsys.readouterr().out
    assert "1. clear path: steps turn -> go; sequencer succeeded" in out
    assert "steps turn -> go -> fallback; sequencer failed" in out
    assert "goto_goal failed: blocked: the bumper is pressed" in out and "back_off succeeded" in out


@pytest.mark.scenario
def test_reflex_demo_stops_short_of_the_wall(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert run_reflex_demo(log_dir=tmp_path).ok, capsys.readouterr().out
    out = capsys.readouterr().out
    assert out.count("reflex_on") >= 2 and out.count("reflex_off") >= 2
    assert "while it fired: base owner goto_goal, reflex in force stop_reflex" in out
    assert "after it let go: base owner goto_goal, reflex in force None" in out
    assert "goal not reached" in out and "bumper never pressed" in out


# ------------------------------------------------------------------ refusals


def test_conflicting_activations_are_refused_naming_both_skills(scene: Robot) -> None:
    client = scene.system.client
    holder = client.activate("goto_goal", {"x": FAR_EAST[0], "y": FAR_EAST[1]})
    for other in ("turn_to_goal", "navigate"):
        with pytest.raises(ActivationRefused) as refused:
            client.activate(other, {"x": 1.0, "y": 1.0})
        assert "'goto_goal'" in str(refused.value) and repr(other) in str(refused.value), refused.value
        assert "actuator 'base'" in str(refused.value)
    assert client.status("goto_goal").state is SkillState.ACTIVE, "a refused activation leaves the holder alone"
    holder.deactivate()
    holder.close()


@pytest.mark.parametrize(("params", "expected"), [
    ({"weights": [{"child": "goto_goal", "weight": 1}, {"child": "avoid_obstacle", "weight": 1}]},
     "'avoid_obstacle', which is not a child of navigate. Did you mean 'avoid_obstacles'?"),
    ({"weights": [{"child": "goto_goal", "weight": 1}]}, "no weight for 'avoid_obstacles' on channel 'v'"),
    ({"weights": [{"child": "goto_goal", "weight": 1}, {"child": "avoid_obstacles", "weight": -1}]},
     "weight -1 for 'avoid_obstacles' on 'v' is negative"),
    ({"weights": [{"child": "goto_goal", "weight": 2}, {"child": "avoid_obstacles", "weight": 1}]},
     "v can reach 2 x 0.4 + 1 x 0.4 = 1.2 m/s, beyond the base's 0.8 m/s"),
    ({"weights": [{"child": "goto_goal", "weight": "NaN"}, {"child": "avoid_obstacles", "weight": 1}]},
     "finite number"),
    ({"weights": [{"child": "goto_goal", "weight": 1}, {"child": "avoid_obstacles", "weight": 1, "channel": "speed"}]},
     "names channel 'speed'; BaseVelocityCommand has ['v', 'omega']"),
    ({"method": "priority", "priorities": [{"child": "goto_goal", "priority": 1},
                                           {"child": "avoid_obstacles", "priority": 1}]},
     "children 'goto_goal' and 'avoid_obstacles' share priority 1; give each a distinct priority"),
    ({"method": "priority", "priorities": [{"child": "goto_goal", "priority": 1}]},
     "no priority for ['avoid_obstacles']"),
])
def test_invalid_weights_and_priorities_get_a_clear_error(ready: Robot, params: dict[str, object],
                                                          expected: str) -> None:
    with pytest.raises(ActivationRefused, match="invalid parameters for navigate") as refused:
        ready.system.client.activate("navigate", {"x": 1.0, "y": 0.0, **params})
    assert expected in str(refused.value), refused.value
    assert ready.sim.state("base").owner is None, "a refused complex skill must not keep the actuator"


def test_a_command_from_a_skill_that_does_not_hold_the_actuator_is_rejected(scene: Robot) -> None:
    system = scene.system
    events = sim_events(system)
    holder = system.client.activate("goto_goal", {"x": FAR_EAST[0], "y": FAR_EAST[1]})
    system.client.session.put(system.keys.actuator("base", "cmd"),
                              encode(BaseVelocityCommand(v=0.3, omega=0.0, sender="turn_to_goal")))
    rejected = events.wait_for(lambda e: e.name == "command_rejected" and isinstance(e.payload, CommandRejected)
                               and e.payload.sender == "turn_to_goal", what="command_rejected for turn_to_goal")
    assert isinstance(rejected.payload, CommandRejected)
    assert (rejected.payload.cause, rejected.payload.holder) == (RejectionCause.NOT_OWNER, "goto_goal")
    assert "held by 'goto_goal'" in rejected.payload.reason
    holder.deactivate()
    holder.close()
    events.close()


def test_the_sequencer_refuses_two_skills_on_one_actuator_naming_both(ready: Robot) -> None:
    steps = [{"name": "both", "skills": [{"skill": "goto_goal", "params": {"x": 1.0, "y": 0.0}},
                                         {"skill": "turn_to_goal", "params": {"x": 1.0, "y": 0.0}}],
              "on_success": "succeed"}]
    with pytest.raises(ActivationRefused) as refused:
        ready.system.client.activate("sequencer", {"steps": steps})
    message = str(refused.value)
    assert "step 'both' would run 'goto_goal' and 'turn_to_goal' at once, both on actuator 'base'" in message
    assert ready.system.client.status("goto_goal").state is not SkillState.ACTIVE


# ------------------------------------------------------------------ crashes


@pytest.mark.scenario
def test_a_child_that_crashes_while_commanding_is_dropped_within_the_timeout(scene: Robot) -> None:
    system = scene.system
    # Optional children (those of a weighted sum are required by default): navigate goes on without
    # avoid_obstacles. A timeout below the heartbeat's 0.25 s, so that the hung child ages out before
    # its activator takes it as not responding.
    handle, decisions = navigating(scene, params={"timeout": 0.15, "weights": [
        {"child": "goto_goal", "weight": 1.0, "required": False},
        {"child": "avoid_obstacles", "weight": 1.0, "required": False}]})
    lost = EventLog(system, "navigate")
    timeout = system.client.status("navigate").params["timeout"]

    # A hung child (alive, silent): its last command ages out within the rule's timeout.
    scene.kill("avoid_obstacles", signal.SIGSTOP)
    mark = len(decisions)
    stale = decisions.wait_for(lambda d: used(d, "avoid_obstacles") is InputUse.STALE, after=mark,
                               what="a decision leaving the silent child out")
    # The age the complex skill saw (its own clock): just past the timeout, at the first decision after it.
    age = next(i.age for i in stale.inputs if i.child == "avoid_obstacles")
    assert age is not None and timeout < age < timeout + 0.25, stale
    assert used(stale, "goto_goal") is InputUse.USED and stale.detail == ""
    # A crashed child (its token gone): dropped at once, and a child failure reported (if its
    # heartbeat's timeout has not already found it not responding).
    scene.kill("avoid_obstacles", signal.SIGKILL)
    event = lost.wait_for("child_lost")
    assert isinstance(event.payload, ChildLost)
    assert (event.payload.child, event.payload.state) == ("avoid_obstacles", SkillState.FAILED)
    assert "was lost" in event.payload.detail or "not responding" in event.payload.detail
    missing = decisions.wait_for(lambda d: used(d, "avoid_obstacles") is InputUse.MISSING, after=len(decisions),
                                 what="a decision showing the lost child missing")
    assert missing.result[0].channel == "v" and missing.result[0].value > 0.0, "goto_goal alone still drives"
    report = handle.next_report(WAIT_S)
    while "avoid_obstacles lost" not in report.detail:
        report = handle.next_report(WAIT_S)
    assert report.state is SkillState.ACTIVE and "without obstacle avoidance" in report.detail

    # The child that matters crashing ends navigate, which releases the base: the robot stops.
    scene.kill("goto_goal", signal.SIGKILL)
    final = handle.wait(WAIT_S)
    assert final.state is SkillState.FAILED and "goto_goal failed" in final.detail and "was lost" in final.detail
    settled(system, timeout=3.0)
    assert scene.sim.state("base").owner is None
    handle.close()
    decisions.close()
    lost.close()


@pytest.mark.scenario
def test_the_proxy_crashing_stops_the_robot(scene: Robot) -> None:
    system = scene.system
    events = sim_events(system)
    handle, decisions = navigating(scene)
    decisions.close()
    watchdog = scene.sim.info().watchdog_timeout

    # Hung (its token still alive): the simulator's watchdog stops the robot.
    scene.kill("navigate", signal.SIGSTOP)
    stop = events.wait_for(lambda e: e.name == "watchdog_stop", what="watchdog_stop")
    assert isinstance(stop.payload, WatchdogStop) and stop.payload.owner == "navigate"
    # Measured by the simulator on its own clock, so a loaded test process cannot skew it.
    assert stop.payload.last_command_age < watchdog + 0.1, stop.payload
    rest = settled(system, timeout=3.0)
    # Crashed (its token gone): the claim is dropped and the base stays stopped.
    scene.kill("navigate", signal.SIGKILL)
    released = events.wait_for(lambda e: e.name == "claim_released", what="claim_released")
    assert isinstance(released.payload, ClaimReleased)
    assert (released.payload.owner, released.payload.cause) == ("navigate", ReleaseCause.OWNER_LOST)
    assert scene.sim.state("base").owner is None
    after = settled(system)
    assert math.dist((after.robot.x, after.robot.y), (rest.robot.x, rest.robot.y)) < 0.02
    assert handle.wait(WAIT_S).state is SkillState.FAILED
    handle.close()
    events.close()


# ------------------------------------------------------------------ the deliberative level


@pytest.mark.scenario
def test_deliberative_skills_run_one_at_a_time_and_memory_outlives_a_restart(scene: Robot, tmp_path: Path) -> None:
    system = scene.system
    memory_dir = tmp_path / "memory"

    def start_memory(name: str) -> ManagedProcess:
        process = system.start(name, ad_command("memory", "--dir", str(memory_dir)))
        system.wait_alive(f"{system.keys.prefix}/alive/memory", process)
        return process

    memory = start_memory("memory")
    skills = ("deliberative_sequencer", "remember_place", "go_to_place")
    extra = [system.start_skill(skill, wait=False) for skill in skills]
    for process, skill in zip(extra, skills, strict=True):
        system.wait_alive(system.keys.alive_skill(skill), process)
    client = system.client

    with pytest.raises(ActivationRefused, match="exactly one deliberative skill per step"):
        client.activate("deliberative_sequencer", {"steps": [
            {"name": "both", "skills": [{"skill": "remember_place", "params": {"name": "home"}},
                                        {"skill": "go_to_place", "params": {"name": "home"}}],
             "on_success": "succeed"}]})
    with pytest.raises(ActivationRefused, match="exactly one deliberative skill per step"):
        client.activate("deliberative_sequencer", {"steps": [
            {"name": "drive", "skills": [{"skill": "goto_goal", "params": {"x": 1.0, "y": 0.0}}],
             "on_success": "succeed"}]})

    learned = client.activate("deliberative_sequencer", {"steps": [
        {"name": "learn", "skills": [{"skill": "remember_place", "params": {"name": "home"}}],
         "on_success": "succeed"}]}).wait(WAIT_S)
    assert learned.state is SkillState.SUCCEEDED, learned.detail
    home = settled(system)

    away = system.client.activate("goto_goal", {"x": 1.2, "y": 0.6})
    assert away.wait(30.0).state is SkillState.SUCCEEDED
    away.close()
    memory.signal(signal.SIGKILL)
    memory.wait(5.0)
    system.wait_gone(f"{system.keys.prefix}/alive/memory")
    start_memory("memory-again")
    record = MemoryClient(system.client.session, system.keys, writer="test").load("places/home", Pose2D)
    assert record is not None and math.hypot(record.x, record.y) < 0.05, record

    reports = {skill: Recorder(system.client.session, system.keys.report(skill), SkillReport)
               for skill in ("go_to_place", "remember_place")}
    back = client.activate("deliberative_sequencer", {"steps": [
        {"name": "return", "skills": [{"skill": "go_to_place", "params": {"name": "home"}}], "on_success": "again"},
        {"name": "again", "skills": [{"skill": "remember_place", "params": {"name": "home_again"}}],
         "on_success": "succeed"},
    ]}).wait(40.0)
    assert back.state is SkillState.SUCCEEDED, back.detail
    end = settled(system)
    assert math.hypot(end.robot.x - home.robot.x, end.robot.y - home.robot.y) < 0.3
    went = [r for r in reports["go_to_place"].samples if r.final]
    remembered = [r for r in reports["remember_place"].samples if not r.final and "activated" in r.detail]
    assert went and remembered and went[-1].stamp <= remembered[-1].stamp, "one deliberative skill at a time"
    for recorder in reports.values():
        recorder.close()
    again = MemoryClient(system.client.session, system.keys, writer="test").load("places/home_again", Pose2D)
    assert again is not None and math.hypot(again.x - record.x, again.y - record.y) < 0.3


def test_a_demo_that_does_not_see_what_it_shows_says_what_was_missing(robot: Robot) -> None:
    with pytest.raises(DemoFailed, match=r"no truth sample .* within 0\.1 s"):
        Recorder(robot.system.client.session, f"{robot.system.keys.prefix}/nothing", GroundTruth).wait_for(
            lambda _: True, timeout=0.1, what="truth sample")


if __name__ == "__main__":  # pragma: no cover
    sys.exit(pytest.main([__file__, "-v"]))
