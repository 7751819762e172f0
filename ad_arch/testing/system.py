"""Systems of real processes for tests: a router and skills on free ports, waited on by readiness.

Two systems: :class:`System`, a router plus whatever processes a test starts, and
:class:`ComposeSystem`, a compose file (or a subset of its services) brought up with the local
launcher, with fault injection (kill -9, SIGSTOP/SIGCONT, restarts). Both are context managers;
``pytest_plugins = ["ad_arch.testing"]`` in a conftest gives the fixtures ``ad_system`` and
``compose_system`` (a factory).

    with System() as system:                   # a router on a free port, its own robot namespace
        system.start_skill("ticker")           # `ad run ticker`, returns once its token is live
        handle = system.client.activate("ticker", {"limit": 3})
        assert handle.wait(timeout=5).state is SkillState.SUCCEEDED

Every process runs in its own process group and is stopped with it; if the block raises,
each process's log tail is printed.
"""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
import uuid
from collections.abc import Callable, Iterator, Mapping, Sequence
from pathlib import Path
from types import TracebackType
from typing import Any

import zenoh

from ..client import Client
from ..errors import ADError
from ..keys import KeyLayout
from ..launcher.state import ProjectState, ServiceState
from ..processes import ManagedProcess, ProcessGroup, process_alive
from ..zenoh_config import ZenohOptions


class NotReady(ADError):
    """A process did not become ready in time (its log tail is in the message)."""


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


def wait_for(condition: Callable[[], Any], what: str, timeout: float = 10.0, period: float = 0.02) -> Any:
    """Poll ``condition`` until it returns a true value (returned) or ``timeout`` runs out
    (NotReady naming ``what``). Only for a condition nothing signals, such as a file growing or
    a port starting to serve; wait on liveliness, an event or a report where there is one."""
    deadline = time.monotonic() + timeout
    while True:
        value = condition()
        if value:
            return value
        if time.monotonic() > deadline:
            raise NotReady(f"timed out after {timeout:g} s waiting for {what}")
        time.sleep(period)  # readiness-ok: the poll of a condition that sends no signal, with a deadline


def ad_command(*args: str) -> list[str]:
    """``ad ARGS`` run with this interpreter, so tests need no PATH set-up."""
    return [sys.executable, "-m", "ad_arch.cli", *args]


