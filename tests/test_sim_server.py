"""The simulator process as the robot's sensor and actuator servers, driven over zenoh.

Every test starts a real router and a real ``python -m simulator`` process (``System``), waits on
its ``alive/sim`` token, and synchronises on samples, events and replies, never on sleeps.
"""

from __future__ import annotations

import math
import queue
import sys
import time
from collections.abc import Callable
from typing import Generic, TypeVar

import msgpack
import numpy as np
import pytest
import zenoh

from ad_arch.client import Client
from ad_arch.errors import RemoteError
from ad_arch.keys import KeyLayout
from ad_arch.processes import ManagedProcess
from ad_arch.testing import System
from ad_arch.wire import decode_sample_as, error_of
from schemas import Message, encode
from schemas.control import ErrorReply, Event
from schemas.robot import (
    ActuatorClaim,
    ActuatorState,
    BaseVelocityCommand,
    CameraImage,
    ClaimReply,
    GroundTruth,
    Odometry,
    RangeScan,
    SimClock,
    TurretState,
)
from schemas.sim import (
    ClaimReleased,
    CommandRejected,
    RejectionCause,
    ReleaseCause,
    Saturation,
    SimMode,
    WatchdogStop,
)
from simulator.claims import Claim, ClaimBook, decide_claim
from simulator.remote import SimRemote
from simulator.schedule import RateSchedule

M = TypeVar("M", bound=Message)

SIM = [sys.executable, "-m", "simulator"]
TIMESTEP = 0.002
WAIT_S = 5.0  # longest wait for any one sample, event or reply
# Odometry against truth after ~0.5 m: the seeded odometry errors (wheel radii, track, travel
# noise) stay well inside these; a sign or frame error would not.
ODOMETRY_POSITION_TOLERANCE = 0.03  # m
ODOMETRY_HEADING_TOLERANCE = 0.03  # rad
PIXEL_TOLERANCE = 2.0  # px between the red blob's centroid and where the target should appear
AT_REST = 0.002  # m of truth movement over 0.2 s that counts as stopped


# ------------------------------------------------------------------ helpers


class Samples(Generic[M]):
    """Decoded samples of one key expression, queued as they arrive."""

    def __init__(self, session: zenoh.Session, key: str, cls: type[M]) -> None:
        self.key = key
        self._queue: queue.Queue[M] = queue.Queue()
        self._sub = session.declare_subscriber(key, lambda s: self._queue.put(decode_sample_as(s, cls)))

    def next(self, where: Callable[[M], bool] = lambda _: True, *, timeout: float = WAIT_S,
             what: str = "a sample") -> M:
        """The next sample for which ``where`` holds; fails after ``timeout`` seconds without one."""
        deadline = time.monotonic() + timeout
        while True:
            remaining = deadline - time.monotonic()
            try:
                sample = self._queue.get(timeout=max(remaining, 0.0))
            except queue.Empty:
                raise AssertionError(f"no {what} on {self.key} within {timeout}s") from None
            if where(sample):
                return sample

    def pending(self) -> list[M]:
        items = []
        while True:
            try:
                items.append(self._queue.get_nowait())
            except queue.Empty:
                return items

    def close(self) -> None:
        self._sub.undeclare()


def start_sim(system: System, *flags: str) -> tuple[SimRemote, ManagedProcess]:
    process = system.start("sim", [*SIM, *flags])
    system.wait_alive(system.keys.alive_sim(), process)
    return SimRemote.for_client(system.client), process


def sim_events(system: System) -> Samples[Event]:
    return Samples(system.client.session, system.keys.sim_events(), Event)


def next_event(events: Samples[Event], name: str, where: Callable[[Event], bool] = lambda _: True) -> Event:
    return events.next(lambda e: e.name == name and where(e), what=f"{name} event")


def error_reply(system: System, key: str, payload: bytes | None) -> ErrorReply:
    kwargs = {} if payload is None else {"payload": payload}
    replies = list(system.client.session.get(key, timeout=WAIT_S, **kwargs))
    assert len(replies) == 1, f"{key}: expected one reply, got {len(replies)}"
    assert replies[0].err is not None, f"{key} accepted {payload!r}"
    return error_of(replies[0].err)


