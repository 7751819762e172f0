"""Layered compose files (`ad up -f compose.yaml -f override.yaml`): the merge rules and loading."""

from __future__ import annotations

import copy
import re
from pathlib import Path

import pytest
import yaml

from ad_arch.launcher.compose import load_compose, resolve_project_name, select_services
from ad_arch.launcher.errors import (
    ComposeFileInvalid,
    ComposeFileNotFound,
    ComposeInterpolationError,
    UnsupportedComposeFeature,
)
from ad_arch.launcher.merge import merge_compose_documents
from ad_arch.launcher.model import DependencyCondition

ROOT = Path(__file__).resolve().parent.parent


def merged_service(base: dict, override: dict, name: str = "app") -> dict:
    document = merge_compose_documents(
        [("base.yaml", {"services": {name: base}}), ("override.yaml", {"services": {name: override}})]
    )
    return document["services"][name]


# The merge rules


def test_environment_merges_by_name_across_list_and_mapping_forms() -> None:
    list_then_mapping = merged_service(
        {"environment": ["MODE=base", "KEEP=kept", "FROM_SHELL"]}, {"environment": {"MODE": "override", "NEW": 3}}
    )
    assert list_then_mapping["environment"] == {"MODE": "override", "KEEP": "kept", "FROM_SHELL": None, "NEW": 3}
    mapping_then_list = merged_service({"environment": {"MODE": "base", "KEEP": "kept"}}, {"environment": ["MODE=x=y"]})
    assert mapping_then_list["environment"] == {"MODE": "x=y", "KEEP": "kept"}


def test_volumes_merge_by_mount_target_later_wins_in_place() -> None:
    service = merged_service(
        {"volumes": ["./data:/data", "/logs", {"type": "bind", "source": "./a", "target": "/etc/a"}]},
        {"volumes": ["/srv/data:/data:ro", {"type": "bind", "source": "./b", "target": "/etc/a"}, "/cache:/cache"]},
    )
    assert service["volumes"] == [
        "/srv/data:/data:ro",
        "/logs",
        {"type": "bind", "source": "./b", "target": "/etc/a"},
        "/cache:/cache",
    ]


def test_command_and_entrypoint_are_replaced_whole() -> None:
    service = merged_service(
        {"command": ["ad", "router", "--listen", "tcp/x"], "entrypoint": "env", "restart": "no"},
        {"command": "ad router --listen tls/x", "entrypoint": ["/bin/sh", "-c"]},
    )
    assert service == {"command": "ad router --listen tls/x", "entrypoint": ["/bin/sh", "-c"], "restart": "no"}


def test_healthcheck_merges_by_key_but_its_test_is_replaced() -> None:
    service = merged_service(
        {"healthcheck": {"test": ["CMD", "ad", "ping"], "interval": "1s", "retries": 30}},
        {"healthcheck": {"test": ["CMD", "ad", "alive", "x"], "retries": 5}},
    )
    assert service["healthcheck"] == {"test": ["CMD", "ad", "alive", "x"], "interval": "1s", "retries": 5}
    kept = merged_service({"healthcheck": {"test": ["CMD", "true"]}}, {"healthcheck": {"timeout": "5s"}})
    assert kept["healthcheck"] == {"test": ["CMD", "true"], "timeout": "5s"}


def test_depends_on_merges_by_service_whatever_its_form() -> None:
    service = merged_service(
        {"depends_on": ["router", "memory"]},
        {"depends_on": {"memory": {"condition": "service_healthy"}, "sim": {"condition": "service_started"}}},
    )
    assert service["depends_on"] == {
        "router": {"condition": "service_started"},
        "memory": {"condition": "service_healthy"},
        "sim": {"condition": "service_started"},
    }


def test_other_sequences_are_appended_without_repeats_and_scalars_replaced() -> None:
    service = merged_service(
        {"profiles": ["demo"], "env_file": "a.env", "stop_grace_period": "10s", "deploy": {"replicas": 1}},
        {"profiles": ["demo", "debug"], "env_file": ["b.env", "a.env"], "stop_grace_period": "2s"},
    )
    assert service["profiles"] == ["demo", "debug"]
    assert service["env_file"] == ["a.env", "b.env"]
    assert service["stop_grace_period"] == "2s"
    assert service["deploy"] == {"replicas": 1}


def test_top_level_mappings_merge_by_key_and_inputs_are_left_alone() -> None:
    shared_env = {"AD_ROBOT": "b21"}  # one object, as a YAML anchor makes it
    base = {
        "name": "base",
        "x-ad": {"restart": "no"},
        "services": {
            "a": {"command": "a", "environment": shared_env},
            "b": {"command": "b", "environment": shared_env},
        },
    }
    override = {"x-ad": {"image": "i"}, "services": {"a": {"environment": {"X": "1"}}, "c": {"command": "c"}}}
    before = copy.deepcopy((base, override))
    merged = merge_compose_documents([("base.yaml", base), ("override.yaml", override)])
    assert merged["x-ad"] == {"restart": "no", "image": "i"}
    assert list(merged["services"]) == ["a", "b", "c"]
    assert merged["services"]["a"]["environment"] == {"AD_ROBOT": "b21", "X": "1"}
    assert merged["services"]["b"]["environment"] == {"AD_ROBOT": "b21"}
    assert (base, override) == before


def test_a_key_in_two_different_forms_is_an_error_naming_both_files() -> None:
    with pytest.raises(ComposeFileInvalid, match=r"services\.app\.deploy is a mapping in base\.yaml but a list"):
        merged_service({"deploy": {"replicas": 1}}, {"deploy": ["x"]})


# Loading several files


def write(path: Path, text: str) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text)
    return path


