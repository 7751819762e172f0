"""Echo side of bench_hop.py: a real skill process (or a raw zenoh echo) on loopback."""

from __future__ import annotations

import argparse
import signal
import sys
import threading
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import zenoh

from ad_arch import Level, Skill, SkillKind, from_skill
from ad_arch.server import SkillServer
from ad_arch.zenoh_config import ZenohOptions, open_session
from hop_messages import SmallSample
from schemas.robot import CameraImage


def echo_skill(schema: type, name: str) -> type[Skill]:
    class Echo(Skill):
        level = Level.AUTOMATIC
        kind = SkillKind.PERCEPTIVE
        inputs = {"ping": from_skill("bench_ping", name, schema, trigger=True)}
        outputs = {"pong": schema}
        trigger = "ping"
        always_active = True

        def step(self, ping):
            return ping

    Echo.name = f"bench_echo_{name}"
    return Echo


def main() -> int:
    parser = argparse.ArgumentParser()
    parser.add_argument("kind", choices=["raw", "small", "image"])
    parser.add_argument("--connect", required=True)
    parser.add_argument("--robot", required=True)
    args = parser.parse_args()
    options = ZenohOptions(mode="client", connect=(args.connect,), robot=args.robot)
    done = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: done.set())
    if args.kind == "raw":
        session = open_session(options)
        pub = session.declare_publisher(f"bench/{args.robot}/raw/pong", congestion_control=zenoh.CongestionControl.BLOCK)
        sub = session.declare_subscriber(f"bench/{args.robot}/raw/ping", lambda s: pub.put(s.payload))
        token = session.liveliness().declare_token(f"bench/{args.robot}/alive/raw")
        done.wait()
        token.undeclare(); sub.undeclare(); session.close()
        return 0
    schema = SmallSample if args.kind == "small" else CameraImage
    server = SkillServer(echo_skill(schema, args.kind), options)
    server.start()
    done.wait()
    server.stop()
    return 0


if __name__ == "__main__":
    sys.exit(main())
