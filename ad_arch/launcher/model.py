"""The compose project as the local launcher runs it.

These models hold the *resolved* form of a compose file: interpolated,
validated against the Compose specification, defaults applied, and reduced to
what the launcher honours (anything else was reported as a warning while
loading). A detached supervisor receives a ``LaunchPlan`` as JSON, so it runs
exactly what ``ad up`` resolved, from the environment ``ad up`` saw.
"""

from __future__ import annotations

from collections.abc import Sequence
from enum import StrEnum
from pathlib import Path

from pydantic import BaseModel, ConfigDict, Field, model_validator

# Compose leaves on-failure/always unbounded; a crash-looping robot process should
# not restart forever unnoticed, so the launcher bounds it and says so.
DEFAULT_MAX_RESTARTS = 5
DEFAULT_RESTART_DELAY_S = 0.1
# Compose specification defaults.
DEFAULT_HEALTHCHECK_INTERVAL_S = 30.0
DEFAULT_HEALTHCHECK_TIMEOUT_S = 30.0
DEFAULT_HEALTHCHECK_RETRIES = 3
DEFAULT_STOP_GRACE_PERIOD_S = 10.0


def describe_compose_files(compose_files: Sequence[Path]) -> str:
    """How messages name a project's files: 'compose.yaml', or 'compose.yaml + override.yaml' (full paths)."""
    return " + ".join(str(path) for path in compose_files)


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class RestartMode(StrEnum):
    NO = "no"
    ON_FAILURE = "on-failure"
    ALWAYS = "always"
    UNLESS_STOPPED = "unless-stopped"


class DependencyCondition(StrEnum):
    SERVICE_STARTED = "service_started"
    SERVICE_HEALTHY = "service_healthy"
    SERVICE_COMPLETED_SUCCESSFULLY = "service_completed_successfully"


class RestartPolicy(_Model):
    mode: RestartMode = RestartMode.NO
    max_restarts: int = Field(default=0, ge=0)
    bound_is_default: bool = False
    initial_delay_s: float = Field(default=DEFAULT_RESTART_DELAY_S, ge=0)

    def should_restart(self, exit_code: int, restarts_so_far: int) -> bool:
        """Whether a process that ended with ``exit_code`` is started again."""
        if self.mode is RestartMode.NO or restarts_so_far >= self.max_restarts:
            return False
        if self.mode is RestartMode.ON_FAILURE:
            return exit_code != 0
        return True

    def describe(self) -> str:
        if self.mode is RestartMode.NO:
            return "no"
        bound = f"{self.max_restarts} restarts" + (" (default bound)" if self.bound_is_default else "")
        return f"{self.mode.value}, at most {bound}"


class DependencyConfig(_Model):
    service: str
    condition: DependencyCondition = DependencyCondition.SERVICE_STARTED
    required: bool = True


class HealthcheckConfig(_Model):
    argv: list[str] = Field(min_length=1)
    interval_s: float = Field(default=DEFAULT_HEALTHCHECK_INTERVAL_S, gt=0)
    timeout_s: float = Field(default=DEFAULT_HEALTHCHECK_TIMEOUT_S, gt=0)
    retries: int = Field(default=DEFAULT_HEALTHCHECK_RETRIES, ge=1)
    start_period_s: float = Field(default=0.0, ge=0)
    start_interval_s: float | None = Field(default=None, gt=0)


class ServiceConfig(_Model):
    name: str
    # Empty for a service that only names an image: it cannot run locally, which
    # is an error only if that service is selected.
    argv: list[str] = Field(default_factory=list)
    environment: dict[str, str] = Field(default_factory=dict)
    working_dir: Path
    # The named volumes' directories it mounts, made before it starts (see ``volumes.py``).
    volume_dirs: list[Path] = Field(default_factory=list)
    depends_on: list[DependencyConfig] = Field(default_factory=list)
    healthcheck: HealthcheckConfig | None = None
    restart: RestartPolicy = Field(default_factory=RestartPolicy)
    stop_signal: str = "SIGTERM"
    stop_grace_period_s: float = Field(default=DEFAULT_STOP_GRACE_PERIOD_S, ge=0)
    profiles: list[str] = Field(default_factory=list)


class ComposeProject(_Model):
    name: str
    # The first file: it sets the project directory, default name and state directory.
    compose_file: Path
    # Every file, merged in this order (``-f a.yaml -f b.yaml``); empty means just ``compose_file``.
    compose_files: tuple[Path, ...] = ()
    project_dir: Path
    services: dict[str, ServiceConfig]

    @model_validator(mode="after")
    def _first_file_is_compose_file(self) -> ComposeProject:
        if not self.compose_files:
            object.__setattr__(self, "compose_files", (self.compose_file,))
        elif self.compose_files[0] != self.compose_file:
            raise ValueError(
                f"compose_file {self.compose_file} must be the first of compose_files {self.compose_files}"
            )
        return self

    @property
    def source(self) -> str:
        """The files as messages name them: 'a.yaml' or 'a.yaml + b.yaml'."""
        return describe_compose_files(self.compose_files)


class LaunchPlan(_Model):
    """What one ``ad up`` runs: the project and the selected services in start order."""

    project: ComposeProject
    services: list[str]

    def service(self, name: str) -> ServiceConfig:
        return self.project.services[name]
