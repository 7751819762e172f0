"""Delivery on the control path (docs/delivery.md): nothing lost, and a loss never unseen.

The long test sends 10,000 samples at 200 Hz through a real skill process on loopback while
another process keeps a core busy, and counts every sample on the two control-path kinds of
stream the skill publishes (a data object and a command), both by value and by zenoh's
sequence numbers, and by the skill's own count of what its input missed. The short ones make
gaps on purpose and check that the skill counts them in its status and tells them as
``samples_lost`` events, rate-limited, that a restarted publisher is no loss, and that a complex
skill counts the gaps in its children's command streams as it counts its inputs'.

This file is also the forwarding skill's program: ``python -m tests.test_delivery`` serves it.
"""

from __future__ import annotations

import os
import re
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import zenoh
import zenoh.ext

from ad_arch import Level, Skill, SkillKind, from_skill
from ad_arch.delivery import DELIVERY, Stream, declare_publisher
from ad_arch.errors import DemoFailed
from ad_arch.processes import ManagedProcess
from ad_arch.server.losses import EVENT_INTERVAL_S
from ad_arch.testing import System
from ad_arch.wire import decode_sample_as
from ad_arch.zenoh_config import ZenohOptions, open_session
from experiments.composition_demo import (
    FUSION_CRATE,
    FUSION_GOAL,
    FUSION_ROBOT,
    Recorder,
    odometry_point,
    set_scene,
    start_robot,
)
from schemas import Message, encode
from schemas.composition import FusionDecision
from schemas.control import Event, SamplesLost
from schemas.demo import Count
from schemas.robot import BaseVelocityCommand

ROOT = Path(__file__).resolve().parents[1]
SAMPLES = 10_000
RATE_HZ = 200.0


class Forward(Skill):
    """Forwards each sample of ``source/value`` to its own data object and, as a command, to a
    reflex key (a command stream that needs no actuator server)."""

    name = "forward"
    level = Level.AUTOMATIC
    kind = SkillKind.SENSORIMOTOR
    inputs = {"value": from_skill("source", "value", Count, trigger=True)}
    outputs = {"value": Count}
    overrides = {"probe": BaseVelocityCommand}
    trigger = "value"
    always_active = True

    def step(self, value: Count | None = None, **_: Any) -> dict[str, Message] | None:
        if value is None:
            return None
        return {"value": value, "probe": BaseVelocityCommand(v=float(value.value), omega=0.0)}


class Counted:
    """The values a subscriber received and the gaps zenoh saw in its publishers' sequences."""

    def __init__(self, session: zenoh.Session, key: str, value_of: Any, last: int) -> None:
        self.values: list[int] = []
        self.missed = 0
        self.qos: set[tuple[str, str, bool]] = set()  # (congestion control, priority, express) seen
        self._value_of = value_of
        self._last = last
        self.changed = threading.Condition()
        self._sub = zenoh.ext.declare_advanced_subscriber(session, key, self._on_sample)
        self._listener = self._sub.sample_miss_listener(self._on_miss)

    def _on_sample(self, sample: zenoh.Sample) -> None:
        with self.changed:
            self.values.append(int(self._value_of(sample)))
            self.qos.add((str(sample.congestion_control), str(sample.priority), sample.express))
            self.changed.notify_all()

    def _on_miss(self, miss: zenoh.ext.Miss) -> None:
        with self.changed:
            self.missed += miss.nb
            self.changed.notify_all()

    def wait_last(self, timeout: float) -> None:
        deadline = time.monotonic() + timeout
        with self.changed:
            while not self.values or self.values[-1] < self._last:
                remaining = deadline - time.monotonic()
                assert remaining > 0, f"the last sample {self._last} did not arrive (last: {self.values[-1:]})"
                self.changed.wait(remaining)

    def close(self) -> None:
        self._listener.undeclare()
        self._sub.undeclare()


class LostEvents:
    """Every ``samples_lost`` event of one skill, in arrival order; waits for a total count."""

    def __init__(self, system: System, skill: str) -> None:
        self.told: list[SamplesLost] = []
        self._changed = threading.Condition()
        self._events = system.client.events(skill, self._on_event, event="samples_lost")

    def _on_event(self, event: Event) -> None:
        if isinstance(event.payload, SamplesLost):
            with self._changed:
                self.told.append(event.payload)
                self._changed.notify_all()

    def wait_count(self, count: int, timeout: float) -> None:
        with self._changed:
            assert self._changed.wait_for(lambda: sum(t.count for t in self.told) >= count, timeout), self.told

    def close(self) -> None:
        self._events.close()


