"""``ad list|get|sub|activate|deactivate|status|events``: a running system's skills, through a client."""

from __future__ import annotations

import argparse
import json
import signal
import sys
import threading
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

from schemas.control import Requester

from ..errors import RequestTimeout
from ..keys import is_wildcard
from ..stop_signal import wait_for_stop_signal
from ..zenoh_config import ZenohOptions
from .command import Command, add_standard_arguments
from .failure import INTERRUPTED, NO_ANSWER, OK, TERMINATED, UsageError
from .output import exit_code, one_line, print_report, show

if TYPE_CHECKING:
    from ..client import ActivationHandle, Client

# `ad list`'s state of a skill that is alive (its liveliness token) but answers no status.
NOT_RESPONDING = "not_responding"


def connect(args: argparse.Namespace) -> Client:
    """A client with the zenoh options of the command line."""
    from ..client import Client

    return Client.connect(ZenohOptions.from_args(args))


def wait_for_signal() -> None:
    """Block until SIGINT or SIGTERM."""
    wait_for_stop_signal()


def cmd_list(args: argparse.Namespace) -> int:
    with connect(args) as client:
        statuses = client.list_skills(timeout=args.timeout)
        hung = client.not_responding({s.skill for s in statuses}, timeout=args.timeout)
    if args.json:
        # A hung skill answers no status: only its name and robot are known, and that it is not responding.
        robot = ZenohOptions.from_args(args).robot
        print(json.dumps([s.model_dump(mode="json") for s in statuses]
                         + [{"skill": name, "robot": robot, "state": NOT_RESPONDING} for name in hung]))
        return 0
    if not statuses and not hung:
        print(f"no skills running on robot {ZenohOptions.from_args(args).robot!r}")
        return 0
    rows = [("SKILL", "LEVEL", "KIND", "STATE", "ACTIVATED BY", "DATA OBJECTS")]
    for s in statuses:
        rows.append((s.skill, s.level.value, s.kind.value, s.state.value + (" (always)" if s.always_active else ""),
                     (s.activated_by or "-") + (" (detached)" if s.detached else ""),
                     " ".join(o.key for o in s.outputs) or "-"))
    rows += [(name, "-", "-", NOT_RESPONDING.replace("_", " "), "-", "-") for name in hung]
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]) - 1)]
    for row in rows:
        print("  ".join(cell.ljust(w) for cell, w in zip(row, widths, strict=False)) + "  " + row[-1])
    return 0


def _check_data_object(client: Client, key: str, timeout: float) -> None:
    """Refuse at once a data object its skill does not have, naming the ones it has."""
    skill = client.keys.skill_of(key)
    if skill is None or "/data/" not in key or is_wildcard(key):
        return
    obj = key.rsplit("/", 1)[-1]
    outputs = [o.name for o in client.status(skill, timeout=timeout).outputs]
    if obj not in outputs:
        raise UsageError(f"skill {skill!r} has no data object {obj!r}; its data objects: "
                         f"{', '.join(sorted(outputs)) or 'none'}")


def cmd_get(args: argparse.Namespace) -> int:
    with connect(args) as client:
        key = client.keys.resolve(args.ref)
        if not is_wildcard(key):
            _check_data_object(client, key, args.timeout)
            value = client.get(args.ref, timeout=args.timeout)
            print(show(value, args.json))
            return 0
        from ..wire import decode_any

        found: dict[str, object] = {}
        for answer in client.session.get(key, timeout=args.timeout):
            if answer.ok is not None:
                found[str(answer.ok.key_expr)] = decode_any(answer.ok.payload, answer.ok.encoding)
    if not found:
        raise RequestTimeout(f"nothing answered {key} within {args.timeout:g}s; `ad keys` lists the live keys")
    if args.json:
        print(json.dumps({k: json.loads(show(v, True)) for k, v in sorted(found.items())}))
    else:
        for k, v in sorted(found.items()):
            print(f"{k}: {one_line(v)}")
    return 0


