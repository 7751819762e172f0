"""``ad pub|call|hz|keys|config``: publish, call, measure and list a running system's keys.

The counterparts of ``ros2 topic pub``, ``ros2 service call``, ``ros2 topic hz``,
``ros2 topic list`` and ``docker compose config``.
"""

from __future__ import annotations

import argparse
import itertools
import json
import os
import statistics
import sys
import threading
import time
from typing import TYPE_CHECKING, Any

from pydantic import ValidationError

from schemas import Message, encode, registered_schemas
from schemas.robot import ActuatorState

from ..actuation import ActuatorLink
from ..errors import ActuatorUnavailable, ADError, RequestTimeout
from ..keys import KeyLayout, is_wildcard
from ..zenoh_config import ZenohOptions
from .command import Command, add_standard_arguments
from .failure import NO_ANSWER, UsageError
from .output import show
from .skills import connect, parse_params

if TYPE_CHECKING:
    from ..client import Client

# The request of each simulator service (``ad/<robot>/sim/ctl/<service>``): what the simulator serves.
SIM_SERVICES = {"pause": "ad.NoArguments", "resume": "ad.NoArguments", "step": "ad.SimStepRequest",
                "reset": "ad.SimResetRequest", "move_object": "ad.MoveObjectRequest",
                "place_robot": "ad.PlaceRobotRequest", "info": "ad.NoArguments"}


def schema_class(name: str) -> type[Message]:
    """The message class of a schema name (``ad.Count`` or ``Count``), or a usage error listing them."""
    known = registered_schemas()
    cls = known.get(name) or known.get(f"ad.{name}")
    if cls is None:
        import difflib

        close = difflib.get_close_matches(name, list(known), n=3, cutoff=0.5)
        hint = f" Did you mean {', '.join(repr(c) for c in close)}?" if close else ""
        raise UsageError(f"no schema {name!r}.{hint} `ad schemas list` names every schema")
    return cls


def build_message(cls: type[Message], params: dict[str, Any]) -> Message:
    """``params`` validated as ``cls``, or a usage error naming the fields."""
    try:
        return cls.model_validate(params)
    except ValidationError as exc:
        problems = "; ".join(f"{'.'.join(str(p) for p in e['loc']) or '(message)'}: {e['msg']}" for e in exc.errors())
        fields = ", ".join(cls.model_fields)
        raise UsageError(f"not a valid {cls.schema_name}: {problems} (its fields: {fields})") from None


def _schema_of_key(args: argparse.Namespace, key: str, keys: KeyLayout) -> str:
    """The schema of what ``key`` carries: a data object's from its skill's status, a sensor's from its
    latest value."""
    if args.schema:
        return str(args.schema)
    skill = keys.skill_of(key)
    with connect(args) as client:
        if skill is not None and "/data/" in key:
            obj = key.rsplit("/", 1)[-1]
            outputs = {o.name: o.schema_ref for o in client.status(skill, timeout=args.timeout).outputs}
            if obj not in outputs:
                raise UsageError(f"skill {skill!r} has no data object {obj!r}; its data objects: "
                                 f"{', '.join(sorted(outputs)) or 'none'}")
            return outputs[obj]
        value = client.get(key, timeout=args.timeout)
    if isinstance(value, Message):
        return type(value).schema_name
    raise UsageError(f"{key} carries no typed message; name its schema with --schema NAME")


def _actuator_part(key: str, keys: KeyLayout) -> tuple[str, str] | None:
    """(actuator, part) of a key under ``actuators/``, or None."""
    marker = f"{keys.prefix}/actuators/"
    if not key.startswith(marker):
        return None
    actuator, _, part = key[len(marker):].partition("/")
    if part not in ("cmd", "claim", "state", "reflex"):
        raise UsageError(f"{key} is no actuator key; an actuator's commands go on actuators/NAME/cmd")
    return actuator, part


