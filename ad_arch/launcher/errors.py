"""The launcher's errors, re-exported from ``ad_arch.errors`` (where every error lives) for older imports."""

from ad_arch.errors import (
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

__all__ = [
    "ComposeFileInvalid",
    "ComposeFileNotFound",
    "ComposeInterpolationError",
    "LauncherError",
    "ProcessStartError",
    "ProjectAlreadyRunning",
    "ProjectNotRunning",
    "ProjectStartFailed",
    "ProjectStopFailed",
    "ServiceSelectionError",
    "UnsupportedComposeFeature",
]
