"""The local compose launcher, run as `python -m ad_arch.launcher` against real processes."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest

import ad_arch
from ad_arch.launcher.compose import load_compose, parse_duration, select_services
from ad_arch.launcher.errors import (
    ComposeFileInvalid,
    ComposeInterpolationError,
    ServiceSelectionError,
    UnsupportedComposeFeature,
)
from ad_arch.launcher.interpolation import Interpolator
from ad_arch.launcher.model import DEFAULT_MAX_RESTARTS, DependencyCondition, LaunchPlan, RestartMode
from ad_arch.launcher.state import ProjectStateDir, ProjectStatus
from ad_arch.launcher.supervisor import Supervisor
from ad_arch.launcher.validation import schema_errors
from ad_arch.launcher.yaml_loading import read_compose_yaml
from ad_arch.processes import process_alive, process_group_alive

DATA = Path(__file__).parent / "data"
REPO_ROOT = Path(ad_arch.__file__).resolve().parent.parent
COMMAND_TIMEOUT_S = 30


def wait_until(condition: Callable[[], bool], timeout: float = 15.0, what: str = "condition") -> None:
    deadline = time.monotonic() + timeout
    while not condition():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout}s waiting for {what}")
        time.sleep(0.02)  # readiness-ok: polls a condition with a deadline


class Launcher:
    """Runs `python -m ad_arch.launcher` with the test's environment and work directory."""

    def __init__(self, work_dir: Path) -> None:
        self.work_dir = work_dir
        self.env = {
            **os.environ,
            "PYTHONPATH": os.pathsep.join(filter(None, [str(REPO_ROOT), os.environ.get("PYTHONPATH")])),
            "AD_STATE_DIR": str(work_dir / "state"),
            "AD_TEST_DIR": str(work_dir),
        }
        for variable in ("COMPOSE_PROJECT_NAME", "COMPOSE_PROFILES", "GREETING", "AD_TEST_MODE"):
            self.env.pop(variable, None)
        self.brought_up: list[Path] = []

    def argv(self, *args: str) -> list[str]:
        return [sys.executable, "-m", "ad_arch.launcher", *args]

    def run(self, *args: str, extra_env: dict[str, str] | None = None) -> subprocess.CompletedProcess[str]:
        return subprocess.run(
            self.argv(*args),
            env={**self.env, **(extra_env or {})},
            cwd=self.work_dir,
            capture_output=True,
            text=True,
            timeout=COMMAND_TIMEOUT_S,
            check=False,
        )

    def up(self, compose_file: Path, *args: str, **kwargs: Any) -> subprocess.CompletedProcess[str]:
        self.brought_up.append(compose_file)
        return self.run("up", "--detach", "-f", str(compose_file), *args, **kwargs)

    def ps(self, compose_file: Path) -> dict[str, Any]:
        result = self.run("ps", "--json", "-f", str(compose_file))
        assert result.returncode == 0, result.stderr
        state: dict[str, Any] = json.loads(result.stdout)
        return state

    def service(self, compose_file: Path, name: str) -> dict[str, Any]:
        return next(s for s in self.ps(compose_file)["services"] if s["name"] == name)


@pytest.fixture
def launcher(tmp_path: Path) -> Iterator[Launcher]:
    runner = Launcher(tmp_path)
    yield runner
    for compose_file in runner.brought_up:
        runner.run("down", "-f", str(compose_file))


def recorded_pids(state: dict[str, Any]) -> list[int]:
    pids = [s["pid"] for s in state["services"] if s["pid"] is not None]
    if state.get("supervisor_pid"):
        pids.append(state["supervisor_pid"])
    return pids


# Validation against the Compose specification


@pytest.mark.parametrize(
    "name",
    [
        "healthy_chain.yaml",
        "healthy_chain_env_list.yaml",
        "crash_loop.yaml",
        "unhealthy.yaml",
        "long_running.yaml",
        "one_shot.yaml",
    ],
)
def test_fixture_files_follow_the_compose_specification(name: str) -> None:
    assert schema_errors(read_compose_yaml(DATA / name)) == []
    load_compose(DATA / name, environ={"AD_TEST_DIR": "/nonexistent"})


def test_an_invalid_file_is_rejected_naming_each_offending_path() -> None:
    with pytest.raises(ComposeFileInvalid) as caught:
        load_compose(DATA / "invalid.yaml", environ={})
    message = str(caught.value)
    assert "does not follow the Compose specification" in message
    assert "services.api: unknown key 'comand'" in message
    assert "services.api.depends_on.db.condition: 'service_ready' is not one of" in message


