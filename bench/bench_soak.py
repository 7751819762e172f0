"""Soak: many approaches in a row through the processes of compose.yaml: ``python bench/bench_soak.py``.

Brings up compose.yaml's approach system on the local launcher (``ad_arch.testing.ComposeSystem``),
then runs ``--runs`` approaches (default 50), each from a random start near the approach start
(up to 0.3 m off, heading up to 0.3 rad off the target's bearing, so that the target is in
view). Every ``--fault-every``-th run (default 10) is faulted at a random moment 0.5-3 s into it,
alternately: one skill of the command path hung (SIGSTOP, SIGCONT once the approach has ended)
and one killed (SIGKILL; the launcher restarts it). A faulted run must end failed naming that
skill, with the robot still afterwards; every other run must succeed.

Prints: successes, failures with their causes, the spread of the final distance error, each
process's RSS and thread count at the start (after the first five runs) and at the end, and
the growth; target: no process grows by more than 10 MB after the first five runs.
"""

from __future__ import annotations

import argparse
import contextlib
import math
import os
import random
import signal
import statistics
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from ad_arch.errors import ADError, RequestTimeout
from ad_arch.testing import ComposeSystem
from schemas.control import SkillState
from schemas.robot import GroundTruth
from schemas.vision import ApproachStatus, ObjectCenter
from simulator.remote import SimRemote

ROOT = Path(__file__).resolve().parent.parent
SERVICES = ["router", "memory", "sim", "object_center", "watch", "orientation", "approach"]
SKILLS = ["approach", "object_center", "orientation", "watch"]
FAULTABLE = ["object_center", "watch", "orientation"]
GROWTH_LIMIT_MB = 10.0


@dataclass
class Run:
    index: int
    fault: str | None  # "hang watch", "kill orientation", ...
    state: SkillState
    detail: str
    seconds: float
    error: float | None
    ok: bool
    # what a run that should have succeeded saw last (approach's status, object_center's centre)
    seen: str = ""


def proc_stats(pid: int) -> tuple[float, int]:
    """(RSS in MB, threads) of a process, from /proc."""
    rss, threads = 0.0, 0
    with open(f"/proc/{pid}/status") as status:
        for line in status:
            if line.startswith("VmRSS:"):
                rss = int(line.split()[1]) / 1024.0
            elif line.startswith("Threads:"):
                threads = int(line.split()[1])
    return rss, threads


def snapshot(system: ComposeSystem) -> dict[str, tuple[int, float, int]]:
    out = {}
    for service in system.state().services:
        if service.name in SERVICES and service.pid is not None:
            try:
                out[service.name] = (service.pid, *proc_stats(service.pid))
            except OSError:
                continue
    return out


def wait_idle(system: ComposeSystem, timeout: float) -> None:
    deadline = time.monotonic() + timeout
    while True:
        statuses = {s.skill: s.state for s in system.client.list_skills(timeout=1.0)}
        if set(SKILLS) <= set(statuses) and SkillState.ACTIVE not in (statuses[s] for s in SKILLS):
            return
        if time.monotonic() > deadline:
            raise RuntimeError(f"skills not back and idle within {timeout} s: {statuses}")
        time.sleep(0.1)


def random_start(sim: SimRemote, rng: random.Random) -> None:
    """Up to 0.3 m off the approach start, heading up to 0.3 rad off the target's bearing: the
    target stays in the camera's view (half its horizontal field is 0.50 rad). Drawing the heading
    off the start's heading instead put the target out of view in some starts (bearing 0.29-0.42
    rad from a start 0.3 m off, less up to -0.3 rad), and those runs failed `target lost`."""
    sim.reset(start="approach")
    truth = sim.latest("sim/truth", GroundTruth)
    target = next(o for o in truth.objects if o.name == "target")
    x, y = truth.robot.x + rng.uniform(-0.3, 0.3), truth.robot.y + rng.uniform(-0.3, 0.3)
    sim.place_robot(x, y, math.atan2(target.y - y, target.x - x) + rng.uniform(-0.3, 0.3))


def still_after(sim: SimRemote, over: float = 0.5, settle: float = 0.3) -> bool:
    """Whether the robot moves less than 1 cm over ``over`` s, from ``settle`` s (sim time) on: the
    watchdog's 0.2 s and the braking."""
    stopped = sim.latest("sim/truth", GroundTruth)
    deadline = time.monotonic() + 5.0
    first = stopped
    while first.stamp - stopped.stamp < settle and time.monotonic() < deadline:
        time.sleep(0.05)
        first = sim.latest("sim/truth", GroundTruth)
    while time.monotonic() < deadline:
        last = sim.latest("sim/truth", GroundTruth)
        if last.stamp - first.stamp >= over:
            return math.hypot(last.robot.x - first.robot.x, last.robot.y - first.robot.y) < 0.01
        time.sleep(0.05)
    return False


