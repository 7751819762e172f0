"""The skill processes of bench_hosts.py and bench_cost.py: a hop between two skills, and idle skills.

    python bench/host_skills.py NAME [NAME ...] --connect ENDPOINT --robot ROBOT

One name serves that skill alone (as ``ad run``), several serve them in one skill host (as
``ad run A B``). The names:

- ``hop_source``: steps on each ``Stimulus`` the benchmark publishes and outputs a ``HopStamp``
  with the wall time in ns at the end of its step;
- ``hop_sink``: steps on each ``HopStamp`` and outputs the ``HopResult``: how long the stamp
  took from the source's step to its own (the hop, including the source's publication);
- ``idle_<n>``: hop_sink under another name (many at once): idle unless activated, then one
  subscriber of hop_source's stamp among many (the fan-out).
"""

from __future__ import annotations

import argparse
import sys
import time

from pydantic import Field

from ad_arch import Level, Skill, SkillKind, from_skill
from ad_arch.server import run_skill, run_skills
from ad_arch.zenoh_config import ZenohOptions, add_zenoh_arguments
from schemas import Message


class Stimulus(Message):
    schema_name = "bench.HostStimulus"
    seq: int = Field(ge=0)


class HopStamp(Message):
    schema_name = "bench.HopStamp"
    seq: int = Field(ge=0)
    sent_ns: int


class HopResult(Message):
    schema_name = "bench.HopResult"
    seq: int = Field(ge=0)
    latency_ns: int


class HopSource(Skill):
    name = "hop_source"
    level = Level.AUTOMATIC
    kind = SkillKind.PERCEPTIVE
    inputs = {"stimulus": from_skill("bench", "stimulus", Stimulus, trigger=True)}
    outputs = {"stamp": HopStamp}
    trigger = "stimulus"

    def step(self, stimulus: Stimulus | None) -> HopStamp | None:
        if stimulus is None:
            return None
        # Stamped as the step returns: the hop is what follows (no validation of a bench stamp).
        return HopStamp.model_construct(seq=stimulus.seq, sent_ns=time.time_ns())


class HopSink(Skill):
    name = "hop_sink"
    level = Level.AUTOMATIC
    kind = SkillKind.PERCEPTIVE
    inputs = {"stamp": from_skill("hop_source", "stamp", HopStamp, trigger=True)}
    outputs = {"result": HopResult}
    trigger = "stamp"

    def step(self, stamp: HopStamp | None) -> HopResult | None:
        if stamp is None:
            return None
        return HopResult(seq=stamp.seq, latency_ns=time.time_ns() - stamp.sent_ns)


def idle_skill(index: int) -> type[Skill]:
    """``idle_<index>``: hop_sink under another name, so that many can run at once. Idle unless
    activated; activated, it is one subscriber of hop_source's stamp (the fan-out)."""
    return type(f"Idle{index}", (HopSink,), {"name": f"idle_{index}", "__module__": __name__})


def skill_named(name: str) -> type[Skill]:
    if name.startswith("idle_") and name[5:].isdigit():
        return idle_skill(int(name[5:]))
    known: dict[str, type[Skill]] = {"hop_source": HopSource, "hop_sink": HopSink}
    if name not in known:
        raise SystemExit(f"no bench skill {name!r}; use hop_source, hop_sink or idle_<n>")
    return known[name]


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("names", nargs="+")
    add_zenoh_arguments(parser)
    args = parser.parse_args()
    classes = [skill_named(name) for name in args.names]
    options = ZenohOptions.from_args(args)
    if len(classes) == 1:
        run_skill(classes[0], options)
    else:
        run_skills(classes, options)
    return 0


if __name__ == "__main__":
    sys.exit(main())
