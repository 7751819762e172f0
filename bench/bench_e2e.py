"""Camera-to-actuator latency: from a frame's render completing to the command it causes taking effect.

    python bench/bench_e2e.py [--seconds 12] [--frames 300] [--hosted] [--peer] [--repeat 1] [--paced-hops 150]

Processes: compose.yaml's approach system on the local launcher (``ad_arch.testing.ComposeSystem``:
router, memory, the simulator in real time with the camera at 30 Hz, object_center, watch,
orientation and approach, each its own process). approach runs on the shipped weights for
``--seconds``; then the simulator's own figures, ``sim/latency`` (docs/latency.md), are read:
for each path a command took, median and p99 per hop, from the stamps its frame's provenance
collected on the way. The turret's path is the one the issue names: the camera frame ->
object_center's ``center`` -> watch's command -> approach's combination -> the simulator.

Baseline: the same skill classes in one process through the public in-process harness
(``simulator.inprocess.WorldSkillRunner``, each skill in an ``ad_arch.testing.SkillHarness``), a
frame rendered by the simulator's own sensor table, ``--frames`` frames: the same hops, timed in
the harness's output sinks. It runs twice: frames back to back (the baseline the 1.5x target is
judged against), and paced at the camera's 30 Hz of wall time, idle in between as the system in
real time is, so that its Python runs as cold as the processes' (the like-for-like ratio, printed
beside the other). A raw zenoh hop paced the same way (``--paced-hops``, through the router and
between peers) shows what each process boundary costs at that pace before any of ad_arch's work.

``--hosted`` runs the same system a second time with compose.hosted.yaml layered over it (the
four approach skills in one skill host, docs/hosts.md) and prints its figures and targets too.
``--peer`` runs each layout again with the simulator and the skills as zenoh peers that exchange
data directly, not through the router (compose.peer.yaml, or compose.hosted.peer.yaml over the
hosted layout). ``--repeat N`` runs the baseline and every layout N times in turn, each ratio
against its own round's baseline, so that the load's swings fall on every layout alike.

Targets: median under 10 ms end to end excluding rendering, and at most 1.5x the in-process
baseline. Wall time, so a loaded machine shows in both.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from ad_arch.errors import RequestTimeout
from ad_arch.learning.messages import NetworkSource
from ad_arch.testing import ComposeSystem, System
from ad_arch.wire import decode_sample_as
from ad_arch.zenoh_config import ZenohOptions
from bench_hop import PingPong, measure_interleaved, peer_session
from schemas import Message
from schemas.sim import LatencyReport, PathLatency
from simulator.inprocess import WorldSkillRunner
from simulator.schedule import steps_for
from simulator.sensors import SensorSampler
from simulator.world import SimConfig, SimWorld
from skills.approach import ApproachParams

ROOT = Path(__file__).resolve().parent.parent
SERVICES = ["router", "memory", "sim", "object_center", "watch", "orientation", "approach"]
HOSTED_SERVICES = ["router", "memory", "sim", "skills"]
CAMERA_HZ = 30.0
TARGET_MS = 10.0
TARGET_RATIO = 1.5
TURRET_PATH = ["sim", "object_center", "watch", "approach", "sim"]
PARAMS = ApproachParams(network=NetworkSource.SHIPPED, timeout=600.0, lost_timeout=600.0)


def ms(seconds: float) -> str:
    return f"{seconds * 1e3:8.2f}"


# ------------------------------------------------------------------ processes
def compose_files(hosted: bool, peer: bool) -> list[Path]:
    files = [ROOT / "compose.yaml"] + ([ROOT / "compose.hosted.yaml"] if hosted else [])
    if peer:
        files.append(ROOT / ("compose.hosted.peer.yaml" if hosted else "compose.peer.yaml"))
    return files


def processes(seconds: float, hosted: bool = False, peer: bool = False) -> LatencyReport:
    files = compose_files(hosted, peer)
    with tempfile.TemporaryDirectory(prefix="ad-bench-e2e-") as state, \
            ComposeSystem(files, HOSTED_SERVICES if hosted else SERVICES, state_dir=Path(state),
                          env={"AD_SIM_MODE": "realtime"}) as system:
        handle = system.client.activate("approach", PARAMS)
        try:
            final = handle.wait(timeout=seconds)  # it may reach the target first
            print(f"note: approach ended {final.state.value} ({final.detail}) before {seconds:g} s", file=sys.stderr)
        except RequestTimeout:
            handle.deactivate()
        handle.close()
        # The latest report (one a second while commands come) covers the run's latest commands.
        for answer in system.client.session.get(system.keys.sim_latency(), timeout=5.0):
            if answer.ok is not None:
                return decode_sample_as(answer.ok, LatencyReport)
    raise SystemExit("the simulator published no sim/latency: no command descending from a frame took effect")


# ------------------------------------------------------------------ in one process
class InProcessTimes:
    """Wall stamps of one frame's way through the harness: render, each skill's output, the command applied."""

    def __init__(self) -> None:
        self.rows: list[list[float]] = []
        self._frame: dict[str, float] = {}

    def stamp(self, what: str) -> None:
        self._frame[what] = time.perf_counter()

    def sink(self, what: str) -> Callable[[str, Message], None]:
        def on_output(out: str, message: Message) -> None:
            if out == "turret" or out == "center":
                self.stamp(what)
                if what == "approach" and {"render start", "render end", "object_center", "watch"} <= set(self._frame):
                    f = self._frame
                    self.rows.append([f["render end"] - f["render start"], f["object_center"] - f["render end"],
                                      f["watch"] - f["object_center"], f["approach"] - f["watch"],
                                      f["approach"] - f["render end"]])
                    self._frame = {}
        return on_output


def in_process(frames: int, *, paced: bool = False) -> np.ndarray:
    """The turret's hops in one process; ``paced``: a frame every camera period of wall time, idle
    in between as in real time, rather than back to back."""
    config = SimConfig(world="visual_target", start="approach")
    world = SimWorld(config)
    times = InProcessTimes()
    sampler = SensorSampler()

    def camera() -> Message:
        times.stamp("render start")
        frame = sampler.sample(world, "camera")
        times.stamp("render end")
        return frame

    period = steps_for(1.0 / CAMERA_HZ, config.timestep) * config.timestep
    runner = WorldSkillRunner(world, period, sources={"camera": camera})
    try:
        runner.activate("approach", PARAMS)
        for name in ("object_center", "watch", "approach"):
            runner.harness(name).on_output(times.sink(name))
        next_frame = time.perf_counter()
        for _ in range(frames):
            if paced:
                next_frame += period
                time.sleep(max(0.0, next_frame - time.perf_counter()))  # pacing, as the real-time simulator does
            runner.step()
            if "approach" not in runner.active():
                break
    finally:
        runner.close()
        world.close()
    return np.asarray(times.rows)


# ------------------------------------------------------------------ a raw hop at the camera's pace
def paced_raw_hop(mode: str, n: int) -> float:
    """Median one-way s of a raw zenoh hop (bench_hop.py's raw echo) paced at the camera's rate:
    what a hop between processes costs at that pace before any of ad_arch's work."""
    with System() as system, contextlib.ExitStack() as stack:
        proc = system.start("echo-raw", [sys.executable, str(ROOT / "bench" / "hop_echo.py"), "raw", "--connect",
                                         system.endpoint, "--robot", system.robot, "--mode", mode])
        system.wait_alive(f"bench/{system.robot}/alive/raw", proc)
        session = system.client.session if mode == "client" else stack.enter_context(
            peer_session(ZenohOptions(mode="peer", connect=(system.endpoint,), robot=system.robot), peers=1))
        ping = PingPong(session, f"bench/{system.robot}/raw/ping", f"bench/{system.robot}/raw/pong")
        payload = bytes(200)  # a command's size; a frame header is smaller
        try:
            (median, _), = measure_interleaved({"raw": (ping, lambda: payload)}, n, warmup=20,
                                                pause=1.0 / CAMERA_HZ).values()
        finally:
            ping.close()
    return median


# ------------------------------------------------------------------ report
def show_path(path: PathLatency) -> None:
    print(f"\n{path.actuator}: {' -> '.join(path.path)} ({path.count} commands)")
    print(f"  {'hop':<48} {'median ms':>9} {'p99 ms':>8}")
    for hop in [path.render, *path.hops, path.total]:
        print(f"  {hop.hop:<48} {ms(hop.median):>9} {ms(hop.p99):>8}")


def show_baseline(baseline: np.ndarray, how: str) -> float:
    names = ["render", "render end -> object_center output", "-> watch output", "-> approach output (applied)",
             "render end -> applied"]
    print(f"in one process (WorldSkillRunner, {len(baseline)} frames, {how}):")
    print(f"  {'hop':<48} {'median ms':>9} {'p99 ms':>8}")
    for i, name in enumerate(names):
        column = baseline[:, i]
        print(f"  {name:<48} {ms(float(np.median(column))):>9} {ms(float(np.percentile(column, 99))):>8}")
    return float(np.median(baseline[:, -1]))


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seconds", type=float, default=12.0, help="how long approach runs through processes")
    parser.add_argument("--frames", type=int, default=300, help="frames through the in-process harness")
    parser.add_argument("--hosted", action="store_true",
                        help="also run the approach skills in one host (compose.hosted.yaml)")
    parser.add_argument("--peer", action="store_true",
                        help="also run each layout with the simulator and the skills as zenoh peers "
                             "(compose.peer.yaml, compose.hosted.peer.yaml)")
    parser.add_argument("--paced-hops", type=int, default=150,
                        help="raw zenoh round trips (client, then peer) paced at the camera's rate, timing a hop "
                             "at that pace; 0 skips")
    parser.add_argument("--repeat", type=int, default=1,
                        help="rounds of the baseline and every layout, in turn; the summary gives each "
                             "layout's median over the rounds")
    args = parser.parse_args()

    layouts = [(hosted, peer) for hosted in ((False, True) if args.hosted else (False,))
               for peer in ((False, True) if args.peer else (False,))]
    status = 0
    summary: list[str] = []
    # per layout: (median, p99, ratio back to back, ratio paced) of each round
    figures: dict[str, list[tuple[float, float, float, float]]] = {}
    for round_ in range(max(1, args.repeat)):
        print(f"\n=== round {round_ + 1}/{max(1, args.repeat)}")
        baseline = in_process(args.frames)
        paced = in_process(args.frames, paced=True)
        hops = {mode: paced_raw_hop(mode, args.paced_hops) for mode in ("client", "peer")} if args.paced_hops else {}
        loads = [os.getloadavg()[0]]  # after the baseline, then after each run
        runs: list[tuple[str, LatencyReport]] = []
        for hosted, peer in layouts:
            label = " + ".join(f.name for f in compose_files(hosted, peer))
            runs.append((label, processes(args.seconds, hosted=hosted, peer=peer)))
            loads.append(os.getloadavg()[0])
        if len(baseline) == 0 or len(paced) == 0:
            print("\nthe in-process harness timed no frame: no baseline", file=sys.stderr)
            return 1
        base = show_baseline(baseline, "frames back to back")
        base_paced = show_baseline(paced, f"paced at {CAMERA_HZ:g} Hz of wall time")
        for mode, hop in hops.items():
            print(f"a raw zenoh hop ({mode}s) paced at {CAMERA_HZ:g} Hz: {hop * 1e3:.2f} ms one way")
        for label, report in runs:
            print(f"\nprocesses ({label}, realtime, camera 30 Hz), from sim/latency:")
            for path in report.paths:
                show_path(path)
            turret = next((p for p in report.paths if p.actuator == "turret" and p.path == TURRET_PATH), None)
            if turret is None:
                print(f"\n{label}: no turret command descending from a frame took effect: no figures",
                      file=sys.stderr)
                status = 1
                continue
            median = turret.total.median
            ratio = median / base if base > 0 else float("inf")
            ratio_paced = median / base_paced if base_paced > 0 else float("inf")
            print(f"\n{label}: turret, render end -> applied: median {median * 1e3:.2f} ms, "
                  f"p99 {turret.total.p99 * 1e3:.2f} ms; in one process {base * 1e3:.2f} ms back to back "
                  f"({ratio:.2f}x), {base_paced * 1e3:.2f} ms paced ({ratio_paced:.2f}x)")
            print(f"  target median < {TARGET_MS:g} ms excluding rendering: "
                  f"{'met' if median * 1e3 < TARGET_MS else 'not met'}")
            print(f"  target <= {TARGET_RATIO}x the in-process baseline: back to back "
                  f"{'met' if ratio <= TARGET_RATIO else 'not met'}, "
                  f"paced {'met' if ratio_paced <= TARGET_RATIO else 'not met'}")
            figures.setdefault(label, []).append((median, turret.total.p99, ratio, ratio_paced))
        paced_hops = "".join(f"raw hop paced ({mode}) {hop * 1e3:.2f} ms; " for mode, hop in hops.items())
        summary.append(f"round {round_ + 1}: in one process {base * 1e3:.2f} ms back to back, "
                       f"{base_paced * 1e3:.2f} ms paced; {paced_hops}load average "
                       f"{', '.join(f'{load:.1f}' for load in loads)} after the baseline and each run")
        summary.extend(f"  {label:<62} {figures[label][-1][0] * 1e3:8.2f} {figures[label][-1][1] * 1e3:8.2f} "
                       f"{figures[label][-1][2]:6.2f}x {figures[label][-1][3]:6.2f}x"
                       for label, _ in runs if label in figures)
    print(f"\nturret, render end -> applied, ms ({'files':<54} {'median':>8} {'p99':>8} {'ratio':>7} "
          f"{'paced':>7}):")
    print("\n".join(summary))
    if args.repeat > 1:
        print("over the rounds, median (min-max) of each round's median, ratio and ratio to the paced baseline:")
        for label, rows in figures.items():
            medians, ratios, paced_ratios = [r[0] * 1e3 for r in rows], [r[2] for r in rows], [r[3] for r in rows]
            print(f"  {label:<62} {float(np.median(medians)):6.2f} ({min(medians):.2f}-{max(medians):.2f}) ms  "
                  f"{float(np.median(ratios)):5.2f}x ({min(ratios):.2f}-{max(ratios):.2f})  "
                  f"{float(np.median(paced_ratios)):5.2f}x ({min(paced_ratios):.2f}-{max(paced_ratios):.2f})")
    return status


if __name__ == "__main__":
    sys.exit(main())
