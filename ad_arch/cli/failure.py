"""How ``ad`` ends on an error: its exit status, and one message (or JSON object) without traceback.

    0  ok
    1  the operation failed (a skill ended failed, a request was refused, a process failed, a
       demonstration or a teaching session did not go as it should)
    2  bad usage or input (unknown option, malformed parameters, unknown key or schema)
    3  nothing answered (no skill, router or value within the timeout)
  130  interrupted by Ctrl-C (SIGINT); 143 by SIGTERM (a followed activation is deactivated first)

An error goes to stderr, as ``error: MESSAGE`` or, with ``--json``, as one JSON object
``{"error": MESSAGE, "hint": WHAT TO DO, "exit": STATUS}``.
"""

from __future__ import annotations

import json
import re
import sys

from ..errors import (
    ActivationRefused,
    ActuatorUnavailable,
    ADError,
    ConfigError,
    DemoFailed,
    InvalidParameters,
    ProcessStartError,
    ProjectStartFailed,
    ProjectStopFailed,
    RemoteError,
    RequestTimeout,
    SimRequestRefused,
    SkillNotFound,
    TeachingError,
)

OK, FAILED, USAGE, NO_ANSWER = 0, 1, 2, 3
INTERRUPTED, TERMINATED = 128 + 2, 128 + 15  # the shells' status for death by SIGINT, SIGTERM
EXIT_CODES = ("exit status: 0 ok, 1 the operation failed, 2 bad usage or input, "
              "3 nothing answered (no skill, router or value in time), 130 Ctrl-C, 143 SIGTERM")

_RUST_SOURCE = re.compile(r"\s*(?:at\s+)?[^\s]*\.rs:\d+(?::\d+)?\.?")
_HINTS = {
    USAGE: "see `ad COMMAND --help` for what the command takes",
    NO_ANSWER: "check that the system is up (`ad ping`, `ad list`), AD_ROBOT and the zenoh endpoints",
    FAILED: "see the message; `ad status SKILL` shows a skill's state",
}


class UsageError(ADError):
    """Input the command cannot use, found by the command itself (exit status 2)."""


def exit_status(exc: BaseException) -> int:
    """The exit status an error ends ``ad`` with: what did not answer is 3, what was tried and
    failed is 1, and every other error is the user's input (2)."""
    if isinstance(exc, (SkillNotFound, RequestTimeout)):
        return NO_ANSWER
    if isinstance(exc, ConfigError) and ("reachable" in str(exc) or "cannot open a zenoh session" in str(exc)):
        return NO_ANSWER
    if isinstance(exc, InvalidParameters):
        return USAGE
    if isinstance(exc, (ActivationRefused, ActuatorUnavailable, RemoteError, ProcessStartError, ProjectStartFailed,
                        ProjectStopFailed, SimRequestRefused, DemoFailed, TeachingError)):
        return FAILED
    return USAGE


def clean(message: str) -> str:
    """``message`` without the Rust source locations zenoh's errors carry."""
    return _RUST_SOURCE.sub("", message)


def report_error(exc: BaseException, *, as_json: bool) -> int:
    """Print ``exc`` for the user (no traceback) and return the exit status."""
    status = exit_status(exc)
    message = clean(str(exc))
    if as_json:
        print(json.dumps({"error": message, "hint": _HINTS[status], "exit": status}), file=sys.stderr)
    else:
        print(f"error: {message}", file=sys.stderr)
    return status