def _command_schema(args: argparse.Namespace, client: Client, actuator: str) -> str:
    """The command schema of ``actuator``: ``--schema``, else what the live skills that drive it declare."""
    if args.schema:
        return str(args.schema)
    for status in client.list_skills(timeout=args.timeout):
        for use in status.actuators:
            if use.actuator == actuator:
                return use.schema_ref
    raise UsageError(f"no live skill declares the command schema of actuator {actuator!r}; name it with "
                     "--schema NAME (`ad schemas list`, e.g. --schema BaseVelocityCommand)")


def _refuse_unclaimed(client: Client, keys: KeyLayout, actuator: str, part: str, timeout: float) -> None:
    """Refuse publishing on an actuator key without the claim, naming who holds it and how to get it."""
    key = keys.actuator(actuator, part)
    if part == "state":
        raise UsageError(f"{key} is the actuator server's own publication; `ad get {key}` reads it")
    if part == "reflex":
        raise UsageError(f"{key} takes reflex overrides, which come from a reflex skill (ad_arch.reflex.Reflex); "
                         f"`ad pub actuators/{actuator}/cmd ... --claim` drives the actuator by hand")
    if part == "claim":
        raise UsageError(f"{key} is a query, not a publication: `ad pub actuators/{actuator}/cmd ... --claim` "
                         "claims the actuator for the command's lifetime")
    try:
        state = client.get(keys.actuator(actuator, "state"), timeout=timeout)
        owner = state.owner if isinstance(state, ActuatorState) else None
    except ADError:
        owner = None
    how = (f"it is held by {owner!r}, which must release it first ({_release_hint(owner)}); then `--claim` takes it"
           if owner else "nobody holds it: `--claim` takes it")
    raise UsageError(f"publishing on {key} needs the claim of actuator {actuator!r}; {how} for this command's "
                     "lifetime (then stops the actuator and releases it)")


def _release_hint(holder: str) -> str:
    return f"`ad deactivate {holder}` if it is a skill, else stop that client"


def cmd_pub(args: argparse.Namespace) -> int:
    options = ZenohOptions.from_args(args)
    keys = KeyLayout(options.robot)
    key = keys.resolve(args.ref)
    if is_wildcard(key):
        raise UsageError(f"cannot publish on {key}: a key expression with wildcards names no one key")
    if args.rate is not None and args.rate <= 0:
        raise UsageError(f"--rate must be above 0 Hz, got {args.rate:g}")
    if args.count is not None and args.count < 1:
        raise UsageError(f"--count must be at least 1, got {args.count}")
    params = parse_params(args.params, args.params_json)
    actuator = _actuator_part(key, keys)
    if actuator is None and args.claim:
        raise UsageError(f"--claim is for an actuator's command key (actuators/NAME/cmd), not {key}")
    from ..wire import encoding_of

    with connect(args) as client:
        link: ActuatorLink | None = None
        if actuator is not None:
            name, part = actuator
            if not args.claim or part != "cmd":
                _refuse_unclaimed(client, keys, name, part, args.timeout)
            cls = schema_class(_command_schema(args, client, name))
            owner = client.requester.name
            if "sender" in cls.model_fields and params.setdefault("sender", owner) != owner:
                raise UsageError(f"sender must be the claim's owner, {owner!r}: leave it out, "
                                 f"not {params['sender']!r}")
            message = build_message(cls, params)
            link = _claim(client, keys, name, cls, args.timeout)
        else:
            cls = schema_class(_schema_of_key(args, key, keys))
            message = build_message(cls, params)
        count = args.count if args.count is not None else (1 if args.rate is None else None)
        publisher = client.session.declare_publisher(key, encoding=encoding_of(cls))
        sent = 0
        try:
            period = 1.0 / args.rate if args.rate else 0.0
            next_at = time.monotonic()
            while count is None or sent < count:
                (link.send if link is not None else publisher.put)(encode(message))
                sent += 1
                if count is not None and sent >= count:
                    break
                next_at += period
                time.sleep(max(0.0, next_at - time.monotonic()))
        except KeyboardInterrupt:  # how a --rate without --count is meant to end
            pass
        finally:
            publisher.undeclare()
            if link is not None:
                link.release()  # stops the actuator, then gives the claim back
                link.close()
    summary: dict[str, Any] = {"key": key, "schema": cls.schema_name, "sent": sent}
    if link is not None:
        summary["claimed_as"] = link.owner
    print(json.dumps(summary) if args.json else f"published {sent} {cls.schema_name} on {key}"
          + (f" as {link.owner}, the claim's owner (released)" if link is not None else ""))
    return 0


