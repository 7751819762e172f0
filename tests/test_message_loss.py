"""Events and reports are never lost silently, even to a slow subscriber; a dropped sample is counted.

A skill server publishes events and reports reliable with ``CongestionControl.BLOCK``: when a
subscriber cannot keep up, the router's queue towards it fills and back-pressure slows the
publisher down instead of dropping anything. Where the delivery table (docs/delivery.md) lets
zenoh drop (camera frames, heartbeats), zenoh's advanced publisher and subscriber
(``zenoh.ext``) can still tell a receiver how many samples it missed.

This file is also the flood skill's program: ``python -m tests.test_message_loss`` serves it.
"""

from __future__ import annotations

import itertools
import os
import sys
import threading
import time
from pathlib import Path
from typing import Any

import zenoh
import zenoh.ext
from pydantic import Field

from ad_arch import Level, Params, Skill, SkillKind
from ad_arch.processes import ManagedProcess
from ad_arch.testing import System
from ad_arch.wire import decode_sample_as
from ad_arch.zenoh_config import ZenohOptions, open_session
from schemas.control import Event, SkillState
from schemas.demo import Count

SLOW_CALLBACK_S = 0.001  # the slow subscriber takes this long per sample
FLOOD_EVENTS = 3000


class FloodParams(Params):
    count: int = Field(default=FLOOD_EVENTS, ge=1)
    per_step: int = Field(default=50, ge=1, description="events emitted in each step")


class Flood(Skill):
    """Emits ``count`` events as fast as its publisher lets it, then succeeds."""

    name = "flood"
    level = Level.AUTOMATIC
    kind = SkillKind.PERCEPTIVE
    params = FloodParams
    events = {"burst": Count}
    rate_hz = 100.0

    def on_activate(self, params: FloodParams) -> None:
        self.config = params
        self.sent = 0

    def step(self, **inputs: Any) -> None:
        for _ in range(min(self.config.per_step, self.config.count - self.sent)):
            self.sent += 1
            self.emit("burst", Count(value=self.sent, stamp=self.now()))
        if self.sent >= self.config.count:
            self.succeed(detail=f"emitted {self.sent} events")


class SequenceRecorder:
    """What a subscriber received, in order; a slow one sleeps in its callback."""

    def __init__(self, delay: float = 0.0) -> None:
        self.delay = delay
        self.seqs: list[int] = []
        self.values: list[int] = []
        self.changed = threading.Condition()

    def on_event(self, sample: zenoh.Sample) -> None:
        event = decode_sample_as(sample, Event)
        if self.delay:
            time.sleep(self.delay)  # readiness-ok: the slow subscriber being simulated
        with self.changed:
            self.seqs.append(event.seq)
            assert isinstance(event.payload, Count)
            self.values.append(event.payload.value)
            self.changed.notify_all()

    def wait_for(self, count: int, timeout: float) -> None:
        deadline = time.monotonic() + timeout
        with self.changed:
            while len(self.seqs) < count:
                remaining = deadline - time.monotonic()
                assert remaining > 0, f"only {len(self.seqs)} of {count} events arrived within {timeout}s"
                self.changed.wait(remaining)

    def gaps(self) -> list[tuple[int, int]]:
        return [(a, b) for a, b in itertools.pairwise(self.seqs) if b != a + 1]


def start_flood(system: System) -> ManagedProcess:
    repo = str(Path(__file__).resolve().parents[1])
    env = {"PYTHONPATH": os.pathsep.join([repo, os.environ.get("PYTHONPATH", "")])}
    process = system.start("flood", [sys.executable, "-m", "tests.test_message_loss"], env=env)
    system.wait_alive(system.keys.alive_skill("flood"), process)
    return process