def red_centroid(image: np.ndarray) -> tuple[float, float] | None:
    """Centroid of saturated red pixels, relative to the image centre (x right, y down)."""
    rgb = image.astype(np.int32)
    r, g, b = rgb[..., 0], rgb[..., 1], rgb[..., 2]
    rows, cols = np.nonzero((r > 40) & (g < 0.3 * r) & (b < 0.3 * r))
    if cols.size == 0:
        return None
    height, width = r.shape
    return (float(cols.mean()) + 0.5 - width / 2.0, float(rows.mean()) + 0.5 - height / 2.0)


def stream_base(sim: SimRemote, clock: Samples[SimClock], v: float, omega: float, seconds: float,
                hz: float = 20.0) -> float:
    """Command the base at ``hz`` for ``seconds`` of sim time, paced by the sim clock; last send time."""
    first = clock.next(what="clock sample").time
    next_send, last_sent = first, first
    while True:
        now = clock.next(what="clock sample").time
        if now >= first + seconds:
            return last_sent
        if now >= next_send:
            sim.command_base(v, omega)
            last_sent, next_send = now, now + 1.0 / hz


def settle(truth: Samples[GroundTruth]) -> GroundTruth:
    """The first truth sample after which the robot moved less than AT_REST in 0.2 s of sim time."""
    earlier = truth.next(what="truth sample")
    while True:
        later = truth.next(lambda t, after=earlier.stamp + 0.2 - 1e-9: t.stamp >= after, what="truth sample")
        if math.hypot(later.robot.x - earlier.robot.x, later.robot.y - earlier.robot.y) < AT_REST:
            return later
        earlier = later


def distance(a: GroundTruth, b: GroundTruth) -> float:
    return math.hypot(a.robot.x - b.robot.x, a.robot.y - b.robot.y)


# ------------------------------------------------------------------ pure parts, in-process


def test_rate_schedule_counts_whole_steps_without_drift() -> None:
    schedule = RateSchedule({"camera": 30.0, "odometry": 100.0, "off": 0.0}, TIMESTEP)
    assert schedule.outputs == ("camera", "odometry")
    assert sorted(schedule.pop_due(0)) == ["camera", "odometry"]
    due_camera = []
    for step in range(1, 15_001):  # 30 s
        if "camera" in schedule.pop_due(step):
            due_camera.append(step)
    # 30 Hz at 500 Hz physics: steps 17, 34, 50, ...; after 30 s still exactly on 1/30 s.
    assert due_camera[:3] == [17, 34, 50] and len(due_camera) == 900 and due_camera[-1] == 15_000
    with pytest.raises(ValueError, match="faster than the physics"):
        RateSchedule({"camera": 1000.0}, TIMESTEP)


def test_claim_decisions_name_the_holder_and_need_a_live_token() -> None:
    keys = KeyLayout("unit")
    book = ClaimBook(["base"])
    live = {keys.alive_client("alice"), keys.alive_client("bob")}

    def claim(owner: str, release: bool = False) -> ClaimReply:
        request = ActuatorClaim(owner=owner, liveliness_key=keys.alive_client(owner), release=release)
        return decide_claim(book, keys, "base", request, live.__contains__)[0]

    assert claim("alice").granted
    refused = claim("bob")
    assert not refused.granted and refused.holder == "alice" and "'alice'" in refused.reason
    assert book.holder("base") == Claim("alice", keys.alive_client("alice"))
    assert not claim("carol").granted  # no live token, and alice holds it anyway
    assert not claim("bob", release=True).granted
    assert claim("alice", release=True).granted and book.holder("base") is None
    assert "no liveliness token" in claim("carol").reason
    assert claim("bob").granted
    assert [r.actuator for r in book.token_gone(keys.alive_client("bob"))] == ["base"]
    assert book.holder("base") is None


# ------------------------------------------------------------------ sensors and driving


def test_driving_forward_one_second_odometry_agrees_with_truth(system: System) -> None:
    sim, _ = start_sim(system, "--start", "paper", "--mode", "realtime")
    session, keys = system.client.session, system.keys
    clock = Samples(session, keys.sim_clock(), SimClock)
    truth = Samples(session, keys.sim_truth(), GroundTruth)
    before = sim.latest("sim/truth", GroundTruth)
    assert sim.claim("base").granted

    stream_base(sim, clock, 0.5, 0.0, seconds=1.0)
    sim.command_base(0.0, 0.0)
    rest = settle(truth)
    odometry = sim.latest("sensors/odometry", Odometry)

    # paper starts facing +x, so the odometry frame (the start pose) is the world frame shifted.
    dx, dy = rest.robot.x - before.robot.x, rest.robot.y - before.robot.y
    assert before.robot.theta == pytest.approx(0.0, abs=1e-6)
    assert 0.4 < dx < 0.65, f"1 s at 0.5 m/s from rest should cover about half a metre, not {dx:.3f} m"
    assert math.hypot(odometry.x - dx, odometry.y - dy) < ODOMETRY_POSITION_TOLERANCE
    assert abs(odometry.theta - rest.robot.theta) < ODOMETRY_HEADING_TOLERANCE
    assert abs(odometry.v) < 0.01
    clock_sample = clock.next(what="clock sample")
    assert 0.5 < clock_sample.real_time_factor < 1.5 and not clock_sample.paused


