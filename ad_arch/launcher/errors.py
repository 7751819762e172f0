"""The launcher's errors live in ``ad_arch.errors``; re-exported here for the launcher modules."""

from ad_arch.errors import (  # noqa: F401
    ComposeFileInvalid,
    ComposeFileNotFound,
    ComposeInterpolationError,
    LauncherError,
    ProcessStartError,
    ProjectAlreadyRunning,
    ProjectNotRunning,
    ProjectStartFailed,
    ProjectStopFailed,
    ServiceSelectionError,
    UnsupportedComposeFeature,
)
