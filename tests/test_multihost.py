"""Several hosts for real: two network namespaces joined by a veth pair stand for two hosts.

Host A runs a router, the simulator and the memory; host B runs its own router, chained to A's
over the link (through a delay proxy on B, off until the delay drill), and the approach skills.
The test process watches from a third place, attached to A's router over a control link no
drill touches. Drills, on one setup: an approach across the hosts succeeds; the link goes down
for 3 s mid-approach (the robot is still within 0.5 s, no process crashes, every session is back
within 2 s of the link coming up, ``ad list`` on either host shows every skill, a new approach
drives); 20 ms added each way on the link, and an approach still succeeds.

Needs root (network namespaces); where they cannot be made the test fails saying so, unless
``AD_SKIP_NETNS=1`` is set on purpose. The recovery times are printed (``pytest -s``).
"""

from __future__ import annotations

import json
import os
import signal
import statistics
import subprocess
import sys
import threading
import time
import uuid
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest
import zenoh

from ad_arch.client import Client
from ad_arch.keys import KeyLayout
from ad_arch.processes import ManagedProcess
from ad_arch.testing import ad_command, free_port, wait_for
from ad_arch.testing.hosts import HostPair, HostsUnavailable
from ad_arch.zenoh_config import ZenohOptions
from schemas.control import SkillState
from simulator.remote import SimRemote
from tests.test_hangs_approach import STILL_WITHIN_S, Truth, last_movement, last_movement_sim, moved

pytestmark = pytest.mark.scenario

SKILLS = ["object_center", "watch", "orientation", "approach"]
LINK_DOWN_S = 3.0
BACK_WITHIN_S = 2.0
DELAY_MS = 20.0
# Prints one line per liveliness change it sees, with the wall time (shared by the namespaces).
WATCHER = """
import sys, threading, time, zenoh
from ad_arch.zenoh_config import ZenohOptions, open_session
session = open_session(ZenohOptions.from_env())
def seen(sample):
    kind = "PUT" if sample.kind == zenoh.SampleKind.PUT else "DELETE"
    print(f"{kind} {sample.key_expr} {time.time():.6f}", flush=True)
sub = session.liveliness().declare_subscriber(sys.argv[1], seen, history=True)
print("watching", flush=True)
threading.Event().wait()  # serve the subscriber until the test stops this process
"""


@dataclass
class TwoHosts:
    pair: HostPair
    robot: str
    client: Client
    env_a: dict[str, str]
    env_b: dict[str, str]
    proxy: ManagedProcess
    watcher_b: ManagedProcess

    @property
    def keys(self) -> KeyLayout:
        return self.client.keys

    def ad_list(self, host: str) -> list[dict[str, object]]:
        env = {**os.environ, **(self.env_a if host == "a" else self.env_b)}
        result = subprocess.run(self.pair.host(host).command(ad_command("list", "--json", "--timeout", "2")),
                                env=env, capture_output=True, text=True, timeout=60)
        assert result.returncode == 0, result.stderr
        listed: list[dict[str, object]] = json.loads(result.stdout)
        return listed

    def idle(self, timeout: float) -> None:
        deadline = time.monotonic() + timeout
        while True:
            statuses = {s.skill: s.state for s in self.client.list_skills(timeout=1.0)}
            if set(SKILLS) <= set(statuses) and SkillState.ACTIVE not in statuses.values():
                return
            assert time.monotonic() < deadline, f"skills not back and idle: {statuses}"
            time.sleep(0.1)  # readiness-ok: polling the statuses


def wait_tokens(client: Client, key: str, names: set[str], timeout: float, *, after: float = 0.0) -> dict[str, float]:
    """Wait until a token of each of ``names`` (the last part of the key) is put after ``after``
    (monotonic); returns when each was seen."""
    seen: dict[str, float] = {}
    done = threading.Event()

    def on_token(sample: zenoh.Sample) -> None:
        name = str(sample.key_expr).rsplit("/", 1)[-1]
        now = time.monotonic()
        if sample.kind == zenoh.SampleKind.PUT and name in names and now >= after and name not in seen:
            seen[name] = now
            if set(seen) >= names:
                done.set()

    sub = client.session.liveliness().declare_subscriber(key, on_token, history=True)
    try:
        assert done.wait(timeout), f"tokens {sorted(names - set(seen))} under {key} not live within {timeout} s"
    finally:
        sub.undeclare()
    return seen


