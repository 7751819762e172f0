"""Hang drills on the processes of compose.yaml: SIGSTOP of each process on the approach command
path mid-approach. The robot is still (ground truth) within 0.5 s of the stop, the top
activator's handle has a failed report naming the hung skill, and once it is SIGCONTed every
skill returns to idle and a new approach from the same start succeeds.

The measured figures are printed (``pytest -s``): time from the stop to the last movement of the
robot, and to the failed report."""

from __future__ import annotations

import itertools
import os
import signal
import threading
import time
from pathlib import Path

import pytest

from ad_arch.client import ActivationHandle
from ad_arch.testing import ComposeSystem
from ad_arch.wire import subscribe_typed
from schemas.control import Event, InputStale, SkillState
from schemas.robot import GroundTruth
from schemas.sim import CommandRejected, RejectionCause
from simulator.remote import SimRemote

COMPOSE = Path(__file__).resolve().parent.parent / "compose.yaml"
APPROACH = ["router", "memory", "sim", "object_center", "watch", "orientation", "approach"]
SKILLS = ["approach", "object_center", "orientation", "watch"]
STILL_WITHIN_S = 0.5
# A ground-truth step smaller than this is no movement (m, rad).
MOVE_EPS_M = 5e-4
TURN_EPS_RAD = 2e-3

pytestmark = pytest.mark.scenario


class Truth:
    """Ground-truth samples with their arrival times (monotonic)."""

    def __init__(self, system: ComposeSystem) -> None:
        self.samples: list[tuple[float, GroundTruth]] = []
        self.arrived = threading.Condition()
        self._sub = system.client.subscribe("sim/truth", self._on)

    def _on(self, key: str, value: object) -> None:
        if isinstance(value, GroundTruth):
            with self.arrived:
                self.samples.append((time.monotonic(), value))
                self.arrived.notify_all()

    def wait(self, predicate, timeout: float, what: str) -> None:  # type: ignore[no-untyped-def]
        deadline = time.monotonic() + timeout
        with self.arrived:
            while not predicate(self.samples):
                left = deadline - time.monotonic()
                assert left > 0, f"no {what} within {timeout} s"
                self.arrived.wait(left)

    def close(self) -> None:
        self._sub.undeclare()


def moved(samples: list[tuple[float, GroundTruth]], since: int, distance: float) -> bool:
    if len(samples) <= since:
        return False
    a, b = samples[since][1].robot, samples[-1][1].robot
    return bool(((b.x - a.x) ** 2 + (b.y - a.y) ** 2) ** 0.5 >= distance)


def last_movement(samples: list[tuple[float, GroundTruth]], since: float) -> float:
    """Arrival time of the last sample that still moved, after ``since``."""
    last = since
    for (_, a), (t, b) in itertools.pairwise(samples):
        if t < since:
            continue
        if (((b.robot.x - a.robot.x) ** 2 + (b.robot.y - a.robot.y) ** 2) ** 0.5 > MOVE_EPS_M
                or abs(b.robot.theta - a.robot.theta) > TURN_EPS_RAD):
            last = t
    return last - since


def last_movement_sim(samples: list[tuple[float, GroundTruth]], since: float) -> float:
    """Sim time from the sample that arrived at ``since`` (monotonic) to the last that still moved."""
    at = next(i for i, (t, _) in enumerate(samples) if t >= since)
    start, last = samples[at][1].stamp, samples[at][1].stamp
    for (_, a), (_, b) in itertools.pairwise(samples[at:]):
        if (((b.robot.x - a.robot.x) ** 2 + (b.robot.y - a.robot.y) ** 2) ** 0.5 > MOVE_EPS_M
                or abs(b.robot.theta - a.robot.theta) > TURN_EPS_RAD):
            last = b.stamp
    return last - start


def wait_idle(system: ComposeSystem, timeout: float) -> None:
    deadline = time.monotonic() + timeout
    while True:
        statuses = {s.skill: s for s in system.client.list_skills(timeout=1.0)}
        if set(SKILLS) <= set(statuses) and not any(statuses[s].state is SkillState.ACTIVE for s in SKILLS):
            return
        assert time.monotonic() < deadline, f"skills not back and idle: { {k: v.state for k, v in statuses.items()} }"
        time.sleep(0.1)  # readiness-ok: polling the statuses


@pytest.fixture(scope="module")
def system(tmp_path_factory: pytest.TempPathFactory):  # type: ignore[no-untyped-def]
    with ComposeSystem(COMPOSE, APPROACH, state_dir=tmp_path_factory.mktemp("hangs")) as running:
        yield running


def until_moving(handle: ActivationHandle, truth: Truth) -> None:
    """Once the approach has reported, until the robot has moved 0.15 m (ground truth)."""
    handle.next_report(timeout=10)
    start = len(truth.samples)
    truth.wait(lambda s: moved(s, start, 0.15), 30.0, "movement of 0.15 m")


