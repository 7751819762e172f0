"""The ``ad`` command line: inspect, drive and run a system of skills.

    ad list                         live skills with level, kind, state and keys
    ad get SKILL/OBJECT | KEY       the latest value, decoded
    ad sub SKILL/OBJECT | KEY       follow a data object, sensor or any key
    ad activate SKILL k=v ...       activate with parameters (or --params-json)
    ad deactivate SKILL             deactivate; prints the final report
    ad status SKILL                 the skill's full status
    ad events SKILL                 follow the skill's events (registers as a listener)
    ad router                       an embedded zenoh router
    ad ping                         exit 0 once a router answers (a healthcheck)
    ad alive skills/NAME | sim      exit 0 if that process is live (a healthcheck)
    ad sim [--world W --start S]    the MuJoCo simulator: sensor and actuator servers
    ad sim-snapshot                 a camera frame and a top-down view as PNG
    ad memory --dir DIR             the long-term memory, persisted in DIR
    ad run NAME | --list            serve a registered skill in this process
    ad schemas export DIR           one JSON Schema per message
    ad certs DIR                    development CA, certificates and configs of the secure profile
    ad train watch|orientation      learn a skill through the real pipeline (lockstep simulator)
    ad figures --out DIR            the paper's Figs. 12-14 from real runs
    ad approach-demo                the visual approach on an already running system
    ad teach docking                demonstrations and refinement trials with a teacher
    ad refinement-figures fig11|table1   Kaiser & Dillmann's Fig. 11 and Table 1 analogues
    ad up / down / ps / logs        run a compose.yaml's services as local processes
    ad demo protocol|fusion|sequence|reflex|approach   whole-system demonstrations
"""

from __future__ import annotations

import argparse
import importlib
import json
import logging
import signal
import sys
import threading
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from pydantic import BaseModel

from schemas import Message
from schemas.control import SkillReport, SkillState

from .errors import ADError
from .zenoh_config import ZenohOptions, add_zenoh_arguments, open_session

Handler = Callable[[argparse.Namespace], int]


def _options(args: argparse.Namespace) -> ZenohOptions:
    return ZenohOptions.from_args(args)


def _client(args: argparse.Namespace):  # type: ignore[no-untyped-def]
    from .client import Client

    return Client.connect(_options(args))


def _show(value: object, as_json: bool) -> str:
    if isinstance(value, BaseModel):
        data: Any = value.model_dump(mode="json")
        if not as_json and isinstance(value, Message):
            for name in type(value).binary_fields:  # pixels are no use on a terminal
                raw = getattr(value, name)
                if isinstance(raw, (bytes, memoryview)):
                    data[name] = f"<{memoryview(raw).nbytes} bytes>"
    elif isinstance(value, bytes):
        data = f"<{len(value)} bytes>"
    else:
        data = value
    if as_json:
        return json.dumps(data, default=_json_default)
    return json.dumps(data, indent=2, default=_json_default)


def _json_default(value: object) -> object:
    if isinstance(value, bytes):
        import base64

        return base64.b64encode(value).decode()
    return str(value)


def _wait_for_signal() -> None:
    done = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: done.set())
    while not done.wait(0.5):
        pass


# --------------------------------------------------------------------------- commands
def cmd_list(args: argparse.Namespace) -> int:
    with _client(args) as client:
        statuses = client.list_skills(timeout=args.timeout)
    if args.json:
        print(json.dumps([s.model_dump(mode="json") for s in statuses]))
        return 0
    if not statuses:
        print(f"no skills running on robot {_options(args).robot!r}")
        return 0
    rows = [("SKILL", "LEVEL", "KIND", "STATE", "ACTIVATED BY", "DATA OBJECTS")]
    for s in statuses:
        rows.append((s.skill, s.level.value, s.kind.value, s.state.value + (" (always)" if s.always_active else ""),
                     s.activated_by or "-", " ".join(o.key for o in s.outputs) or "-"))
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]) - 1)]
    for row in rows:
        print("  ".join(cell.ljust(w) for cell, w in zip(row, widths)) + "  " + row[-1])
    return 0


def cmd_get(args: argparse.Namespace) -> int:
    with _client(args) as client:
        value = client.get(args.ref, timeout=args.timeout)
    print(_show(value, args.json))
    return 0


def cmd_sub(args: argparse.Namespace) -> int:
    lock = threading.Lock()
    remaining = [args.count]
    done = threading.Event()

    def show(key: str, value: object) -> None:
        with lock:
            if args.json:
                print(json.dumps({"key": key, "value": json.loads(_show(value, True))}), flush=True)
            else:
                print(f"{key}: {_show(value, True)}", flush=True)
            if remaining[0] is not None:
                remaining[0] -= 1
                if remaining[0] <= 0:
                    done.set()

    with _client(args) as client:
        sub = client.subscribe(args.ref, show)
        if args.count is not None:
            done.wait(args.timeout)
        else:
            _wait_for_signal()
        sub.undeclare()
    return 0 if args.count is None or done.is_set() else 1


