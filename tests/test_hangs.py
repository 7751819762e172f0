"""Hang detection on real processes: a SIGSTOPped skill is reported not responding by its
activator's handle within its heartbeat timeout, loses its liveliness (and so its claims) within
about a second of zenoh's lease, and once SIGCONTed ends its activation idle without a stale output."""

from __future__ import annotations

import json
import os
import queue
import signal
import threading
import time
import uuid
from collections.abc import Iterator

import pytest
import zenoh

from ad_arch.cli import main
from ad_arch.contract import HEARTBEAT_OBJECT
from ad_arch.errors import SkillNotResponding
from ad_arch.keys import KeyLayout
from ad_arch.testing import System, wait_for
from ad_arch.zenoh_config import HEARTBEAT_MISSES, HEARTBEAT_PERIOD_S, LEASE_MS
from schemas.control import SkillState
from schemas.demo import Count

pytestmark = pytest.mark.scenario


@pytest.fixture
def system(tmp_path) -> Iterator[System]:  # type: ignore[no-untyped-def]
    with System(log_dir=tmp_path) as running:
        yield running


def stopped(pid: int) -> None:
    os.killpg(os.getpgid(pid), signal.SIGSTOP)


def resumed(pid: int) -> None:
    os.killpg(os.getpgid(pid), signal.SIGCONT)


def test_a_hung_skill_is_reported_not_responding_and_goes_idle_without_a_stale_output(
        system: System, capsys: pytest.CaptureFixture[str]) -> None:
    process = system.start_skill("ticker")
    counts: queue.Queue[int] = queue.Queue()
    sub = system.client.subscribe("ticker/count", lambda key, value: counts.put(value.value)
                                  if isinstance(value, Count) else None)
    final_at: list[float] = []
    handle = system.client.activate("ticker", {}, on_final=lambda report: final_at.append(time.monotonic()))
    assert handle.heartbeat_timeout == pytest.approx(HEARTBEAT_PERIOD_S * HEARTBEAT_MISSES)
    while counts.get(timeout=10) < 5:  # stepping, and its counts arrive
        pass
    try:
        stopped(process.pid)
        t_stop = time.monotonic()
        # until the lease runs out: alive, but answering nothing (what `ad list` shows as not responding)
        with pytest.raises(SkillNotResponding, match=r"'ticker' .* is not responding"):
            system.client.status("ticker", timeout=0.2)
        assert system.client.not_responding(set(), timeout=0.2) == ["ticker"]
        # `ad list --json` lists it too, with its state (in this process: a new one would outlive the lease)
        assert main(["list", "--json", "--robot", system.robot, "--connect", system.endpoint,
                     "--timeout", "0.3"]) == 0
        listed = {entry["skill"]: entry for entry in json.loads(capsys.readouterr().out)}
        assert listed["ticker"]["state"] == "not_responding", listed
        final = handle.wait(timeout=5)
        t_report = final_at[0] - t_stop
        assert final.state is SkillState.FAILED, final
        assert "ticker is not responding" in final.detail, final.detail
        assert t_report < handle.heartbeat_timeout + 0.25, f"failed report after {t_report:.3f} s"
        heard = [counts.get_nowait() for _ in range(counts.qsize())]
        before = max(heard) if heard else 0
        # zenoh's lease closes the hung session: its token (and any claim) goes in about a second
        gone = threading.Event()
        tokens = system.client.session.liveliness().declare_subscriber(
            system.keys.alive_skill("ticker"),
            lambda sample: gone.set() if sample.kind == zenoh.SampleKind.DELETE else None)
        assert gone.wait(timeout=LEASE_MS / 1000 * 3), "the hung skill's token outlived the lease"
        t_gone = time.monotonic() - t_stop
        tokens.undeclare()
        print(f"\nSIGSTOP -> failed report {t_report * 1000:.0f} ms; -> token gone {t_gone * 1000:.0f} ms")
    finally:
        resumed(process.pid)
    system.wait_alive(system.keys.alive_skill("ticker"), process)
    deadline = time.monotonic() + 10
    while (status := system.client.status("ticker")).state is SkillState.ACTIVE:
        assert time.monotonic() < deadline, "the resumed skill is still active"
    assert status.state is SkillState.IDLE and status.last_report is not None
    assert status.last_report.final and "was not responding" in status.last_report.detail
    # at most the sample in flight at the stop; no step ran for the ended activation
    after = [counts.get_nowait() for _ in range(counts.qsize())]
    assert all(value <= before + 1 for value in after), (before, after)
    sub.undeclare()
    handle.close()
    # and it serves a new activation as before
    again = system.client.activate("ticker", {"limit": 3})
    assert again.wait(timeout=10).state is SkillState.SUCCEEDED


def test_a_parent_ends_the_activation_of_a_child_it_takes_as_not_responding(tmp_path) -> None:  # type: ignore[no-untyped-def]
    """ticker keeps running but its heartbeats are lost on the way (the router drops them, as a
    congested link drops what it may): tally, its activator, takes it as not responding and
    tells it to end its activation, rather than leaving it active with nobody to end it."""
    robot = f"test-{uuid.uuid4().hex[:8]}"
    beats = KeyLayout(robot).data("ticker", HEARTBEAT_OBJECT)
    config = tmp_path / "router.json5"
    config.write_text(json.dumps({"access_control": {
        "enabled": True, "default_permission": "allow",
        "rules": [{"id": "lose-ticker-beats", "messages": ["put"], "flows": ["ingress"], "permission": "deny",
                   "key_exprs": [beats]}],
        "subjects": [{"id": "loopback", "interfaces": ["lo"]}],
        "policies": [{"rules": ["lose-ticker-beats"], "subjects": ["loopback"]}]}}))
    with System(robot=robot, log_dir=tmp_path, router_env={"AD_ZENOH_CONFIG": str(config)}) as system:
        system.start_skill("ticker")
        system.start_skill("tally")
        handle = system.client.activate("tally", {"target": 1_000_000})  # it activates ticker before answering
        try:
            deadline = time.monotonic() + 5
            while (status := system.client.status("ticker")).state is SkillState.ACTIVE:
                assert time.monotonic() < deadline, f"ticker still active, activated by {status.activated_by}"
                time.sleep(0.05)  # readiness-ok: polling its status until it ends
            assert status.last_report is not None and "not responding" in status.last_report.detail, status
        finally:
            handle.close()


def threads_of(pid: int) -> int:
    with open(f"/proc/{pid}/status") as status:
        return next(int(line.split()[1]) for line in status if line.startswith("Threads:"))


def test_a_parent_lets_go_of_a_child_that_ended_on_its_own(system: System) -> None:
    """Every subscription of a handle holds a thread: the handle of a child whose activation ended
    on its own (here: killed) is closed, so that the parent's threads do not grow per activation."""
    tally = system.start_skill("tally")

    def cycle(index: int) -> None:
        ticker = system.start_skill("ticker", name=f"ticker-{index}")
        handle = system.client.activate("tally", {"target": 1_000_000})
        ticker.signal(signal.SIGKILL)
        ticker.wait(timeout=10)
        system.wait_gone(system.keys.alive_skill("ticker"))
        handle.deactivate(reason="next cycle")
        handle.close()

    cycle(0)
    baseline = threads_of(tally.pid)
    for index in range(1, 3):
        cycle(index)
    # the closing runs on a thread of its own: wait for it to be done
    wait_for(lambda: threads_of(tally.pid) <= baseline,  # readiness-ok: a thread count sends no signal
             f"tally's threads back to {baseline}", timeout=5)
    assert threads_of(tally.pid) <= baseline, "the handles of the killed children still hold their threads"
