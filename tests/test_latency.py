"""sim/latency's figures from the provenance of the commands that took effect, and the simulator's
inbox handing commands over while its loop waits for the wall clock (pure logic)."""

from __future__ import annotations

import pytest

from ad_arch.provenance import newest
from schemas.provenance import HopEvent, Provenance
from schemas.robot import BaseVelocityCommand
from simulator.actuators import OwnerCommand
from simulator.claims import ClaimChanged
from simulator.inbox import Inbox
from simulator.latency import LatencyMeter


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
