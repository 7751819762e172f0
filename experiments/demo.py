"""``ad demo``: the protocol demo, every part a real process on a private router.

It starts an embedded router on a free port, the ``ticker`` and ``tally`` skills, prints
``ad list``, activates ``tally`` (which activates ``ticker``: data flow) and prints each report
until the final one. Each demo says what it does through ``say`` and returns what it measured;
``ad demo ... --json`` prints that as one JSON object.
"""

from __future__ import annotations

import os
import subprocess
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from ad_arch.cli.output import report_line
from ad_arch.errors import ComposeFileNotFound, DemoFailed
from ad_arch.testing import System, ad_command
from schemas.control import SkillReport, SkillState

if TYPE_CHECKING:
    from experiments.training.demo import ApproachDemoResult

Say = Callable[[str], None]


@dataclass(frozen=True)
class ProtocolDemoResult:
    """The protocol demo: tally's final report, how many reports came, and the wall time."""

    target: int
    final: SkillReport
    reports: int
    seconds: float

    @property
    def ok(self) -> bool:
        return self.final.state is SkillState.SUCCEEDED


def run_protocol_demo(*, target: int = 10, say: Say = print) -> ProtocolDemoResult:
    started = time.monotonic()
    with System(robot="demo") as system:
        say(f"router on {system.endpoint}, robot namespace {system.robot!r}")
        for skill in ("ticker", "tally"):
            system.start_skill(skill)
        say("$ ad list")
        say(subprocess.run(ad_command("list"), env={**os.environ, **system.env}, capture_output=True, text=True,
                           check=True).stdout)
        say(f"$ ad activate tally target={target}")
        handle = system.client.activate("tally", {"target": target})
        reports: list[SkillReport] = []
        for report in handle.reports(timeout=10):
            say(report_line(report))
            reports.append(report)
        handle.close()
    if not reports or not reports[-1].final:
        raise DemoFailed(f"tally sent {len(reports)} reports and no final one; run with -v to see its log")
    return ProtocolDemoResult(target, reports[-1], len(reports), time.monotonic() - started)


APPROACH_SERVICES = ("router", "memory", "sim", "object_center", "watch", "orientation", "approach")
DEMO_STATE = Path(".ad") / "demo-approach"


def demo_compose_file(given: Path | None, say: Say = print) -> Path:
    """The compose file of the main job: the one given, else ``compose.yaml`` here (a checkout),
    else the installed package's, written out (with its secure override) into the demo's state."""
    from ad_arch.launcher.project_files import write_project_files

    if given is not None:
        if not given.is_file():
            raise ComposeFileNotFound(f"compose file {given} does not exist; check the -f/--file path")
        return given
    here = Path("compose.yaml")
    if here.is_file():
        return here
    written = write_project_files(DEMO_STATE / "project", force=True)
    say(f"no compose.yaml here: running the installed package's, written to {written[0]} "
        "(`ad init DIR` writes them where you want them)")
    return written[0]


def run_main_demo(*, compose_file: Path, out: Path, timeout: float, secure: bool = False,
                  say: Say = print) -> ApproachDemoResult:
    """The main job: compose.yaml's system on the local launcher, then the visual approach.

    ``secure`` layers compose.secure.yaml over it (TLS with client certificates, passwords and
    access control), with a development CA and certificates made for this run.
    """
    from ad_arch.testing import ComposeSystem
    from experiments.training.demo import run_approach_demo

    state = DEMO_STATE
    if secure:
        from ad_arch.security.testing import secure_compose_system

        secure_file = compose_file.parent / "compose.secure.yaml"
        say(f"$ ad certs {state / 'certs'}; ad up -f {compose_file} -f {secure_file} {' '.join(APPROACH_SERVICES)}")
        system = secure_compose_system(state, APPROACH_SERVICES, project_dir=compose_file.parent, robot="b21")
    else:
        say(f"$ ad up -f {compose_file} {' '.join(APPROACH_SERVICES)}   (free port, robot namespace of its own)")
        system = ComposeSystem(compose_file, APPROACH_SERVICES, state_dir=state, robot="b21")
    with system:
        say(f"up: {', '.join(APPROACH_SERVICES)} on {system.endpoint}, robot {system.robot!r}")
        say(subprocess.run(ad_command("list"), env=system.client_env(), capture_output=True, text=True).stdout)
        demo = run_approach_demo(system.client, out=out, timeout=timeout, show=say)
    say("$ ad down")
    return demo
