"""Skill hosts: several skills in one process, over one zenoh session, each still its own skill.

A router process and a host of ticker, tally and object_center in the test process (real
servers on a real session); the test's client is another session, an outside client. The
approach system from compose.yaml with its skills in one host (compose.hosted.yaml) is the
scenario at the end.
"""

from __future__ import annotations

import os
import queue
import subprocess
import threading
from collections.abc import Iterator
from pathlib import Path

import pytest
import yaml

from ad_arch import Level, Skill, SkillKind, from_skill
from ad_arch.launcher.compose import load_compose, select_services
from ad_arch.launcher.validation import validate_compose_document
from ad_arch.server import SkillHostProcess
from ad_arch.testing import ComposeSystem, System, ad_command
from ad_arch.wire import encoding_of
from schemas import encode
from schemas.control import SkillState
from schemas.demo import Count
from skills.object_center import ObjectCenterSkill
from skills.tally import Tally
from skills.ticker import Ticker
from tests.approach_checks import approach_succeeds_and_is_seen

ROOT = Path(__file__).resolve().parent.parent
CYCLE_LENGTH = 1000  # hops of a data cycle: far deeper than the interpreter's recursion limit


class Ping(Skill):
    """Half of a data cycle: answers each of pong's counts with the next one, up to CYCLE_LENGTH."""

    name = "ping"
    level = Level.AUTOMATIC
    kind = SkillKind.PERCEPTIVE
    inputs = {"count": from_skill("pong", "count", Count, trigger=True)}
    outputs = {"count": Count}
    trigger = "count"

    def step(self, count: Count | None) -> Count | None:
        if count is None or count.value >= CYCLE_LENGTH:
            return None
        return Count(value=count.value + 1, stamp=self.now())


class Pong(Ping):
    name = "pong"
    inputs = {"count": from_skill("ping", "count", Count, trigger=True)}


HANG = threading.Event()  # set: the hung step returns (at the end of the module)


class Hang(Skill):
    """A step that does not return until the test lets it: a hung active object."""

    name = "hang"
    level = Level.AUTOMATIC
    kind = SkillKind.PERCEPTIVE
    outputs = {"count": Count}
    rate_hz = 20.0

    def step(self) -> Count:
        HANG.wait()
        return Count(value=0, stamp=self.now())


@pytest.fixture(scope="module")
def hosted(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[System, SkillHostProcess]]:
    with System(log_dir=tmp_path_factory.mktemp("logs")) as system:
        host = SkillHostProcess([Ticker, Tally, ObjectCenterSkill, Ping, Pong, Hang], system.options)
        host.start()
        try:
            yield system, host
        finally:
            HANG.set()
            host.stop()


def test_each_skill_of_a_host_answers_for_itself(hosted: tuple[System, SkillHostProcess]) -> None:
    system, _ = hosted
    statuses = {s.skill: s for s in system.client.list_skills()}
    assert {"ticker", "tally", "object_center", "ping", "pong"} <= set(statuses)
    assert {s.pid for s in statuses.values()} == {os.getpid()}  # one process
    assert statuses["tally"].level is Level.DELIBERATIVE and statuses["ticker"].outputs[0].name == "count"
    assert set(system.client.live_skills()) >= set(statuses)  # a liveliness token each


def test_a_sibling_gets_each_publication_once_and_outside_subscribers_get_it_too(
        hosted: tuple[System, SkillHostProcess]) -> None:
    system, _ = hosted
    outside: queue.Queue[object] = queue.Queue()
    sub = system.client.subscribe("ticker/count", lambda key, value: outside.put(value))
    try:
        handle = system.client.activate("tally", {"target": 8})
        reports = list(handle.reports(timeout=10))
        handle.close()
    finally:
        sub.undeclare()
    final = reports[-1]
    assert final.state is SkillState.SUCCEEDED and "counted to 8" in final.detail, final
    # tally steps once per count handed over in the host: a count delivered twice would repeat.
    progress = [r.progress for r in reports if r.progress is not None]
    assert progress == sorted(set(progress)) and progress[-1] == 1.0, progress
    seen = []
    while not outside.empty():
        seen.append(outside.get_nowait())
    assert seen and all(isinstance(v, Count) for v in seen)  # still published on zenoh
    assert [i.lost for i in system.client.status("tally").inputs] == [0]  # a hand-over leaves no gap
    assert isinstance(system.client.get("tally/seen"), Count)  # each skill's own data object
    value = system.client.get("ticker/count")
    assert isinstance(value, Count) and value.value >= 8