def two_file_project(tmp_path: Path) -> tuple[Path, Path]:
    base = write(
        tmp_path / "robot" / "compose.yaml",
        """
services:
  router:
    command: ad router --listen tcp/127.0.0.1:${PORT}
    environment: [AD_ROBOT=b21, MODE=base]
    healthcheck: {test: [CMD, ad, ping], interval: 1s, retries: 30}
  skill:
    command: ad run watch
    environment: {AD_ROBOT: b21}
    depends_on: [router]
""",
    )
    write(tmp_path / "robot" / ".env", "PORT=7000\nLEVEL=secure\n")
    write(tmp_path / "robot" / "extra.env", "FROM_ENV_FILE=yes\n")
    override = write(
        tmp_path / "overrides" / "secure.yaml",
        """
services:
  router:
    command: ad router --listen tls/127.0.0.1:${PORT}
    environment: {MODE: "${LEVEL}"}
    healthcheck: {retries: 5}
  skill:
    env_file: extra.env
    depends_on: {router: {condition: service_healthy}}
  logger:
    command: ad sub '**'
    depends_on: [router]
""",
    )
    return base, override


def test_load_compose_merges_files_in_order_with_the_first_file_as_the_project(tmp_path: Path) -> None:
    base, override = two_file_project(tmp_path)
    loaded = load_compose([base, override], environ={})
    project = loaded.project
    assert loaded.warnings == []
    assert project.compose_files == (base, override) and project.compose_file == base
    # Project directory, default name, .env variables and relative paths: the first file's.
    assert project.project_dir == base.parent and project.name == "robot"
    router, skill = project.services["router"], project.services["skill"]
    assert router.argv == ["ad", "router", "--listen", "tls/127.0.0.1:7000"]
    assert router.environment == {"AD_ROBOT": "b21", "MODE": "secure"}
    assert router.healthcheck is not None and router.healthcheck.argv == ["ad", "ping"]
    assert (router.healthcheck.interval_s, router.healthcheck.retries) == (1.0, 5)
    assert skill.environment == {"FROM_ENV_FILE": "yes", "AD_ROBOT": "b21"}
    assert skill.depends_on[0].condition is DependencyCondition.SERVICE_HEALTHY
    assert select_services(project) == ["router", "skill", "logger"]
    assert resolve_project_name([base, override], None, environ={}) == "robot"


def test_a_later_name_wins_and_a_single_path_still_loads(tmp_path: Path) -> None:
    base, override = two_file_project(tmp_path)
    named = write(tmp_path / "named.yaml", "name: renamed\n")
    assert load_compose([base, override, named], environ={}).project.name == "renamed"
    assert resolve_project_name([base, named], None, environ={}) == "renamed"
    single = load_compose(base, environ={}).project
    assert single.compose_files == (base,) and single.source == str(base)


def test_errors_name_the_files_involved(tmp_path: Path) -> None:
    base, _ = two_file_project(tmp_path)
    with pytest.raises(ComposeFileNotFound, match=r"compose file .*missing\.yaml does not exist"):
        load_compose([base, tmp_path / "missing.yaml"], environ={})
    typo = write(tmp_path / "typo.yaml", "services:\n  router:\n    comand: x\n")
    with pytest.raises(ComposeFileInvalid, match=rf"{re.escape(f'{base} + {typo}')} does not follow the Compose"):
        load_compose([base, typo], environ={})
    required = write(tmp_path / "required.yaml", "services:\n  router:\n    environment: {X: '${NEEDED:?give it}'}\n")
    with pytest.raises(ComposeInterpolationError, match=rf"^{re.escape(str(required))}: .*NEEDED"):
        load_compose([base, required], environ={})
    ghost = write(tmp_path / "ghost.yaml", "services:\n  skill:\n    depends_on: [ghost]\n")
    with pytest.raises(
        ComposeFileInvalid, match=rf"'ghost', which is not a service in {re.escape(f'{base} + {ghost}')}"
    ):
        load_compose([base, ghost], environ={})


def test_a_service_an_override_adds_must_be_complete(tmp_path: Path) -> None:
    base, _ = two_file_project(tmp_path)
    partial = write(tmp_path / "partial.yaml", "services:\n  recorder:\n    environment: {A: b}\n")
    project = load_compose([base, partial], environ={}).project
    with pytest.raises(UnsupportedComposeFeature, match=r"no command for recorder.*an override file adds"):
        select_services(project, ["recorder"])


# The repository's own files


def test_the_secure_override_over_compose_yaml(tmp_path: Path) -> None:
    certs = tmp_path / "certs"
    loaded = load_compose([ROOT / "compose.yaml", ROOT / "compose.secure.yaml"], environ={"AD_CERTS_DIR": str(certs)})
    services = loaded.project.services
    base = yaml.safe_load((ROOT / "compose.yaml").read_text())["services"]
    assert list(services) == list(base)
    assert loaded.warnings == []  # the certificate mounts are same-path binds: nothing to warn about
    assert services["router"].argv == ["ad", "router", "--listen", "tls/127.0.0.1:7447"]
    for name, service in services.items():
        assert service.environment["AD_ZENOH_CONFIG"] == f"{certs}/config/{name}.json5", name
        assert service.environment["AD_ZENOH_CONNECT"] == "tls/127.0.0.1:7447", name
        assert service.environment["AD_ROBOT"] == "b21", name  # kept from compose.yaml
        assert service.healthcheck is not None, name
    assert loaded.project.project_dir == ROOT
    with pytest.raises(ComposeInterpolationError, match=r"compose\.secure\.yaml: .*AD_CERTS_DIR"):
        load_compose([ROOT / "compose.yaml", ROOT / "compose.secure.yaml"], environ={})
