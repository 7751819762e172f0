"""``ad router|ping|alive|memory|run|schemas``: the processes of a system, and their healthchecks.

``ad ping`` and ``ad alive`` are compose healthchecks, run every second per service: they import
no more than a zenoh session needs.
"""

from __future__ import annotations

import argparse
import json
import signal
import sys
import threading
from pathlib import Path

from ..errors import RequestTimeout
from ..zenoh_config import ZenohOptions, open_session
from .command import Command, add_standard_arguments
from .failure import UsageError
from .skills import wait_for_signal


def cmd_router(args: argparse.Namespace) -> int:
    # A router connects only where its --connect flags say (to chain routers): the
    # AD_ZENOH_CONNECT that every other process shares names this very router.
    options = ZenohOptions.from_args(args, mode="router").with_overrides(
        mode="router", connect=tuple(args.connect or ()))
    session = open_session(options)
    listen = list(options.effective_listen())
    print(json.dumps({"router": str(session.info.zid()), "listen": listen}) if args.json
          else f"zenoh router listening on {', '.join(listen)}", flush=True)
    try:
        wait_for_signal()
    finally:
        session.close()
    return 0


def cmd_ping(args: argparse.Namespace) -> int:
    options = ZenohOptions.from_args(args).with_overrides(mode="client")
    session = open_session(options)
    routers = list(session.info.routers_zid())
    session.close()
    if not routers:
        raise RequestTimeout("connected, but no router answered; start one with `ad router`")
    print(json.dumps({"router": str(routers[0])}) if args.json else f"router {routers[0]} reachable")
    return 0


def cmd_alive(args: argparse.Namespace) -> int:
    """Exit 0 if ``ad/<robot>/alive/<what>`` has a liveliness token (each of them, given several):
    a compose healthcheck (a skill host's checks all its skills at once)."""
    from ..keys import KeyLayout

    options = ZenohOptions.from_args(args)
    prefix = KeyLayout(options.robot).prefix
    keys = [f"{prefix}/alive/{what}" for what in args.what]
    session = open_session(options)
    try:
        alive = {key: any(r.ok is not None for r in session.liveliness().get(key, timeout=args.timeout))
                 for key in keys}
    finally:
        session.close()
    if args.json:
        documents = [{"key": key, "alive": found} for key, found in alive.items()]
        print(json.dumps(documents[0] if len(documents) == 1 else documents))
    else:
        for key, found in alive.items():
            if found:
                print(f"{key}: alive")
            else:
                print(f"{key}: not alive", file=sys.stderr)
    return 0 if all(alive.values()) else 1


def cmd_memory(args: argparse.Namespace) -> int:
    from ..keys import KeyLayout
    from ..memory import run_memory

    options = ZenohOptions.from_args(args)
    session = open_session(options)
    done = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: done.set())
    keys = KeyLayout(options.robot)

    def serving(records: int) -> None:
        if args.json:
            print(json.dumps({"memory": keys.memory(), "dir": args.dir, "records": records}), flush=True)

    try:
        run_memory(Path(args.dir), session, keys, done, serving=serving)
    finally:
        session.close()
    return 0


def cmd_run(args: argparse.Namespace) -> int:
    from ..registry import skill_class, skill_entries

    if args.list or not args.names:
        if args.json:
            print(json.dumps([{"name": e.name, "installed": e.skill_cls is not None,
                               "level": e.skill_cls.level.value if e.skill_cls is not None else None,
                               "kind": e.skill_cls.kind.value if e.skill_cls is not None else None,
                               "extra": e.missing.extra if e.missing is not None else None,
                               "summary": e.summary} for e in skill_entries()]))
            return 0
        for entry in skill_entries():
            if entry.skill_cls is None:
                extra = entry.missing.extra if entry.missing is not None else "?"
                print(f"{entry.name:<22} {'-':<13} {'-':<13} not installed: needs the {extra!r} extra "
                      f"(pip install 'ad_arch[{extra}]')")
                continue
            cls = entry.skill_cls
            print(f"{entry.name:<22} {cls.level.value:<13} {cls.kind.value:<13} {entry.summary}")
        return 0
    twice = sorted({name for name in args.names if args.names.count(name) > 1})
    if twice:
        raise UsageError(f"{', '.join(twice)} named more than once; a skill host serves each skill once")
    classes = [skill_class(name) for name in args.names]
    from ..server import run_skill, run_skills

    if len(classes) == 1:
        run_skill(classes[0], ZenohOptions.from_args(args))
    else:
        run_skills(classes, ZenohOptions.from_args(args))
    return 0


