"""Cost as work grows (issue 17, item 6): idle skills as separate processes and in one skill host.

    python bench/bench_cost.py [--sizes 1,5,20,50] [--idle-window 5] [--round-trips 20] [--publications 40]

For each N of ``--sizes``: N idle skills (bench/host_skills.py's ``idle_<n>``) and the publisher
``hop_source``, first as N + 1 processes, then as one host. Printed, for each:

- resident memory (MB, all the processes) and threads;
- CPU at idle (% of one core, over ``--idle-window`` s) and wake-ups per second (voluntary
  context switches) of the Python threads and of zenoh's runtime threads. Target: 0 % CPU and no
  Python wake-up at idle (no polling); zenoh's keep-alives are what is left, one set per session;
- the activation round trip of idle_0: ``activate`` until its reply, ``deactivate`` until its
  final report (medians);
- with N of at least 50 (the largest size): a data object's fan-out, hop_source's stamp to 1, 10
  and 50 activated subscribers, until the last of them has stepped (median and p99).

Each configuration is its own baseline for the other (the same run, the same machine): timing
figures depend on the machine's load, which is printed.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import threading
import time
from collections.abc import Sequence
from pathlib import Path

import psutil
import zenoh

from ad_arch.testing import System
from ad_arch.wire import decode_sample_as, encoding_of
from schemas import encode

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
from bench_hosts import pct, settle_memory  # noqa: E402  # the bench's own helpers, beside it
from host_skills import HopResult, Stimulus  # noqa: E402

FAN_OUTS = (1, 10, 50)


def wakeups(pid: int) -> tuple[int, int]:
    """Voluntary context switches so far of (the Python threads, the other threads) of ``pid``:
    a Python thread keeps the interpreter's name, zenoh's runtime threads have their own."""
    task_dir = Path(f"/proc/{pid}/task")
    main_name = (task_dir / str(pid) / "comm").read_text().strip()
    python = other = 0
    for task in task_dir.iterdir():
        try:
            name = (task / "comm").read_text().strip()
            status = (task / "status").read_text()
        except OSError:  # the thread ended meanwhile
            continue
        switches = next(int(row.split()[1]) for row in status.splitlines() if row.startswith("voluntary_ctxt"))
        if name == main_name:
            python += switches
        else:
            other += switches
    return python, other


def idle_cost(pids: Sequence[int], window: float) -> tuple[float, float, float]:
    """(CPU % of one core, Python wake-ups/s, runtime wake-ups/s) of ``pids`` over ``window`` s."""
    processes = [psutil.Process(pid) for pid in pids]
    cpu0 = sum(p.cpu_times().user + p.cpu_times().system for p in processes)
    wake0 = [wakeups(pid) for pid in pids]
    t0 = time.monotonic()
    time.sleep(window)  # readiness-ok: the idle window itself, measured
    elapsed = time.monotonic() - t0
    cpu1 = sum(p.cpu_times().user + p.cpu_times().system for p in processes)
    wake1 = [wakeups(pid) for pid in pids]
    python = sum(b[0] - a[0] for a, b in zip(wake0, wake1, strict=True)) / elapsed
    other = sum(b[1] - a[1] for a, b in zip(wake0, wake1, strict=True)) / elapsed
    return 100.0 * (cpu1 - cpu0) / elapsed, python, other


def round_trips(system: System, n: int) -> tuple[float, float]:
    """Medians (ms) of idle_0's activation reply and of its deactivation until the final report."""
    activate, deactivate = [], []
    for _ in range(n):
        t0 = time.perf_counter()
        handle = system.client.activate("idle_0")
        t1 = time.perf_counter()
        handle.deactivate()
        t2 = time.perf_counter()
        handle.close()
        activate.append((t1 - t0) * 1e3)
        deactivate.append((t2 - t1) * 1e3)
    return statistics.median(activate), statistics.median(deactivate)


def fan_out(system: System, subscribers: int, publications: int) -> list[float]:
    """hop_source's stamp to ``subscribers`` idle skills: until the last one stepped (us), per publication."""
    client = system.client
    results: dict[int, list[float]] = {}
    arrived = threading.Condition()

    def on_result(sample: zenoh.Sample) -> None:
        result = decode_sample_as(sample, HopResult)
        with arrived:
            results.setdefault(result.seq, []).append(result.latency_ns / 1e3)
            arrived.notify_all()

    subs = [client.session.declare_subscriber(system.keys.data(f"idle_{i}", "result"), on_result)
            for i in range(subscribers)]
    pub = client.session.declare_publisher(system.keys.data("bench", "stimulus"), encoding=encoding_of(Stimulus))
    handles = [client.activate("hop_source"), *(client.activate(f"idle_{i}") for i in range(subscribers))]
    warmup = 5
    try:
        for seq in range(publications + warmup):
            pub.put(encode(Stimulus(seq=seq)))
            with arrived:
                if not arrived.wait_for(lambda seq=seq: len(results.get(seq, ())) >= subscribers, timeout=10.0):
                    raise RuntimeError(f"publication {seq} reached {len(results.get(seq, ()))} of {subscribers}")
    finally:
        for handle in reversed(handles):
            handle.deactivate()
            handle.close()
        for sub in subs:
            sub.undeclare()
        pub.undeclare()
    return [max(results[seq]) for seq in range(warmup, publications + warmup)]