def test_a_slow_subscriber_gets_every_event_and_the_final_report(system: System) -> None:
    process = start_flood(system)
    slow, fast = SequenceRecorder(delay=SLOW_CALLBACK_S), SequenceRecorder()
    # The slow subscriber has its own session (its own link), as a slow process would.
    slow_session = open_session(system.options)
    try:
        slow_session.declare_subscriber(system.keys.events("flood"), slow.on_event)
        subscription = system.client.events("flood", lambda event: None)  # registered as a listener
        system.client.session.declare_subscriber(system.keys.events("flood"), fast.on_event)
        started = time.monotonic()
        handle = system.client.activate("flood", {"count": FLOOD_EVENTS})
        final = handle.wait(timeout=60)
        assert final.state is SkillState.SUCCEEDED and f"emitted {FLOOD_EVENTS}" in final.detail
        slow.wait_for(FLOOD_EVENTS, timeout=60)
        elapsed = time.monotonic() - started
        fast.wait_for(FLOOD_EVENTS, timeout=10)
        subscription.close()
    finally:
        slow_session.close()
    for recorder in (slow, fast):
        assert recorder.gaps() == [], recorder.gaps()[:10]
        assert recorder.values == list(range(1, FLOOD_EVENTS + 1))
    # The flood was offered at 5000 events/s; the slow subscriber took at least its own time.
    assert elapsed >= FLOOD_EVENTS * SLOW_CALLBACK_S
    assert process.poll() is None
    print(f"\n{FLOOD_EVENTS} events to a {SLOW_CALLBACK_S * 1000:g} ms/event subscriber in {elapsed:.1f}s, no gap",
          file=sys.stderr)


def test_dropped_commands_are_counted_by_zenoh_miss_detection(system: System) -> None:
    """The "latest wins" side: with DROP a slow receiver may miss samples, but never unknowingly."""
    sent = 5000
    key = f"{system.keys.prefix}/actuators/probe/cmd"
    received: list[int] = []
    missed: list[int] = []
    changed = threading.Condition()

    def on_sample(sample: zenoh.Sample) -> None:
        time.sleep(SLOW_CALLBACK_S)  # readiness-ok: the slow subscriber being simulated
        with changed:
            received.append(int(sample.payload.to_string()))
            changed.notify_all()

    def on_miss(miss: zenoh.ext.Miss) -> None:
        with changed:
            missed.append(miss.nb)
            changed.notify_all()

    receiver = open_session(system.options)
    sender = open_session(system.options)
    try:
        subscriber = zenoh.ext.declare_advanced_subscriber(
            receiver, key, on_sample, recovery=zenoh.ext.RecoveryConfig(periodic_queries=None, heartbeat=True),
            subscriber_detection=True)
        subscriber.sample_miss_listener(on_miss)
        publisher = zenoh.ext.declare_advanced_publisher(
            sender, key, congestion_control=zenoh.CongestionControl.DROP, express=True,
            cache=zenoh.ext.CacheConfig(max_samples=1),
            sample_miss_detection=zenoh.ext.MissDetectionConfig(heartbeat=0.1, sporadic_heartbeat=None),
            publisher_detection=True)
        # Miss detection counts from the first sample a subscriber sees: probe until one arrives.
        n = 0
        with changed:
            while not received:
                assert n < 1000, "the advanced subscriber never received a probe"
                n += 1
                publisher.put(str(n))
                changed.wait(0.01)
        first, probes = received[0], n
        for n in range(probes + 1, probes + sent + 1):
            publisher.put(str(n))
        expected = n - first + 1
        deadline = time.monotonic() + 60
        with changed:
            # Trailing drops are reported by the heartbeat, so this settles even if the last one was dropped.
            while len(received) + sum(missed) < expected:
                remaining = deadline - time.monotonic()
                assert remaining > 0, f"{len(received)} received + {sum(missed)} reported missed of {expected}"
                changed.wait(remaining)
    finally:
        sender.close()
        receiver.close()
    assert received == sorted(received) and len(set(received)) == len(received)
    assert len(received) + sum(missed) == expected
    print(f"\nDROP to a slow subscriber: {len(received)} of {expected} received, {sum(missed)} reported missed",
          file=sys.stderr)


if __name__ == "__main__":
    from ad_arch.server import run_skill

    run_skill(Flood, ZenohOptions.from_env())