def cmd_sub(args: argparse.Namespace) -> int:
    lock = threading.Lock()
    remaining = [args.count]
    done = threading.Event()

    def on_sample(key: str, value: object) -> None:
        with lock:
            if args.json:
                print(json.dumps({"key": key, "value": json.loads(show(value, True))}), flush=True)
            else:
                print(f"{key}: {one_line(value)}", flush=True)
            if remaining[0] is not None:
                remaining[0] -= 1
                if remaining[0] <= 0:
                    done.set()

    with connect(args) as client:
        _check_data_object(client, client.keys.resolve(args.ref), args.timeout)
        sub = client.subscribe(args.ref, on_sample)
        if args.count is not None:
            done.wait(args.timeout)
        else:
            wait_for_signal()
        sub.undeclare()
    return 0 if args.count is None or done.is_set() else NO_ANSWER


def parse_params(pairs: Sequence[str], params_json: str | None) -> dict[str, Any]:
    """Activation parameters from ``key=value`` words (JSON values, else text) and ``--params-json``."""
    params: dict[str, Any] = {}
    if params_json:
        try:
            loaded = json.loads(params_json)
        except json.JSONDecodeError as exc:
            raise UsageError(f"--params-json is not JSON ({exc}); give one object, e.g. '{{\"target\": 5}}'") from exc
        if not isinstance(loaded, dict):
            raise UsageError(f"--params-json must be a JSON object, got {type(loaded).__name__}")
        params.update(loaded)
    for pair in pairs:
        key, sep, raw = pair.partition("=")
        if not sep or not key:
            raise UsageError(f"parameter {pair!r} is not key=value (e.g. target=5, or use --params-json)")
        try:
            params[key] = json.loads(raw)
        except json.JSONDecodeError:
            params[key] = raw
    return params


class _Terminated(Exception):
    """SIGTERM arrived while a command followed an activation."""


def _raise_terminated(*_: object) -> None:
    raise _Terminated


def cmd_activate(args: argparse.Namespace) -> int:
    params = parse_params(args.params, args.params_json)
    if args.detach:
        return _activate_detached(args, params)
    # Ctrl-C and SIGTERM both end the activation before the command exits (and SIGINT may have
    # been ignored by whoever started us: following without it could not be stopped cleanly).
    previous = {signal.SIGINT: signal.signal(signal.SIGINT, signal.default_int_handler),
                signal.SIGTERM: signal.signal(signal.SIGTERM, _raise_terminated)}
    try:
        with connect(args) as client:
            handle = client.activate(args.skill, params, timeout=args.timeout)
            try:
                return _follow(handle, args)
            finally:
                handle.close()
    except _Terminated:  # before the activation was accepted: nothing of ours is running
        return TERMINATED
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)


def _follow(handle: ActivationHandle, args: argparse.Namespace) -> int:
    """Print the activation's reports until its final one; on Ctrl-C or SIGTERM, deactivate it."""
    if handle.reparameterised:  # an always-active skill: its activation is not ours to follow or end
        print(json.dumps({"skill": handle.skill, "activation_id": handle.activation_id, "reparameterised": True})
              if args.json else f"{handle.skill} re-parameterised (activation {handle.activation_id})")
        return OK
    if not args.json:
        print(f"following {handle.skill} (activation {handle.activation_id}) until its final report; "
              "Ctrl-C deactivates it, `--detach` leaves it running", file=sys.stderr, flush=True)
    final = None
    try:
        for report in handle.reports(timeout=args.report_timeout):
            print_report(report, args.json)
            final = report
    except (KeyboardInterrupt, _Terminated) as stop:
        interrupted = isinstance(stop, KeyboardInterrupt)
        final = handle.deactivate(reason=f"{'Ctrl-C' if interrupted else 'SIGTERM'} to `ad activate`")
        print_report(final, args.json)
        return INTERRUPTED if interrupted else TERMINATED
    assert final is not None
    return exit_code(final)


def _activate_detached(args: argparse.Namespace, params: dict[str, Any]) -> int:
    """Activate under the user's own name, not bound to this command: it runs on after the exit."""
    from ..client import Client, detached_user_name

    requester = Requester(name=detached_user_name())
    with Client.connect(ZenohOptions.from_args(args), requester=requester) as client:
        handle = client.activate(args.skill, params, timeout=args.timeout, detach=True)
        handle.close()
    verb = "re-parameterised" if handle.reparameterised else "activated"
    if args.json:
        print(json.dumps({"skill": args.skill, "activation_id": handle.activation_id, "activated_by": requester.name,
                          "detached": True, "reparameterised": handle.reparameterised}))
    else:
        print(f"{args.skill} {verb}, detached, held by {requester.name} (activation {handle.activation_id}); "
              f"`ad deactivate {args.skill}` ends it")
    return OK


