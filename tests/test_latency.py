"""sim/latency's figures from the provenance of the commands that took effect, the simulator's
inbox handing commands over while its loop waits for the wall clock (pure logic), and a real-time
simulator in this process sending a frame before that wait."""

from __future__ import annotations

import threading

import pytest
import zenoh

from ad_arch.frames import RING_CHUNK
from ad_arch.provenance import newest
from ad_arch.testing import System, wait_for
from ad_arch.wire import decode_sample_as
from schemas.frames import unpack_frame
from schemas.provenance import HopEvent, Provenance
from schemas.robot import BaseVelocityCommand
from schemas.sim import LatencyReport, SensorRates, SimMode
from simulator.actuators import OwnerCommand
from simulator.claims import ClaimChanged
from simulator.inbox import Inbox
from simulator.latency import LatencyMeter
from simulator.server import SimServer
from simulator.settings import SimSettings
from simulator.world import SimConfig


def travelled(frame: int, rendered: float, *hops: tuple[str, HopEvent, float]) -> Provenance:
    provenance = Provenance(frame=frame, render_started=rendered - 0.004, rendered=rendered)
    for node, event, stamp in hops:
        provenance = provenance.with_hop(node, event, stamp)
    return provenance


def test_each_path_gets_its_hops_in_order_and_their_median() -> None:
    meter = LatencyMeter(window=3)
    for frame, delay in enumerate([0.001, 0.002, 0.003, 0.004]):  # the first leaves the window of 3
        meter.record("turret", travelled(frame, 10.0, ("sim", HopEvent.SENT, 10.0 + delay),
                                         ("watch", HopEvent.RECEIVED, 10.010), ("sim", HopEvent.APPLIED, 10.020)))
    meter.record("base", travelled(9, 20.0, ("sim", HopEvent.SENT, 20.001), ("sim", HopEvent.APPLIED, 20.002)))
    report = meter.report()
    turret, base = report.paths
    assert (turret.actuator, turret.path, turret.count) == ("turret", ["sim", "watch", "sim"], 3)
    assert [h.hop for h in turret.hops] == ["render end -> sim sent", "sim sent -> watch received",
                                            "watch received -> sim applied"]
    assert turret.hops[0].median == pytest.approx(0.003)
    assert turret.total.median == pytest.approx(0.020)
    assert turret.render.median == pytest.approx(0.004)
    assert (base.path, base.count) == (["sim"], 1)


def test_a_step_carries_the_provenance_of_its_latest_frame() -> None:
    older, later = travelled(1, 1.0), travelled(2, 2.0)
    assert newest([None, later, older]) is later
    assert newest([None]) is None


def test_commands_at_the_head_of_the_inbox_are_taken_while_the_rest_keep_their_order() -> None:
    inbox = Inbox()
    first, second = (OwnerCommand("base", BaseVelocityCommand(v=v, omega=0.0, sender="approach")) for v in (0.1, 0.2))
    claim = ClaimChanged("base")
    for item in (first, second, claim, OwnerCommand("base", BaseVelocityCommand(v=0.3, omega=0.0))):
        inbox.put(item)
    assert inbox.wait_for_commands(0.0) == [first, second]
    assert inbox.wait_for_commands(0.0) == []  # a claim change waits for the loop, and what follows it too
    assert inbox.drain()[0] is claim


def test_in_real_time_a_frame_goes_out_once_rendered_not_when_the_wall_clock_reaches_it(system: System) -> None:
    only_camera = SensorRates(camera=30.0, turret=0.0, wheels=0.0, odometry=0.0, ranges=0.0, bumper=0.0, clock=0.0,
                              truth=0.0, actuator_state=0.0)
    server = SimServer(SimSettings(world=SimConfig(world="visual_target", start="approach"), mode=SimMode.REALTIME,
                                   rates=only_camera), system.options)
    server.start()
    stamps: list[float] = []  # of the frames that went out
    arrived = threading.Condition()

    def on_header(sample: zenoh.Sample) -> None:  # every frame's header goes out on <key>/@shm
        with arrived:
            stamps.append(float(unpack_frame(sample.payload.to_bytes()).fields["stamp"]))  # type: ignore[arg-type]
            arrived.notify_all()
    subscriber = system.client.session.declare_subscriber(f"{system.keys.sensor('camera')}/{RING_CHUNK}", on_header)
    try:
        wait_for(lambda: server.iterate(paced=False) or stamps, "a frame reaching the subscriber")
        sent_before_the_wait: list[bool] = []
        wait_until = server.pacer.wait_until

        def waiting(sim_time: float, *args: object, **kwargs: object) -> float:
            with arrived:  # the frame rendered for sim_time must not wait for the wall clock to reach it
                sent_before_the_wait.append(arrived.wait_for(lambda: sim_time in stamps, timeout=5.0))
            return wait_until(sim_time, *args, **kwargs)  # type: ignore[arg-type]

        server.pacer.wait_until = waiting  # type: ignore[method-assign]
        server.restart_pacing()
        server.iterate(paced=True)  # the camera is the only output: this iteration renders it
        assert sent_before_the_wait == [True]
    finally:
        subscriber.undeclare()
        server.close()


def test_sim_latency_answers_the_figures_as_they_stand_not_the_last_publication(system: System) -> None:
    # A run's last commands may take effect within a second of the last publication (and none may
    # follow to publish them): a query right after the run must still see their path.
    server = SimServer(SimSettings(world=SimConfig(world="visual_target", start="approach")), system.options)
    server.start()
    try:
        server.latency.record("turret", travelled(1, 10.0, ("sim", HopEvent.SENT, 10.001),
                                                  ("approach", HopEvent.RECEIVED, 10.002),
                                                  ("sim", HopEvent.APPLIED, 10.003)))
        server.publishing.publish_latency(server.latency.report())
        server.latency.record("turret", travelled(2, 11.0, ("sim", HopEvent.SENT, 11.001),
                                                  ("watch", HopEvent.RECEIVED, 11.002),
                                                  ("sim", HopEvent.APPLIED, 11.003)))
        replies = [r.ok for r in system.client.session.get(system.keys.sim_latency(), timeout=5.0) if r.ok is not None]
        assert replies, "sim/latency did not answer"
        paths = [p.path for p in decode_sample_as(replies[0], LatencyReport).paths]
        assert paths == [["sim", "approach", "sim"], ["sim", "watch", "sim"]]
    finally:
        server.close()
