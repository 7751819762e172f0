"""A test System under the secure profile: TLS with mTLS, user/password and access control.

    with secure_system(tmp_path) as system:           # router with its ACL, test client as `user`
        system.start_skill("ticker")                  # runs with ticker's certificate and password
        system.start("sim", ad_command("sim"), env=system.env_for("sim"))

    with secure_compose_system(tmp_path, ["ticker", "tally"]) as system:   # compose.yaml + compose.secure.yaml
        system.client.activate("tally", {"target": 3}).wait(timeout=10)

Every process started through it gets ``AD_ZENOH_CONFIG`` for its role (``start_skill`` picks
the skill's; ``start`` takes ``role=``), so extending a test to more services only means
naming their roles in the profile.
"""

from __future__ import annotations

import uuid
from collections.abc import Mapping, Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

from ..processes import ManagedProcess
from ..testing import ComposeSystem, System
from .profile import ROUTER, USER, ProfileFiles, SecurityProfile, write_profile

# Refused credentials should fail a test's process within a couple of seconds.
TEST_CONNECT_TIMEOUT_MS = 2000


class SecureSystem(System):
    def __init__(self, directory: Path, *, profile: SecurityProfile | None = None, robot: str | None = None,
                 log_dir: Path | None = None, env: Mapping[str, str] | None = None, ready_timeout: float = 20.0,
                 router_env: Mapping[str, str] | None = None) -> None:
        # The robot name goes into the rules, so the profile is written once System chose it
        # (the profile's own robot is replaced).
        super().__init__(robot=robot, log_dir=log_dir, env=env, ready_timeout=ready_timeout, protocol="tls")
        base = profile or SecurityProfile(connect_timeout_ms=TEST_CONNECT_TIMEOUT_MS)
        self.profile = replace(base, robot=self.robot)
        self.files: ProfileFiles = write_profile(directory, self.profile)
        self.router_env = {**self.router_env, "AD_ZENOH_CONFIG": str(self.files.config(ROUTER)), **(router_env or {})}
        self.options = self.options.with_overrides(config_file=str(self.files.config(USER)))

    def env_for(self, role: str) -> dict[str, str]:
        """The environment that makes a process use ``role``'s certificate, password and config."""
        return {"AD_ZENOH_CONFIG": str(self.files.config(role))}

    def start(self, name: str, argv: Sequence[str], *, env: Mapping[str, str] | None = None,
              role: str | None = None) -> ManagedProcess:
        role_env = self.env_for(role) if role else {}
        return super().start(name, argv, env={**role_env, **(env or {})})

    def start_skill(self, skill: str, *, env: Mapping[str, str] | None = None, name: str | None = None,
                    wait: bool = True, role: str | None = None) -> ManagedProcess:
        return super().start_skill(skill, env={**self.env_for(role or skill), **(env or {})}, name=name, wait=wait)


def secure_system(directory: Path, **kwargs: Any) -> SecureSystem:
    """A :class:`SecureSystem` whose profile, certificates and logs live under ``directory``."""
    kwargs.setdefault("log_dir", directory / "logs")
    return SecureSystem(directory / "profile", **kwargs)


def secure_compose_system(directory: Path, services: Sequence[str] = (), *, project_dir: Path | None = None,
                          robot: str | None = None, profile: SecurityProfile | None = None,
                          **kwargs: Any) -> ComposeSystem:
    """compose.yaml under compose.secure.yaml on the local launcher (``ad up -f ... -f ...``), with
    a development CA, certificates and configs written under ``directory / "certs"`` for its robot.

    ``project_dir`` holds the two compose files (default: the working directory); the test's
    client is the ``user`` role, over TLS.
    """
    project_dir = (project_dir or Path.cwd()).resolve()
    robot = robot or f"test-{uuid.uuid4().hex[:8]}"
    base = profile or SecurityProfile(connect_timeout_ms=TEST_CONNECT_TIMEOUT_MS)
    files = write_profile(directory / "certs", replace(base, robot=robot))
    kwargs.setdefault("state_dir", directory / "state")
    return ComposeSystem([project_dir / "compose.yaml", project_dir / "compose.secure.yaml"], services,
                         robot=robot, env={"AD_CERTS_DIR": str(files.directory), **kwargs.pop("env", {})},
                         protocol="tls", client_config=files.config(USER), **kwargs)