def _parse_params(pairs: Sequence[str], params_json: str | None) -> dict[str, Any]:
    params: dict[str, Any] = {}
    if params_json:
        loaded = json.loads(params_json)
        if not isinstance(loaded, dict):
            raise ADError(f"--params-json must be a JSON object, got {type(loaded).__name__}")
        params.update(loaded)
    for pair in pairs:
        key, sep, raw = pair.partition("=")
        if not sep or not key:
            raise ADError(f"parameter {pair!r} is not key=value (e.g. target=5, or use --params-json)")
        try:
            params[key] = json.loads(raw)
        except json.JSONDecodeError:
            params[key] = raw
    return params


def _print_report(report: SkillReport, as_json: bool) -> None:
    if as_json:
        print(report.model_dump_json(), flush=True)
        return
    parts = [f"[{report.skill}] {report.state.value}{' (final)' if report.final else ''}"]
    if report.progress is not None:
        parts.append(f"progress={report.progress:.2f}")
    if report.error is not None:
        parts.append(f"error={report.error:g}")
    if report.detail:
        parts.append(report.detail)
    print(" ".join(parts), flush=True)


def _exit_code(report: SkillReport) -> int:
    return 1 if report.state is SkillState.FAILED else 0


def cmd_activate(args: argparse.Namespace) -> int:
    params = _parse_params(args.params, args.params_json)
    with _client(args) as client:
        handle = client.activate(args.skill, params, timeout=args.timeout)
        if not args.wait:
            verb = "re-parameterised" if handle.reparameterised else "activated"
            print(f"{args.skill} {verb} (activation {handle.activation_id})")
            handle.close()
            return 0
        try:
            final = None
            for report in handle.reports(timeout=args.report_timeout):
                _print_report(report, args.json)
                final = report
        except KeyboardInterrupt:
            final = handle.deactivate(reason="interrupted from the command line")
            _print_report(final, args.json)
        handle.close()
    assert final is not None
    return _exit_code(final)


def cmd_deactivate(args: argparse.Namespace) -> int:
    with _client(args) as client:
        report = client.deactivate(args.skill, timeout=args.timeout)
    _print_report(report, args.json)
    return 0


def cmd_status(args: argparse.Namespace) -> int:
    with _client(args) as client:
        status = client.status(args.skill, timeout=args.timeout)
    print(_show(status, args.json))
    return 0


def cmd_events(args: argparse.Namespace) -> int:
    done = threading.Event()
    seen = [0]

    def show(event: Any) -> None:
        print(event.model_dump_json() if args.json else
              f"[{event.source}] #{event.seq} {event.name} {_show(event.payload, True) if event.payload else ''}",
              flush=True)
        seen[0] += 1
        if args.count is not None and seen[0] >= args.count:
            done.set()

    with _client(args) as client:
        sub = client.events(args.skill, show, event=args.event, timeout=args.timeout)
        if args.count is not None:
            done.wait(args.timeout_events)
        else:
            _wait_for_signal()
        sub.close()
    return 0 if args.count is None or done.is_set() else 1


def cmd_router(args: argparse.Namespace) -> int:
    # A router connects only where its --connect flags say (to chain routers): the
    # AD_ZENOH_CONNECT that every other process shares names this very router.
    options = ZenohOptions.from_args(args, mode="router").with_overrides(
        mode="router", connect=tuple(args.connect or ()))
    session = open_session(options)
    print(f"zenoh router listening on {', '.join(options.effective_listen())}", flush=True)
    try:
        _wait_for_signal()
    finally:
        session.close()
    return 0


def cmd_ping(args: argparse.Namespace) -> int:
    options = _options(args).with_overrides(mode="client")
    session = open_session(options)
    routers = list(session.info.routers_zid())
    session.close()
    if not routers:
        print("connected, but no router answered", file=sys.stderr)
        return 1
    print(f"router {routers[0]} reachable")
    return 0


def cmd_alive(args: argparse.Namespace) -> int:
    """Exit 0 if ``ad/<robot>/alive/<what>`` has a liveliness token: a compose healthcheck."""
    from .keys import KeyLayout

    options = _options(args)
    key = f"{KeyLayout(options.robot).prefix}/alive/{args.what}"
    session = open_session(options)
    try:
        found = any(r.ok is not None for r in session.liveliness().get(key, timeout=args.timeout))
    finally:
        session.close()
    if not found:
        print(f"{key}: not alive", file=sys.stderr)
        return 1
    print(f"{key}: alive")
    return 0