def test_camera_sees_the_target_where_the_paper_puts_it_and_follows_a_moved_target(system: System) -> None:
    width, height = 320, 240
    sim, _ = start_sim(system, "--start", "paper", "--mode", "lockstep",
                       "--camera-width", str(width), "--camera-height", str(height))
    frame = sim.latest("sensors/camera", CameraImage)
    assert (frame.width, frame.height, frame.encoding.value) == (width, height, "rgb8")
    centroid = red_centroid(frame.to_array())
    assert centroid is not None, "the red target is not in the paper start's first frame"
    expected = (243.0 * width / 640.0, 82.0 * height / 480.0)
    assert math.dist(centroid, expected) < PIXEL_TOLERANCE, f"target at {centroid}, expected {expected}"

    # Straight ahead of the camera (pan and tilt 0, optical centre 1.07 m up): the image centre.
    moved = sim.move_object("target", 1.0, 0.0, 1.07)
    assert moved.objects[0].x == pytest.approx(1.0) and moved.objects[0].z == pytest.approx(1.07)
    sim.step(1, publish_all=True)
    centred = red_centroid(sim.latest("sensors/camera", CameraImage).to_array())
    assert centred is not None and math.dist(centred, (0.0, 0.0)) < PIXEL_TOLERANCE, centred


def test_fast_mode_pause_step_resume_and_the_configured_outputs(system: System) -> None:
    sim, process = start_sim(system, "--mode", "fast", "--camera-width", "160", "--camera-height", "120",
                             "--camera-hz", "10", "--ranges-hz", "0", "--seed", "4")
    info = sim.info()
    assert info.mode is SimMode.FAST and info.seed == 4 and info.world == "visual_target"
    assert (info.camera_width, info.camera_height, info.rates.camera, info.rates.ranges) == (160, 120, 10.0, 0.0)
    assert info.limits.max_linear_speed > 0 and info.watchdog_clock == "sim"
    clock = Samples(system.client.session, system.keys.sim_clock(), SimClock)
    fast = clock.next(lambda c: c.time > 3.0, what="clock past 3 s")
    assert fast.real_time_factor > 1.0
    frame = sim.latest("sensors/camera", CameraImage)
    assert (frame.width, frame.height) == (160, 120)
    with pytest.raises(RemoteError, match="is off"):
        sim.latest("sensors/ranges", RangeScan)
    with pytest.raises(RemoteError, match="pause it first"):
        sim.step(5)

    paused = sim.pause()
    assert paused.paused
    frozen = sim.info().time
    assert sim.info().time == frozen and sim.info().paused
    stepped = sim.step(7)
    assert stepped.time == pytest.approx(frozen + 7 * TIMESTEP, abs=1e-9) and stepped.steps == 7
    sim.resume()
    clock.next(lambda c: c.time > stepped.time + 1.0 and not c.paused, what="clock running again")

    second = system.start("sim-duplicate", [*SIM, "--mode", "fast"])
    assert second.wait(WAIT_S * 2) == 2
    assert "already serves robot" in second.log_tail()
    assert process.stop() == 0, process.log_tail()
    system.wait_gone(system.keys.alive_sim())


# ------------------------------------------------------------------ actuators


