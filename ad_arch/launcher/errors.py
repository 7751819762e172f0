"""Errors of process supervision and the local compose launcher.

Each message says what was wrong and what to do about it. These are meant to
move into ``ad_arch.errors`` once the launcher is wired into the ``ad`` CLI.

    ADError
    ├── ProcessStartError        a local process could not be started
    └── LauncherError
        ├── ComposeFileNotFound      no compose file where one was looked for
        ├── ComposeFileInvalid       YAML syntax, schema or meaning of the file is wrong
        ├── ComposeInterpolationError  a required ${VAR:?...} is unset, or bad $ syntax
        ├── UnsupportedComposeFeature  the file needs something the local launcher cannot do
        ├── ServiceSelectionError    unknown service or profile-disabled dependency
        ├── ProjectAlreadyRunning    a second `ad up` on a running project
        ├── ProjectNotRunning        nothing to show or follow for that project
        ├── ProjectStartFailed       a service failed or went unhealthy during `ad up`
        └── ProjectStopFailed        `ad down` could not stop every process
"""

from __future__ import annotations

from ad_arch.errors import ADError


class ProcessStartError(ADError):
    """A local process could not be started (missing program, bad cwd, started twice)."""


class LauncherError(ADError):
    """Base of the compose launcher's errors."""


class ComposeFileNotFound(LauncherError):
    """No compose file at the given path, or none of the default names in the directory."""


class ComposeFileInvalid(LauncherError):
    """The compose file is not valid YAML, not valid per the Compose specification, or inconsistent."""


class ComposeInterpolationError(ComposeFileInvalid):
    """A ``${VAR:?message}`` variable is unset or empty, or a ``$`` expression is malformed."""


class UnsupportedComposeFeature(LauncherError):
    """The file relies on a Compose feature that the local launcher cannot provide."""


class ServiceSelectionError(LauncherError):
    """A requested service does not exist, or a needed dependency is disabled by its profiles."""


class ProjectAlreadyRunning(LauncherError):
    """``ad up`` on a project whose supervisor (or leftover processes) still runs."""


class ProjectNotRunning(LauncherError):
    """The project has no state to show (never started, or already brought down)."""


class ProjectStartFailed(LauncherError):
    """A service failed, exited or went unhealthy before the project was up."""


class ProjectStopFailed(LauncherError):
    """Some processes of the project survived ``ad down``."""
