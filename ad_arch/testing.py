"""Test support that ships with the package: real processes on free ports, waited on by readiness.

    with System() as system:                   # a router on a free port, its own robot namespace
        system.start_skill("ticker")           # `ad run ticker`, returns once its token is live
        handle = system.client.activate("ticker", {"limit": 3})
        assert handle.wait(timeout=5).state is SkillState.SUCCEEDED

Every process runs in its own process group and is stopped with it; if the block raises,
each process's log tail is printed.
"""

from __future__ import annotations

import os
import socket
import sys
import threading
import time
import uuid
from collections.abc import Mapping, Sequence
from pathlib import Path
from types import TracebackType

import zenoh

from .client import Client
from .errors import ADError
from .keys import KeyLayout
from .processes import ManagedProcess, ProcessGroup
from .zenoh_config import ZenohOptions


class NotReady(ADError):
    """A process did not become ready in time (its log tail is in the message)."""


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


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
    def __enter__(self) -> "System":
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
