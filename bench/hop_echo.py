"""Echo side of bench_hop.py: a real skill process (or a raw zenoh echo) on loopback."""

from __future__ import annotations

import argparse
import signal
import sys
import threading

import zenoh

from ad_arch import Level, Skill, SkillKind, from_skill
from ad_arch.server import SkillServer
from ad_arch.wire import decode_sample_as, encode, encoding_of
from ad_arch.zenoh_config import ZenohOptions, open_session
from hop_messages import TYPED_KINDS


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
    parser.add_argument("kind", choices=["raw", "raw-bytes", "raw-typed", *(kind for kind, _ in TYPED_KINDS)])
    parser.add_argument("--connect", required=True)
    parser.add_argument("--robot", required=True)
    parser.add_argument("--mode", choices=["client", "peer"], default="client")
    args = parser.parse_args()
    options = ZenohOptions(mode=args.mode, connect=(args.connect,), robot=args.robot)
    done = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: done.set())
    if args.kind in ("raw", "raw-bytes"):
        # raw forwards the payload untouched; raw-bytes hands it to Python as bytes and publishes
        # those, as any code that reads the data must.
        path = args.kind.replace("-", "_")
        session = open_session(options)
        pub = session.declare_publisher(f"bench/{args.robot}/{path}/pong",
                                        congestion_control=zenoh.CongestionControl.BLOCK)
        forward = (lambda s: pub.put(s.payload)) if args.kind == "raw" else (lambda s: pub.put(s.payload.to_bytes()))
        sub = session.declare_subscriber(f"bench/{args.robot}/{path}/ping", forward)
        token = session.liveliness().declare_token(f"bench/{args.robot}/alive/{path}")
        done.wait()
        token.undeclare()
        sub.undeclare()
        session.close()
        return 0
    if args.kind == "raw-typed":
        # The codec alone, without the skill server: decode and validate, encode, publish.
        session = open_session(options)
        entities = []
        for kind, schema in TYPED_KINDS:
            pub = session.declare_publisher(f"bench/{args.robot}/raw_typed/{kind}/pong", encoding=encoding_of(schema),
                                            congestion_control=zenoh.CongestionControl.BLOCK)
            entities += [pub, session.declare_subscriber(
                f"bench/{args.robot}/raw_typed/{kind}/ping",
                lambda s, pub=pub, schema=schema: pub.put(encode(decode_sample_as(s, schema))))]
        token = session.liveliness().declare_token(f"bench/{args.robot}/alive/raw_typed")
        done.wait()
        token.undeclare()
        for entity in reversed(entities):
            entity.undeclare()
        session.close()
        return 0
    schema = dict(TYPED_KINDS)[args.kind]
    server = SkillServer(echo_skill(schema, args.kind), options)
    server.start()
    done.wait()
    server.stop()
    return 0


if __name__ == "__main__":
    sys.exit(main())
