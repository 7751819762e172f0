"""The approach demo recorded, then replayed with ``ad replay --rate 4``: the same sequence of approach reports.

The training system (the simulator in lockstep mode, long-term memory, the four approach skills)
runs as processes; the recorder records the whole namespace while the demo drives the approach.
The replay goes into a fresh namespace through the ``ad replay`` command.
"""

from __future__ import annotations

import queue
import subprocess
import time
from pathlib import Path

from mcap.reader import make_reader

from ad_arch.keys import KeyLayout
from ad_arch.recording.recorder import Recorder
from ad_arch.testing import System, ad_command
from ad_arch.wire import decode_sample_as
from experiments.training.demo import run_approach_demo
from experiments.training.launch import ALL_SKILLS, start_training_system
from schemas import decode_as
from schemas.control import SkillReport
from skills.approach import ApproachParams, NetworkSource

SHIPPED = ApproachParams(network=NetworkSource.SHIPPED)
RATE = 4.0


def _seen(report: SkillReport) -> tuple[object, ...]:
    return report.skill, report.activation_id, report.seq, report.state, report.final, report.detail, report.progress


def test_a_recorded_approach_replayed_at_rate_4_gives_the_same_reports(tmp_path: Path) -> None:
    path = tmp_path / "approach.mcap"
    with System(log_dir=tmp_path / "logs") as system:
        start_training_system(system, memory_dir=tmp_path / "memory", skills=ALL_SKILLS)
        with Recorder(system.client.session, path, [f"{system.keys.prefix}/**"], keys=system.keys):
            result = run_approach_demo(system.client, out=None, params=SHIPPED, show=lambda _: None)
        assert result.reached
        recorded: list[SkillReport] = []
        times: list[int] = []
        with open(path, "rb") as stream:  # every skill's reports, in the order they were received
            for _, channel, message in make_reader(stream).iter_messages():
                if channel.topic.startswith(f"{system.keys.prefix}/skills/") and channel.topic.endswith("/report"):
                    recorded.append(decode_as(message.data, SkillReport))
                    times.append(message.log_time)
        approach = [r for r in recorded if r.skill == "approach"]
        assert len(approach) >= 2 and approach[-1].final and len({r.skill for r in recorded}) >= 2

        fresh = KeyLayout(f"replay-{system.robot}")
        replayed: queue.Queue[tuple[float, SkillReport]] = queue.Queue()
        sub = system.client.session.declare_subscriber(
            f"{fresh.prefix}/skills/*/report",
            lambda s: replayed.put((time.monotonic(), decode_sample_as(s, SkillReport))))
        done = subprocess.run(ad_command("replay", str(path), "--rate", str(RATE), "--robot", fresh.robot,
                                         "--connect", system.endpoint), capture_output=True, text=True, timeout=120)
        sub.undeclare()
        assert done.returncode == 0, done.stderr
        arrivals = [replayed.get_nowait() for _ in range(replayed.qsize())]
        assert [_seen(r) for _, r in arrivals] == [_seen(r) for r in recorded]
        span = (times[-1] - times[0]) / 1e9 / RATE
        replayed_span = arrivals[-1][0] - arrivals[0][0]
        assert abs(replayed_span - span) <= 0.1 * span + 0.1, (replayed_span, span)  # on shared, loaded cores
