"""``ad certs DIR``: make the secure profile (CA, certificates, per-role zenoh configs)."""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path

from ..errors import ConfigError
from ..zenoh_config import DEFAULT_ROBOT
from .limits import CONTROL_PAYLOAD_LIMIT
from .profile import (
    DEFAULT_ACTUATOR_OWNERS,
    DEFAULT_ROUTER_HOSTS,
    DEFAULT_SKILLS,
    DEFAULT_USERS,
    ROUTER,
    SecurityProfile,
    parse_owner_table,
    write_profile,
)


def add_certs_arguments(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> argparse.ArgumentParser:
    """Register ``ad certs``; its handler is :func:`cmd_certs`."""
    help_text = "make a development CA, per-service certificates and secure zenoh configs"
    owners = ", ".join(f"{a}={o}" for a, owner_list in DEFAULT_ACTUATOR_OWNERS.items() for o in owner_list)
    parser = subparsers.add_parser(
        "certs", help=help_text,
        description=f"{help_text}. Run each process with AD_ZENOH_CONFIG=DIR/config/<service>.json5 and "
                    "tls/HOST:PORT endpoints (see docs/security.md).")
    parser.add_argument("dir", type=Path, help="output directory (an existing CA in DIR/ca is kept)")
    parser.add_argument("--robot", default=None,
                        help=f"robot namespace the rules cover (env AD_ROBOT; default {DEFAULT_ROBOT})")
    parser.add_argument("--skill", action="append", default=None, metavar="NAME",
                        help=f"a skill service, repeatable (default: {', '.join(DEFAULT_SKILLS)})")
    parser.add_argument("--user", action="append", default=None, metavar="NAME",
                        help="a user/client identity for the ad CLI and scripts, repeatable (default: user)")
    parser.add_argument("--owner", action="append", default=None, metavar="ACTUATOR=SKILL",
                        help=f"the skill that may command an actuator, repeatable (default: {owners})")
    parser.add_argument("--reflex", action="append", default=[], metavar="ACTUATOR=SKILL",
                        help="a reflex skill that may override an actuator, repeatable (default: none)")
    parser.add_argument("--router-host", action="append", default=None, metavar="HOST",
                        help=f"a name or address clients use to reach the router, repeatable "
                             f"(default: {', '.join(DEFAULT_ROUTER_HOSTS)})")
    parser.add_argument("--path-prefix", default=None, metavar="PATH",
                        help="where DIR is mounted for the processes, e.g. /certs in containers "
                             "(default: DIR's absolute path)")
    parser.add_argument("--connect-timeout", type=float, default=5.0, metavar="SECONDS",
                        help="how long a client retries a refused connection before it exits (default 5)")
    parser.add_argument("--control-payload-limit", type=int, default=CONTROL_PAYLOAD_LIMIT, metavar="BYTES",
                        help=f"largest control request the router lets through (default {CONTROL_PAYLOAD_LIMIT})")
    parser.add_argument("--days", type=int, default=365, help="validity of the service certificates (default 365)")
    parser.add_argument("--new-ca", action="store_true",
                        help="replace the CA in DIR/ca (every process needs the new files)")
    parser.add_argument("--json", action="store_true", help="machine-readable output")
    parser.set_defaults(handler=cmd_certs)
    return parser


def cmd_certs(args: argparse.Namespace) -> int:
    profile = SecurityProfile(
        robot=args.robot or os.environ.get("AD_ROBOT") or DEFAULT_ROBOT,
        skills=tuple(args.skill) if args.skill else DEFAULT_SKILLS,
        users=tuple(args.user) if args.user else DEFAULT_USERS,
        actuator_owners=parse_owner_table(args.owner, "--owner") if args.owner else dict(DEFAULT_ACTUATOR_OWNERS),
        reflex_owners=parse_owner_table(args.reflex, "--reflex"),
        router_hosts=tuple(args.router_host) if args.router_host else DEFAULT_ROUTER_HOSTS,
        connect_timeout_ms=int(args.connect_timeout * 1000),
        control_payload_limit=args.control_payload_limit,
        certificate_days=args.days,
    )
    try:
        files = write_profile(args.dir, profile, path_prefix=args.path_prefix, new_ca=args.new_ca)
    except OSError as exc:
        raise ConfigError(f"cannot write the secure profile into {args.dir}: {exc.strerror or exc} "
                          f"({exc.filename or args.dir}); give a directory you may create and write") from None
    if args.json:
        print(json.dumps({"robot": profile.robot, "dir": str(files.directory), "ca": str(files.ca_certificate),
                          "ca_key": str(files.ca_key),
                          "configs": {role: str(files.config(role)) for role in profile.role_names()},
                          "endpoints": [f"tls/{host}:7447" for host in profile.router_hosts]}))
        return 0
    print(f"secure profile for robot {profile.robot!r} in {files.directory}:")
    print(f"  CA            {files.ca_certificate} "
          f"(its key {files.ca_key} signs new certificates; keep it off the robot)")
    print(f"  router        AD_ZENOH_CONFIG={files.config(ROUTER)}  ad router --listen tls/0.0.0.0:7447")
    for role in profile.role_names():
        if role != ROUTER:
            print(f"  {role:<13} AD_ZENOH_CONFIG={files.config(role)}")
    print(f"  endpoints     tls/HOST:7447 with HOST one of {', '.join(profile.router_hosts)}")
    return 0
