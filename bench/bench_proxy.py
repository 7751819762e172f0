"""The latency a complex skill adds to a movement command, against the direct path, in one run.

    python bench/bench_proxy.py [--n 400] [--hosted] [--peer]

A complex skill (Fig. 8 of the AD paper) holds the actuator and passes its children's commands
on: a child's command goes child -> router -> complex skill -> router -> simulator instead of
child -> router -> simulator. Everything runs on loopback through one router, each part in its
own process (the simulator in lockstep mode, idle but serving the claims; ``bench_child`` and
``bench_proxy`` from bench/proxy_skills.py). Commands are received on the actuator's ``cmd`` key
and decoded as the simulator does, by a second session of this process; each command carries
its sequence number in ``v``, so the first command with that value is the one timed.

Two measurements, each direct vs through the complex skill (and, for the first, a raw zenoh
relay: the floor of any extra hop through the router):

- command: from a child's command publication to its arrival on the ``cmd`` key. This process
  publishes the command itself, on the ``cmd`` key as an owner does (direct), or on the child's
  data object as a child under a complex skill does (the child process runs, idle);
- stimulus: from an input sample to the command on the ``cmd`` key, through ``bench_child``,
  which steps on it; the child's own hop and step are in both paths.

The complex skill sends at its rate (50 Hz), so a command waits for the next tick, on average
half a period; with ``timing=child_command`` it also combines and sends on each child command,
on the delivery thread. The difference between the two is the tick-phase component.

``--hosted`` serves ``bench_child`` and ``bench_proxy`` in one skill host (docs/hosts.md): the
child's commands reach the complex skill in process, so the stimulus path through it has the same
two zenoh hops as the direct one (stimulus -> child, command -> ``cmd``); the command measurement
still comes over zenoh from this process. ``--peer`` makes every session (the simulator, the
skill processes, the relay and this process's two) a zenoh peer that connects to the others
directly: the direct command becomes one hop, so any extra hop weighs more in the ratio.

The paths are measured in rounds (each round every path, ``--rounds``), and the samples of each
path pooled, so that a machine whose load changes during the run affects them all alike.
"""

from __future__ import annotations

import argparse
import os
import random
import statistics
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import zenoh

from ad_arch.client import Client
from ad_arch.testing import System, wait_for
from ad_arch.wire import decode_sample_as, encoding_of
from proxy_skills import PEER_LISTEN, PROXY_RATE_HZ, SEQ_TO_V, Stimulus, options_for, relay_key, relay_token
from schemas import encode
from schemas.composition import FusionTiming
from schemas.robot import BaseVelocityCommand
from simulator.remote import SimRemote

HERE = Path(__file__).resolve().parent
TARGET_RATIO = 1.5
READY_SEQ = 7999  # the commands that wait for a path to be up; measured ones are 1-7000


class CommandProbe:
    """The base's cmd key as the simulator sees it: each command decoded, the awaited one timed."""

    def __init__(self, session: zenoh.Session, key: str) -> None:
        self._expected: float | None = None
        self._arrived = threading.Event()
        self._at = 0.0
        self._sub = session.declare_subscriber(key, self._on_command)

    def _on_command(self, sample: zenoh.Sample) -> None:
        received = time.perf_counter()
        command = decode_sample_as(sample, BaseVelocityCommand)
        expected = self._expected
        if expected is not None and abs(command.v - expected) < 1e-9 and not self._arrived.is_set():
            self._at = received
            self._arrived.set()

    def latency(self, send: Callable[[int], None], seq: int) -> float:
        self._arrived.clear()
        self._expected = seq * SEQ_TO_V
        sent = time.perf_counter()
        send(seq)
        if not self._arrived.wait(5.0):
            raise TimeoutError(f"command {seq} never reached the cmd key")
        return self._at - sent

    def wait_path(self, send: Callable[[int], None], timeout: float = 10.0) -> None:
        """Send READY_SEQ until one arrives: the path is up end to end. A peer learns of a new
        subscription over its own link to the subscriber, not through the router that carried
        the activation's reply, so a command sent right after an activation can find nobody."""
        deadline = time.monotonic() + timeout
        self._expected = READY_SEQ * SEQ_TO_V
        self._arrived.clear()
        while True:
            send(READY_SEQ)
            if self._arrived.wait(0.1):
                return
            if time.monotonic() > deadline:
                raise TimeoutError(f"no command reached the cmd key within {timeout:g} s")

    def close(self) -> None:
        self._sub.undeclare()