@pytest.mark.parametrize("hung", ["watch", "orientation", "object_center", "approach"])
def test_a_hung_process_on_the_command_path_stops_the_robot_and_names_itself(system: ComposeSystem,
                                                                           hung: str) -> None:
    sim = SimRemote.for_client(system.client)
    wait_idle(system, 20.0)
    group = os.getpgid(system.pid(hung))  # asked now: `ad ps` is no part of the drill's timing
    sim.reset(start="approach")
    truth = Truth(system)
    handle = system.client.activate("approach")
    try:
        until_moving(handle, truth)
        try:
            os.killpg(group, signal.SIGSTOP)
            t_stop = time.monotonic()
            final = handle.wait(timeout=5.0)
            t_report = time.monotonic() - t_stop
            truth.wait(lambda s: s[-1][0] - t_stop > 1.2, 10.0, "truth 1.2 s after the stop")
        finally:
            os.killpg(group, signal.SIGCONT)
        still_wall = last_movement(truth.samples, t_stop)
        # judged in sim time: on a loaded machine the simulator may run behind real time, and the
        # robot brakes in sim time (the wall-clock figure is printed too)
        still = last_movement_sim(truth.samples, t_stop)
        print(f"\n{hung}: SIGSTOP -> robot still {still * 1000:.0f} ms (sim time; {still_wall * 1000:.0f} ms wall), "
              f"-> approach's failed report "
              f"{t_report * 1000:.0f} ms: {final.detail}")
        assert final.state is SkillState.FAILED, final
        assert hung in final.detail, final.detail
        assert still <= STILL_WITHIN_S, f"robot moved until {still:.3f} s (sim time) after {hung} was stopped"
    finally:
        truth.close()
        handle.close()
    # back from the stop: every skill idle, nothing stale sent, and the approach works again
    wait_idle(system, 20.0)
    sim.reset(start="approach")
    again = system.client.activate("approach").wait(timeout=90)
    assert again.state is SkillState.SUCCEEDED, again.detail


def test_a_hung_simulator_fails_the_approach_on_its_stale_sensors_and_applies_nothing_stale(
        system: ComposeSystem) -> None:
    """SIGSTOP of the simulator (the robot's sensor and actuator servers) mid-approach, for less than
    zenoh's lease (its session survives): approach sees its turret and bumper streams stop and
    fails naming the stale stream; once resumed, the simulator refuses the commands that waited
    for it (older than its command timeout) and the robot comes to rest instead of lurching."""
    sim = SimRemote.for_client(system.client)
    wait_idle(system, 20.0)
    group = os.getpgid(system.pid("sim"))
    sim.reset(start="approach")
    truth = Truth(system)
    stale_events: list[Event] = []
    rejected: list[CommandRejected] = []
    rejections = subscribe_typed(system.client.session, system.keys.sim_event("command_rejected"), Event,
                                 lambda key, event: rejected.append(event.payload)
                                 if isinstance(event.payload, CommandRejected) else None)
    stale = threading.Event()
    events = system.client.events("approach", lambda event: (stale_events.append(event), stale.set()),
                                  event="input_stale")
    handle = system.client.activate("approach")
    try:
        until_moving(handle, truth)
        try:
            os.killpg(group, signal.SIGSTOP)
            t_stop = time.monotonic()
            assert stale.wait(timeout=3.0), "approach did not take its sensor streams as stale"
            t_stale = time.monotonic() - t_stop
            # stopped a while longer, within the lease (the session survives): approach's last commands wait
            time.sleep(max(0.0, 0.7 - t_stale))  # readiness-ok: the length of the drill's stop
        finally:
            os.killpg(group, signal.SIGCONT)
        t_resume = time.monotonic()
        final = handle.wait(timeout=5.0)
        truth.wait(lambda s: s[-1][0] - t_resume > 1.0, 10.0, "truth 1 s after the resume")
        print(f"\nsim: SIGSTOP -> input_stale {t_stale * 1000:.0f} ms: {final.detail}; "
              f"{sum(r.cause is RejectionCause.STALE for r in rejected)} stale commands refused on resuming")
        assert final.state is SkillState.FAILED, final
        assert "stale" in final.detail and "sensors/" in final.detail, final.detail
        assert [e.payload.source for e in stale_events if isinstance(e.payload, InputStale)], stale_events
        assert any(r.cause is RejectionCause.STALE and r.sender == "approach" for r in rejected), rejected
        # after the resume: what moves is the braking of the motion the stop froze, nothing more
        resumed_at = next(i for i, (t, _) in enumerate(truth.samples) if t >= t_resume)
        still = last_movement(truth.samples, t_resume)
        a, b = truth.samples[resumed_at][1].robot, truth.samples[-1][1].robot
        drift = ((b.x - a.x) ** 2 + (b.y - a.y) ** 2) ** 0.5
        print(f"sim: after SIGCONT the robot moved {drift * 100:.1f} cm, still after {still * 1000:.0f} ms")
        assert still <= STILL_WITHIN_S and drift < 0.05, (still, drift)
    finally:
        events.close()
        rejections.undeclare()
        truth.close()
        handle.close()
    # the resumed simulator serves a new approach: it drives again
    wait_idle(system, 20.0)
    sim.reset(start="approach")
    truth = Truth(system)
    try:
        with system.client.activate("approach") as again:
            again.next_report(timeout=10)
            truth.wait(lambda s: moved(s, 0, 0.15), 30.0, "movement of 0.15 m after the resume")
    finally:
        truth.close()