def test_watchdog_stops_the_robot_when_commands_stop_in_realtime(system: System) -> None:
    sim, _ = start_sim(system, "--start", "approach", "--mode", "realtime", "--watchdog", "0.2")
    session, keys = system.client.session, system.keys
    clock = Samples(session, keys.sim_clock(), SimClock)
    truth = Samples(session, keys.sim_truth(), GroundTruth)
    states = Samples(session, keys.actuator("base", "state"), ActuatorState)
    events = sim_events(system)
    before = sim.latest("sim/truth", GroundTruth)
    assert sim.claim("base").granted

    stream_base(sim, clock, 0.4, 0.0, seconds=0.6)
    stopped = next_event(events, "watchdog_stop")
    payload = stopped.payload
    assert isinstance(payload, WatchdogStop) and stopped.source == "sim"
    assert (payload.actuator, payload.owner, payload.timeout, payload.clock) == ("base", sim.owner, 0.2, "wall")
    assert payload.last_command_age >= 0.2
    rest = settle(truth)
    assert distance(rest, before) > 0.1, "the robot never moved"
    state = sim.state("base")
    assert state.stopped_by_watchdog and state.owner == sim.owner and state.last_command_age >= 0.2
    assert [e for e in events.pending() if e.name == "watchdog_stop"] == [], "watchdog_stop must come once per stop"

    sim.command_base(0.0, 0.0)  # a valid command re-arms it
    states.next(lambda s: not s.stopped_by_watchdog, what="state cleared by a valid command")


def test_watchdog_counts_sim_time_in_lockstep(system: System) -> None:
    sim, _ = start_sim(system, "--start", "approach", "--mode", "lockstep", "--watchdog", "0.2")
    events = sim_events(system)
    assert sim.claim("base").granted
    now = sim.info().time
    for _ in range(10):
        # The command is in force from `now`, the time before the step.
        last_command, now = now, sim.step(duration=0.05, base=(0.4, 0.0)).time
    sim.step(duration=0.8)
    stopped = next_event(events, "watchdog_stop")
    assert isinstance(stopped.payload, WatchdogStop) and stopped.payload.clock == "sim"
    assert stopped.stamp == pytest.approx(last_command + 0.2, abs=1e-9)
    # At rest over the last 0.2 s of sim time (read by query: a subscriber may drop samples
    # that lockstep publishes as fast as it steps).
    earlier = sim.latest("sim/truth", GroundTruth)
    sim.step(duration=0.2)
    end = sim.latest("sim/truth", GroundTruth)
    assert end.stamp == pytest.approx(earlier.stamp + 0.2, abs=1e-9)
    assert distance(end, earlier) < AT_REST


def test_claim_conflict_is_refused_naming_the_holder(system: System) -> None:
    sim, _ = start_sim(system, "--mode", "lockstep")
    events = sim_events(system)
    with Client.connect(system.options) as alice_client, Client.connect(system.options) as bob_client:
        alice, bob = SimRemote.for_client(alice_client), SimRemote.for_client(bob_client)
        assert alice.claim("base").granted

        refused = bob.claim("base")
        assert not refused.granted and refused.holder == alice.owner and repr(alice.owner) in refused.reason
        assert sim.state("base").owner == alice.owner, "a refused claim must leave the holder alone"
        assert alice.claim("base").granted, "the holder may claim again"
        release = bob.release("base")
        assert not release.granted and release.holder == alice.owner

        with pytest.raises(RemoteError, match=f"held by {alice.owner!r}"):
            bob.step(1, base=(0.2, 0.0))
        next_event(events, "command_rejected")
        bob.command_base(0.2, 0.0)
        rejected = next_event(events, "command_rejected").payload
        assert isinstance(rejected, CommandRejected)
        assert (rejected.cause, rejected.sender, rejected.holder) == (RejectionCause.NOT_OWNER, bob.owner, alice.owner)
        assert repr(alice.owner) in rejected.reason

        assert alice.release("base").granted
        assert sim.state("base").owner is None
        assert bob.claim("base").granted and sim.state("base").owner == bob.owner
        assert bob.claim("turret").granted, "actuators are claimed one by one"

    ghost = ActuatorClaim(owner="ghost", liveliness_key=system.keys.alive_client("ghost"))
    answer = sim.call(system.keys.actuator("turret", "claim"), ghost, ClaimReply)
    assert not answer.granted and "no liveliness token" in answer.reason
    elsewhere = ActuatorClaim(owner="ghost", liveliness_key="somewhere/else")
    answer = sim.call(system.keys.actuator("turret", "claim"), elsewhere, ClaimReply)
    assert not answer.granted and "not a liveliness token of robot" in answer.reason


