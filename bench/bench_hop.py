"""Data-object hop and activation round trip, against raw zenoh (and dora, if installed).

    python bench/bench_hop.py [--n 2000]

One-way latency is half the round trip of a ping from this process through an echo process and
back, on loopback through an embedded router. Three paths, measured in the same run, one round
trip on each in turn, so that they share the machine's ups and downs:

- raw: eclipse-zenoh bytes, a subscriber that re-publishes the payload without reading it;
- raw bytes: the same, but every end handles the data as Python bytes, as code that uses it
  must (the sender makes bytes from the frame, the echo and the receiver read the payload);
- raw typed: the same, but every end encodes and decodes (and validates) the typed message with
  ad_arch's codec, without the skill server: the cost of typed messages alone;
- ad_arch: a typed message published as a data object; the echo is a real skill process whose
  active object is triggered by the input, validates it, and returns it as its own data object.
  Frames go the way ad_arch sends them (ad_arch.frames): every end here is on one host, so the
  pixels are in each publisher's shared-memory ring and zenoh carries the 68-byte header;
- dora (optional, `pip install -e '.[bench]'`): two dora Python nodes doing the same.

Sizes: a ~200 B message, a 320x240 RGB image and a 1920x1080 RGB one (hd). With ``--paced 30``,
the small hop once more with the machine idle for a camera period before each round trip, as on
the camera-to-actuator path (docs/latency.md: waking an idle machine). Then: activation round trip (activate, then
the first report), and the crash report: a skill killed with SIGKILL while active, until its
activator holds the failed final report.
"""

from __future__ import annotations

import argparse
import contextlib
import itertools
import signal
import statistics
import sys
import threading
import time
from pathlib import Path

import numpy as np
import zenoh

from ad_arch.frames import FramePublisher, subscribe_frames
from ad_arch.keys import KeyLayout
from ad_arch.testing import System
from ad_arch.wire import decode_sample_as, encode, encoding_of
from ad_arch.zenoh_config import ZenohOptions, open_session
from hop_messages import IMAGE_SHAPES, TYPED_KINDS, SmallSample
from schemas.control import SkillState
from schemas.robot import CameraImage

HERE = Path(__file__).resolve().parent


class PingPong:
    """Send one payload, wait for its echo; returns round-trip seconds."""

    def __init__(self, session: zenoh.Session, ping_key: str, pong_key: str, decode=None) -> None:
        self.got = threading.Event()
        self.decode = decode
        typed = decode is not None and decode != "bytes"
        self.pub = session.declare_publisher(ping_key, congestion_control=zenoh.CongestionControl.BLOCK,
                                           **({"encoding": decode[1]} if typed else {}))
        self.sub = session.declare_subscriber(pong_key, self._on_pong)

    def _on_pong(self, sample: zenoh.Sample) -> None:
        if self.decode == "bytes":
            sample.payload.to_bytes()
        elif self.decode:
            decode_sample_as(sample, self.decode[0])
        self.got.set()

    def once(self, payload_factory) -> float:
        self.got.clear()
        t0 = time.perf_counter()
        self.pub.put(payload_factory())
        if not self.got.wait(5.0):
            raise TimeoutError("echo did not answer within 5 s")
        return time.perf_counter() - t0

    def close(self) -> None:
        self.sub.undeclare()
        self.pub.undeclare()


class FramePingPong(PingPong):
    """PingPong of frames as ad_arch sends them: a FramePublisher, and a frame subscriber."""

    def __init__(self, session: zenoh.Session, ping_key: str, pong_key: str) -> None:
        self.got = threading.Event()
        self.pub = FramePublisher(session, ping_key, congestion_control=zenoh.CongestionControl.BLOCK)
        self.sub = subscribe_frames(session, pong_key, CameraImage, lambda key, frame, provenance: self.got.set())


@contextlib.contextmanager
def peer_session(options: ZenohOptions, *, peers: int, timeout: float = 10.0):
    """A peer session, returned once it has direct links to ``peers`` other peers (the echoes)."""
    session = open_session(options)
    try:
        deadline = time.monotonic() + timeout
        while len(list(session.info.peers_zid())) < peers:
            if time.monotonic() > deadline:
                raise TimeoutError(f"only {len(list(session.info.peers_zid()))} of {peers} echo peers linked "
                                   f"within {timeout:g} s")
            time.sleep(0.01)
        yield session
    finally:
        session.close()


def stats(samples: list[float]) -> tuple[float, float]:
    one_way = sorted(s / 2 for s in samples)
    return statistics.median(one_way), one_way[min(len(one_way) - 1, int(0.99 * len(one_way)))]


