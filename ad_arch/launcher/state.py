"""A project's state directory: lock, state file, launch plan and logs.

Layout of ``.ad/<project>/`` next to the compose file (or
``$AD_STATE_DIR/<project>/``)::

    lock            flock held by the project's supervisor for its whole life
    state.json      ProjectState, rewritten atomically on every change
    plan.json       the LaunchPlan the supervisor runs (mode 0600: it holds env values)
    supervisor.log  the detached supervisor's own output
    logs/<service>.log

The lock, not the state file, says whether a supervisor runs: the kernel
drops an flock when its holder dies, however it dies, so a crashed
supervisor never leaves a project that looks running.
"""

from __future__ import annotations

import fcntl
import json
import os
import shutil
from collections.abc import Mapping
from datetime import UTC, datetime
from enum import StrEnum
from pathlib import Path
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError

from ad_arch.errors import LauncherError
from ad_arch.launcher.model import LaunchPlan

STATE_DIR_VARIABLE = "AD_STATE_DIR"
DEFAULT_STATE_DIR_NAME = ".ad"


class ServiceStatus(StrEnum):
    WAITING = "waiting"  # for its dependencies
    STARTING = "starting"  # running, healthcheck not passed yet
    RUNNING = "running"  # running, no healthcheck
    HEALTHY = "healthy"
    UNHEALTHY = "unhealthy"
    RESTARTING = "restarting"  # exited, restart pending after backoff
    EXITED = "exited"  # ended with status 0, no restart follows
    FAILED = "failed"  # ended otherwise (or could not start), no restart follows
    STOPPED = "stopped"  # stopped by `ad down` / Ctrl-C


ALIVE_STATUSES = frozenset(
    {ServiceStatus.STARTING, ServiceStatus.RUNNING, ServiceStatus.HEALTHY, ServiceStatus.UNHEALTHY}
)
FINAL_STATUSES = frozenset({ServiceStatus.EXITED, ServiceStatus.FAILED, ServiceStatus.STOPPED})


class ProjectStatus(StrEnum):
    STARTING = "starting"
    UP = "up"
    FAILED = "failed"
    STOPPING = "stopping"
    STOPPED = "stopped"


class _StateModel(BaseModel):
    model_config = ConfigDict(extra="forbid")


class ServiceState(_StateModel):
    name: str
    status: ServiceStatus = ServiceStatus.WAITING
    pid: int | None = None
    # Start time of ``pid`` (clock ticks since boot) so a reused PID is never signalled.
    pid_start_ticks: int | None = None
    starts: int = 0
    restarts: int = 0
    max_restarts: int = 0
    exit_code: int | None = None
    has_healthcheck: bool = False
    detail: str | None = None
    log_file: Path


class ProjectState(_StateModel):
    schema_version: Literal[1] = 1
    project: str
    compose_file: Path
    status: ProjectStatus = ProjectStatus.STARTING
    detached: bool
    supervisor_pid: int | None = None
    supervisor_start_ticks: int | None = None
    failed_service: str | None = None
    failure: str | None = None
    updated_at: datetime = Field(default_factory=lambda: datetime.now(UTC))
    services: list[ServiceState]

    def service(self, name: str) -> ServiceState:
        for service in self.services:
            if service.name == name:
                return service
        raise KeyError(name)


class ProjectLock:
    """An exclusive flock on the project's lock file, held through an open fd."""

    def __init__(self, fd: int) -> None:
        self.fd = fd

    def close(self) -> None:
        # Only closes this descriptor: a child that inherited it (pass_fds)
        # shares the open file description and keeps the lock.
        if self.fd >= 0:
            os.close(self.fd)
            self.fd = -1

    def __del__(self) -> None:
        self.close()