def test_bad_commands_are_reported_and_the_robot_keeps_its_last_safe_command(system: System) -> None:
    sim, _ = start_sim(system, "--start", "approach", "--mode", "lockstep", "--watchdog", "2.0")
    session, keys = system.client.session, system.keys
    events = sim_events(system)
    assert sim.claim("base").granted
    sim.step(duration=1.0, base=(0.3, 0.0))
    cmd_key = keys.actuator("base", "cmd")
    bad = {
        "nan": msgpack.packb({"v": float("nan"), "omega": 0.0, "sender": sim.owner}),
        "inf": msgpack.packb({"v": 0.1, "omega": float("inf"), "sender": sim.owner}),
        "garbage": b"\xc1\xc1 not msgpack",
        "out_of_range": encode(BaseVelocityCommand(v=5.0, omega=0.0, sender=sim.owner)),
    }
    for payload in bad.values():
        session.put(cmd_key, payload)
    rejections = []
    for _ in bad:
        rejected = next_event(events, "command_rejected").payload
        assert isinstance(rejected, CommandRejected) and rejected.actuator == "base"
        rejections.append(rejected)
    reasons = " | ".join(r.reason for r in rejections)
    assert "v: Input should be a finite number" in reasons, reasons
    assert "omega: Input should be a finite number" in reasons, reasons
    assert "not valid msgpack" in reasons, reasons
    out_of_range = [r for r in rejections if r.cause is RejectionCause.OUT_OF_RANGE]
    assert len(out_of_range) == 1 and "beyond its limit" in out_of_range[0].reason
    assert sum(r.cause is RejectionCause.INVALID for r in rejections) == 3
    assert all(r.sender == sim.owner for r in rejections if "msgpack" not in r.reason)

    # A step request carrying a bad command is refused whole: nothing is applied or stepped.
    before = sim.info().time
    with pytest.raises(RemoteError, match=r"nothing was stepped: v=5 m/s is beyond its limit"):
        sim.step(duration=0.5, base=(5.0, 0.0), turret=(0.1, 0.0))
    assert sim.info().time == before
    next_event(events, "command_rejected", lambda e: "v=5" in e.payload.reason)

    # Still 0.3 m/s: not stopped, not clipped to the 0.8 m/s limit, not changed to 0.1.
    start = sim.latest("sim/truth", GroundTruth)
    sim.step(duration=0.5)
    end = sim.latest("sim/truth", GroundTruth)
    assert distance(end, start) == pytest.approx(0.3 * 0.5, abs=0.005)
    assert not sim.state("base").stopped_by_watchdog


def test_turret_against_its_joint_limit_reports_saturation(system: System) -> None:
    sim, _ = start_sim(system, "--start", "approach", "--mode", "lockstep", "--watchdog", "5.0")
    events = sim_events(system)
    info = sim.info()
    assert sim.claim("turret").granted
    sim.step(duration=1.0, turret=(0.0, info.limits.max_tilt_rate))
    saturation = next_event(events, "saturation").payload
    assert isinstance(saturation, Saturation)
    assert (saturation.actuator, saturation.axis) == ("turret", "tilt")
    assert saturation.limit == pytest.approx(info.limits.tilt_max)
    assert sim.state("turret").saturated
    assert sim.latest("sensors/turret", TurretState).tilt == pytest.approx(info.limits.tilt_max, abs=0.02)

    sim.step(duration=0.1, turret=(0.0, -0.5))
    assert not sim.state("turret").saturated


def test_owner_liveliness_disappearing_releases_the_claim_and_stops_the_robot(system: System) -> None:
    sim, _ = start_sim(system, "--start", "approach", "--mode", "lockstep", "--watchdog", "5.0")
    events = sim_events(system)
    owner_client = Client.connect(system.options)
    owner = SimRemote.for_client(owner_client)
    assert owner.claim("base").granted
    owner.step(duration=0.5, base=(0.4, 0.0))
    owner_client.close()

    released = next_event(events, "claim_released").payload
    assert isinstance(released, ClaimReleased)
    assert (released.actuator, released.owner, released.cause) == ("base", owner.owner, ReleaseCause.OWNER_LOST)
    assert sim.state("base").owner is None
    sim.step(duration=0.5)
    before = sim.latest("sim/truth", GroundTruth)
    sim.step(duration=0.2)
    assert distance(sim.latest("sim/truth", GroundTruth), before) < AT_REST
    assert sim.claim("base").granted, "a freed actuator can be claimed by someone else"