class System:
    """A router plus the processes a test starts, with a client in the test process."""

    def __init__(self, *, robot: str | None = None, log_dir: Path | None = None,
                 env: Mapping[str, str] | None = None, ready_timeout: float = 20.0,
                 protocol: str = "tcp", router_env: Mapping[str, str] | None = None,
                 client_config: str | None = None) -> None:
        self.port = free_port()
        self.endpoint = f"{protocol}/127.0.0.1:{self.port}"
        self.robot = robot or f"test-{uuid.uuid4().hex[:8]}"
        self.keys = KeyLayout(self.robot)
        self.ready_timeout = ready_timeout
        self.log_dir = log_dir
        self.processes = ProcessGroup(stop_timeout=5.0)
        self.env = {"AD_ZENOH_CONNECT": self.endpoint, "AD_ROBOT": self.robot, "AD_ZENOH_MODE": "client",
                    "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl"), "PYTHONUNBUFFERED": "1", **(env or {})}
        # The router's own environment on top of ``env`` (e.g. its AD_ZENOH_CONFIG).
        self.router_env = dict(router_env or {})
        self.options = ZenohOptions(mode="client", connect=(self.endpoint,), robot=self.robot,
                                    config_file=client_config)
        self._client: Client | None = None

    # lifecycle
    def __enter__(self) -> System:
        try:
            self.start_router()
        except BaseException:
            self.close(failed=True)
            raise
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close(failed=exc_type is not None)

    def close(self, *, failed: bool = False) -> None:
        if self._client is not None:
            self._client.close()
            self._client = None
        self.processes.stop_all()
        if failed:
            self.processes.dump_log_tails()

    @property
    def client(self) -> Client:
        if self._client is None:
            self._client = Client.connect(self.options)
        return self._client

    # processes
    def _log_path(self, name: str) -> Path | None:
        return None if self.log_dir is None else self.log_dir / f"{name}.log"

    def start(self, name: str, argv: Sequence[str], *, env: Mapping[str, str] | None = None) -> ManagedProcess:
        return self.processes.start(name, argv, env={**self.env, **(env or {})}, log_path=self._log_path(name))

    def start_router(self) -> ManagedProcess:
        process = self.start("router", ad_command("router", "--listen", self.endpoint), env=self.router_env)
        deadline = time.monotonic() + self.ready_timeout
        while True:
            try:
                with socket.create_connection(("127.0.0.1", self.port), timeout=0.2):
                    return process
            except OSError:
                if process.poll() is not None or time.monotonic() > deadline:
                    raise NotReady(f"router did not listen on {self.endpoint}:\n{process.log_tail()}") from None
                time.sleep(0.01)

    def start_skill(self, skill: str, *, env: Mapping[str, str] | None = None, name: str | None = None,
                    wait: bool = True) -> ManagedProcess:
        process = self.start(name or skill, ad_command("run", skill), env=env)
        if wait:
            self.wait_alive(self.keys.alive_skill(skill), process)
        return process

    def wait_alive(self, token_key: str, process: ManagedProcess | None = None,
                   timeout: float | None = None) -> None:
        """Block until a liveliness token matching ``token_key`` exists."""
        seen = threading.Event()

        def on_token(sample: zenoh.Sample) -> None:
            if sample.kind == zenoh.SampleKind.PUT:
                seen.set()

        sub = self.client.session.liveliness().declare_subscriber(token_key, on_token, history=True)
        try:
            deadline = time.monotonic() + (timeout or self.ready_timeout)
            while not seen.wait(0.05):
                if process is not None and process.poll() is not None:
                    raise NotReady(f"{process.name} exited with {process.returncode} before {token_key} "
                                   f"was live:\n{process.log_tail()}")
                if time.monotonic() > deadline:
                    tail = process.log_tail() if process is not None else ""
                    raise NotReady(f"{token_key} not live within {timeout or self.ready_timeout}s\n{tail}")
        finally:
            sub.undeclare()

    def wait_gone(self, token_key: str, timeout: float = 10.0) -> None:
        gone = threading.Event()
        present = threading.Event()

        def on_token(sample: zenoh.Sample) -> None:
            if sample.kind == zenoh.SampleKind.DELETE:
                gone.set()
            else:
                present.set()

        sub = self.client.session.liveliness().declare_subscriber(token_key, on_token, history=True)
        try:
            if not any(r.ok is not None for r in self.client.session.liveliness().get(token_key, timeout=1.0)):
                return
            if not gone.wait(timeout):
                raise NotReady(f"{token_key} still live after {timeout}s")
        finally:
            sub.undeclare()


# --------------------------------------------------------------------------- compose systems


class ComposeSystemError(ADError):
    """The compose system did not come up, or a fault drill could not be applied."""