def one_run(system: ComposeSystem, sim: SimRemote, index: int, fault: tuple[str, str] | None,
            rng: random.Random) -> Run:
    random_start(sim, rng)
    label = None
    group = None
    if fault is not None:
        label = f"{fault[0]} {fault[1]}"
        group = os.getpgid(system.pid(fault[1]))  # asked before: `ad ps` is no part of the run
    started = time.monotonic()
    handle = system.client.activate("approach")
    try:
        if fault is not None and group is not None:
            with contextlib.suppress(RequestTimeout):  # still running at the fault's moment: the point
                handle.wait(timeout=rng.uniform(0.5, 3.0))
            os.killpg(group, signal.SIGSTOP if fault[0] == "hang" else signal.SIGKILL)
        final = handle.wait(timeout=90.0)
        if fault is not None:
            stopped = still_after(sim)
            ok = final.state is SkillState.FAILED and fault[1] in final.detail and stopped
        else:
            ok = final.state is SkillState.SUCCEEDED
    finally:
        if fault is not None and fault[0] == "hang" and group is not None:
            os.killpg(group, signal.SIGCONT)
        handle.close()
    seen = "" if ok or fault is not None else last_seen(system)
    return Run(index, label, final.state, final.detail, time.monotonic() - started, final.error, ok, seen)


def last_seen(system: ComposeSystem) -> str:
    """approach's last status and object_center's last centre: why a run failed that should not have."""
    parts = []
    for ref, cls in (("approach/status", ApproachStatus), ("object_center/center", ObjectCenter)):
        try:
            value = system.client.get_as(ref, cls, timeout=1.0)
        except ADError as exc:
            parts.append(f"{ref}: {exc}")
            continue
        parts.append(f"{ref}: {value.model_dump_json(exclude_none=True)[:300]}")
    return "; ".join(parts)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--runs", type=int, default=50)
    parser.add_argument("--fault-every", type=int, default=10)
    parser.add_argument("--seed", type=int, default=1)
    args = parser.parse_args()
    rng = random.Random(args.seed)
    runs: list[Run] = []
    state_dir = Path(os.environ.get("TMPDIR", "/tmp")) / f"ad-soak-{os.getpid()}"
    with ComposeSystem(ROOT / "compose.yaml", SERVICES, state_dir=state_dir) as system:
        sim = SimRemote.for_client(system.client)
        first: dict[str, tuple[int, float, int]] = {}
        faults = 0
        for index in range(1, args.runs + 1):
            wait_idle(system, 60.0)
            fault = None
            if args.fault_every and index % args.fault_every == 0:
                fault = ("hang" if faults % 2 == 0 else "kill", rng.choice(FAULTABLE))
                faults += 1
            run = one_run(system, sim, index, fault, rng)
            runs.append(run)
            print(f"run {index:3d} {run.fault or '':22s} {run.state.value:9s} {'ok ' if run.ok else 'BAD'} "
                  f"{run.seconds:5.1f} s  {run.detail}", flush=True)
            if index == min(5, args.runs):
                first = snapshot(system)
        wait_idle(system, 60.0)
        last = snapshot(system)
        lost = {s.skill: {i.name: i.lost for i in [*s.inputs, *s.child_commands]}
                for s in system.client.list_skills(timeout=2.0) if s.skill in SKILLS}
    clean = [r for r in runs if r.fault is None]
    faulted = [r for r in runs if r.fault is not None]
    print(f"\nruns {len(runs)}: not faulted {sum(r.ok for r in clean)}/{len(clean)} succeeded; "
          f"faulted {sum(r.ok for r in faulted)}/{len(faulted)} failed with the right cause and a still robot")
    for r in runs:
        if not r.ok:
            print(f"  run {r.index}: {r.fault or 'no fault'}: {r.state.value}: {r.detail}")
            if r.seen:
                print(f"    last seen: {r.seen}")
    errors = [abs(r.error) for r in clean if r.ok and r.error is not None]
    if errors:
        print(f"final distance error (m): median {statistics.median(errors):.3f}, max {max(errors):.3f}, "
              f"stdev {statistics.pstdev(errors):.3f}")
    print(f"\n{'process':14s} {'RSS after 5 MB':>14s} {'RSS end MB':>10s} {'growth':>7s} {'threads':>9s}")
    worst = 0.0
    for name in SERVICES:
        if name not in first or name not in last:
            continue
        (pid0, rss0, th0), (pid1, rss1, th1) = first[name], last[name]
        growth = rss1 - rss0 if pid0 == pid1 else float("nan")
        if pid0 == pid1:
            worst = max(worst, growth)
        note = "" if pid0 == pid1 else " (restarted)"
        print(f"{name:14s} {rss0:14.1f} {rss1:10.1f} {growth:7.1f} {th0:4d}->{th1:<4d}{note}")
    counted = ", ".join(f"{skill}.{name} {n}" for skill in sorted(lost) for name, n in sorted(lost[skill].items()))
    print(f"samples lost (per input, since each skill's server started; a killed one restarts at 0): {counted}")
    ok = all(r.ok for r in runs) and worst <= GROWTH_LIMIT_MB
    print(f"\nsoak: {'OK' if ok else 'FAILED'} (largest growth {worst:.1f} MB, limit {GROWTH_LIMIT_MB:g} MB)")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