@dataclass(frozen=True)
class Figures:
    median: float
    mean: float
    p99: float

    @classmethod
    def of(cls, samples: list[float]) -> Figures:
        ordered = sorted(samples)
        return cls(statistics.median(ordered), statistics.fmean(ordered), ordered[int(0.99 * (len(ordered) - 1))])


def measure(probe: CommandProbe, send: Callable[[int], None], n: int, rng: random.Random,
            warmup: int = 20) -> list[float]:
    probe.wait_path(send)
    samples = []
    for i in range(warmup + n):
        latency = probe.latency(send, 1 + (i % 7000))
        if i >= warmup:
            samples.append(latency)
        # A random gap as long as a tick spreads the sends evenly over the complex skill's tick phase.
        time.sleep(rng.uniform(0.0, 1.0 / PROXY_RATE_HZ))
    return samples


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--n", type=int, default=400, help="commands timed per path")
    parser.add_argument("--rounds", type=int, default=4, help="rounds over every path (n / rounds each)")
    parser.add_argument("--hosted", action="store_true",
                        help="bench_child and bench_proxy in one skill host (child commands handed over in process)")
    parser.add_argument("--peer", action="store_true",
                        help="every session a zenoh peer, connected to the others directly (not through the router)")
    args = parser.parse_args()
    load_before = os.getloadavg()[0]
    per_round = max(1, args.n // args.rounds)
    rng = random.Random(0)
    samples: dict[tuple[str, str], list[float]] = {}

    def record(measurement: str, path: str, latencies: list[float]) -> None:
        samples.setdefault((measurement, path), []).extend(latencies)
    with System() as system:
        keys = system.keys
        mode = "peer" if args.peer else "client"
        peer_flags = ["--zenoh-mode", "peer", "--listen", PEER_LISTEN] if args.peer else []
        sim = system.start("sim", [sys.executable, "-m", "simulator", "--mode", "lockstep", *peer_flags])
        skills = [sys.executable, str(HERE / "proxy_skills.py")]
        common = ["--connect", system.endpoint, "--robot", system.robot, "--zenoh-mode", mode]
        groups = [["bench_child", "bench_proxy"]] if args.hosted else [["bench_child"], ["bench_proxy"]]
        processes = {name: process for group in groups
                     for process in [system.start("+".join(group), [*skills, *group, *common])] for name in group}
        relay = system.start("relay", [*skills, "relay", *common])
        system.wait_alive(keys.alive_sim(), sim)
        for name, process in processes.items():
            system.wait_alive(keys.alive_skill(name), process)
        system.wait_alive(relay_token(system.robot), relay)
        client = system.client
        owner = SimRemote.for_client(client)
        options = options_for(mode, system.endpoint, system.robot)
        with Client.connect(options) as receiver, Client.connect(options) as sender:
            if args.peer:
                # The sim, the relay, the skill processes and the other session of this process.
                others = 3 + len(groups)
                for session in (receiver.session, sender.session):
                    wait_for(lambda session=session: len(list(session.info.peers_zid())) >= others,
                             f"{others} peers connected directly")
            probe = CommandProbe(receiver.session, keys.actuator("base", "cmd"))
            # As ActuatorLink puts on the cmd key and a data object on its key.
            cmd_pub = sender.session.declare_publisher(
                keys.actuator("base", "cmd"), encoding=encoding_of(BaseVelocityCommand),
                congestion_control=zenoh.CongestionControl.DROP, express=True)
            child_pub = sender.session.declare_publisher(keys.data("bench_child", "base"),
                                                         encoding=encoding_of(BaseVelocityCommand))
            relay_pub = sender.session.declare_publisher(relay_key(system.robot),
                                                         encoding=encoding_of(BaseVelocityCommand))
            stimulus_pub = sender.session.declare_publisher(keys.data("bench", "stimulus"),
                                                            encoding=encoding_of(Stimulus))

            def command(publisher: zenoh.Publisher, sender: str) -> Callable[[int], None]:
                return lambda seq: publisher.put(encode(BaseVelocityCommand(v=seq * SEQ_TO_V, omega=0.0,
                                                                            sender=sender)))

            def stimulus(seq: int) -> None:
                stimulus_pub.put(encode(Stimulus(seq=seq)))

            for round_ in range(args.rounds):
                print(f"round {round_ + 1}/{args.rounds}", flush=True)
                if not owner.claim("base").granted:
                    raise RuntimeError("the benchmark could not claim the base")
                record("command", "direct", measure(probe, command(cmd_pub, owner.owner), per_round, rng))
                record("command", "relay", measure(probe, command(relay_pub, owner.owner), per_round, rng))
                owner.release("base")
                child = client.activate("bench_child")
                record("stimulus", "direct", measure(probe, stimulus, per_round, rng))
                child.deactivate()
                child.close()
                for timing in (FusionTiming.RATE, FusionTiming.CHILD_COMMAND):
                    proxy = client.activate("bench_proxy", {"timing": timing.value})
                    record("command", timing.value, measure(probe, command(child_pub, "bench_child"), per_round, rng))
                    record("stimulus", timing.value, measure(probe, stimulus, per_round, rng))
                    proxy.deactivate()
                    proxy.close()
            probe.close()

    results = {key: Figures.of(latencies) for key, latencies in samples.items()}
    period_ms = 1e3 / PROXY_RATE_HZ
    print(f"\n{'measurement':<10} {'path':<32} {'median us':>10} {'mean us':>9} {'p99 us':>9} {'x direct':>9}")
    names = {"direct": "direct", "relay": "raw zenoh relay (extra hop)",
             FusionTiming.RATE.value: f"complex skill, at its rate ({PROXY_RATE_HZ:g} Hz)",
             FusionTiming.CHILD_COMMAND.value: "complex skill, on child command"}
    for measurement in ("command", "stimulus"):
        base = results[(measurement, "direct")].median
        for path in ("direct", "relay", FusionTiming.RATE.value, FusionTiming.CHILD_COMMAND.value):
            if (measurement, path) not in results:
                continue
            f = results[(measurement, path)]
            print(f"{measurement:<10} {names[path]:<32} {f.median * 1e6:>10.1f} {f.mean * 1e6:>9.1f} "
                  f"{f.p99 * 1e6:>9.1f} {f.median / base:>9.2f}")
    for measurement in ("command", "stimulus"):
        tick = (results[(measurement, FusionTiming.RATE.value)].mean
                - results[(measurement, FusionTiming.CHILD_COMMAND.value)].mean)
        print(f"tick-phase component ({measurement}): mean {tick * 1e3:.2f} ms (half a {period_ms:g} ms period "
              f"is {period_ms / 2:g} ms)")
    proxy_hop = results[("command", FusionTiming.CHILD_COMMAND.value)].median - results[("command", "direct")].median
    relay_hop = results[("command", "relay")].median - results[("command", "direct")].median
    print(f"extra hop (command, medians): complex skill +{proxy_hop * 1e6:.0f} us, raw relay +{relay_hop * 1e6:.0f} us")
    layout = (f"{'child and complex skill in one host' if args.hosted else 'each skill its own process'}, "
              f"{'peers' if args.peer else 'clients of the router'}")
    for measurement in ("command", "stimulus"):
        ratio = (results[(measurement, FusionTiming.CHILD_COMMAND.value)].median
                 / results[(measurement, "direct")].median)
        verdict = "meets" if ratio < TARGET_RATIO else "misses"
        print(f"target < {TARGET_RATIO}x direct ({measurement}, on child command; {layout}): "
              f"{ratio:.2f}x, {verdict} it")
    print(f"load average {load_before:.1f} before, {os.getloadavg()[0]:.1f} after")
    return 0


if __name__ == "__main__":
    sys.exit(main())
