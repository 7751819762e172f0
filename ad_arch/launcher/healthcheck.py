"""Running a service's healthcheck, without blocking the supervisor.

Semantics follow Compose: a probe passes with exit status 0; ``retries``
consecutive failures make the service unhealthy; failures during
``start_period`` do not count (a success there still makes it healthy);
probes run every ``start_interval`` during the start period and every
``interval`` after. One difference, for faster local start-up: the first
probe runs as soon as the service has started, not one interval later.
"""

from __future__ import annotations

import os
import signal
import subprocess
import tempfile
import time
from collections.abc import Mapping
from contextlib import suppress
from enum import StrEnum
from pathlib import Path
from typing import IO

from ad_arch.launcher.model import HealthcheckConfig
from ad_arch.processes import process_group_alive

_OUTPUT_KEPT_BYTES = 2048


def _kill_group(pgid: int) -> None:
    with suppress(ProcessLookupError, PermissionError):
        os.killpg(pgid, signal.SIGKILL)


class Health(StrEnum):
    STARTING = "starting"
    HEALTHY = "healthy"
    UNHEALTHY = "unhealthy"


class HealthMonitor:
    """Probes one running service; call ``tick()`` often, read ``health``."""

    def __init__(self, config: HealthcheckConfig, *, env: Mapping[str, str], cwd: Path) -> None:
        self.config = config
        self.env = dict(env)
        self.cwd = cwd
        self.health = Health.STARTING
        self.consecutive_failures = 0
        self.last_output = ""
        self._service_started_at = 0.0
        self._next_probe_at = 0.0
        self._probe: subprocess.Popen[bytes] | None = None
        self._probe_output: IO[bytes] | None = None
        self._probe_started_at = 0.0

    def reset(self, now: float) -> None:
        """The service (re)started: forget earlier results, probe right away."""
        self.close()
        self.health = Health.STARTING
        self.consecutive_failures = 0
        self.last_output = ""
        self._service_started_at = now
        self._next_probe_at = now

    def _in_start_period(self, now: float) -> bool:
        return now - self._service_started_at < self.config.start_period_s

    def _interval(self, now: float) -> float:
        if self._in_start_period(now) and self.health is Health.STARTING:
            return self.config.start_interval_s or self.config.interval_s
        return self.config.interval_s

    def tick(self, now: float) -> Health:
        if self._probe is not None:
            returncode = self._probe.poll()
            if returncode is None and now - self._probe_started_at >= self.config.timeout_s:
                self._kill_probe()
                self._record(now, passed=False, output=f"healthcheck timed out after {self.config.timeout_s:g}s")
            elif returncode is not None:
                output = self._read_output()
                # A probe's backgrounded children would otherwise outlive it.
                _kill_group(self._probe.pid)
                self._finish_probe()
                self._record(now, passed=returncode == 0, output=output or f"exit status {returncode}")
        elif now >= self._next_probe_at:
            self._start_probe(now)
        return self.health

    def _record(self, now: float, *, passed: bool, output: str) -> None:
        self.last_output = output.strip()
        self._next_probe_at = now + self._interval(now)
        if passed:
            self.consecutive_failures = 0
            self.health = Health.HEALTHY
            return
        if self._in_start_period(now) and self.health is Health.STARTING:
            return
        self.consecutive_failures += 1
        if self.consecutive_failures >= self.config.retries:
            self.health = Health.UNHEALTHY

    def _start_probe(self, now: float) -> None:
        self._probe_output = tempfile.TemporaryFile()  # noqa: SIM115 - open until the probe ends
        self._probe_started_at = now
        try:
            self._probe = subprocess.Popen(
                self.config.argv,
                stdin=subprocess.DEVNULL,
                stdout=self._probe_output,
                stderr=subprocess.STDOUT,
                env={**os.environ, **self.env},
                cwd=self.cwd,
                start_new_session=True,
                close_fds=True,
            )
        except OSError as error:
            self._finish_probe()
            output = f"healthcheck command {self.config.argv[0]!r} failed to start: {error}"
            self._record(now, passed=False, output=output)

    def _read_output(self) -> str:
        if self._probe_output is None:
            return ""
        self._probe_output.seek(0, os.SEEK_END)
        size = self._probe_output.tell()
        self._probe_output.seek(max(0, size - _OUTPUT_KEPT_BYTES))
        return self._probe_output.read().decode("utf-8", errors="replace")

    def _kill_probe(self) -> None:
        if self._probe is None:
            return
        _kill_group(self._probe.pid)
        self._probe.wait()
        # Anything the probe forked is in its group and was killed with it.
        deadline = time.monotonic() + 1.0
        while process_group_alive(self._probe.pid) and time.monotonic() < deadline:
            time.sleep(0.01)
        self._finish_probe()

    def _finish_probe(self) -> None:
        self._probe = None
        if self._probe_output is not None:
            self._probe_output.close()
            self._probe_output = None

    def close(self) -> None:
        """Stop a probe in flight (the service stopped or exited)."""
        if self._probe is not None:
            self._kill_probe()
