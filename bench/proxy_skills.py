"""The skill processes of bench_proxy.py: a child commanding the base, and a complex skill over it.

    python bench/proxy_skills.py bench_child|bench_proxy|relay ... --connect ENDPOINT --robot ROBOT
                                 [--zenoh-mode client|peer]

``bench_child`` steps on each ``Stimulus`` the benchmark publishes and commands the base with
``v = seq * 1e-4`` (so the benchmark knows which command it receives); ``bench_proxy`` claims
the base, activates ``bench_child`` and passes its commands on with weight 1 (an identity), at
its rate (50 Hz) or, with ``timing=child_command``, on each child command as well. ``relay`` is
the floor of any extra hop: a raw zenoh subscriber on ``relay_key`` that puts the bytes it gets
on the base's ``cmd`` key, decoding nothing. ``bench_child bench_proxy`` serves both in one skill
host (docs/hosts.md): the child's commands are handed to the complex skill in process.
"""

from __future__ import annotations

import argparse
import signal
import sys
import threading

import zenoh
from pydantic import Field

from ad_arch import Level, Params, Skill, SkillKind, from_skill
from ad_arch.composition import Combination, ComplexSkill, WeightedSum
from ad_arch.keys import KeyLayout
from ad_arch.server import SkillHostProcess, SkillServer
from ad_arch.zenoh_config import ZenohOptions, open_session
from schemas import Message
from schemas.composition import ChildWeight, FusionTiming
from schemas.robot import BaseVelocityCommand

SEQ_TO_V = 1e-4  # v of the command that answers stimulus seq; 8000 stimuli stay within 0.8 m/s
PROXY_RATE_HZ = 50.0
PEER_LISTEN = "tcp/127.0.0.1:0"  # the system picks a free port


class Stimulus(Message):
    schema_name = "bench.Stimulus"
    seq: int = Field(ge=0, le=8000)


class BenchChild(Skill):
    name = "bench_child"
    level = Level.AUTOMATIC
    kind = SkillKind.SENSORIMOTOR
    inputs = {"stimulus": from_skill("bench", "stimulus", Stimulus, trigger=True)}
    actuators = {"base": BaseVelocityCommand}
    trigger = "stimulus"

    def step(self, stimulus: Stimulus | None) -> BaseVelocityCommand | None:
        if stimulus is None:
            return None
        return BaseVelocityCommand(v=stimulus.seq * SEQ_TO_V, omega=0.0)


class BenchProxyParams(Params):
    timing: FusionTiming = FusionTiming.RATE


class BenchProxy(ComplexSkill):
    name = "bench_proxy"
    level = Level.AUTOMATIC
    kind = SkillKind.SENSORIMOTOR
    params = BenchProxyParams
    actuators = {"base": BaseVelocityCommand}
    rate_hz = PROXY_RATE_HZ

    def combination(self, actuator: str, params: Params) -> Combination:
        assert isinstance(params, BenchProxyParams)
        return WeightedSum(weights=[ChildWeight(child="bench_child", weight=1.0)], timeout=5.0, timing=params.timing)

    def on_activate(self, params: BenchProxyParams) -> None:
        self.activate("bench_child")

    def step(self) -> None:
        return None


SKILLS: dict[str, type[Skill]] = {"bench_child": BenchChild, "bench_proxy": BenchProxy}


def relay_key(robot: str) -> str:
    return f"bench/{robot}/relay/base"


def relay_token(robot: str) -> str:
    return f"bench/{robot}/alive/relay"


def run_relay(options: ZenohOptions, done: threading.Event) -> None:
    session = open_session(options)
    cmd = session.declare_publisher(KeyLayout(options.robot).actuator("base", "cmd"),
                                    congestion_control=zenoh.CongestionControl.DROP, express=True)
    sub = session.declare_subscriber(relay_key(options.robot), lambda sample: cmd.put(sample.payload,
                                                                                       encoding=sample.encoding))
    token = session.liveliness().declare_token(relay_token(options.robot))
    done.wait()
    token.undeclare()
    sub.undeclare()
    session.close()


def options_for(mode: str, connect: str, robot: str) -> ZenohOptions:
    """A client of the router, or a peer that also listens on a free loopback port of its own, so
    that the other peers connect to it directly."""
    if mode == "peer":
        return ZenohOptions(mode="peer", connect=(connect,), listen=(PEER_LISTEN,), robot=robot)
    return ZenohOptions(mode="client", connect=(connect,), robot=robot)


def main() -> int:
    parser = argparse.ArgumentParser()
    parser.add_argument("skill", nargs="+", choices=[*sorted(SKILLS), "relay"],
                        help="one skill, several (served in one host), or relay")
    parser.add_argument("--connect", required=True)
    parser.add_argument("--robot", required=True)
    parser.add_argument("--zenoh-mode", choices=["client", "peer"], default="client")
    args = parser.parse_args()
    options = options_for(args.zenoh_mode, args.connect, args.robot)
    done = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: done.set())
    if "relay" in args.skill:
        if len(args.skill) > 1:
            parser.error("relay runs alone")
        run_relay(options, done)
        return 0
    classes = [SKILLS[name] for name in args.skill]
    server = SkillServer(classes[0], options) if len(classes) == 1 else SkillHostProcess(classes, options)
    server.start()
    done.wait()
    server.stop()
    return 0


if __name__ == "__main__":
    sys.exit(main())
