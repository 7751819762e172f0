"""compose.yaml: valid per the Compose specification, and runnable with the local launcher."""

import re
import signal
from pathlib import Path

import pytest
import yaml

from ad_arch.errors import ComposeFileInvalid
from ad_arch.launcher.compose import load_compose
from ad_arch.launcher.validation import compose_schema_source, validate_compose_document
from ad_arch.testing import ComposeSystem, System, ad_command, free_port
from schemas.control import SkillState

ROOT = Path(__file__).resolve().parent.parent
COMPOSE = ROOT / "compose.yaml"


def test_compose_file_is_valid_per_the_compose_specification():
    document = yaml.safe_load(COMPOSE.read_text())
    validate_compose_document(document, str(COMPOSE))
    assert "compose-spec" in compose_schema_source()
    loaded = load_compose(COMPOSE)
    assert loaded.warnings == []
    services = loaded.project.services
    for name in ("router", "sim", "memory", "object_center", "watch", "orientation", "approach"):
        assert name in services and services[name].healthcheck is not None


def test_a_broken_compose_file_is_rejected_naming_the_path(tmp_path):
    document = yaml.safe_load(COMPOSE.read_text())
    document["services"]["router"]["restart"] = {"policy": "sometimes"}
    with pytest.raises(ComposeFileInvalid, match=re.escape("services.router.restart")):
        validate_compose_document(document, str(COMPOSE))


def test_demo_services_from_compose_with_a_kill_and_restart(tmp_path):
    with ComposeSystem(COMPOSE, ["ticker", "tally"], state_dir=tmp_path) as system:
        final = system.client.activate("tally", {"target": 3}).wait(timeout=10)
        assert final.state is SkillState.SUCCEEDED
        handle = system.client.activate("tally", {"target": 100_000})
        handle.next_report(timeout=5)
        old = system.kill("tally")
        assert handle.wait(timeout=5).state is SkillState.FAILED
        system.wait_restarted("tally", old)
        again = system.client.activate("tally", {"target": 2}).wait(timeout=10)
        assert again.state is SkillState.SUCCEEDED
        assert system.service("tally").restarts == 1


def test_two_chained_routers_with_skills_split_between_them(tmp_path):
    with System(log_dir=tmp_path) as system:
        second_port = free_port()
        second = f"tcp/127.0.0.1:{second_port}"
        system.start("router-b", ad_command("router", "--listen", second, "--connect", system.endpoint))
        system.start_skill("ticker")  # on the first router
        system.start("tally", ad_command("run", "tally"), env={"AD_ZENOH_CONNECT": second})
        system.wait_alive(system.keys.alive_skill("tally"), system.processes["tally"])
        final = system.client.activate("tally", {"target": 3}).wait(timeout=10)
        assert final.state is SkillState.SUCCEEDED
        system.processes["router-b"].signal(signal.SIGTERM)