def test_schema_reports_wrong_types_at_their_path() -> None:
    document = {"services": {"sim": {"command": 3, "healthcheck": {"retries": [1]}}}}
    assert schema_errors(document) == [
        "services.sim.command: 3 is not of type array or null or string",
        "services.sim.healthcheck.retries: [1] is not of type 'number', 'string'",
    ]


# Loading: interpolation, defaults, what is honoured


def test_interpolation_forms() -> None:
    interpolator = Interpolator({"SET": "value", "EMPTY": ""})
    cases = {
        "$SET and ${SET}": "value and value",
        "${UNSET:-fallback} ${EMPTY:-fallback} [${EMPTY-not used: EMPTY is set}]": "fallback fallback []",
        "${UNSET-dash}": "dash",
        "${SET:+alt}/${UNSET:+alt}/${EMPTY+alt}": "alt//alt",
        "${UNSET:-${SET}-nested}": "value-nested",
        "price $$5 and $${SET}": "price $5 and ${SET}",
        "${UNSET}": "",
    }
    for template, expected in cases.items():
        assert interpolator.interpolate(template, "test") == expected, template
    assert interpolator.unset_names == {"UNSET"}
    with pytest.raises(ComposeInterpolationError, match=r"NEEDED.*give it a value"):
        interpolator.interpolate("${NEEDED:?give it a value}", "services.x.command")
    with pytest.raises(ComposeInterpolationError, match=r"write \$\$ for a literal dollar"):
        interpolator.interpolate("5$ only", "services.x.command")


def test_restart_policies_and_durations_are_resolved() -> None:
    project = load_compose(DATA / "crash_loop.yaml", environ={}).project
    inline = project.services["crash_inline"].restart
    assert (inline.mode, inline.max_restarts, inline.bound_is_default) == (RestartMode.ON_FAILURE, 2, False)
    deploy = project.services["crash_deploy"].restart
    assert (deploy.mode, deploy.max_restarts, deploy.initial_delay_s) == (RestartMode.ON_FAILURE, 2, 0.05)
    assert parse_duration("1m30s", "x") == 90.0
    assert parse_duration("250ms", "x") == 0.25
    with pytest.raises(ComposeFileInvalid, match="not a duration"):
        parse_duration("10", "services.x.stop_grace_period")


def write_compose(tmp_path: Path, text: str, name: str = "compose.yaml") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def test_unbounded_restart_gets_the_stated_default_bound_and_unsupported_keys_warn_once(tmp_path: Path) -> None:
    compose_file = write_compose(
        tmp_path,
        """
services:
  a:
    command: sleep 1
    restart: always
    ports: ["7447:7447"]
    volumes: ["./data:/data"]
  b:
    command: sleep 1
    restart: no
    ports: ["8080:8080"]
networks:
  robot: {}
""",
    )
    loaded = load_compose(compose_file, environ={})
    a, b = loaded.project.services["a"], loaded.project.services["b"]
    assert (a.restart.mode, a.restart.max_restarts, a.restart.bound_is_default) == (
        RestartMode.ALWAYS,
        DEFAULT_MAX_RESTARTS,
        True,
    )
    assert b.restart.mode is RestartMode.NO  # YAML 1.2: `no` is a string, as in Compose
    port_warnings = [w for w in loaded.warnings if w.startswith("'ports'")]
    assert port_warnings == [
        "'ports' (services a, b) is not honoured by the local launcher and is ignored: "
        "services share the host network, so each listens on its own port directly"
    ]
    assert any(w.startswith("'volumes' (service a)") for w in loaded.warnings)
    assert any("top-level 'networks'" in w for w in loaded.warnings)
    assert any(f"after {DEFAULT_MAX_RESTARTS} restarts" in w for w in loaded.warnings)


def test_dependency_rules(tmp_path: Path) -> None:
    needs_health = write_compose(
        tmp_path,
        "services:\n  a: {command: x, depends_on: {b: {condition: service_healthy}}}\n  b: {command: y}\n",
        "health.yaml",
    )
    with pytest.raises(ComposeFileInvalid, match="'b' has no healthcheck"):
        load_compose(needs_health, environ={})
    cycle = write_compose(
        tmp_path, "services:\n  a: {command: x, depends_on: [b]}\n  b: {command: y, depends_on: [a]}\n", "cycle.yaml"
    )
    with pytest.raises(ComposeFileInvalid, match="cycle: a -> b -> a"):
        load_compose(cycle, environ={})
    unknown = write_compose(tmp_path, "services:\n  a: {command: x, depends_on: [ghost]}\n", "unknown.yaml")
    with pytest.raises(ComposeFileInvalid, match="'ghost', which is not a service"):
        load_compose(unknown, environ={})