class ComposeSystem:
    """Services of compose files (later files override earlier ones, as with ``ad up -f a -f b``)
    on the local launcher, on a free port and a robot namespace of their own.

    ``protocol`` and ``client_config`` are for the test's own client: ``"tls"`` and a role's
    zenoh config when the files turn on the secure profile.
    """

    def __init__(self, compose_files: str | Path | Sequence[str | Path], services: Sequence[str] = (), *,
                 state_dir: Path, robot: str | None = None, env: Mapping[str, str] | None = None,
                 up_timeout: float = 120.0, protocol: str = "tcp", client_config: Path | None = None) -> None:
        files = [compose_files] if isinstance(compose_files, (str, Path)) else list(compose_files)
        if not files:
            raise ComposeSystemError("ComposeSystem needs at least one compose file")
        self.compose_files = tuple(Path(f).resolve() for f in files)
        self.compose_file = self.compose_files[0]
        self.services = list(services)
        # Absolute: `ad up` runs in the project directory, which need not be this process's.
        state_dir = state_dir.resolve()
        self.state_dir = state_dir
        self.port = free_port()
        self.robot = robot or f"test-{uuid.uuid4().hex[:8]}"
        self.project = f"ad-{self.robot}"
        self.keys = KeyLayout(self.robot)
        self.endpoint = f"{protocol}/127.0.0.1:{self.port}"
        self.up_timeout = up_timeout
        self.env = {**os.environ, "AD_ROUTER_PORT": str(self.port), "AD_ROBOT": self.robot,
                    "AD_STATE_DIR": str(state_dir / "launcher"),
                    "AD_ZENOH_CONNECT": self.endpoint, "AD_ZENOH_MODE": "client", **(env or {})}
        self.options = ZenohOptions(mode="client", connect=(self.endpoint,), robot=self.robot,
                                    config_file=str(client_config) if client_config else None)
        self._client: Client | None = None

    def client_env(self) -> dict[str, str]:
        """The environment for an ``ad`` command run as this system's own client."""
        env = dict(self.env)
        if self.options.config_file:
            env["AD_ZENOH_CONFIG"] = self.options.config_file
        return env

    def _file_arguments(self) -> list[str]:
        return [arg for path in self.compose_files for arg in ("-f", str(path))]

    # lifecycle
    def __enter__(self) -> ComposeSystem:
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
        result = self._ad("up", "--detach", *self._file_arguments(), "-p", self.project,
                          "--wait-timeout", str(self.up_timeout), *self.services, timeout=self.up_timeout + 30)
        if result.returncode != 0:
            raise ComposeSystemError(f"`ad up` failed ({result.returncode}):\n{result.stdout}\n{result.stderr}")

    def down(self, *, dump_logs: bool = False) -> None:
        if dump_logs:
            sys.stderr.write(self.log_tails())
        if self._client is not None:
            self._client.close()
            self._client = None
        self._ad("down", *self._file_arguments(), "-p", self.project, timeout=120)

    @property
    def client(self) -> Client:
        if self._client is None:
            self._client = Client.connect(self.options)
        return self._client

    # introspection
    def state(self) -> ProjectState:
        result = self._ad("ps", *self._file_arguments(), "-p", self.project, "--json", timeout=30)
        if result.returncode != 0:
            raise ComposeSystemError(f"`ad ps` failed: {result.stderr}")
        document = json.loads(result.stdout)
        document.pop("supervisor_running", None)
        return ProjectState.model_validate(document)

    def service(self, name: str) -> ServiceState:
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

    def wait_restarted(self, name: str, old_pid: int, timeout: float = 180.0) -> int:
        """Wait until the launcher has restarted ``name`` and it is healthy again."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            service = self.service(name)
            if service.pid is not None and service.pid != old_pid and service.status.value in ("healthy", "running"):
                return service.pid
            time.sleep(0.05)
        raise ComposeSystemError(f"{name} was not restarted within {timeout}s:\n{self.log_tails()}")

    def restart(self, name: str, timeout: float = 180.0) -> int:
        """Kill a service and wait for its restart policy to bring it back."""
        return self.wait_restarted(name, self.kill(name), timeout)


try:
    import pytest
except ImportError:  # the fixtures are only for pytest users
    pytest = None  # type: ignore[assignment]  # pytest is optional: None says it is missing

if pytest is not None:

    @pytest.fixture
    def ad_system(tmp_path: Path) -> Iterator[System]:
        """A router on a free port with its own robot namespace; logs in tmp_path."""
        with System(log_dir=tmp_path) as running:
            yield running

    @pytest.fixture
    def compose_system(tmp_path: Path) -> Iterator[Callable[..., ComposeSystem]]:
        """``compose_system("compose.yaml", ["sim", "watch"])`` brings those services up."""
        opened: list[ComposeSystem] = []

        def bring_up(compose_file: str | Path, services: Sequence[str] = (), **kwargs: Any) -> ComposeSystem:
            system = ComposeSystem(compose_file, services, state_dir=tmp_path / f"compose{len(opened)}", **kwargs)
            system.__enter__()
            opened.append(system)
            return system

        yield bring_up
        for system in reversed(opened):
            system.down(dump_logs=False)