def cmd_schemas_export(args: argparse.Namespace) -> int:
    from schemas import registered_schemas

    from ..registry import skill_entries

    # Skills' parameter models register themselves when their modules load.
    for entry in skill_entries():
        if entry.missing is not None:
            print(f"not exported: the parameters of skill {entry.name}, as {entry.missing}", file=sys.stderr)
    out = Path(args.dir)
    out.mkdir(parents=True, exist_ok=True)
    for name, cls in registered_schemas().items():
        schema = cls.model_json_schema()
        schema["$id"] = name
        (out / f"{name}.json").write_text(json.dumps(schema, indent=2) + "\n")
    print(json.dumps({"dir": str(out), "schemas": len(registered_schemas())}) if args.json
          else f"wrote {len(registered_schemas())} schemas to {out}")
    return 0


def cmd_schemas_list(args: argparse.Namespace) -> int:
    from schemas import registered_schemas

    names = list(registered_schemas())
    print(json.dumps(names) if args.json else "\n".join(names))
    return 0


def cmd_schemas_show(args: argparse.Namespace) -> int:
    from .topics import schema_class

    cls = schema_class(args.name)
    schema = cls.model_json_schema()
    schema["$id"] = cls.schema_name
    print(json.dumps(schema) if args.json else json.dumps(schema, indent=2))
    return 0


def _router_arguments(parser: argparse.ArgumentParser) -> None:
    add_standard_arguments(parser, timeout=None)
    parser.set_defaults(handler=cmd_router)


def _ping_arguments(parser: argparse.ArgumentParser) -> None:
    add_standard_arguments(parser, timeout=None)
    parser.set_defaults(handler=cmd_ping)


def _alive_arguments(parser: argparse.ArgumentParser) -> None:
    add_standard_arguments(parser)
    parser.add_argument("what", nargs="+", help="skills/NAME, sim, memory, clients/NAME (several: all must be)")
    parser.set_defaults(handler=cmd_alive)


def _memory_arguments(parser: argparse.ArgumentParser) -> None:
    add_standard_arguments(parser, timeout=None)
    parser.add_argument("--dir", default=".ad/memory", help="where records persist (default .ad/memory)")
    parser.set_defaults(handler=cmd_memory)


def _run_arguments(parser: argparse.ArgumentParser) -> None:
    add_standard_arguments(parser, timeout=None)
    parser.add_argument("names", nargs="*", metavar="name",
                        help="the skill to serve; several: served in one process (a skill host)")
    parser.add_argument("--list", action="store_true", help="list registered skills")
    parser.set_defaults(handler=cmd_run)


def _schemas_arguments(parser: argparse.ArgumentParser) -> None:
    schemas_sub = parser.add_subparsers(dest="schemas_command", required=True)
    export = schemas_sub.add_parser("export", help="write one JSON Schema per message to DIR")
    export.add_argument("dir")
    export.add_argument("--json", action="store_true", help="machine-readable output")
    export.set_defaults(handler=cmd_schemas_export)
    listing = schemas_sub.add_parser("list", help="the name of every message schema")
    listing.add_argument("--json", action="store_true", help="machine-readable output")
    listing.set_defaults(handler=cmd_schemas_list)
    show = schemas_sub.add_parser("show", help="one message's JSON Schema (as ros2 interface show)")
    show.add_argument("name", help="a schema name, e.g. ad.Count or Count")
    show.add_argument("--json", action="store_true", help="on one line")
    show.set_defaults(handler=cmd_schemas_show)


SERVICE_COMMANDS = (
    Command("router", "run an embedded zenoh router", _router_arguments),
    Command("ping", "check that a zenoh router is reachable", _ping_arguments),
    Command("alive", "exit 0 if a liveliness token is present (healthchecks)", _alive_arguments),
    Command("memory", "serve the long-term memory from a directory", _memory_arguments),
    Command("run", "serve a registered skill, or several in one process (--list: every skill)", _run_arguments),
    Command("schemas", "message schemas (list; show NAME; export DIR)", _schemas_arguments),
)