class ProjectStateDir:
    def __init__(self, root: Path) -> None:
        self.root = root

    @classmethod
    def for_project(cls, project_dir: Path, project: str, environ: Mapping[str, str] | None = None) -> ProjectStateDir:
        environ = os.environ if environ is None else environ
        override = environ.get(STATE_DIR_VARIABLE)
        base = Path(override) if override else project_dir / DEFAULT_STATE_DIR_NAME
        return cls(base.resolve() / project)

    def __repr__(self) -> str:
        return f"ProjectStateDir({str(self.root)!r})"

    @property
    def state_file(self) -> Path:
        return self.root / "state.json"

    @property
    def plan_file(self) -> Path:
        return self.root / "plan.json"

    @property
    def lock_file(self) -> Path:
        return self.root / "lock"

    @property
    def logs_dir(self) -> Path:
        return self.root / "logs"

    @property
    def supervisor_log(self) -> Path:
        return self.root / "supervisor.log"

    def service_log(self, service: str) -> Path:
        return self.logs_dir / f"{service}.log"

    def try_lock(self) -> ProjectLock | None:
        """The project lock, or None if a supervisor holds it."""
        self.root.mkdir(parents=True, exist_ok=True)
        fd = os.open(self.lock_file, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(fd)
            return None
        return ProjectLock(fd)

    def supervisor_running(self) -> bool:
        if not self.lock_file.exists():
            return False
        lock = self.try_lock()
        if lock is None:
            return True
        lock.close()
        return False

    def read_state(self) -> ProjectState | None:
        try:
            text = self.state_file.read_text(encoding="utf-8")
        except FileNotFoundError:
            return None
        try:
            return ProjectState.model_validate_json(text)
        except ValidationError as error:
            raise LauncherError(
                f"state file {self.state_file} is unreadable ({error.error_count()} problems); "
                f"if no process of this project runs, delete {self.root}"
            ) from error

    def write_state(self, state: ProjectState) -> None:
        state.updated_at = datetime.now(UTC)
        self._write_atomically(self.state_file, state.model_dump_json(indent=2), mode=0o644)

    def write_plan(self, plan: LaunchPlan) -> None:
        self._write_atomically(self.plan_file, plan.model_dump_json(indent=2), mode=0o600)

    def read_plan(self) -> LaunchPlan:
        try:
            return LaunchPlan.model_validate_json(self.plan_file.read_text(encoding="utf-8"))
        except (FileNotFoundError, ValidationError) as error:
            raise LauncherError(f"launch plan {self.plan_file} is missing or unreadable; run `ad up` again") from error

    def clear_run_files(self) -> None:
        """Forget the previous run: its state, plan and logs."""
        for path in (self.state_file, self.plan_file, self.supervisor_log):
            path.unlink(missing_ok=True)
        shutil.rmtree(self.logs_dir, ignore_errors=True)
        self.logs_dir.mkdir(parents=True, exist_ok=True)

    def remove_state(self) -> None:
        self.state_file.unlink(missing_ok=True)
        self.plan_file.unlink(missing_ok=True)

    def known_services(self) -> list[str]:
        state = self.read_state()
        if state is not None:
            return [service.name for service in state.services]
        if self.logs_dir.is_dir():
            return sorted(path.stem for path in self.logs_dir.glob("*.log"))
        return []

    @staticmethod
    def _write_atomically(path: Path, text: str, *, mode: int) -> None:
        path.parent.mkdir(parents=True, exist_ok=True)
        temporary = path.with_name(f".{path.name}.{os.getpid()}.tmp")
        fd = os.open(temporary, os.O_WRONLY | os.O_CREAT | os.O_TRUNC | os.O_CLOEXEC, mode)
        with os.fdopen(fd, "w", encoding="utf-8") as stream:
            stream.write(text)
        os.replace(temporary, path)


def state_as_json(state: ProjectState, *, supervisor_running: bool) -> str:
    document = state.model_dump(mode="json")
    document["supervisor_running"] = supervisor_running
    return json.dumps(document, indent=2)