def test_service_selection_follows_profiles_and_dependency_order(tmp_path: Path) -> None:
    compose_file = write_compose(
        tmp_path,
        """
services:
  viewer: {command: v, depends_on: [sim], profiles: [debug]}
  planner: {command: p, depends_on: {sim: {condition: service_started}}}
  sim: {command: s}
  recorder: {command: r, profiles: [record]}
  docker_only: {image: some/image, profiles: [docker]}
""",
    )
    project = load_compose(compose_file, environ={}).project
    assert project.services["planner"].depends_on[0].condition is DependencyCondition.SERVICE_STARTED
    assert select_services(project) == ["sim", "planner"]
    assert select_services(project, profiles={"debug"}) == ["sim", "viewer", "planner"]
    assert select_services(project, ["recorder"]) == ["recorder"]
    with pytest.raises(ServiceSelectionError, match="no service named 'ghost'"):
        select_services(project, ["ghost"])
    with pytest.raises(UnsupportedComposeFeature, match="no command for docker_only"):
        select_services(project, ["docker_only"])


# Running services


def test_up_waits_for_the_healthcheck_and_passes_environment(launcher: Launcher) -> None:
    compose_file = DATA / "healthy_chain.yaml"
    result = launcher.up(compose_file, extra_env={"GREETING": "hi"})
    assert result.returncode == 0, result.stderr
    assert "project 'chain' is up" in result.stderr

    seen = json.loads((launcher.work_dir / "api.json").read_text())
    assert seen == {
        "db_ready_at_start": True,
        "GREETING": "hi",
        "MODE": "default-mode",
        "LITERAL": "costs $5",
        "FROM_LIST": None,
        "COUNT": "3",
    }
    state = launcher.ps(compose_file)
    assert state["status"] == "up" and state["supervisor_running"] is True
    statuses = {s["name"]: s["status"] for s in state["services"]}
    assert statuses == {"db": "healthy", "api": "running"}
    assert all(process_alive(pid) for pid in recorded_pids(state))

    logs = launcher.run("logs", "--file", str(compose_file), "db")
    assert logs.returncode == 0
    assert logs.stdout.splitlines() == ["db | db booting", "db | db ready"]

    down = launcher.run("down", "-f", str(compose_file))
    assert down.returncode == 0, down.stderr
    assert not any(process_alive(pid) for pid in recorded_pids(state))


def test_list_forms_of_environment_and_depends_on(launcher: Launcher) -> None:
    compose_file = DATA / "healthy_chain_env_list.yaml"
    result = launcher.up(compose_file, "--project-name", "envlist", extra_env={"PASSED_THROUGH": "from-shell"})
    assert result.returncode == 0, result.stderr
    wait_until(lambda: (launcher.work_dir / "worker.env").exists(), what="worker to write its environment")
    assert (launcher.work_dir / "worker.env").read_text() == "hello-list|from-shell"
    assert launcher.run("down", "-f", str(compose_file), "-p", "envlist").returncode == 0


def test_crashing_service_is_restarted_within_its_bound_then_failed(launcher: Launcher) -> None:
    compose_file = DATA / "crash_loop.yaml"
    result = launcher.up(compose_file)
    assert result.returncode == 0, result.stderr

    def both_failed() -> bool:
        return {s["status"] for s in launcher.ps(compose_file)["services"]} == {"failed"}

    wait_until(both_failed, what="both crashing services to be marked failed")
    for name, exit_code in (("crash_inline", 3), ("crash_deploy", 4)):
        starts = (launcher.work_dir / f"{name}.starts").read_text().splitlines()
        assert starts == ["started"] * 3, name
        service = launcher.service(compose_file, name)
        assert (service["starts"], service["restarts"], service["exit_code"]) == (3, 2, exit_code)
        assert "after 2 restarts" in service["detail"]

    table = launcher.run("ps", "-f", str(compose_file))
    row = next(line for line in table.stdout.splitlines() if line.startswith("crash_inline "))
    assert row.split()[:5] == ["crash_inline", "failed", "2/2", "-", "status"]
    logs = launcher.run("logs", "--file", str(compose_file), "crash_inline")
    assert logs.stdout.count("crash_inline | crash_inline giving up") == 3