def cmd_deactivate(args: argparse.Namespace) -> int:
    with connect(args) as client:
        report = client.deactivate(args.skill, timeout=args.timeout)
    print_report(report, args.json)
    return 0


def cmd_status(args: argparse.Namespace) -> int:
    with connect(args) as client:
        status = client.status(args.skill, timeout=args.timeout)
    print(show(status, args.json))
    return 0


def cmd_events(args: argparse.Namespace) -> int:
    done = threading.Event()
    seen = [0]

    def on_event(event: Any) -> None:
        print(event.model_dump_json() if args.json else
              f"[{event.source}] #{event.seq} {event.name} {one_line(event.payload) if event.payload else ''}",
              flush=True)
        seen[0] += 1
        if args.count is not None and seen[0] >= args.count:
            done.set()

    with connect(args) as client:
        sub = client.events(args.skill, on_event, event=args.event, timeout=args.timeout)
        if args.count is not None:
            done.wait(args.timeout_events)
        else:
            wait_for_signal()
        sub.close()
    return 0 if args.count is None or done.is_set() else 1


def _list_arguments(parser: argparse.ArgumentParser) -> None:
    add_standard_arguments(parser)
    parser.set_defaults(handler=cmd_list)


def _get_arguments(parser: argparse.ArgumentParser) -> None:
    add_standard_arguments(parser)
    parser.add_argument("ref", help="SKILL/OBJECT, sensors/NAME or a full key")
    parser.set_defaults(handler=cmd_get)


def _sub_arguments(parser: argparse.ArgumentParser) -> None:
    add_standard_arguments(parser, timeout=10.0)
    parser.add_argument("ref", help="SKILL/OBJECT, sensors/NAME or a key expression")
    parser.add_argument("--count", type=int, default=None,
                        help="exit after N samples (non-zero if fewer within --timeout)")
    parser.set_defaults(handler=cmd_sub)


def _activate_arguments(parser: argparse.ArgumentParser) -> None:
    add_standard_arguments(parser)
    parser.add_argument("skill")
    parser.add_argument("params", nargs="*", metavar="key=value", help="values are JSON (5, true, \"x\") or plain text")
    parser.add_argument("--params-json", default=None, help="parameters as one JSON object")
    how = parser.add_mutually_exclusive_group()
    how.add_argument("--detach", action="store_true",
                     help="leave it running under your name after the command exits; `ad deactivate` ends it")
    how.add_argument("--wait", action="store_true", help="follow it to its final report (the default)")
    parser.add_argument("--report-timeout", type=float, default=None, metavar="SECONDS",
                        help="give up following after this long without a report (default: no limit)")
    parser.set_defaults(handler=cmd_activate)


def _deactivate_arguments(parser: argparse.ArgumentParser) -> None:
    add_standard_arguments(parser)
    parser.add_argument("skill")
    parser.set_defaults(handler=cmd_deactivate)


def _status_arguments(parser: argparse.ArgumentParser) -> None:
    add_standard_arguments(parser)
    parser.add_argument("skill")
    parser.set_defaults(handler=cmd_status)


def _events_arguments(parser: argparse.ArgumentParser) -> None:
    add_standard_arguments(parser)
    parser.add_argument("skill")
    parser.add_argument("--event", default="*", help="only this event")
    parser.add_argument("--count", type=int, default=None, help="exit after N events")
    parser.add_argument("--timeout-events", type=float, default=30.0, help="with --count: give up after this long")
    parser.set_defaults(handler=cmd_events)


SKILL_COMMANDS = (
    Command("list", "list live skills", _list_arguments),
    Command("get", "latest value of a data object, sensor or key", _get_arguments),
    Command("sub", "follow a data object, sensor or key", _sub_arguments),
    Command("activate", "activate a skill and follow it to its final report (or --detach)", _activate_arguments),
    Command("deactivate", "deactivate a skill", _deactivate_arguments),
    Command("status", "status of a skill", _status_arguments),
    Command("events", "follow a skill's events", _events_arguments),
)
