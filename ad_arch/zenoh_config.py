"""One zenoh configuration helper for every process: flags, environment variables, defaults.

Every process (skills, the simulator, the router, the CLI) takes the same options:

    --zenoh-mode client|peer|router   AD_ZENOH_MODE      (default: client; `ad router`: router)
    --connect ENDPOINT (repeatable)   AD_ZENOH_CONNECT   comma-separated (default: tcp/127.0.0.1:7447)
    --listen ENDPOINT (repeatable)    AD_ZENOH_LISTEN    comma-separated (router default: tcp/127.0.0.1:7447)
    --robot NAME                      AD_ROBOT           robot namespace (default: robot)
    --zenoh-config FILE               AD_ZENOH_CONFIG    a zenoh JSON5 file, applied first

Flags win over the environment. Multicast scouting is off: processes find each other through
the router's endpoint, so two robots or two test systems on one host never cross-talk.

Client mode is the default because a client routes every query through the router, which
knows every queryable at once; a fresh peer only routes to the declarations it has received so
far, so a query sent just after it opens (``ad list``, a liveliness probe) can find nobody.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from typing import Literal, TypedDict, Unpack

import zenoh

from .errors import ConfigError
from .keys import check_name

Mode = Literal["peer", "client", "router"]
MODES: tuple[Mode, ...] = ("peer", "client", "router")
DEFAULT_ENDPOINT = "tcp/127.0.0.1:7447"
DEFAULT_ROBOT = "b21"  # compose.yaml's default too, so `ad up -d` then `ad list` meet (the paper's robot)
RECONNECT_INITIAL_MS = 50
RECONNECT_MAX_MS = 250
# A session that sends nothing (not even its keep-alives, every LEASE_MS / KEEP_ALIVE) for LEASE_MS
# is closed by its peer, and its liveliness tokens go with it: a hung process (SIGSTOP) loses its
# claims in about a second, not zenoh's default 10 s.
LEASE_MS = 1000
KEEP_ALIVE = 4
# An active skill's heartbeat (ad_arch.server.heartbeat): its period, and how many may be missed
# before its activator takes it as not responding.
HEARTBEAT_PERIOD_S = 0.05
HEARTBEAT_MISSES = 10


class ZenohOverrides(TypedDict, total=False):
    """The fields of :class:`ZenohOptions` that ``with_overrides`` may change."""

    mode: Mode
    connect: tuple[str, ...]
    listen: tuple[str, ...]
    robot: str
    config_file: str | None
    extra: tuple[tuple[str, str], ...]


@dataclass(frozen=True)
class ZenohOptions:
    mode: Mode = "client"
    connect: tuple[str, ...] = ()
    listen: tuple[str, ...] = ()
    robot: str = DEFAULT_ROBOT
    config_file: str | None = None
    extra: tuple[tuple[str, str], ...] = field(default=())

    def __post_init__(self) -> None:
        if self.mode not in MODES:
            raise ConfigError(f"zenoh mode {self.mode!r} is not one of {', '.join(MODES)}")
        for endpoint in (*self.connect, *self.listen):
            if "/" not in endpoint:
                raise ConfigError(
                    f"endpoint {endpoint!r} has no protocol; write it like {DEFAULT_ENDPOINT}"
                )
        try:
            check_name(self.robot, "robot name")
        except ValueError as exc:
            raise ConfigError(f"{exc} (set with --robot or AD_ROBOT)") from None

    @classmethod
    def from_env(cls, environ: Mapping[str, str] | None = None, *, mode: Mode | None = None) -> ZenohOptions:
        env = os.environ if environ is None else environ
        return cls(
            mode=_mode(env.get("AD_ZENOH_MODE") or mode or "client", "AD_ZENOH_MODE"),
            connect=_split(env.get("AD_ZENOH_CONNECT", "")),
            listen=_split(env.get("AD_ZENOH_LISTEN", "")),
            robot=env.get("AD_ROBOT") or DEFAULT_ROBOT,
            config_file=env.get("AD_ZENOH_CONFIG") or None,
        )

    @classmethod
    def from_args(cls, args: argparse.Namespace, environ: Mapping[str, str] | None = None,
                  *, mode: Mode | None = None) -> ZenohOptions:
        base = cls.from_env(environ, mode=mode)
        return replace(
            base,
            mode=_mode(args.zenoh_mode, "--zenoh-mode") if args.zenoh_mode else base.mode,
            connect=tuple(args.connect) if args.connect else base.connect,
            listen=tuple(args.listen) if args.listen else base.listen,
            robot=args.robot or base.robot,
            config_file=args.zenoh_config or base.config_file,
        )

    def with_overrides(self, **changes: Unpack[ZenohOverrides]) -> ZenohOptions:
        return replace(self, **changes)

    def effective_connect(self) -> tuple[str, ...]:
        if self.connect or self.mode == "router":
            return self.connect
        return (DEFAULT_ENDPOINT,)

    def effective_listen(self) -> tuple[str, ...]:
        if self.listen or self.mode != "router":
            return self.listen
        return (DEFAULT_ENDPOINT,)

    def to_zenoh(self) -> zenoh.Config:
        if self.config_file:
            try:
                conf = zenoh.Config.from_file(self.config_file)
            except Exception as exc:  # zenoh raises its own ZError with the parse position
                raise ConfigError(f"cannot read zenoh config {self.config_file!r}: {exc}") from exc
        else:
            conf = zenoh.Config()
        settings: list[tuple[str, object]] = [
            ("mode", self.mode),
            ("scouting/multicast/enabled", False),
            # After a router restart every session must be back within a second, not zenoh's
            # default back-off of 1 s growing to 4 s.
            ("connect/retry", {"period_init_ms": RECONNECT_INITIAL_MS, "period_max_ms": RECONNECT_MAX_MS,
                               "period_increase_factor": 1.5}),
            ("transport/link/tx/lease", LEASE_MS),
            ("transport/link/tx/keep_alive", KEEP_ALIVE),
        ]
        if self.effective_connect():
            settings.append(("connect/endpoints", list(self.effective_connect())))
        if self.effective_listen():
            settings.append(("listen/endpoints", list(self.effective_listen())))
        for key, value in settings:
            conf.insert_json5(key, json.dumps(value))
        for key, value in self.extra:
            conf.insert_json5(key, value)
        return conf


def add_zenoh_arguments(parser: argparse.ArgumentParser) -> None:
    """The zenoh options, with zenoh's own tools' short forms (``-m``, ``-e``, ``-l``, ``-c``)
    where the command does not already use that letter."""
    taken = set(parser._option_string_actions)

    def flags(short: str, long: str) -> list[str]:
        return [long] if short in taken else [short, long]

    group = parser.add_argument_group("zenoh")
    group.add_argument(*flags("-m", "--zenoh-mode"), dest="zenoh_mode", choices=MODES, default=None,
                       help="zenoh session mode (env AD_ZENOH_MODE)")
    group.add_argument(*flags("-e", "--connect"), dest="connect", action="append", default=None, metavar="ENDPOINT",
                       help=f"endpoint to connect to, repeatable (env AD_ZENOH_CONNECT; default {DEFAULT_ENDPOINT})")
    group.add_argument(*flags("-l", "--listen"), dest="listen", action="append", default=None, metavar="ENDPOINT",
                       help="endpoint to listen on, repeatable (env AD_ZENOH_LISTEN)")
    group.add_argument("--robot", default=None, help=f"robot namespace (env AD_ROBOT; default {DEFAULT_ROBOT})")
    group.add_argument(*flags("-c", "--zenoh-config"), dest="zenoh_config", default=None, metavar="FILE",
                       help="zenoh JSON5 config applied before the options above (env AD_ZENOH_CONFIG)")


def open_session(options: ZenohOptions, *, connect_timeout: float = 10.0) -> zenoh.Session:
    """Open a session; with connect endpoints, return only once a router or peer is connected.

    A peer-mode ``zenoh.open`` returns before its connections are up, and a query sent then
    finds nobody; waiting here gives every caller a session that can see the system.
    """
    try:
        session = zenoh.open(options.to_zenoh())
    except ConfigError:
        raise
    except Exception as exc:
        from .security.diagnostics import open_failure_hint

        hint = open_failure_hint(options.config_file)
        raise ConfigError(
            f"cannot open a zenoh session (mode {options.mode}, connect "
            f"{list(options.effective_connect())}, listen {list(options.effective_listen())}): {exc}. "
            + (hint or "Check that the endpoints are free/reachable and that `ad router` is running.")
        ) from exc
    if options.mode == "router" or not options.effective_connect():
        return session
    deadline = time.monotonic() + connect_timeout
    while not (list(session.info.routers_zid()) or list(session.info.peers_zid())):
        if time.monotonic() > deadline:
            session.close()
            raise ConfigError(
                f"no zenoh router or peer reachable at {', '.join(options.effective_connect())} within "
                f"{connect_timeout:g}s; start one with `ad router --listen ENDPOINT` or fix "
                "--connect / AD_ZENOH_CONNECT")
        time.sleep(0.005)
    return session


def _split(value: str) -> tuple[str, ...]:
    return tuple(part.strip() for part in value.split(",") if part.strip())


def _mode(value: str, source: str) -> Mode:
    if value not in MODES:
        raise ConfigError(f"{source}={value!r} is not a zenoh mode; use one of {', '.join(MODES)}")
    return value