def cmd_run(args: argparse.Namespace) -> int:
    from .registry import registered, skill_class
    from .server import run_skill

    if args.list or not args.name:
        for name, cls in registered().items():
            doc = (sys.modules[cls.__module__].__doc__ or "").strip().splitlines()
            print(f"{name:<18} {cls.level.value:<13} {cls.kind.value:<13} {doc[0] if doc else ''}")
        return 0
    run_skill(skill_class(args.name), _options(args))
    return 0


def cmd_schemas_export(args: argparse.Namespace) -> int:
    from schemas import registered_schemas

    from .registry import registered

    registered()  # skills' parameter models register themselves on import
    out = Path(args.dir)
    out.mkdir(parents=True, exist_ok=True)
    for name, cls in registered_schemas().items():
        schema = cls.model_json_schema()
        schema["$id"] = name
        (out / f"{name}.json").write_text(json.dumps(schema, indent=2) + "\n")
    print(f"wrote {len(registered_schemas())} schemas to {out}")
    return 0


def cmd_memory(args: argparse.Namespace) -> int:
    from .keys import KeyLayout
    from .memory import run_memory

    options = _options(args)
    session = open_session(options)
    done = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: done.set())
    try:
        run_memory(Path(args.dir), session, KeyLayout(options.robot), done)
    finally:
        session.close()
    return 0


def cmd_demo_approach(args: argparse.Namespace) -> int:
    from experiments.demo import run_main_demo

    return run_main_demo(compose_file=args.file, out=args.out, timeout=args.timeout, secure=args.secure)


def cmd_demo(args: argparse.Namespace) -> int:
    from experiments.demo import run_protocol_demo

    return run_protocol_demo(target=args.target)


# --------------------------------------------------------------------------- parser
# Commands whose arguments are defined next to heavy code (MuJoCo, OpenCV, the launcher, the
# training): their modules are imported only when the command line asks for one of them, so
# that `ad ping` and `ad alive`, which compose healthchecks run every second, start fast.
LIGHT_COMMANDS = frozenset({"list", "get", "sub", "activate", "deactivate", "status", "events", "router", "ping",
                            "alive", "memory", "run", "schemas"})
HEAVY_ARGUMENTS: tuple[tuple[tuple[str, ...], str, str], ...] = (
    (("up", "down", "ps", "logs"), "ad_arch.launcher", "add_arguments"),
    (("certs",), "ad_arch.security.cli", "add_certs_arguments"),
    (("train",), "experiments.training.cli", "add_train_arguments"),
    (("figures",), "experiments.figures", "add_figures_arguments"),
    (("approach-demo",), "experiments.training.demo", "add_approach_demo_arguments"),
    (("teach",), "experiments.teaching", "add_teach_arguments"),
    (("refinement-figures",), "experiments.refinement_figures", "add_refinement_figures_arguments"),
)
HEAVY_COMMANDS = frozenset({"sim", "sim-snapshot", "demo", *(n for names, _, _ in HEAVY_ARGUMENTS for n in names)})


def command_name(argv: Sequence[str]) -> str | None:
    """The subcommand named on a command line (the first word that is not an option)."""
    return next((a for a in argv if not a.startswith("-")), None)