@pytest.fixture(scope="module")
def hosts(tmp_path_factory: pytest.TempPathFactory) -> Iterator[TwoHosts]:
    if os.environ.get("AD_SKIP_NETNS") == "1":
        pytest.skip("AD_SKIP_NETNS=1: the multi-host drills, which need network namespaces (root), are skipped "
                    "on purpose")
    log_dir = tmp_path_factory.mktemp("multihost")
    pair = HostPair(log_dir=log_dir)
    try:
        pair.make()
    except HostsUnavailable as exc:
        pair.close()
        pytest.fail(f"cannot make the two hosts: {exc}. Run as root, or set AD_SKIP_NETNS=1 to skip these drills "
                    "on purpose")
    failed = True
    client: Client | None = None
    try:
        robot = f"test-{uuid.uuid4().hex[:8]}"
        port_a, port_b, port_proxy = free_port(), free_port(), free_port()
        common = {"AD_ROBOT": robot, "AD_ZENOH_MODE": "client", "PYTHONUNBUFFERED": "1",
                  "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
        env_a = {**common, "AD_ZENOH_CONNECT": f"tcp/127.0.0.1:{port_a}"}
        env_b = {**common, "AD_ZENOH_CONNECT": f"tcp/127.0.0.1:{port_b}"}
        # host A: its router (for A's processes, host B's router and the test), the simulator, the memory
        pair.start("a", "router", ad_command("router", "--listen", f"tcp/0.0.0.0:{port_a}"), env=env_a)
        options = ZenohOptions(mode="client", connect=(f"tcp/{pair.control_address}:{port_a}",), robot=robot)
        deadline = time.monotonic() + 20
        while client is None:
            try:
                client = Client.connect(options)
            except Exception:
                assert time.monotonic() < deadline, "host A's router did not come up"
                time.sleep(0.1)  # readiness-ok: the router's port, which sends no signal
        pair.start("a", "memory", ad_command("memory", "--dir", str(log_dir / "memory")), env=env_a)
        pair.start("a", "sim", ad_command("sim", "--world", "visual_target", "--start", "approach"), env=env_a)
        # host B: a router chained to A's through the delay proxy (off), and the approach skills
        proxy = pair.start("b", "delay-proxy", [sys.executable, "-m", "ad_arch.testing.delay_proxy", "--listen",
                                                f"127.0.0.1:{port_proxy}", "--to", f"{pair.a.address}:{port_a}",
                                                "--delay-ms", str(DELAY_MS), "--start-off"], env=env_b)
        pair.start("b", "router", ad_command("router", "--listen", f"tcp/127.0.0.1:{port_b}",
                                             "--connect", f"tcp/127.0.0.1:{port_proxy}"), env=env_b)
        keys = KeyLayout(robot)
        wait_tokens(client, f"{keys.prefix}/alive/*", {"sim", "memory"}, 60)
        for skill in SKILLS:
            pair.start("b", skill, ad_command("run", skill), env=env_b)
        wait_tokens(client, keys.alive_skills(), set(SKILLS), 60)  # host B's router is up, and chained
        watcher_b = pair.start("b", "watcher", [sys.executable, "-c", WATCHER, keys.alive_any()], env=env_b)
        assert watcher_b.log_path is not None
        wait_for(lambda: "watching" in watcher_b.log_path.read_text() or watcher_b.poll() is not None,  # type: ignore[union-attr]
                 "host B's liveliness watcher", timeout=30)  # readiness-ok: its first line
        assert watcher_b.poll() is None, watcher_b.log_tail()
        yield TwoHosts(pair, robot, client, env_a, env_b, proxy, watcher_b)
        failed = False
    finally:
        if client is not None:
            client.close()
        pair.close(failed=failed)


def test_an_approach_across_two_hosts_succeeds(hosts: TwoHosts) -> None:
    hosts.idle(30)
    SimRemote.for_client(hosts.client).reset(start="approach")
    final = hosts.client.activate("approach", timeout=10).wait(timeout=90)
    assert final.state is SkillState.SUCCEEDED, final.detail


def _watcher_puts(log: Path, since: float) -> dict[str, float]:
    """When host B's watcher saw each token put again after ``since`` (wall time)."""
    seen: dict[str, float] = {}
    for line in log.read_text().splitlines():
        kind, _, rest = line.partition(" ")
        key, _, stamp = rest.rpartition(" ")
        if kind == "PUT" and float(stamp or 0) >= since:
            seen.setdefault(key.rsplit("/", 1)[-1], float(stamp))
    return seen


def test_the_link_down_for_3_s_mid_approach_stops_the_robot_and_everything_comes_back(hosts: TwoHosts) -> None:
    client, pair = hosts.client, hosts.pair
    hosts.idle(30)
    sim = SimRemote.for_client(client)
    sim.reset(start="approach")
    truth = Truth(hosts)  # type: ignore[arg-type]  # it needs only .client
    handle = client.activate("approach", timeout=10)
    try:
        handle.next_report(timeout=10)
        start = len(truth.samples)
        truth.wait(lambda s: moved(s, start, 0.15), 30.0, "movement of 0.15 m")
        pair.link_down()
        t_down = time.monotonic()
        try:
            time.sleep(LINK_DOWN_S)  # readiness-ok: the length of the outage is the drill
        finally:
            pair.link_up()
        t_up, wall_up = time.monotonic(), time.time()
        # host A's side: every session of host B is back (its tokens put again)
        back = wait_tokens(client, hosts.keys.alive_skills(), set(SKILLS), 10, after=t_up)
        recovery_a = max(back.values()) - t_up
        still_wall = last_movement(truth.samples, t_down)
        still = last_movement_sim(truth.samples, t_down)
        final = handle.wait(timeout=5)
    finally:
        truth.close()
        handle.close()
    # host B's side: the simulator's and the memory's sessions are back
    log = hosts.watcher_b.log_path
    assert log is not None
    deadline = time.monotonic() + 10
    while not {"sim", "memory"} <= set(b_side := _watcher_puts(log, wall_up)):
        assert time.monotonic() < deadline, f"host B does not see sim and memory again: {log.read_text()[-2000:]}"
        time.sleep(0.05)  # readiness-ok: reading the watcher's log
    recovery_b = max(b_side[n] for n in ("sim", "memory")) - wall_up
    print(f"\nlink down {LINK_DOWN_S:g} s mid-approach: robot still {still * 1000:.0f} ms after (sim time; "
          f"{still_wall * 1000:.0f} ms of wall time at the test's end of the control link); approach's final "
          f"report: {final.state.value}: {final.detail}; back after the link came up: host B's skills seen from A "
          f"{recovery_a * 1000:.0f} ms, host A's sim and memory seen from B {recovery_b * 1000:.0f} ms")
    # sim time: on a loaded machine the simulator may run slower than real time, and the robot brakes in sim time
    assert still <= STILL_WITHIN_S, f"the robot moved until {still:.3f} s (sim time) after the link went down"
    assert final.state is not SkillState.SUCCEEDED, final
    assert recovery_a <= BACK_WITHIN_S and recovery_b <= BACK_WITHIN_S, (recovery_a, recovery_b)
    crashed = [p.name for p in pair.processes if p.poll() is not None]
    assert not crashed, f"processes exited: {crashed}"
    for host in ("a", "b"):
        listed = {entry["skill"]: entry["state"] for entry in hosts.ad_list(host)}
        assert set(SKILLS) <= set(listed), f"`ad list` on host {host}: {listed}"
    # and a new approach drives across the hosts again
    hosts.idle(20)
    sim.reset(start="approach")
    truth = Truth(hosts)  # type: ignore[arg-type]
    try:
        with client.activate("approach", timeout=10) as again:
            again.next_report(timeout=10)
            truth.wait(lambda s: moved(s, 0, 0.15), 30.0, "movement of 0.15 m after the outage")
    finally:
        truth.close()


def test_an_approach_succeeds_with_20_ms_added_each_way_on_the_link(hosts: TwoHosts) -> None:
    client = hosts.client
    hosts.idle(30)

    def round_trip() -> float:
        times = []
        for _ in range(5):
            started = time.monotonic()
            client.status("approach", timeout=2)
            times.append(time.monotonic() - started)
        return statistics.median(times)

    before = round_trip()
    hosts.proxy.signal(signal.SIGUSR1)
    try:
        after = round_trip()
        print(f"\nstatus round trip across the link: {before * 1000:.1f} ms, with the delay {after * 1000:.1f} ms")
        assert after - before > DELAY_MS / 1000, "the delay is not on the link"
        SimRemote.for_client(client).reset(start="approach")
        final = client.activate("approach", timeout=10).wait(timeout=90)
        assert final.state is SkillState.SUCCEEDED, final.detail
    finally:
        hosts.proxy.signal(signal.SIGUSR2)
