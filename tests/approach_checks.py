"""What must hold of any layout of the approach system (compose.yaml and its overrides): shared by
the tests of the skill host and of the peer layouts."""

from __future__ import annotations

import json
import subprocess
from typing import Any

from ad_arch.learning.messages import NetworkSource
from ad_arch.testing import ComposeSystem, ad_command
from schemas.control import SkillState
from schemas.sim import LatencyReport
from skills.approach import ApproachParams

APPROACH_SKILLS = {"object_center", "watch", "orientation", "approach"}


def approach_succeeds_and_is_seen(system: ComposeSystem) -> dict[str, dict[str, Any]]:
    """The approach on the shipped weights succeeds; the CLI (`ad list`, `ad get`) sees the four
    skills and object_center's centre; the frames' provenance reached the turret's commands
    (``sim/latency``). Returns `ad list --json`'s statuses by skill."""
    handle = system.client.activate("approach", ApproachParams(network=NetworkSource.SHIPPED))
    final = handle.wait(timeout=60)
    assert final.state is SkillState.SUCCEEDED, final

    def ad(*args: str) -> subprocess.CompletedProcess[str]:
        return subprocess.run(ad_command(*args, "--json", "--timeout", "5"), env=system.client_env(),
                              capture_output=True, text=True, timeout=60)

    statuses = {s["skill"]: s for s in json.loads(ad("list").stdout)}
    assert set(statuses) == APPROACH_SKILLS, statuses
    got = ad("get", "object_center/center")
    assert got.returncode == 0 and "frame" in json.loads(got.stdout), got.stderr
    latency = system.client.get("sim/latency", timeout=5.0)
    assert isinstance(latency, LatencyReport)
    turret = [p.path for p in latency.paths if p.actuator == "turret"]
    assert ["sim", "object_center", "watch", "approach", "sim"] in turret, turret
    return statuses