def build_parser(command: str | None = None) -> argparse.ArgumentParser:
    """The ``ad`` parser; with ``command``, the heavy commands other than that one are left out."""
    parser = argparse.ArgumentParser(prog="ad", description="AD architecture skill servers over zenoh")
    parser.add_argument("-v", "--verbose", action="store_true", help="debug logging")
    sub = parser.add_subparsers(dest="command", required=True)

    def wanted(*names: str) -> bool:
        # Everything for `ad --help` or a word that is no command (argparse lists the choices).
        return command in names or command not in LIGHT_COMMANDS | HEAVY_COMMANDS

    def command_parser(name: str, handler: Handler, help: str, *, timeout: float | None = 2.0,
                       json_flag: bool = True) -> argparse.ArgumentParser:
        p = sub.add_parser(name, help=help, description=help)
        add_zenoh_arguments(p)
        if timeout is not None:
            p.add_argument("--timeout", type=float, default=timeout, help="seconds to wait for answers")
        if json_flag:
            p.add_argument("--json", action="store_true", help="machine-readable output")
        p.set_defaults(handler=handler)
        return p

    command_parser("list", cmd_list, "list live skills")
    p = command_parser("get", cmd_get, "latest value of a data object, sensor or key")
    p.add_argument("ref", help="SKILL/OBJECT, sensors/NAME or a full key")
    p = command_parser("sub", cmd_sub, "follow a data object, sensor or key", timeout=10.0)
    p.add_argument("ref", help="SKILL/OBJECT, sensors/NAME or a key expression")
    p.add_argument("--count", type=int, default=None, help="exit after N samples (non-zero if fewer within --timeout)")
    p = command_parser("activate", cmd_activate, "activate a skill with parameters")
    p.add_argument("skill")
    p.add_argument("params", nargs="*", metavar="key=value", help="values are JSON (5, true, \"x\") or plain text")
    p.add_argument("--params-json", default=None, help="parameters as one JSON object")
    p.add_argument("--wait", action="store_true", help="print reports until the final one; exit 1 if it failed")
    p.add_argument("--report-timeout", type=float, default=60.0, help="with --wait: longest silence between reports")
    p = command_parser("deactivate", cmd_deactivate, "deactivate a skill")
    p.add_argument("skill")
    p = command_parser("status", cmd_status, "status of a skill")
    p.add_argument("skill")
    p = command_parser("events", cmd_events, "follow a skill's events")
    p.add_argument("skill")
    p.add_argument("--event", default="*", help="only this event")
    p.add_argument("--count", type=int, default=None, help="exit after N events")
    p.add_argument("--timeout-events", type=float, default=30.0, help="with --count: give up after this long")
    command_parser("router", cmd_router, "run an embedded zenoh router", timeout=None, json_flag=False)
    command_parser("ping", cmd_ping, "check that a zenoh router is reachable", timeout=None, json_flag=False)
    p = command_parser("alive", cmd_alive, "exit 0 if a liveliness token is present (healthchecks)", json_flag=False)
    p.add_argument("what", help="skills/NAME, sim, memory, clients/NAME")
    if wanted("sim", "sim-snapshot"):
        from simulator.cli import add_sim_arguments, add_snapshot_arguments, run_sim, run_snapshot

        p = command_parser("sim", run_sim, "run the MuJoCo simulator: the robot's sensor and actuator servers",
                           timeout=None, json_flag=False)
        add_sim_arguments(p)
        p = sub.add_parser("sim-snapshot", help="save a camera frame and a top-down view as PNG (no zenoh)")
        add_snapshot_arguments(p)
        p.set_defaults(handler=run_snapshot)
    p = command_parser("memory", cmd_memory, "serve the long-term memory from a directory", timeout=None, json_flag=False)
    p.add_argument("--dir", default=".ad/memory", help="where records persist (default .ad/memory)")
    p = command_parser("run", cmd_run, "serve a registered skill", timeout=None, json_flag=False)
    p.add_argument("name", nargs="?")
    p.add_argument("--list", action="store_true", help="list registered skills")
    schemas_p = sub.add_parser("schemas", help="message schemas")
    schemas_sub = schemas_p.add_subparsers(dest="schemas_command", required=True)
    p = schemas_sub.add_parser("export", help="write one JSON Schema per message to DIR")
    p.add_argument("dir")
    p.set_defaults(handler=cmd_schemas_export)
    for names, module, function in HEAVY_ARGUMENTS:
        if wanted(*names):
            getattr(importlib.import_module(module), function)(sub)
    if wanted("demo"):
        _add_demo_commands(sub)
    return parser


def _add_demo_commands(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    demo = sub.add_parser("demo", help="demonstrations, each a whole system of real processes")
    demos = demo.add_subparsers(dest="demo", required=True)
    p = demos.add_parser("protocol", help="the skill protocol without a robot: router, ticker and tally")
    p.add_argument("--target", type=int, default=10)
    p.set_defaults(handler=cmd_demo)
    from experiments.composition_demo import add_demo_arguments

    add_demo_arguments(demos)
    p = demos.add_parser("approach", help="the main job: compose.yaml's system, then the learned visual approach")
    p.add_argument("-f", "--file", type=Path, default=Path("compose.yaml"), help="compose file (default compose.yaml)")
    p.add_argument("--out", type=Path, default=Path("out/approach.png"), help="trajectory figure (Fig. 14)")
    p.add_argument("--timeout", type=float, default=120.0, help="seconds before the approach gives up")
    p.add_argument("--secure", action="store_true",
                   help="with compose.secure.yaml over it: TLS, client certificates, passwords, access control")
    p.set_defaults(handler=cmd_demo_approach)


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser(command_name(sys.argv[1:] if argv is None else argv))
    # key=value parameters may come before or after `ad activate`'s options.
    args, extra = parser.parse_known_args(argv)
    if extra:
        if getattr(args, "handler", None) is cmd_activate and all("=" in e and not e.startswith("-") for e in extra):
            args.params = [*args.params, *extra]
        else:
            parser.error(f"unrecognized arguments: {' '.join(extra)}")
    logging.basicConfig(level=logging.DEBUG if args.verbose else logging.INFO,
                        format="%(asctime)s %(name)s %(levelname)s %(message)s")
    try:
        return args.handler(args)
    except ADError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
