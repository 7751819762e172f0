"""``ad demo``: the protocol demo, every part a real process on a private router.

It starts an embedded router on a free port, the ``ticker`` and ``tally`` skills, prints
``ad list``, activates ``tally`` (which activates ``ticker``: data flow) and prints each report
until the final one.
"""

from __future__ import annotations

import subprocess
from pathlib import Path

from ad_arch.cli import print_report
from ad_arch.testing import System, ad_command
from schemas.control import SkillState


def run_protocol_demo(*, target: int = 10) -> int:
    with System(robot="demo") as system:
        print(f"router on {system.endpoint}, robot namespace {system.robot!r}")
        for skill in ("ticker", "tally"):
            system.start_skill(skill)
        env = {**__import__("os").environ, **system.env}
        print("$ ad list")
        print(subprocess.run(ad_command("list"), env=env, capture_output=True, text=True, check=True).stdout)
        print(f"$ ad activate tally target={target} --wait")
        handle = system.client.activate("tally", {"target": target})
        final = None
        for report in handle.reports(timeout=10):
            print_report(report, False)
            final = report
        handle.close()
    assert final is not None
    return 0 if final.state is SkillState.SUCCEEDED else 1


APPROACH_SERVICES = ("router", "memory", "sim", "object_center", "watch", "orientation", "approach")
DEMO_STATE = Path(".ad") / "demo-approach"


def demo_compose_file(given: Path | None) -> Path:
    """The compose file of the main job: the one given, else ``compose.yaml`` here (a checkout),
    else the installed package's, written out (with its secure override) into the demo's state."""
    from ad_arch.launcher.project_files import write_project_files

    if given is not None:
        return given
    here = Path("compose.yaml")
    if here.is_file():
        return here
    written = write_project_files(DEMO_STATE / "project", force=True)
    print(f"no compose.yaml here: running the installed package's, written to {written[0]} "
          "(`ad init DIR` writes them where you want them)")
    return written[0]


def run_main_demo(*, compose_file: Path, out: Path, timeout: float, secure: bool = False) -> int:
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
        print(f"$ ad certs {state / 'certs'}; ad up -f {compose_file} -f {secure_file} {' '.join(APPROACH_SERVICES)}")
        system = secure_compose_system(state, APPROACH_SERVICES, project_dir=compose_file.parent, robot="b21")
    else:
        print(f"$ ad up -f {compose_file} {' '.join(APPROACH_SERVICES)}   (free port, robot namespace of its own)")
        system = ComposeSystem(compose_file, APPROACH_SERVICES, state_dir=state, robot="b21")
    with system:
        print(f"up: {', '.join(APPROACH_SERVICES)} on {system.endpoint}, robot {system.robot!r}")
        print(subprocess.run(ad_command("list"), env=system.client_env(), capture_output=True, text=True).stdout)
        result = run_approach_demo(system.client, out=out, timeout=timeout)
    print("$ ad down")
    return 0 if result.reached else 1