def _claim(client: Client, keys: KeyLayout, actuator: str, cls: type[Message], timeout: float) -> ActuatorLink:
    """The actuator claimed for this command (its client's liveliness token frees it if we die)."""
    owner = client.requester.name
    link = ActuatorLink(client.session, keys, owner, actuator, cls, liveliness_key=keys.alive_client(owner))
    try:
        reply = link.take(timeout)
    except ActuatorUnavailable as exc:  # nothing answered the claim
        link.close()
        raise RequestTimeout(str(exc)) from None
    if not reply.granted:
        link.close()
        if reply.holder is None:
            raise ActuatorUnavailable(f"the claim of actuator {actuator!r} was refused: {reply.reason}")
        raise ActuatorUnavailable(f"actuator {actuator!r} is held by {reply.holder!r}, so `--claim` cannot take it; "
                                  f"it must release it first ({_release_hint(reply.holder)}), then try again")
    return link


def _service_key(service: str, keys: KeyLayout) -> tuple[str, str | None]:
    """The key of ``sim/NAME`` or ``SKILL/status``, and the schema of its request (None: no payload)."""
    head, sep, tail = service.partition("/")
    if not sep or not tail or "/" in tail:
        raise UsageError(f"cannot call {service!r}: name sim/SERVICE ({', '.join(SIM_SERVICES)}) or SKILL/status")
    if head == "sim":
        if tail not in SIM_SERVICES:
            raise UsageError(f"no simulator service {tail!r}; the simulator serves {', '.join(SIM_SERVICES)}")
        return keys.sim_ctl(tail), SIM_SERVICES[tail]
    if tail == "status":
        return keys.ctl(head, "status"), None
    raise UsageError(f"cannot call {service!r}: a skill's service for `ad call` is SKILL/status; "
                     "`ad activate`, `ad deactivate` and `ad events` make its other requests")


def cmd_call(args: argparse.Namespace) -> int:
    from ..errors import RemoteError
    from ..wire import decode_any, encoding_of, error_of

    options = ZenohOptions.from_args(args)
    keys = KeyLayout(options.robot)
    with connect(args) as client:
        key, schema = _service_key(args.service, keys)
        params = parse_params(args.params, args.params_json)
        kwargs: dict[str, Any] = {"timeout": args.timeout}
        if schema is not None:
            cls = schema_class(schema)
            kwargs.update(payload=encode(build_message(cls, params)), encoding=encoding_of(cls))
        elif params:
            raise UsageError(f"{key} takes no parameters, got {', '.join(params)}")
        answers = []
        for answer in client.session.get(key, **kwargs):
            if answer.ok is None:
                err = error_of(answer.err)
                raise RemoteError(key, err.code, err.message)
            answers.append(decode_any(answer.ok.payload, answer.ok.encoding))
    if not answers:
        what = "the simulator (`ad alive sim`)" if key.startswith(f"{keys.prefix}/sim/") else "the skill (`ad list`)"
        raise RequestTimeout(f"nothing answered {key} within {args.timeout:g}s; is {what} running?")
    for value in answers:
        print(show(value, args.json))
    return 0