def test_second_up_is_refused_and_down_leaves_no_process(launcher: Launcher) -> None:
    compose_file = DATA / "long_running.yaml"
    first = launcher.up(compose_file)
    assert first.returncode == 0, first.stderr
    grandchild = int((launcher.work_dir / "grandchild.pid").read_text())
    state = launcher.ps(compose_file)
    pids = recorded_pids(state)
    assert len(pids) == 3 and all(process_alive(pid) for pid in pids) and process_alive(grandchild)

    second = launcher.up(compose_file)
    assert second.returncode != 0
    assert "project 'longrun' is already running" in second.stderr
    assert "ad down" in second.stderr
    assert launcher.ps(compose_file)["supervisor_pid"] == state["supervisor_pid"]

    down = launcher.run("down", "-f", str(compose_file))
    assert down.returncode == 0, down.stderr
    assert "project 'longrun' is down" in down.stderr
    for pid in [*pids, grandchild]:
        assert not process_alive(pid), pid
    for service in state["services"]:
        assert not process_group_alive(service["pid"])
    assert "is not running" in launcher.run("ps", "-f", str(compose_file)).stdout
    assert launcher.run("down", "-f", str(compose_file)).returncode == 0


def test_down_cleans_up_after_a_killed_supervisor(launcher: Launcher) -> None:
    compose_file = DATA / "long_running.yaml"
    assert launcher.up(compose_file).returncode == 0
    grandchild = int((launcher.work_dir / "grandchild.pid").read_text())
    state = launcher.ps(compose_file)
    os.kill(state["supervisor_pid"], signal.SIGKILL)
    wait_until(lambda: not process_alive(state["supervisor_pid"]), what="the supervisor to die")

    refused = launcher.up(compose_file)
    assert refused.returncode != 0 and "still has processes from an earlier run" in refused.stderr

    assert launcher.run("down", "-f", str(compose_file)).returncode == 0
    for pid in [*recorded_pids(state), grandchild]:
        assert not process_alive(pid), pid


def test_failing_healthcheck_fails_up_with_the_service_log_tail(launcher: Launcher) -> None:
    compose_file = DATA / "unhealthy.yaml"
    result = launcher.up(compose_file)
    assert result.returncode == 1
    assert "sensor: calibration file missing" in result.stderr
    assert "service 'sensor' is unhealthy" in result.stderr
    assert "probe says no" in result.stderr
    state = launcher.ps(compose_file)
    assert state["supervisor_running"] is False and state["status"] == "failed"
    statuses = {s["name"]: s["status"] for s in state["services"]}
    assert statuses == {"sensor": "unhealthy", "planner": "stopped"}
    assert launcher.service(compose_file, "planner")["starts"] == 0
    assert not any(process_alive(pid) for pid in recorded_pids(state))


def test_attached_up_streams_prefixed_logs_until_sigterm(launcher: Launcher) -> None:
    compose_file = DATA / "long_running.yaml"
    launcher.brought_up.append(compose_file)
    stdout_path = launcher.work_dir / "attached.out"
    with stdout_path.open("w") as stdout:
        process = subprocess.Popen(
            launcher.argv("up", "-f", str(compose_file)),
            env=launcher.env,
            cwd=launcher.work_dir,
            stdout=stdout,
            stderr=subprocess.PIPE,
            text=True,
        )
    try:
        wait_until(
            lambda: {"parent | parent up", "worker | worker up"} <= set(stdout_path.read_text().splitlines()),
            what="prefixed log lines from both services",
        )
        state = launcher.ps(compose_file)
        assert state["detached"] is False and state["supervisor_pid"] == process.pid
        process.send_signal(signal.SIGTERM)
        _, stderr = process.communicate(timeout=COMMAND_TIMEOUT_S)
    finally:
        if process.poll() is None:
            process.kill()
            process.communicate()
    assert process.returncode == 0, stderr
    assert "[ad] worker: stopped" in stderr
    assert stderr.index("[ad] worker: stopped") < stderr.index("[ad] parent: stopped")
    grandchild = int((launcher.work_dir / "grandchild.pid").read_text())
    assert not any(process_alive(pid) for pid in [*recorded_pids(state), grandchild])


