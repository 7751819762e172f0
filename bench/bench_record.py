"""Does the recorder keep up with the approach system, and does the replay keep its timing?

A router, the simulator in real time (camera 30 Hz 320x240 and every sensor at its default
rate) and the approach skills (object_center, watch, orientation, approach) as processes;
object_center is kept active so it publishes a centre per frame. For ``--duration`` seconds
the recorder (in this process) records the whole robot namespace while an independent
subscriber in a second session counts what was published per key: zero samples may be missed.
It prints the recorder's CPU share (this process's CPU time over wall time, the counter
included), MB/s and the file size per minute. Then the sensors are replayed into a fresh
namespace at rate 1, and the median error of the replayed inter-arrival times against the
recorded ones is printed (goal: under 1 ms).

    MUJOCO_GL=egl python bench/bench_record.py --duration 60
"""

from __future__ import annotations

import argparse
import hashlib
import os
import statistics
import tempfile
import threading
import time
from pathlib import Path

import zenoh

from ad_arch.recording.reading import iter_messages, read_contents
from ad_arch.recording.recorder import Recorder, format_channel_table
from ad_arch.recording.replayer import Replayer
from ad_arch.testing import System
from ad_arch.zenoh_config import open_session
from experiments.training.launch import ALL_SKILLS, start_memory, start_simulator, start_skills


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--duration", type=float, default=60.0, help="seconds to record")
    parser.add_argument("--no-replay", action="store_true", help="skip the replay timing")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp, System(log_dir=Path(tmp)) as system:
        start_simulator(system, lockstep=False, start="paper")
        start_memory(system, Path(tmp) / "memory")
        start_skills(system, ALL_SKILLS, sim_clock=False)
        system.client.activate("object_center", {"tag": "bench"})
        counter = open_session(system.options)
        published: dict[str, list[bytes]] = {}
        lock = threading.Lock()

        def count(sample: zenoh.Sample) -> None:
            digest = hashlib.blake2b(sample.payload.to_bytes(), digest_size=16).digest()
            with lock:
                published.setdefault(str(sample.key_expr), []).append(digest)

        path = Path(tmp) / "bench.mcap"
        recorder = Recorder(system.client.session, path, [f"{system.keys.prefix}/**"], keys=system.keys)
        # The counter subscribes before the recorder and unsubscribes after it; a sample it saw is missed
        # if the recording lacks it although it holds samples of that key from before and after it.
        counting = counter.declare_subscriber(f"{system.keys.prefix}/**", count)
        cpu0, wall0 = time.process_time(), time.monotonic()
        recorder.start()
        time.sleep(args.duration)
        summary = recorder.stop()
        wall, cpu = time.monotonic() - wall0, time.process_time() - cpu0
        counting.undeclare()
        counter.close()
        size = path.stat().st_size
        contents = read_contents(path)
        recorded: dict[str, set[bytes]] = {}
        for channel, message in iter_messages(contents):
            if channel.zenoh_key is not None:
                recorded.setdefault(channel.zenoh_key, set()).add(
                    hashlib.blake2b(message.data, digest_size=16).digest())
        missed, compared = {}, 0
        for key, digests in published.items():
            inside = [i for i, d in enumerate(digests) if d in recorded.get(key, set())]
            if not inside:
                missed[key] = len(digests)
                continue
            window = digests[inside[0]:inside[-1] + 1]
            compared += len(window)
            lost = sum(d not in recorded[key] for d in window)
            if lost:
                missed[key] = lost
        print(f"recorded {summary.samples} samples on {len(recorded)} keys in {wall:.1f} s "
              f"({summary.samples / wall:.0f} samples/s)")
        print(f"published in the recording's span (independent subscriber): {compared}; "
              f"missed by the recorder: {sum(missed.values())} {missed if missed else ''}")
        print(format_channel_table(summary))
        received = recorder.received_bytes / 1e6
        print(f"received {received:.1f} MB of payloads ({received / wall:.2f} MB/s); the file holds them "
              "zstd-compressed, with the Foxglove views")
        print(f"recorder CPU share: {100 * cpu / wall:.0f}% of one core (this process, {os.cpu_count()} cores)")
        print(f"file: {size / 1e6:.1f} MB, {size / 1e6 / wall:.2f} MB/s, {size / 1e6 / wall * 60:.0f} MB per minute")
        if not args.no_replay:
            fresh = f"replay-{system.robot}"
            with Replayer(system.client.session, path, robot=fresh, only=["sensors/**"]) as replayer:
                stats = replayer.run()
            recorded_times = [m.log_time for c, m in iter_messages(contents) if c.topic in replayer.channels]
            assert len(recorded_times) == len(stats.lateness_s)
            errors = [abs(b - a) for a, b in zip(stats.lateness_s, stats.lateness_s[1:], strict=False)]
            p99 = sorted(errors)[int(len(errors) * 0.99)]
            print(f"replay: {stats.published} messages; inter-arrival error median "
                  f"{statistics.median(errors) * 1e3:.3f} ms, 99th percentile {p99 * 1e3:.3f} ms; "
                  f"lateness median {statistics.median(stats.lateness_s) * 1e3:.3f} ms")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
