"""A system brought up from a compose file, for scripted integration tests and demos.

    with ComposeSystem("compose.yaml", services=["ticker", "tally"], state_dir=tmp_path) as system:
        final = system.client.activate("tally", {"target": 3}).wait(timeout=10)
        system.kill("tally")                    # kill -9, the restart policy brings it back
        system.wait_restarted("tally")

Each system gets a free router port and its own robot namespace (through the compose file's
``AD_ROUTER_PORT`` and ``AD_ROBOT`` variables) and its own launcher project and state
directory, so two test systems never collide. ``ad up`` returns once every service's
healthcheck passes; nothing here waits on a fixed sleep. If the block raises, each service's
log tail is printed.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
import uuid
from collections.abc import Mapping, Sequence
from pathlib import Path
from types import TracebackType

from .client import Client
from .errors import ADError
from .keys import KeyLayout
from .launcher.state import ProjectState
from .processes import process_alive
from .testing import ad_command, free_port
from .zenoh_config import ZenohOptions


class ComposeSystemError(ADError):
    """The compose system did not come up, or a fault drill could not be applied."""


class ComposeSystem:
    def __init__(self, compose_file: str | Path, services: Sequence[str] = (), *, state_dir: Path,
                 robot: str | None = None, env: Mapping[str, str] | None = None,
                 up_timeout: float = 120.0) -> None:
        self.compose_file = Path(compose_file).resolve()
        self.services = list(services)
        self.state_dir = state_dir
        self.port = free_port()
        self.robot = robot or f"test-{uuid.uuid4().hex[:8]}"
        self.project = f"ad-{self.robot}"
        self.keys = KeyLayout(self.robot)
        self.endpoint = f"tcp/127.0.0.1:{self.port}"
        self.up_timeout = up_timeout
        self.env = {**os.environ, "AD_ROUTER_PORT": str(self.port), "AD_ROBOT": self.robot,
                    "AD_STATE_DIR": str(state_dir / "launcher"), "AD_MEMORY_DIR": str(state_dir / "memory"),
                    "AD_ZENOH_CONNECT": self.endpoint, "AD_ZENOH_MODE": "client", **(env or {})}
        self.options = ZenohOptions(mode="client", connect=(self.endpoint,), robot=self.robot)
        self._client: Client | None = None

    # lifecycle
    def __enter__(self) -> "ComposeSystem":
        try:
            self.up()
        except BaseException:
            self.down(dump_logs=True)
            raise
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.down(dump_logs=exc_type is not None)

    def _ad(self, *args: str, timeout: float) -> subprocess.CompletedProcess[str]:
        return subprocess.run(ad_command(*args), env=self.env, capture_output=True, text=True, timeout=timeout,
                              cwd=self.compose_file.parent)

    def up(self) -> None:
        result = self._ad("up", "--detach", "-f", str(self.compose_file), "-p", self.project,
                          "--wait-timeout", str(self.up_timeout), *self.services, timeout=self.up_timeout + 30)
        if result.returncode != 0:
            raise ComposeSystemError(f"`ad up` failed ({result.returncode}):\n{result.stdout}\n{result.stderr}")

    def down(self, *, dump_logs: bool = False) -> None:
        if dump_logs:
            sys.stderr.write(self.log_tails())
        if self._client is not None:
            self._client.close()
            self._client = None
        self._ad("down", "-f", str(self.compose_file), "-p", self.project, timeout=120)

    @property
    def client(self) -> Client:
        if self._client is None:
            self._client = Client.connect(self.options)
        return self._client

    # introspection
    def state(self) -> ProjectState:
        result = self._ad("ps", "-f", str(self.compose_file), "-p", self.project, "--json", timeout=30)
        if result.returncode != 0:
            raise ComposeSystemError(f"`ad ps` failed: {result.stderr}")
        document = json.loads(result.stdout)
        document.pop("supervisor_running", None)
        return ProjectState.model_validate(document)

    def service(self, name: str):  # type: ignore[no-untyped-def]
        for service in self.state().services:
            if service.name == name:
                return service
        raise ComposeSystemError(f"no service {name!r} in project {self.project}")

    def pid(self, name: str) -> int:
        pid = self.service(name).pid
        if pid is None or not process_alive(pid):
            raise ComposeSystemError(f"service {name!r} has no running process")
        return pid

    def log_tails(self, lines: int = 40) -> str:
        out = []
        try:
            services = self.state().services
        except (ComposeSystemError, ValueError, subprocess.SubprocessError):
            return ""
        for service in services:
            try:
                text = Path(service.log_file).read_text(errors="replace").splitlines()[-lines:]
            except OSError:
                continue
            out.append(f"----- {service.name} (last {len(text)} lines) -----\n" + "\n".join(text) + "\n")
        return "".join(out)

    # fault injection
    def signal(self, name: str, sig: int) -> int:
        pid = self.pid(name)
        os.killpg(os.getpgid(pid), sig)
        return pid

    def kill(self, name: str) -> int:
        """kill -9 the service's process group; returns the PID that was killed."""
        return self.signal(name, signal.SIGKILL)

    def pause(self, name: str) -> None:
        self.signal(name, signal.SIGSTOP)

    def resume(self, name: str) -> None:
        self.signal(name, signal.SIGCONT)

    def wait_restarted(self, name: str, old_pid: int, timeout: float = 60.0) -> int:
        """Wait until the launcher has restarted ``name`` and it is healthy again."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            service = self.service(name)
            if service.pid not in (None, old_pid) and service.status.value in ("healthy", "running"):
                return service.pid  # type: ignore[return-value]
            time.sleep(0.05)
        raise ComposeSystemError(f"{name} was not restarted within {timeout}s:\n{self.log_tails()}")

    def restart(self, name: str, timeout: float = 60.0) -> int:
        """Kill a service and wait for its restart policy to bring it back."""
        return self.wait_restarted(name, self.kill(name), timeout)
