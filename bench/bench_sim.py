"""How fast the simulator process runs: ``python bench/bench_sim.py [--seconds 5]``.

Starts a router and ``python -m simulator`` as real processes (``ad_arch.testing.System``),
subscribes to every output as a system of skills would (so every sample really crosses the
network), and prints for each configuration:

* the real-time factor, from the sim clock samples received: sim seconds per wall second;
* the loop's busy fraction, from ``sim/ctl/info``: the share of wall time the simulation loop
  worked rather than waited (the headroom in realtime mode is 1 - busy);
* samples received per wall second of each output.

Targets: realtime with the camera at 30 Hz (320x240) and every sensor keeps a factor >= 1.0;
fast mode runs >= 20x real time without the camera and >= 5x with it at 30 Hz of sim time.
Exits 1 if a target is missed. The figures depend on the machine; the load average is printed
with them, since another busy process on a 2-core machine shows up directly in them.
"""

from __future__ import annotations

import argparse
import os
import sys
import threading
import time
from dataclasses import dataclass

import zenoh

from ad_arch.testing import System
from ad_arch.wire import subscribe_typed
from schemas.robot import SimClock
from simulator.remote import SimRemote

OUTPUTS = ("camera", "turret", "wheels", "odometry", "ranges", "bumper")
WARM_UP_S = 1.0


@dataclass(frozen=True)
class Case:
    name: str
    flags: tuple[str, ...]
    target_factor: float
    # Realtime pacing never runs ahead of the wall clock, so keeping up measures 1.0 give or take
    # the jitter of the clock samples' arrival times at the ends of the window.
    tolerance: float = 0.0


CASES = (
    Case("realtime, camera 30 Hz 320x240, all sensors", ("--mode", "realtime"), 1.0, tolerance=0.01),
    Case("fast, no camera", ("--mode", "fast", "--camera-hz", "0"), 20.0),
    Case("fast, camera 30 Hz (sim time) 320x240", ("--mode", "fast"), 5.0),
)


@dataclass(frozen=True)
class Figures:
    real_time_factor: float
    busy_fraction: float
    rates: dict[str, float]


class Counter:
    def __init__(self) -> None:
        self.count = 0
        self._lock = threading.Lock()

    def __call__(self, _: zenoh.Sample) -> None:
        with self._lock:
            self.count += 1


def measure(case: Case, seconds: float) -> Figures:
    with System() as system:
        process = system.start("sim", [sys.executable, "-m", "simulator", "--start", "paper",
                                       "--camera-width", "320", "--camera-height", "240", *case.flags])
        system.wait_alive(system.keys.alive_sim(), process)
        session, keys = system.client.session, system.keys
        sim = SimRemote.for_client(system.client)
        counters = {name: Counter() for name in (*OUTPUTS, "truth")}
        subscribers = [session.declare_subscriber(keys.sensor(name), counters[name]) for name in OUTPUTS]
        subscribers.append(session.declare_subscriber(keys.sim_truth(), counters["truth"]))
        clock: list[tuple[float, float]] = []
        subscribers.append(subscribe_typed(
            session, keys.sim_clock(), SimClock, lambda _key, c: clock.append((time.monotonic(), c.time))))

        time.sleep(WARM_UP_S)  # a benchmark's measuring window, not synchronisation
        start_counts = {name: c.count for name, c in counters.items()}
        start_clock = len(clock)
        busy = []
        started = time.monotonic()
        while time.monotonic() - started < seconds:
            time.sleep(1.0)
            busy.append(sim.info().loop_busy_fraction)
        elapsed = time.monotonic() - started
        window = clock[start_clock:]
        for sub in subscribers:
            sub.undeclare()
        (wall_0, sim_0), (wall_1, sim_1) = window[0], window[-1]
        return Figures(
            real_time_factor=(sim_1 - sim_0) / (wall_1 - wall_0),
            busy_fraction=sum(busy) / len(busy),
            rates={name: (c.count - start_counts[name]) / elapsed for name, c in counters.items()},
        )


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=5.0, help="measuring window per configuration")
    args = parser.parse_args()
    print(f"{os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.2f} at start; "
          f"{args.seconds:g} s per configuration after {WARM_UP_S:g} s of warm-up")
    missed = 0
    for case in CASES:
        figures = measure(case, args.seconds)
        ok = figures.real_time_factor >= case.target_factor * (1.0 - case.tolerance)
        missed += not ok
        print(f"\n{case.name}")
        within = f" within {case.tolerance:.0%}" if case.tolerance else ""
        print(f"  real-time factor {figures.real_time_factor:7.3f}x  (target >= {case.target_factor:g}x{within}: "
              f"{'met' if ok else 'MISSED'})")
        print(f"  loop busy        {figures.busy_fraction:7.0%}    (headroom {1 - figures.busy_fraction:.0%})")
        print("  received per wall second: " + ", ".join(
            f"{name} {rate:.0f}" for name, rate in figures.rates.items()))
    print(f"\nload average {os.getloadavg()[0]:.2f} at the end")
    return 1 if missed else 0


if __name__ == "__main__":
    sys.exit(main())