def test_up_ps_logs_down_with_an_override_file_layered_over_the_base(launcher: Launcher) -> None:
    base = write_compose(
        launcher.work_dir,
        """
services:
  app:
    command: python -c "print('base command')"
    environment: [MODE=base, KEEP=kept]
""",
        "compose.yaml",
    )
    override = write_compose(
        launcher.work_dir,
        """
services:
  app:
    command:
      - python
      - -c
      - |
        import json, os, pathlib, signal
        seen = {key: os.environ.get(key) for key in ("MODE", "KEEP")}
        (pathlib.Path(os.environ["AD_TEST_DIR"]) / "app.json").write_text(json.dumps(seen))
        print("app up", flush=True)
        signal.pause()
    environment: {MODE: override}
  extra:
    command: python -c "import signal; print('extra up', flush=True); signal.pause()"
    depends_on: [app]
""",
        "compose.override-test.yaml",
    )
    files = ["-f", str(base), "-f", str(override)]
    launcher.brought_up.append(base)  # `ad down -f compose.yaml` finds the same project
    result = launcher.run("up", "--detach", *files)
    assert result.returncode == 0, result.stderr
    wait_until(lambda: (launcher.work_dir / "app.json").exists(), what="app to write what it saw")
    assert json.loads((launcher.work_dir / "app.json").read_text()) == {"MODE": "override", "KEEP": "kept"}

    ps = launcher.run("ps", "--json", *files)
    assert ps.returncode == 0, ps.stderr
    state = json.loads(ps.stdout)
    assert {s["name"]: s["status"] for s in state["services"]} == {"app": "running", "extra": "running"}
    assert Path(state["compose_file"]) == base

    wait_until(
        lambda: "extra up" in launcher.run("logs", "--file", str(base), "--file", str(override)).stdout,
        what="extra's output in `ad logs`",
    )
    down = launcher.run("down", *files)
    assert down.returncode == 0, down.stderr
    assert not any(process_alive(pid) for pid in recorded_pids(state))


def test_ps_and_logs_on_a_project_that_never_ran(launcher: Launcher) -> None:
    compose_file = DATA / "long_running.yaml"
    assert "is not running" in launcher.run("ps", "-f", str(compose_file)).stdout
    logs = launcher.run("logs", "--file", str(compose_file))
    assert logs.returncode == 1 and "start it with `ad up`" in logs.stderr


def test_completed_successfully_dependency_gates_start_and_its_failure_fails_up(launcher: Launcher) -> None:
    compose_file = DATA / "one_shot.yaml"
    result = launcher.up(compose_file, "app")
    assert result.returncode == 0, result.stderr
    assert (launcher.work_dir / "app.out").read_text() == "app-saw-migration\n"
    statuses = {s["name"]: s["status"] for s in launcher.ps(compose_file)["services"]}
    assert statuses == {"migrate": "exited", "app": "running"}
    assert launcher.run("down", "-f", str(compose_file)).returncode == 0

    failed = launcher.up(compose_file, "broken_app")
    assert failed.returncode == 1
    assert "service 'broken_migrate' failed: exited with status 2" in failed.stderr
    assert "migration 0042 failed: table locked" in failed.stderr
    assert launcher.service(compose_file, "broken_app")["starts"] == 0


def test_supervisor_fails_start_up_when_a_dependency_can_no_longer_become_healthy(tmp_path: Path) -> None:
    compose_file = write_compose(
        tmp_path,
        """
name: inprocess
services:
  init:
    command: sh -c 'echo init done'
    healthcheck: {test: ["CMD", "false"], interval: 10s}
  app:
    command: sleep 600
    depends_on: {init: {condition: service_healthy}}
""",
    )
    project = load_compose(compose_file, environ={}).project
    plan = LaunchPlan(project=project, services=select_services(project))
    state_dir = ProjectStateDir(tmp_path / "state")
    state_dir.clear_run_files()
    events: list[str] = []
    supervisor = Supervisor(plan, state_dir, detached=False, report=events.append)

    assert supervisor.run(until_all_finished=True) is ProjectStatus.FAILED

    state = state_dir.read_state()
    assert state is not None and state.failed_service == "init"
    assert state.failure == (
        "exited (status 0) before becoming healthy, so 'app' (depends_on condition service_healthy) cannot start"
    )
    assert state.service("app").starts == 0
    assert state_dir.service_log("init").read_text() == "init done\n"
    assert any(event.startswith("project inprocess: failed") for event in events)