def test_reset_with_the_same_seed_reproduces_the_episode(system: System) -> None:
    sim, _ = start_sim(system, "--mode", "lockstep", "--watchdog", "1.0")
    assert sim.claim("base").granted

    def episode(seed: int) -> tuple[list[tuple[float, float, float]], Odometry]:
        info = sim.reset(seed=seed)
        assert info.seed == seed and info.episode_time == 0.0
        poses = []
        for i in range(25):
            reply = sim.step(20, base=(0.4, 0.8 * math.sin(i / 5.0)))
            truth = sim.latest("sim/truth", GroundTruth)
            assert truth.stamp == pytest.approx(reply.time, abs=1e-9), "truth was not published for the new time"
            poses.append((truth.robot.x, truth.robot.y, truth.robot.theta))
        return poses, sim.latest("sensors/odometry", Odometry)

    first, first_odometry = episode(5)
    again, again_odometry = episode(5)
    other, _ = episode(6)
    assert first == again, "same seed and commands must give the same trajectory"
    assert (first_odometry.x, first_odometry.y, first_odometry.theta) == \
        (again_odometry.x, again_odometry.y, again_odometry.theta)
    assert first != other, "a different seed must start elsewhere"
    assert math.dist(first[0][:2], first[-1][:2]) > 0.2, "the robot never moved"


# ------------------------------------------------------------------ services and bad requests


def test_malformed_requests_get_error_replies_and_the_simulator_keeps_serving(system: System) -> None:
    sim, process = start_sim(system, "--start", "paper", "--mode", "lockstep")
    keys = system.keys
    garbage = (b"\xc1\xc1\xc1", msgpack.packb([1, 2, 3]), msgpack.packb({"bogus": 1}))
    for service in ("pause", "resume", "step", "reset", "move_object", "place_robot", "info"):
        for payload in garbage:
            error = error_reply(system, keys.sim_ctl(service), payload)
            assert error.code == "bad_request" and service in error.message
            assert "msgpack" in error.message or "invalid" in error.message, error.message
    for actuator in ("base", "turret"):
        for payload in (*garbage, None):
            error = error_reply(system, keys.actuator(actuator, "claim"), payload)
            assert error.code == "bad_request", error.message
        assert "no payload" in error_reply(system, keys.actuator(actuator, "state"), b"x").message
    for sensor in ("camera", "turret", "wheels", "odometry", "ranges", "bumper"):
        assert "takes no payload" in error_reply(system, keys.sensor(sensor), b"\x80").message

    target = sim.latest("sim/truth", GroundTruth).objects[0]
    cases: list[tuple[str, dict[str, object] | None, str]] = [
        ("step", {"steps": "many"}, "steps: Input should be a valid integer"),
        ("step", {"steps": 1, "duration": 0.1}, "not both"),
        ("step", {"steps": 0}, "greater than or equal to 1"),
        ("step", {"duration": float("nan")}, "finite number"),
        ("reset", {"start": "papr"}, "Did you mean 'paper'"),
        ("reset", {"world": "moon"}, "unknown world"),
        ("reset", {"seed": -1}, "greater than or equal to 0"),
        ("move_object", None, "none was sent"),
        ("move_object", {"name": "tagret", "x": 0.0, "y": 0.0}, "Did you mean 'target'"),
        ("move_object", {"name": "target", "x": 99.0, "y": 0.0}, "beyond its limit"),
        ("place_robot", {"x": target.x, "y": target.y, "theta": 0.0}, "overlap"),
        ("pause", None, "lockstep mode"),
        ("resume", {}, "lockstep mode"),
    ]
    for service, body, expected in cases:
        error = error_reply(system, keys.sim_ctl(service), None if body is None else msgpack.packb(body))
        assert expected in error.message, f"{service} {body}: {error.message}"

    info = sim.info()
    assert info.start == "paper" and info.time == 0.0 and process.poll() is None
    assert sim.step(3).steps == 3
    docking = sim.reset(world="docking")
    assert docking.world == "docking" and docking.start == docking.starts[0]
    assert sim.reset(world="visual_target", start="paper").movable_objects == ["target"]


# ------------------------------------------------------------------ reflex overrides


def put_reflex(system: System, sender: str, v: float, omega: float = 0.0) -> None:
    system.client.session.put(system.keys.actuator("base", "reflex"),
                              encode(BaseVelocityCommand(v=v, omega=omega, sender=sender)))


def advance(sim: SimRemote, seconds: float, base: tuple[float, float] | None = None) -> float:
    """Step ``seconds``; the robot's forward displacement over them (truth; the approach start faces +x)."""
    before = sim.latest("sim/truth", GroundTruth).robot.x
    sim.step(duration=seconds, base=base)
    return sim.latest("sim/truth", GroundTruth).robot.x - before


