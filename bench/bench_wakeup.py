"""What waking an idle process costs on this machine, without zenoh or Python's threads in the way.

    python bench/bench_wakeup.py [--n 1000] [--rate 30]

Two processes pass one byte back and forth over a pair of pipes: back to back, then with the
machine idle for 1/rate s before each round trip, as the camera-to-actuator path sees it (a frame
every 33 ms at 30 Hz). One-way is half the round trip. The paced figure over the back-to-back one
is the operating system's own price for each wake-up of an idle process, which every hop between
processes pays at least once and the in-process baseline of bench_e2e.py not at all
(docs/latency.md: waking an idle machine).
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--n", type=int, default=1000, help="round trips back to back (a quarter of it paced)")
    parser.add_argument("--rate", type=float, default=30.0, help="paced round trips a second")
    args = parser.parse_args()
    if args.n < 10 or args.rate <= 0:
        parser.error(f"need --n >= 10 and --rate > 0, got --n {args.n} --rate {args.rate:g}")
    ping_r, ping_w = os.pipe()
    pong_r, pong_w = os.pipe()
    child = os.fork()
    if child == 0:
        while (byte := os.read(ping_r, 1)) != b"q":
            os.write(pong_w, byte)
        os._exit(0)

    def one_way() -> float:
        t0 = time.perf_counter()
        os.write(ping_w, b"x")
        os.read(pong_r, 1)
        return (time.perf_counter() - t0) / 2

    def measure(n: int, pause: float) -> list[float]:
        samples = []
        for _ in range(n):
            if pause:
                time.sleep(pause)  # pacing: the machine is to go idle between round trips
            samples.append(one_way())
        return sorted(samples)

    try:
        measure(200, 0.0)
        rows = {"back to back": measure(args.n, 0.0), f"paced {args.rate:g} Hz": measure(args.n // 4, 1 / args.rate)}
    finally:
        os.write(ping_w, b"q")
        os.waitpid(child, 0)
    base = statistics.median(rows["back to back"])
    print(f"{'pipe one-way':<16} {'median us':>10} {'p90 us':>8} {'x back to back':>15}")
    for name, samples in rows.items():
        median = statistics.median(samples)
        print(f"{name:<16} {median * 1e6:>10.1f} {samples[int(0.9 * len(samples))] * 1e6:>8.1f} {median / base:>15.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