def run_configuration(n: int, hosted: bool, args: argparse.Namespace) -> dict[str, object]:
    names = ["hop_source", *(f"idle_{i}" for i in range(n))]
    command = [sys.executable, str(HERE / "host_skills.py")]
    with System(ready_timeout=600.0) as system:
        common = ["--connect", system.endpoint, "--robot", system.robot]
        groups = [names] if hosted else [[name] for name in names]
        started = time.monotonic()
        processes = [system.start("+".join(g) if len(g) < 3 else "host", [*command, *g, *common]) for g in groups]
        for group, process in zip(groups, processes, strict=True):
            for name in group:
                system.wait_alive(system.keys.alive_skill(name), process)
        up = time.monotonic() - started
        pids = [p.pid for p in processes if p.pid is not None]
        memory = settle_memory(pids)
        cpu, python_wakeups, runtime_wakeups = idle_cost(pids, args.idle_window)
        activate_ms, deactivate_ms = round_trips(system, args.round_trips)
        fans = {m: fan_out(system, m, args.publications) for m in FAN_OUTS if m <= n and n == max(args.sizes)}
    return {"up": up, "rss": sum(r for r, _ in memory), "threads": sum(t for _, t in memory), "cpu": cpu,
            "python_wakeups": python_wakeups, "runtime_wakeups": runtime_wakeups, "activate": activate_ms,
            "deactivate": deactivate_ms, "fans": fans, "per_process": memory}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--sizes", type=lambda text: [int(x) for x in text.split(",")], default=[1, 5, 20, 50],
                        help="numbers of idle skills (default 1,5,20,50)")
    parser.add_argument("--idle-window", type=float, default=5.0, help="seconds of idle measured (default 5)")
    parser.add_argument("--round-trips", type=int, default=20, help="activations timed (default 20)")
    parser.add_argument("--publications", type=int, default=40, help="publications timed per fan-out (default 40)")
    args = parser.parse_args()
    print(f"machine: {psutil.cpu_count()} cores, load average {' '.join(f'{x:.1f}' for x in psutil.getloadavg())}")
    rows = []
    for n in args.sizes:
        for hosted in (False, True):
            label = f"{n} idle, {'one host' if hosted else f'{n + 1} processes'}"
            print(f"... {label}", flush=True)
            figures = run_configuration(n, hosted, args)
            rows.append((label, figures))
    print(f"\n{'configuration':<26} {'up s':>6} {'RSS MB':>8} {'threads':>8} {'CPU %':>6} {'py wake/s':>10} "
          f"{'zenoh wake/s':>12} {'activate ms':>12} {'deactivate ms':>14}")
    for label, f in rows:
        print(f"{label:<26} {f['up']:6.1f} {f['rss']:8.1f} {f['threads']:8d} {f['cpu']:6.2f} "
              f"{f['python_wakeups']:10.1f} {f['runtime_wakeups']:12.1f} {f['activate']:12.1f} {f['deactivate']:14.1f}")
    single = [f for label, f in rows if label.startswith("1 idle,") and "processes" in label]
    if single:
        per = single[0]["per_process"]
        print(f"\none skill process: {statistics.median(r for r, _ in per):.1f} MB resident, "
              f"{statistics.median(t for _, t in per):.0f} threads (median of {len(per)})")
    fan_rows = [(label, f["fans"]) for label, f in rows if f["fans"]]
    if fan_rows:
        print("\nfan-out of hop_source's stamp, until the last subscriber stepped:")
        for label, fans in fan_rows:
            for m, samples in fans.items():
                print(f"  {label:<26} to {m:2d}: median {statistics.median(samples):9.1f} us   "
                      f"p99 {pct(samples, 0.99):9.1f} us")
    print("\ntargets:")
    for label, f in rows:
        processes = len(f["per_process"])
        print(f"  {'met   ' if f['python_wakeups'] == 0 else 'MISSED'} idle without polling, {label}: "
              f"{f['python_wakeups']:.1f} Python wake-ups/s; {f['cpu'] / processes:.2f} % CPU per process, "
              f"{f['runtime_wakeups'] / processes:.1f} zenoh wake-ups/s per session (its keep-alives)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