def test_a_reflex_overrides_the_owner_while_it_lasts_then_the_owner_applies_again(system: System) -> None:
    sim, _ = start_sim(system, "--start", "approach", "--mode", "lockstep", "--watchdog", "5.0",
                       "--reflex-timeout", "1.0")
    assert sim.info().reflex_timeout == 1.0
    states = Samples(system.client.session, system.keys.actuator("base", "state"), ActuatorState)
    reflex = system.client.requester.name  # any sender with a live token
    with Client.connect(system.options) as owner_client:
        owner = SimRemote.for_client(owner_client)

        # Nobody holds the base: a reflex acts all the same, and the base stops when it lapses.
        put_reflex(system, reflex, 0.3)
        states.next(lambda s: s.reflex == reflex and s.owner is None, what="state with the reflex in force")
        assert advance(sim, 0.9) > 0.1
        sim.step(duration=0.2)
        states.next(lambda s: s.reflex is None, what="state once the reflex lapsed")
        sim.step(duration=0.5)
        assert abs(advance(sim, 0.3)) < AT_REST

        assert owner.claim("base").granted
        assert advance(owner, 1.0, base=(0.4, 0.0)) > 0.2
        put_reflex(system, reflex, -0.2)
        overridden = states.next(lambda s: s.reflex == reflex, what="state with the reflex in force")
        assert overridden.owner == owner.owner, "a reflex overrides the owner; it does not take the claim"
        # The owner keeps commanding 0.4 m/s forward; the reflex's -0.2 m/s is what the base does.
        owner.step(duration=0.5, base=(0.4, 0.0))
        assert advance(owner, 0.4, base=(0.4, 0.0)) < -0.05
        # The override lapses 1 s after the reflex's only command: the owner's command applies again.
        owner.step(duration=0.3, base=(0.4, 0.0))
        assert states.next(lambda s: s.reflex is None, what="state once the reflex lapsed").owner == owner.owner
        assert advance(owner, 0.5, base=(0.4, 0.0)) > 0.1
        assert sim.state("base").reflex is None


def test_reflex_commands_are_checked_like_commands(system: System) -> None:
    sim, _ = start_sim(system, "--start", "approach", "--mode", "lockstep")
    events = sim_events(system)
    reflex_key = system.keys.actuator("base", "reflex")
    session, reflex = system.client.session, system.client.requester.name
    session.put(reflex_key, msgpack.packb({"v": float("nan"), "omega": 0.0, "sender": reflex}))
    invalid = next_event(events, "command_rejected").payload
    assert isinstance(invalid, CommandRejected) and invalid.cause is RejectionCause.INVALID
    assert "reflex command" in invalid.reason and "finite number" in invalid.reason
    put_reflex(system, reflex, 5.0)
    beyond = next_event(events, "command_rejected").payload
    assert isinstance(beyond, CommandRejected) and beyond.cause is RejectionCause.OUT_OF_RANGE
    assert "reflex command" in beyond.reason and "beyond its limit" in beyond.reason
    for sender in ("ghost", "", "bad/name"):
        put_reflex(system, sender, 0.1)
        refused = next_event(events, "command_rejected").payload
        assert isinstance(refused, CommandRejected) and refused.cause is RejectionCause.NOT_LIVE, refused
        assert "no live token" in refused.reason
    assert sim.state("base").reflex is None
    before = sim.latest("sim/truth", GroundTruth)
    sim.step(duration=0.3)
    assert distance(sim.latest("sim/truth", GroundTruth), before) < AT_REST, "a refused reflex must not move the base"


def test_the_reflex_timeout_counts_wall_time_in_realtime(system: System) -> None:
    start_sim(system, "--start", "approach", "--mode", "realtime", "--reflex-timeout", "0.15")
    states = Samples(system.client.session, system.keys.actuator("base", "state"), ActuatorState)
    reflex = system.client.requester.name
    put_reflex(system, reflex, 0.0, 0.5)
    started = states.next(lambda s: s.reflex == reflex, what="state with the reflex in force")
    ended = states.next(lambda s: s.reflex is None, what="state once the reflex lapsed")
    # State stamps are sim time, which runs at the wall clock's pace in realtime mode.
    assert 0.14 <= ended.stamp - started.stamp < 0.5