def measure_interleaved(paths: dict[str, tuple[PingPong, object]], n: int,
                        warmup: int = 200, pause: float = 0.0) -> dict[str, tuple[float, float]]:
    """Round trips on every path in turn (the order rotating), so that a machine that slows down
    or speeds up during the run weighs on all paths alike and the ratios stay comparable.
    ``pause`` s of idleness before each round trip paces them, as a camera paces its frames."""
    names = list(paths)
    samples: dict[str, list[float]] = {name: [] for name in names}
    for i in range(warmup + n):
        for k in range(len(names)):
            name = names[(i + k) % len(names)]
            pp, factory = paths[name]
            if pause and i >= warmup:
                time.sleep(pause)  # pacing, not synchronisation: the machine is to go idle between hops
            try:
                rtt = pp.once(factory)
            except TimeoutError:
                raise TimeoutError(f"the echo of {name} did not answer within 5 s") from None
            if i >= warmup:
                samples[name].append(rtt)
    return {name: stats(values) for name, values in samples.items()}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--n", type=int, default=2000, help="round trips per measurement")
    parser.add_argument("--kills", type=int, default=10, help="skills killed to time the activator's failed report")
    parser.add_argument("--mode", choices=["client", "peer"], default="client",
                        help="zenoh mode of every process but the router: client (the default deployment, "
                             "each hop through the router) or peer (direct links between processes, found "
                             "through the router)")
    parser.add_argument("--paced", type=float, default=0.0, metavar="HZ",
                        help="also time the small hop paced at HZ round trips a second (30: the camera's "
                             "rate), the machine idle in between, as the camera-to-actuator path sees it")
    args = parser.parse_args()
    if args.paced < 0:
        parser.error(f"--paced must be a rate in Hz (30 for the camera's), or 0 to skip; got {args.paced:g}")
    rng = np.random.default_rng(0)
    images = {kind: rng.integers(0, 255, shape, dtype=np.uint8) for kind, shape in IMAGE_SHAPES.items()}
    small = SmallSample(seq=1, stamp=time.time(), values=[float(v) for v in rng.normal(size=20)])
    small_wire = encode(small)
    print(f"payloads: small {len(small_wire)} B, " + ", ".join(
        f"{kind} {len(encode(CameraImage.from_array(pixels, stamp=0.0)))} B" for kind, pixels in images.items()))

    results: dict[tuple[str, str], tuple[float, float]] = {}
    with System() as system, contextlib.ExitStack() as stack:
        keys = KeyLayout(system.robot)
        echo = [sys.executable, str(HERE / "hop_echo.py")]
        common = ["--connect", system.endpoint, "--robot", system.robot, "--mode", args.mode]
        for path in ("raw", "raw-bytes", "raw-typed"):
            proc = system.start(f"echo-{path}", [*echo, path, *common])
            system.wait_alive(f"bench/{system.robot}/alive/{path.replace('-', '_')}", proc)
        for kind, _ in TYPED_KINDS:
            proc = system.start(f"echo-{kind}", [*echo, kind, *common])
            system.wait_alive(keys.alive_skill(f"bench_echo_{kind}"), proc)
        session = system.client.session if args.mode == "client" else stack.enter_context(
            peer_session(ZenohOptions(mode="peer", connect=(system.endpoint,), robot=system.robot),
                         peers=3 + len(TYPED_KINDS)))

        raw_pp = PingPong(session, f"bench/{system.robot}/raw/ping", f"bench/{system.robot}/raw/pong")
        bytes_pp = PingPong(session, f"bench/{system.robot}/raw_bytes/ping", f"bench/{system.robot}/raw_bytes/pong",
                            decode="bytes")
        typed_pp, codec_pp = {}, {}
        for kind, schema in TYPED_KINDS:
            decode = (schema, encoding_of(schema))
            ping, pong = keys.data("bench_ping", kind), keys.data(f"bench_echo_{kind}", "pong")
            typed_pp[kind] = (FramePingPong(session, ping, pong) if kind in IMAGE_SHAPES
                              else PingPong(session, ping, pong, decode=decode))
            codec_pp[kind] = PingPong(session, f"bench/{system.robot}/raw_typed/{kind}/ping",
                                      f"bench/{system.robot}/raw_typed/{kind}/pong", decode=decode)
        paths = {
            "small": {"raw": (raw_pp, lambda: small_wire), "raw bytes": (bytes_pp, lambda: small_wire),
                      "raw typed": (codec_pp["small"], lambda: encode(small)),
                      "ad_arch": (typed_pp["small"], lambda: encode(small))},
        }
        frame_numbers = itertools.count(1)  # a camera numbers its frames
        for kind, pixels in images.items():
            # Each end makes what it sends from the camera's array, as a camera driver does.
            frame_bytes = pixels.tobytes()
            paths[kind] = {
                "raw": (raw_pp, lambda frame_bytes=frame_bytes: frame_bytes),
                "raw bytes": (bytes_pp, pixels.tobytes),
                "raw typed": (codec_pp[kind], lambda pixels=pixels: encode(CameraImage.from_array(pixels, stamp=0.0))),
                # A camera hands over each new image (copy=False); the publisher copies it once, into its ring.
                "ad_arch": (typed_pp[kind], lambda pixels=pixels, numbers=frame_numbers: CameraImage.from_array(
                    pixels, stamp=0.0, frame=next(numbers), copy=False)),
            }
        for pp in typed_pp.values():
            if isinstance(pp, FramePingPong) and not pp.pub.wait_for_readers(10):
                raise TimeoutError("the frame echo did not subscribe within 10 s")
        rounds = {"small": (args.n, 200), "image": (args.n // 4, 200), "hd": (max(20, args.n // 40), 10)}
        for size, by_path in paths.items():
            n, warmup = rounds[size]
            results.update({(path, size): value
                            for path, value in measure_interleaved(by_path, n, warmup).items()})
        if args.paced:
            paced = f"small@{args.paced:g}Hz"
            results.update({(path, paced): value for path, value in measure_interleaved(
                paths["small"], max(50, args.n // 8), warmup=20, pause=1.0 / args.paced).items()})
        for pp in (raw_pp, bytes_pp, *codec_pp.values(), *typed_pp.values()):
            pp.close()

        system.start_skill("ticker")
        rtts = []
        for _ in range(100):
            t0 = time.perf_counter()
            handle = system.client.activate("ticker")
            handle.next_report(timeout=5)
            rtts.append(time.perf_counter() - t0)
            handle.deactivate()
            handle.close()
        rtts.sort()

        crash_reports = []
        for trial in range(args.kills):
            process = system.start_skill("tally", name=f"tally-{trial}")
            handle = system.client.activate("tally", {"target": 1_000_000})
            handle.next_report(timeout=5)
            killed_at = time.perf_counter()
            process.signal(signal.SIGKILL)
            final = handle.wait(timeout=5)
            crash_reports.append(time.perf_counter() - killed_at)
            if final.state is not SkillState.FAILED:
                raise RuntimeError(f"a killed skill's activator got {final.state.value}, not failed: {final.detail}")
            handle.close()
            system.wait_gone(keys.alive_skill("tally"))

    dora = dora_hop(args.n)
    if dora:
        results.update(dora)

    print(f"\nzenoh mode: {args.mode}")
    print(f"{'path':<10} {'size':<11} {'median us':>10} {'p99 us':>9} {'x raw':>7} {'x raw bytes':>12}")
    for (path, size), (median, p99) in sorted(results.items(), key=lambda kv: (kv[0][1], kv[0][0])):
        base, base_bytes = results[("raw", size)][0], results[("raw bytes", size)][0]
        print(f"{path:<10} {size:<11} {median * 1e6:>10.1f} {p99 * 1e6:>9.1f} {median / base:>7.2f} "
              f"{median / base_bytes:>12.2f}")
    print()
    for line in target_lines(results):
        print(line)
    print(f"activation round trip (activate -> first report): median {statistics.median(rtts) * 1e3:.2f} ms, "
          f"p99 {rtts[98] * 1e3:.2f} ms")
    print(f"crash report (SIGKILL of an active skill -> its activator's failed report, {len(crash_reports)} kills): "
          f"median {statistics.median(crash_reports) * 1e3:.1f} ms, max {max(crash_reports) * 1e3:.1f} ms "
          "(target 100 ms)")
    if not dora:
        print("dora: not installed (pip install -e '.[bench]') — skipped")
    return 0


def target_lines(results: dict[tuple[str, str], tuple[float, float]]) -> list[str]:
    """Each target of the hop, met or not, from this run's medians."""
    def ratio(path: str, size: str, base: str) -> float | None:
        if (path, size) not in results or (base, size) not in results:
            return None
        return results[(path, size)][0] / results[(base, size)][0]

    lines = []
    for size, base, limit in (("small", "raw", 1.3), ("image", "raw", 1.1), ("image", "raw bytes", 1.05)):
        value = ratio("ad_arch", size, base)
        if value is not None:
            lines.append(f"target ad_arch {size} <= {limit}x {base}: {value:.2f}x "
                         f"{'met' if value <= limit else 'MISSED'}")
    for size in ("small", "image", "hd"):
        value = ratio("ad_arch", size, "dora")
        if value is not None:
            lines.append(f"target ad_arch {size} no slower than dora: {value:.2f}x dora "
                         f"{'met' if value <= 1.0 else 'MISSED'}")
    value = ratio("ad_arch", "hd", "raw")
    if value is not None:
        lines.append(f"target ad_arch hd faster than raw zenoh: {value:.2f}x raw {'met' if value < 1.0 else 'MISSED'}")
    return lines


def dora_hop(n: int) -> dict[tuple[str, str], tuple[float, float]] | None:
    try:
        from bench_dora import run_dora_hop
    except ImportError:
        return None
    results = run_dora_hop(n)
    if results is None:
        return None
    return {("dora", kind): stats(samples) for kind, samples in results.items()}


if __name__ == "__main__":
    sys.exit(main())
