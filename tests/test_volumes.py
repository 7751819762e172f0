"""Named volumes on the local launcher: a directory per project that `ad down` keeps."""

from pathlib import Path

import pytest

from ad_arch.errors import ComposeFileInvalid
from ad_arch.launcher.compose import load_compose
from ad_arch.launcher.volumes import volume_directory
from ad_arch.memory import MemoryClient, MemoryStore
from ad_arch.testing import ComposeSystem
from schemas.demo import Count

ROOT = Path(__file__).resolve().parent.parent


def write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "compose.yaml"
    path.write_text(text)
    return path


def test_a_named_volume_is_a_directory_of_the_project_named_wherever_the_service_names_its_path(tmp_path):
    compose = write(tmp_path, """
name: robot
services:
  store:
    command: ["keep", "--dir", "/data/records", "--other=/data", "/database"]
    environment: {WHERE: /data, ELSEWHERE: /srv/data}
    volumes: ["data:/data", {type: volume, source: cache, target: /cache}]
    healthcheck: {test: ["CMD", "test", "-d", "/cache"]}
volumes:
  data:
  cache: {name: robot-cache}
""")
    loaded = load_compose(compose, environ={"AD_STATE_DIR": str(tmp_path / "state")})
    data, cache = tmp_path / "state" / "robot" / "volumes" / "data", tmp_path / "state" / "robot" / "volumes" / "cache"
    store = loaded.project.services["store"]
    assert store.argv == ["keep", "--dir", f"{data}/records", f"--other={data}", "/database"]
    assert store.environment == {"WHERE": str(data), "ELSEWHERE": "/srv/data"}
    assert store.healthcheck.argv == ["test", "-d", str(cache)]
    assert store.volume_dirs == sorted([data, cache])
    assert loaded.warnings == []
    # Beside the compose file when no state directory is set.
    beside = load_compose(compose, environ={}).project.services["store"]
    assert beside.argv[2] == f"{tmp_path.resolve()}/.ad/robot/volumes/data/records"


def test_an_undeclared_volume_and_a_driver_setting_are_reported(tmp_path):
    compose = write(tmp_path, "services:\n  s:\n    command: x\n    volumes: ['dta:/data']\nvolumes:\n  data:\n")
    with pytest.raises(ComposeFileInvalid, match=r"services.s.volumes\[0\]: volume 'dta' is not declared.*data"):
        load_compose(compose, environ={})
    compose = write(tmp_path, "services:\n  s:\n    command: x\n    volumes: ['data:/data']\n"
                              "volumes:\n  data: {driver: local}\n")
    assert any(w.startswith("volumes.data.driver is not honoured") for w in load_compose(compose, environ={}).warnings)


def test_what_the_memory_learned_survives_ad_down(tmp_path):
    """compose.yaml's memory keeps its records in its named volume, as `docker compose down` would."""
    robot = "volume-test"
    with ComposeSystem(ROOT / "compose.yaml", ["memory"], state_dir=tmp_path, robot=robot) as system:
        MemoryClient(system.client.session, system.keys, writer="test").store("places/dock", Count(value=7, stamp=1.0))
    # After `ad down`: the project's volume directory still holds the record, for the next `ad up`.
    record = MemoryStore(tmp_path / "launcher" / f"ad-{robot}" / "volumes" / "memory").get("places/dock")
    assert record is not None and record.value == Count(value=7, stamp=1.0)


def test_ad_down_volumes_forgets_them_and_plain_down_keeps_them(tmp_path, monkeypatch, capsys):
    from ad_arch.cli import main

    compose = write(tmp_path, "name: robot\nservices:\n  s:\n    command: x\n    volumes: ['data:/data']\n"
                              "volumes:\n  data:\n")
    monkeypatch.setenv("AD_STATE_DIR", str(tmp_path / "state"))
    record = volume_directory(tmp_path / "state" / "robot", "data") / "record"
    record.parent.mkdir(parents=True)
    record.write_text("learned")
    assert main(["down", "-f", str(compose)]) == 0
    assert record.read_text() == "learned"
    assert main(["down", "-f", str(compose), "--volumes"]) == 0
    assert not record.parent.exists() and "removed volume 'data'" in capsys.readouterr().err