def test_an_exception_in_one_skills_step_fails_only_that_skills_activation(
        hosted: tuple[System, SkillHostProcess]) -> None:
    system, host = hosted
    watching = system.client.activate("object_center", {})
    failing = system.client.activate("ticker", {"fail_at": 3})
    final = failing.wait(timeout=10)
    assert final.state is SkillState.FAILED and "fault drill" in final.detail, final
    assert system.client.status("object_center").state is SkillState.ACTIVE and watching.final is None
    assert host.server("object_center").state is SkillState.ACTIVE
    again = system.client.activate("ticker", {"limit": 2})  # the failed skill serves on
    assert again.wait(timeout=10).state is SkillState.SUCCEEDED
    assert watching.deactivate().state is SkillState.IDLE


def test_a_hung_skill_is_not_responding_to_its_activator_and_its_sibling_goes_on(
        hosted: tuple[System, SkillHostProcess]) -> None:
    system, _ = hosted
    sibling = system.client.activate("ticker", {})
    hung = system.client.activate("hang", {})
    final = hung.wait(timeout=10)  # its own heartbeat stopped: the activator gives up on it
    assert final.state is SkillState.FAILED and "not responding" in final.detail, final
    assert sibling.final is None and system.client.status("ticker").state is SkillState.ACTIVE
    assert sibling.deactivate().state is SkillState.IDLE


def test_a_data_cycle_in_a_host_does_not_reenter_a_skill(hosted: tuple[System, SkillHostProcess]) -> None:
    system, _ = hosted
    last = threading.Event()
    sub = system.client.subscribe("pong/count", lambda key, value: isinstance(value, Count)
                                  and value.value >= CYCLE_LENGTH and last.set())
    ping = system.client.activate("ping", {})
    pong = system.client.activate("pong", {})
    try:
        # From outside the host (the test's session), on pong's key: starts the cycle.
        system.client.session.put(system.keys.data("pong", "count"), encode(Count(value=0, stamp=0.0)),
                                  encoding=encoding_of(Count))
        assert last.wait(timeout=20), "the cycle stopped before its end"
        for handle in (ping, pong):
            assert handle.final is None and system.client.status(handle.skill).state is SkillState.ACTIVE
    finally:
        sub.undeclare()
        for handle in (ping, pong):
            handle.deactivate()


def test_a_skill_named_twice_is_refused_without_a_traceback() -> None:
    result = subprocess.run(ad_command("run", "ticker", "tally", "ticker"), capture_output=True, text=True,
                            timeout=60)
    assert result.returncode == 2 and "ticker named more than once" in result.stderr
    assert "Traceback" not in result.stderr


# ------------------------------------------------------------------ the approach system in one host

def test_the_hosted_variant_is_valid_compose_and_replaces_the_four_skill_services() -> None:
    document = yaml.safe_load((ROOT / "compose.hosted.yaml").read_text())
    validate_compose_document(document, "compose.hosted.yaml")
    project = load_compose([ROOT / "compose.yaml", ROOT / "compose.hosted.yaml"], environ={}).project
    enabled = set(select_services(project))
    assert "skills" in enabled and not enabled & {"object_center", "watch", "orientation", "approach"}
    assert project.services["skills"].argv[-4:] == ["object_center", "watch", "orientation", "approach"]


@pytest.mark.scenario
def test_the_approach_succeeds_with_its_skills_in_one_host(tmp_path: Path) -> None:
    services = ["router", "memory", "sim", "skills"]
    with ComposeSystem([ROOT / "compose.yaml", ROOT / "compose.hosted.yaml"], services,
                       state_dir=tmp_path) as system:
        # The frames' provenance came through the in-host hand-overs to the turret's commands.
        statuses = approach_succeeds_and_is_seen(system)
        assert {s["pid"] for s in statuses.values()} == {system.pid("skills")}
