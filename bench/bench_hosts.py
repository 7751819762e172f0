"""Skill hosts against separate processes (issue 17, item 5), each figure beside its baseline from the same run.

    python bench/bench_hosts.py [--hops 400] [--no-approach]

1. Memory: the approach's four skills (object_center, watch, orientation, approach) as four
   ``ad run`` processes (the sum of their resident memory) against one ``ad run object_center
   watch orientation approach`` host. Target: the host under a third of the four.
2. Hop: a data object from one skill's step to the next skill's step (bench/host_skills.py's
   hop_source -> hop_sink, stepping on delivery), the two in one host (handed over in process)
   against two processes (zenoh, through the router). Target: in-host median under 20 us.
3. Camera to actuator: the approach system of compose.yaml (router, memory, simulator in real
   time at 30 Hz, the skills) running the visual approach, its skills as four processes against
   compose.hosted.yaml's one host: the turret path's latency from the frame's render completing
   to its command taking effect in the simulator, per hop, from the frame's provenance
   (``sim/latency``, as bench/bench_e2e.py reads it). Target: hosted median under the
   separate-process median.

Timing figures depend on the machine's load: compare each to its baseline in the same run.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import threading
import time
from collections.abc import Sequence
from pathlib import Path

import psutil

from ad_arch.errors import RequestTimeout
from ad_arch.testing import ComposeSystem, System, ad_command
from ad_arch.wire import decode_sample_as, encoding_of
from schemas import encode
from schemas.sim import LatencyReport, PathLatency

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(HERE))
from bench_e2e import PARAMS as E2E_PARAMS  # noqa: E402  # the bench's own, beside it
from bench_e2e import TURRET_PATH  # noqa: E402
from host_skills import HopResult, Stimulus  # noqa: E402

APPROACH_SKILLS = ("object_center", "watch", "orientation", "approach")


def resident_mb(pid: int) -> tuple[float, int]:
    """Resident memory (MB) and thread count of a process and its children (a wrapper's child)."""
    process = psutil.Process(pid)
    rss, threads = 0.0, 0
    for each in [process, *process.children(recursive=True)]:
        rss += each.memory_info().rss / 2**20
        threads += each.num_threads()
    return rss, threads


def settle_memory(pids: Sequence[int], period: float = 0.5, rounds: int = 20) -> list[tuple[float, int]]:
    """Each process's memory once it stops growing (start-up done), or after ``rounds`` periods."""
    previous = [resident_mb(pid) for pid in pids]
    for _ in range(rounds):
        time.sleep(period)  # readiness-ok: nothing signals that a process's imports and threads are done
        now = [resident_mb(pid) for pid in pids]
        if all(abs(a[0] - b[0]) < 0.5 for a, b in zip(now, previous, strict=True)):
            return now
        previous = now
    return previous


def pct(samples: Sequence[float], q: float) -> float:
    ordered = sorted(samples)
    return ordered[min(len(ordered) - 1, int(q * len(ordered)))]


def line(label: str, samples: Sequence[float], unit: str = "us") -> str:
    return (f"  {label:<28} median {statistics.median(samples):9.1f} {unit}   p99 {pct(samples, 0.99):9.1f} {unit}"
            f"   (n={len(samples)})")


# ------------------------------------------------------------------ 1. memory

def measure_memory() -> tuple[float, int, float, int, list[tuple[str, float, int]]]:
    with System() as system:
        separate = {name: system.start_skill(name) for name in APPROACH_SKILLS}
        figures = settle_memory([p.pid for p in separate.values()])
        each = [(name, rss, threads) for name, (rss, threads) in zip(separate, figures, strict=True)]
        for process in separate.values():
            process.stop()
        for name in APPROACH_SKILLS:
            system.wait_gone(system.keys.alive_skill(name))
        host = system.start("host", ad_command("run", *APPROACH_SKILLS))
        for name in APPROACH_SKILLS:
            system.wait_alive(system.keys.alive_skill(name), host)
        ((host_rss, host_threads),) = settle_memory([host.pid])
    return (sum(r for _, r, _ in each), sum(t for _, _, t in each), host_rss, host_threads, each)


# ------------------------------------------------------------------ 2. hop

def measure_hop(system: System, n: int) -> list[float]:
    """n stimuli, one at a time: the hop of each (us), as the sink measured it."""
    client = system.client
    results: dict[int, float] = {}
    arrived = threading.Condition()

    def on_result(sample: object) -> None:
        result = decode_sample_as(sample, HopResult)  # type: ignore[arg-type]
        with arrived:
            results[result.seq] = result.latency_ns / 1e3
            arrived.notify_all()

    sub = client.session.declare_subscriber(system.keys.data("hop_sink", "result"), on_result)
    pub = client.session.declare_publisher(system.keys.data("bench", "stimulus"), encoding=encoding_of(Stimulus))
    source, sink = client.activate("hop_source"), client.activate("hop_sink")
    try:
        for seq in range(n + 20):
            pub.put(encode(Stimulus(seq=seq)))
            with arrived:
                if not arrived.wait_for(lambda seq=seq: seq in results, timeout=5.0):
                    raise RuntimeError(f"no hop result for stimulus {seq}")
    finally:
        sink.deactivate()
        source.deactivate()
        sub.undeclare()
        pub.undeclare()
    return [results[seq] for seq in range(20, n + 20)]  # the first 20 warm up


def hop_pair(n: int, hosted: bool) -> list[float]:
    with System() as system:
        command = [sys.executable, str(HERE / "host_skills.py")]
        common = ["--connect", system.endpoint, "--robot", system.robot]
        groups = [["hop_source", "hop_sink"]] if hosted else [["hop_source"], ["hop_sink"]]
        for group in groups:
            process = system.start("+".join(group), [*command, *group, *common])
            for name in group:
                system.wait_alive(system.keys.alive_skill(name), process)
        return measure_hop(system, n)


# ------------------------------------------------------------------ 3. camera to actuator

def camera_to_actuator(hosted: bool, seconds: float) -> PathLatency | None:
    """The turret path's figures from the simulator's sim/latency (bench_e2e's measure) after
    ``seconds`` of the approach, the skills as four processes or in compose.hosted.yaml's host."""
    files = [ROOT / "compose.yaml"] + ([ROOT / "compose.hosted.yaml"] if hosted else [])
    services = ["router", "memory", "sim", *(["skills"] if hosted else APPROACH_SKILLS)]
    with tempfile.TemporaryDirectory() as state, \
            ComposeSystem(files, services, state_dir=Path(state), env={"AD_SIM_MODE": "realtime"}) as system:
        handle = system.client.activate("approach", E2E_PARAMS)
        try:
            final = handle.wait(timeout=seconds)
            print(f"  note: approach ended {final.state.value} ({final.detail}) before {seconds:g} s")
        except RequestTimeout:
            handle.deactivate()
        handle.close()
        for answer in system.client.session.get(system.keys.sim_latency(), timeout=5.0):
            if answer.ok is not None:
                report = decode_sample_as(answer.ok, LatencyReport)
                return next((p for p in report.paths if p.actuator == "turret" and p.path == TURRET_PATH), None)
    return None


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--hops", type=int, default=400, help="hops timed per configuration")
    parser.add_argument("--no-approach", action="store_true", help="skip the camera-to-actuator runs")
    parser.add_argument("--seconds", type=float, default=12.0, help="how long each approach runs (default 12)")
    args = parser.parse_args()
    print(f"machine: {psutil.cpu_count()} cores, load average {' '.join(f'{x:.1f}' for x in psutil.getloadavg())}")
    met: list[tuple[str, bool]] = []

    print("\n1. memory: the approach's four skills")
    total, total_threads, host_rss, host_threads, each = measure_memory()
    for name, rss, threads in each:
        print(f"  {name:<28} {rss:7.1f} MB  {threads:3d} threads  (a process of its own)")
    print(f"  {'four processes':<28} {total:7.1f} MB  {total_threads:3d} threads")
    print(f"  {'one host':<28} {host_rss:7.1f} MB  {host_threads:3d} threads   {host_rss / total:.2f}x the four")
    met.append((f"host memory under a third of four processes ({host_rss:.0f} MB vs {total / 3:.0f} MB)",
                host_rss < total / 3))

    print(f"\n2. hop: hop_source's step -> hop_sink's step, {args.hops} hops each")
    separate = hop_pair(args.hops, hosted=False)
    hosted = hop_pair(args.hops, hosted=True)
    print(line("two processes (zenoh)", separate))
    print(line("one host (in process)", hosted))
    print(f"  in-host median {statistics.median(hosted) / statistics.median(separate):.3f}x the separate processes'")
    met.append((f"in-host hop median under 20 us ({statistics.median(hosted):.1f} us)", statistics.median(hosted) < 20))

    if not args.no_approach:
        print(f"\n3. camera to actuator: the visual approach, realtime, camera 30 Hz, {args.seconds:g} s each "
              "(sim/latency, as bench/bench_e2e.py)")
        paths: dict[str, PathLatency | None] = {}
        for label, is_hosted in (("four processes", False), ("one host", True)):
            path = paths[label] = camera_to_actuator(is_hosted, args.seconds)
            if path is None:
                print(f"  {label}: no turret command descending from a frame took effect")
                continue
            print(f"  {label}: {' -> '.join(path.path)} ({path.count} commands)")
            for hop in [path.render, *path.hops, path.total]:
                print(f"    {hop.hop:<46} median {hop.median * 1e3:7.2f} ms   p99 {hop.p99 * 1e3:7.2f} ms")
        separate_path, hosted_path = paths["four processes"], paths["one host"]
        if separate_path is not None and hosted_path is not None:
            sep, host = separate_path.total.median * 1e3, hosted_path.total.median * 1e3
            print(f"  render end -> applied: hosted median {host:.2f} ms, four processes {sep:.2f} ms "
                  f"({host / sep:.2f}x)")
            met.append((f"camera-to-actuator median hosted under separate ({host:.2f} ms vs {sep:.2f} ms)",
                        host < sep))

    print("\ntargets:")
    for target, ok in met:
        print(f"  {'met   ' if ok else 'MISSED'} {target}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