def cmd_hz(args: argparse.Namespace) -> int:
    """The rate of the samples on a key: mean rate and the period's min, max and standard deviation."""
    arrivals: list[float] = []
    lock = threading.Lock()
    if args.window < 2:
        raise UsageError(f"--window must be at least 2 samples, got {args.window}")

    def on_sample(_key: str, _value: object) -> None:
        with lock:
            arrivals.append(time.monotonic())
            del arrivals[:-args.window - 1]

    def line() -> dict[str, float] | None:
        with lock:
            times = list(arrivals)
        if len(times) < 2:
            return None
        periods = [b - a for a, b in itertools.pairwise(times)]
        mean = statistics.fmean(periods)
        return {"rate": 1.0 / mean if mean > 0 else float("inf"), "min": min(periods), "max": max(periods),
                "std": statistics.pstdev(periods), "window": len(periods)}

    key = KeyLayout(ZenohOptions.from_args(args).robot).resolve(args.ref)
    deadline = None if args.duration is None else time.monotonic() + args.duration
    with connect(args) as client:
        sub = client.subscribe(args.ref, on_sample)
        last = None
        try:
            while deadline is None or time.monotonic() < deadline:
                time.sleep(min(1.0, max(0.0, deadline - time.monotonic())) if deadline is not None else 1.0)
                last = line()
                if last is None:
                    if not args.json:
                        print(f"no samples on {key} yet", file=sys.stderr, flush=True)
                    continue
                if args.json:
                    print(json.dumps({"key": key, **last}), flush=True)
                else:
                    print(f"{key}: average rate {last['rate']:.3f} Hz; period min {last['min']:.4f}s "
                          f"max {last['max']:.4f}s std dev {last['std']:.5f}s window {last['window']:.0f}",
                          flush=True)
        except KeyboardInterrupt:
            pass
        sub.undeclare()
    return 0 if last is not None else NO_ANSWER


def cmd_keys(args: argparse.Namespace) -> int:
    """Every live key under the robot's prefix that answers a query, with its schema and publisher."""
    from ..wire import schema_of

    keys = KeyLayout(ZenohOptions.from_args(args).robot)
    pattern = keys.resolve(args.pattern) if args.pattern else f"{keys.prefix}/**"
    rows: dict[str, tuple[str, str]] = {}
    with connect(args) as client:
        statuses = client.list_skills(timeout=args.timeout)
        for status in statuses:
            for io in status.outputs:
                rows[io.key] = (io.schema_ref, f"skill {status.skill}")
        for answer in client.session.get(pattern, timeout=args.timeout):
            if answer.ok is None:
                continue
            key = str(answer.ok.key_expr)
            if key not in rows:
                skill = keys.skill_of(key)
                publisher = f"skill {skill}" if skill else key[len(keys.prefix) + 1:].split("/")[0]
                rows[key] = (schema_of(answer.ok.encoding) or "-", publisher)
    import zenoh

    wanted = zenoh.KeyExpr(pattern)
    found = sorted((k, v) for k, v in rows.items() if wanted.intersects(zenoh.KeyExpr(k)))
    if args.json:
        print(json.dumps([{"key": k, "schema": s, "publisher": p} for k, (s, p) in found]))
        return 0
    if not found:
        print(f"no live key matches {pattern}", file=sys.stderr)
        return NO_ANSWER
    from schemas import schema_class as registered_class
    from schemas.frames import FRAME_MIME

    # A frame is not a msgpack map (schemas.frames): say so where the schema is listed.
    found = [(k, (f"{s} (frame)" if getattr(registered_class(s), "wire_mime", None) == FRAME_MIME else s, p))
             for k, (s, p) in found]
    width = max(len(k) for k, _ in found)
    swidth = max(len(s) for _, (s, _p) in found)
    for k, (s, p) in found:
        print(f"{k:<{width}}  {s:<{swidth}}  {p}")
    return 0