def start_forward(system: System) -> ManagedProcess:
    env = {"PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])}
    process = system.start("forward", [sys.executable, "-m", "tests.test_delivery"], env=env)
    system.wait_alive(system.keys.alive_skill("forward"), process)
    return process


def first_through(publisher: Any, counted: Counted) -> None:
    """Send value 0 until one comes out of the skill: its input subscription is in place."""
    with counted.changed:
        for _ in range(500):
            publisher.put(encode(Count(value=0, stamp=0.0)))
            if counted.changed.wait_for(lambda: bool(counted.values), timeout=0.02):
                return
    raise AssertionError("nothing came out of the forward skill")


def test_an_always_active_skill_is_alive_once_its_inputs_listen(system: System) -> None:
    """The skill's liveliness token is the sign a publisher waits for: a sample sent the moment the
    token appears reaches the always-active skill, with no retries (and no first_through)."""
    session, keys = system.client.session, system.keys
    out = Counted(session, keys.data("forward", "value"), lambda s: decode_sample_as(s, Count).value, 1)
    source = declare_publisher(session, keys.data("source", "value"), Count, Stream.DATA_OBJECT)
    sent = threading.Event()

    def on_token(sample: zenoh.Sample) -> None:
        if sample.kind == zenoh.SampleKind.PUT and not sent.is_set():
            source.put(encode(Count(value=1, stamp=0.0)))
            sent.set()

    token = session.liveliness().declare_subscriber(keys.alive_skill("forward"), on_token)
    try:
        start_forward(system)
        assert sent.wait(10), "the forward skill's liveliness token never appeared"
        out.wait_last(timeout=10)
    finally:
        token.undeclare()
        out.close()
        source.undeclare()
    assert out.values == [1]


def test_ten_thousand_samples_at_200_hz_through_a_skill_with_a_core_busy(system: System) -> None:
    process = start_forward(system)
    system.start("busy", [sys.executable, "-c", "while True: pass"])
    session, keys = system.client.session, system.keys
    data = Counted(session, keys.data("forward", "value"), lambda s: decode_sample_as(s, Count).value, SAMPLES)
    command = Counted(session, keys.actuator("probe", "reflex"),
                      lambda s: decode_sample_as(s, BaseVelocityCommand).v, SAMPLES)
    source = declare_publisher(session, keys.data("source", "value"), Count, Stream.DATA_OBJECT)
    try:
        first_through(source, data)
        started = time.monotonic()
        for n in range(1, SAMPLES + 1):
            # Pacing the stream at its rate, not waiting for anything.
            delay = started + n / RATE_HZ - time.monotonic()
            if delay > 0:
                time.sleep(delay)  # readiness-ok: the sender's 200 Hz pace
            source.put(encode(Count(value=n, stamp=time.monotonic())))
        sent_in = time.monotonic() - started
        data.wait_last(timeout=30)
        command.wait_last(timeout=30)
        status = system.client.status("forward")
    finally:
        data.close()
        command.close()
        source.undeclare()
    for stream, kind in ((data, Stream.DATA_OBJECT), (command, Stream.COMMAND)):
        after_probes = [v for v in stream.values if v > 0]
        assert after_probes == list(range(1, SAMPLES + 1)), sorted(set(range(1, SAMPLES + 1)) - set(after_probes))[:20]
        assert stream.missed == 0
        # They arrived as the table says they are sent (never dropped under congestion).
        table = DELIVERY[kind]
        assert stream.qos == {(str(table.congestion_control), str(table.priority), table.express)}
        assert table.congestion_control == zenoh.CongestionControl.BLOCK
    assert [(i.name, i.lost) for i in status.inputs] == [("value", 0)]
    assert process.poll() is None
    print(f"\n{SAMPLES} samples offered at {RATE_HZ:g} Hz (sent in {sent_in:.1f} s) with a core busy: "
          f"data object {len(data.values)} received, command {len(command.values)}, none missing",
          file=sys.stderr)


def test_gaps_are_counted_and_told_once_a_second_and_a_restart_is_no_gap(system: System) -> None:
    start_forward(system)
    session, keys = system.client.session, system.keys
    lost = LostEvents(system, "forward")
    out = Counted(session, keys.data("forward", "value"), lambda s: decode_sample_as(s, Count).value, 0)
    # A publisher numbering its samples by hand, so that some numbers can be left out.
    source = zenoh.ext.declare_advanced_publisher(session, keys.data("source", "value"),
                                                  sample_miss_detection=zenoh.ext.MissDetectionConfig(
                                                      heartbeat=None, sporadic_heartbeat=None))
    plain = session.declare_publisher(keys.data("source", "value"))
    restarted = open_session(system.options)
    try:
        first_through(source, out)  # sequence numbers from 0 on, as the advanced publisher sends them
        sn = len(out.values) - 1
        # Two gaps of 2 (numbers skipped), within one event interval: one event at once, the
        # second gap told in the next event, a second later.
        for skip in (0, 0, 2, 0, 2, 0):
            sn += 1 + skip
            plain.put(encode(Count(value=sn, stamp=0.0)), source_info=zenoh.SourceInfo(source.id, sn))
        lost.wait_count(4, timeout=5 + EVENT_INTERVAL_S)
        # A publisher of another process (another session) starts from 0 again: no gap.
        again = declare_publisher(restarted, keys.data("source", "value"), Count, Stream.DATA_OBJECT)
        for n in range(3):
            again.put(encode(Count(value=1000 + n, stamp=0.0)))
        out._last = 1002
        out.wait_last(timeout=5)
        status = system.client.status("forward")
    finally:
        out.close()
        restarted.close()
        lost.close()
    assert [t.count for t in lost.told] == [2, 2]
    assert [t.total for t in lost.told] == [2, 4]
    assert all(t.input == "value" and t.key == keys.data("source", "value") for t in lost.told)
    assert lost.told[0].sources == [str(source.id)]
    assert [(i.name, i.lost) for i in status.inputs] == [("value", 4)]


def test_a_complex_skill_counts_the_gaps_in_its_children_s_commands(system: System) -> None:
    """navigate combines goto_goal's commands (on each one): samples missing from a numbered
    sequence on goto_goal's ``base`` stream count in navigate's status and tell ``samples_lost``."""
    sim = start_robot(system, ("goto_goal", "avoid_obstacles", "navigate"))
    set_scene(sim, FUSION_ROBOT, FUSION_CRATE)
    session, keys = system.client.session, system.keys
    lost = LostEvents(system, "navigate")
    decisions = Recorder(session, keys.data("navigate", "fusion_base"), FusionDecision)
    key = keys.data("goto_goal", "base")
    # Commands beside goto_goal's own, from a publisher numbering them by hand (a still command: the
    # robot waits for goto_goal's next one).
    source = zenoh.ext.declare_advanced_publisher(session, key, sample_miss_detection=zenoh.ext.MissDetectionConfig(
        heartbeat=None, sporadic_heartbeat=None))
    plain = session.declare_publisher(key)

    def combined(v: float) -> Callable[[FusionDecision], bool]:
        return lambda d: any(i.child == "goto_goal" and any(c.channel == "v" and c.value == v for c in i.command)
                             for i in d.inputs)

    goal = odometry_point(FUSION_ROBOT, FUSION_GOAL)
    handle = system.client.activate("navigate", {"x": goal[0], "y": goal[1]})
    try:
        # sequence numbers from 0 on, until one is in a decision: navigate's subscription is in place
        marker, sn = 0.0125, -1
        for _ in range(200):
            source.put(encode(BaseVelocityCommand(v=marker, omega=0.0, sender="goto_goal")))
            sn += 1
            try:
                decisions.wait_for(combined(marker), timeout=0.05, what="the marked command combined")
                break
            except DemoFailed:
                continue
        else:
            raise AssertionError("navigate never combined the marked command")
        for skip in (0, 3, 0):  # one gap of 3
            sn += 1 + skip
            plain.put(encode(BaseVelocityCommand(v=marker, omega=0.0, sender="goto_goal")),
                      source_info=zenoh.SourceInfo(source.id, sn))
        lost.wait_count(3, timeout=5 + EVENT_INTERVAL_S)
        status = system.client.status("navigate")
    finally:
        handle.deactivate()
        decisions.close()
        lost.close()
    assert [(t.input, t.key, t.count, t.total) for t in lost.told] == [("goto_goal/base", key, 3, 3)]
    assert lost.told[0].sources == [str(source.id)]
    streams = {c.name: c for c in status.child_commands}
    assert set(streams) == {"goto_goal/base", "avoid_obstacles/base"}, streams
    assert (streams["goto_goal/base"].lost, streams["avoid_obstacles/base"].lost) == (3, 0)
    assert streams["goto_goal/base"].key == key


def test_every_publisher_is_declared_through_the_delivery_table() -> None:
    """The table is the one place: no publisher of the framework or the simulator bypasses it
    but the tools that put what a person or a recording gives them on any key."""
    assert set(DELIVERY) == set(Stream)
    tools = {"ad_arch/recording/replayer.py", "ad_arch/cli/topics.py"}
    bypassing = [f"{path.relative_to(ROOT)}"
                 for package in ("ad_arch", "simulator") for path in sorted((ROOT / package).rglob("*.py"))
                 if path.name != "delivery.py" and str(path.relative_to(ROOT)) not in tools
                 and re.search(r"\.declare_publisher\(|declare_advanced_publisher\(", path.read_text())]
    assert bypassing == []


if __name__ == "__main__":
    from ad_arch.server import run_skill

    run_skill(Forward, ZenohOptions.from_env())
