"""Fault drills on the whole system from compose.yaml (local launcher, realtime simulator)."""

import contextlib
import queue
import socket
import threading
import time
from pathlib import Path

import pytest

from ad_arch.testing import ComposeSystem
from schemas.control import SkillState
from schemas.robot import GroundTruth
from simulator.remote import SimRemote

COMPOSE = Path(__file__).resolve().parent.parent / "compose.yaml"
APPROACH = ["router", "memory", "sim", "object_center", "watch", "orientation", "approach"]
SKILLS = ["approach", "object_center", "orientation", "watch"]

pytestmark = pytest.mark.scenario


def truth_samples(system):
    samples: queue.Queue = queue.Queue()
    sub = system.client.subscribe("sim/truth", lambda key, value: samples.put(value))
    return samples, sub


def wait_until_moved(samples: queue.Queue, distance: float) -> None:
    start = None
    while True:
        truth = samples.get(timeout=30)
        if not isinstance(truth, GroundTruth):
            continue
        start = start or truth
        if ((truth.robot.x - start.robot.x) ** 2 + (truth.robot.y - start.robot.y) ** 2) ** 0.5 >= distance:
            return


def next_truth(samples: queue.Queue) -> GroundTruth:
    while True:
        truth = samples.get(timeout=10)
        if isinstance(truth, GroundTruth):
            return truth


def wait_listening(port: int, timeout: float = 60.0) -> None:
    """Until the launcher has restarted the router and it accepts connections again."""
    deadline = time.monotonic() + timeout
    while True:
        try:
            socket.create_connection(("127.0.0.1", port), timeout=0.2).close()
            return
        except OSError:
            assert time.monotonic() < deadline, "router never came back"


def wait_recovered(system, skills, timeout: float) -> float:
    """Until every skill and the simulator are reachable again; returns the seconds it took."""
    start = time.monotonic()

    def sim_alive() -> bool:
        return any(r.ok is not None for r in
                   system.client.session.liveliness().get(system.keys.alive_sim(), timeout=0.2))

    while set(skills) - set(system.client.live_skills(timeout=0.2)) or not sim_alive():
        assert time.monotonic() - start < timeout, "sessions did not reconnect"
    return time.monotonic() - start


def assert_still(samples: queue.Queue, over: float = 0.5, tolerance: float = 0.01, settle: float = 0.3) -> None:
    """After ``settle`` s of sim time (the watchdog's 0.2 s and the base's deceleration), the robot
    moves less than ``tolerance`` m over ``over`` s."""
    while not samples.empty():  # what arrived before the stop says nothing about after it
        samples.get_nowait()
    stopped_at = next_truth(samples).stamp
    first = next_truth(samples)
    while first.stamp - stopped_at < settle:
        first = next_truth(samples)
    while True:
        last = samples.get(timeout=10)
        if isinstance(last, GroundTruth) and last.stamp - first.stamp >= over:
            break
    moved = ((last.robot.x - first.robot.x) ** 2 + (last.robot.y - first.robot.y) ** 2) ** 0.5
    assert moved < tolerance, f"robot moved {moved:.3f} m while it should be stopped"


def test_killing_a_skill_mid_approach_fails_it_stops_the_robot_and_it_comes_back(tmp_path):
    with ComposeSystem(COMPOSE, APPROACH, state_dir=tmp_path) as system:
        samples, sub = truth_samples(system)
        handle = system.client.activate("approach")
        handle.next_report(timeout=10)
        wait_until_moved(samples, 0.2)
        old = system.kill("watch")
        final = handle.wait(timeout=10)
        assert final.state is SkillState.FAILED and "watch" in final.detail
        assert_still(samples)
        sub.undeclare()
        system.wait_restarted("watch", old)
        SimRemote.for_client(system.client).reset(start="approach")
        again = system.client.activate("approach").wait(timeout=90)
        assert again.state is SkillState.SUCCEEDED, again.detail

        # the simulator dies and comes back: the skills carry on with it
        old_sim = system.kill("sim")
        system.wait_restarted("sim", old_sim)
        after = system.client.activate("approach").wait(timeout=90)
        assert after.state is SkillState.SUCCEEDED, after.detail


def test_router_restart_recovers_every_session_and_the_robot_stops_meanwhile(tmp_path):
    with ComposeSystem(COMPOSE, APPROACH, state_dir=tmp_path) as system:
        sim = SimRemote.for_client(system.client)
        assert sim.claim("base").granted
        streaming = threading.Event()
        streaming.set()

        def drive() -> None:
            while streaming.is_set():
                with contextlib.suppress(Exception):  # the router is down: the command goes nowhere, as on a real link
                    sim.command_base(0.2, 0.0)
                streaming.wait(0.05)  # readiness-ok: the command stream's own 20 Hz rate, not a sync
        driver = threading.Thread(target=drive)
        driver.start()
        try:
            old = system.kill("router")
        finally:
            streaming.clear()
            driver.join()
        wait_listening(system.port)
        # How fast (the 1 s) is bench/bench_recovery.py's to measure; here: that they do.
        wait_recovered(system, SKILLS, timeout=30.0)
        # Cut off from its owner, the base was stopped: by the watchdog, or by releasing the claim
        # of an owner whose liveliness vanished with the router; either way it is still now.
        state = sim.state("base")
        assert state.stopped_by_watchdog or state.owner is None, state
        samples, sub = truth_samples(system)
        assert_still(samples, settle=0.0)
        sub.undeclare()
        system.wait_restarted("router", old)