def cmd_config(args: argparse.Namespace) -> int:
    """The compose files merged and interpolated, as YAML (``docker compose config``)."""
    import yaml

    from ..launcher.compose import (
        _merged_document,
        find_compose_files,
        interpolation_variables,
        load_compose,
    )
    from ..launcher.interpolation import Interpolator

    loaded = load_compose(args.file, project_name=args.project_name)  # validates, and names the project
    files = find_compose_files(args.file)
    document = _merged_document(files, Interpolator(interpolation_variables(files[0].parent, dict(os.environ))))
    document = {"name": loaded.project.name, **{k: v for k, v in document.items() if k != "name"}}
    if args.json:
        print(json.dumps(document, default=str))
    else:
        sys.stdout.write(yaml.safe_dump(document, sort_keys=False, default_flow_style=False))
    for warning in loaded.warnings:
        print(f"warning: {warning}", file=sys.stderr)
    return 0


def _pub_arguments(parser: argparse.ArgumentParser) -> None:
    add_standard_arguments(parser)
    parser.add_argument("ref", help="SKILL/OBJECT, sensors/NAME, actuators/NAME/cmd (with --claim) or a full key")
    parser.add_argument("params", nargs="*", metavar="key=value", help="the message's fields (JSON values or text)")
    parser.add_argument("--params-json", default=None, help="the message's fields as one JSON object")
    parser.add_argument("--schema", default=None, help="the message's schema (default: the key's own)")
    parser.add_argument("--rate", type=float, default=None, metavar="HZ", help="publish repeatedly at this rate")
    parser.add_argument("--count", type=int, default=None,
                        help="publish N times (default 1; with --rate: until Ctrl-C)")
    parser.add_argument("--claim", action="store_true",
                        help="on actuators/NAME/cmd: claim the actuator for this command's lifetime (refused while "
                             "someone else holds it); at the end the actuator is stopped and released")
    parser.set_defaults(handler=cmd_pub)


def _call_arguments(parser: argparse.ArgumentParser) -> None:
    add_standard_arguments(parser)
    parser.add_argument("service", help=f"sim/SERVICE ({', '.join(SIM_SERVICES)}) or SKILL/status")
    parser.add_argument("params", nargs="*", metavar="key=value", help="the request's fields (JSON values or text)")
    parser.add_argument("--params-json", default=None, help="the request's fields as one JSON object")
    parser.set_defaults(handler=cmd_call)


def _hz_arguments(parser: argparse.ArgumentParser) -> None:
    add_standard_arguments(parser, timeout=None)
    parser.add_argument("ref", help="SKILL/OBJECT, sensors/NAME or a key expression")
    parser.add_argument("--window", type=int, default=100, help="samples the statistics are over (default 100)")
    parser.add_argument("--duration", type=float, default=None, metavar="SECONDS",
                        help="stop after this long (default: Ctrl-C); exit 3 if nothing arrived")
    parser.set_defaults(handler=cmd_hz)


def _keys_arguments(parser: argparse.ArgumentParser) -> None:
    add_standard_arguments(parser)
    parser.add_argument("pattern", nargs="?", default=None, help="a short ref or key expression (default: all)")
    parser.set_defaults(handler=cmd_keys)


def _config_arguments(parser: argparse.ArgumentParser) -> None:
    from ..launcher.commands import _add_project_arguments

    _add_project_arguments(parser)
    parser.add_argument("--json", action="store_true", help="JSON instead of YAML")
    parser.set_defaults(handler=cmd_config)


TOPIC_COMMANDS = (
    Command("pub", "publish a message, validated against the key's schema", _pub_arguments),
    Command("call", "call a service (sim/reset, sim/step, SKILL/status, ...)", _call_arguments),
    Command("hz", "rate of a data object, sensor or key", _hz_arguments),
    Command("keys", "every live key with its schema and publisher", _keys_arguments),
    Command("config", "the merged, interpolated compose files (as docker compose config)", _config_arguments),
)
