"""Fuzzing a running system: every queryable and every subscribed key gets thousands of bad messages.

Real processes (router, ticker, tally; the simulator in its own test) receive random bytes,
valid msgpack of the wrong shape, schema-shaped messages with NaN, inf, huge, negative and
wrong-typed values, wrong schema names in the encoding, and oversized payloads. Afterwards:
no process crashed, every query got exactly one reply and every malformed one an error reply,
valid calls still work, and the robot never moved faster than its limits nor reported a
non-finite value.
"""

from __future__ import annotations

import enum
import math
import sys
import threading
import time
import types
import typing
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import msgpack
import pytest
import zenoh
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from ad_arch.security.limits import CONTROL_PAYLOAD_LIMIT
from ad_arch.testing import System
from ad_arch.wire import encoding_of
from schemas import Message
from schemas.codec import DecodeError, decode_as
from schemas.control import (
    ActivationRequest,
    DeactivationRequest,
    EventRegistration,
    SkillReport,
    SkillState,
)
from schemas.demo import Count
from skills.tally import TallyParams
from skills.ticker import TickerParams

QUERY_TIMEOUT_S = 10.0
BATCH = 10  # messages per hypothesis example
FUZZ_SETTINGS = settings(max_examples=600, deadline=None, database=None, derandomize=True,
                         suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large,
                                                HealthCheck.filter_too_much])
INT64_MIN, UINT64_MAX = -(2**63), 2**64 - 1
EXTREME_FLOATS = [math.nan, math.inf, -math.inf, 1e308, -1e308, -1.0, 0.0, -0.0, 5e-324, 1e9]
EXTREME_INTS = [-1, 0, 1, 2**31, 2**63 - 1, INT64_MIN, UINT64_MAX]
TRICKY_TEXT = ["", "ticker", "tally", "x" * 2000, "ad/**", "../../etc/passwd", "user-\U0001f916", "\x00", "*"]


# ---------------------------------------------------------------------------- strategies


def msgpack_values(max_leaves: int = 8) -> st.SearchStrategy[Any]:
    scalars = (st.none() | st.booleans() | st.integers(INT64_MIN, UINT64_MAX) | st.floats()
               | st.text(max_size=20) | st.binary(max_size=20))
    return st.recursive(scalars, lambda inner: st.lists(inner, max_size=4)
                        | st.dictionaries(st.text(max_size=8), inner, max_size=4), max_leaves=max_leaves)


def _value_for(annotation: Any, name: str, depth: int,
               hints: Mapping[str, st.SearchStrategy[Any]]) -> st.SearchStrategy[Any]:
    """A value for a field: usually of its type with extremes mixed in, sometimes of any type."""
    if name in hints:
        return hints[name] | _typed(annotation, name, depth, hints)
    return _typed(annotation, name, depth, hints) | _typed(annotation, name, depth, hints) | msgpack_values(4)


def _typed(annotation: Any, name: str, depth: int,
           hints: Mapping[str, st.SearchStrategy[Any]]) -> st.SearchStrategy[Any]:
    origin = typing.get_origin(annotation)
    if origin in (typing.Union, types.UnionType):
        return st.one_of([_typed(arg, name, depth, hints) for arg in typing.get_args(annotation)])
    if origin is typing.Annotated:
        return _typed(typing.get_args(annotation)[0], name, depth, hints)
    if origin in (list, Sequence):
        (item,) = typing.get_args(annotation) or (Any,)
        return st.lists(_typed(item, name, depth + 1, hints), max_size=4)
    if name == "params":  # activation parameters: the demo skills' own models, mangled
        return shaped(TickerParams, depth + 1) | shaped(TallyParams, depth + 1)
    if origin in (dict, Mapping) or annotation is dict:
        return st.dictionaries(st.text(max_size=8), msgpack_values(4), max_size=4)
    if annotation is type(None):
        return st.none()
    if annotation is bool:
        return st.booleans()
    if annotation is int:
        return st.integers(INT64_MIN, UINT64_MAX) | st.sampled_from(EXTREME_INTS)
    if annotation is float:
        return st.floats() | st.sampled_from(EXTREME_FLOATS)
    if annotation is str:
        return st.text(max_size=30) | st.sampled_from(TRICKY_TEXT)
    if annotation is bytes:
        return st.binary(max_size=64)
    if isinstance(annotation, type) and issubclass(annotation, enum.Enum):
        return st.sampled_from([m.value for m in annotation]) | st.text(max_size=10)
    if isinstance(annotation, type) and issubclass(annotation, Message):
        return shaped(annotation, depth + 1) if depth < 2 else msgpack_values(4)
    return msgpack_values(4)


def shaped(schema: type[Message], depth: int = 0,
           hints: Mapping[str, st.SearchStrategy[Any]] | None = None) -> st.SearchStrategy[dict[str, Any]]:
    """A map with ``schema``'s field names (any may be missing), bad values, and sometimes extra keys."""
    fields = {name: _value_for(info.annotation, name, depth, hints or {}) for name, info in schema.model_fields.items()}
    required = {name: strategy for name, strategy in fields.items() if schema.model_fields[name].is_required()}
    optional = {name: strategy for name, strategy in fields.items() if name not in required}
    complete = st.fixed_dictionaries(required, optional=optional)
    partial = st.fixed_dictionaries({}, optional=fields)
    extra = st.tuples(complete, st.dictionaries(st.text(max_size=8), msgpack_values(3), min_size=1, max_size=2)).map(
        lambda parts: {**parts[1], **parts[0]})
    return complete | complete | complete | partial | extra


def _pack(value: Any) -> bytes:
    return msgpack.packb(value, use_bin_type=True)


def payloads(schema: type[Message] | None,
             hints: Mapping[str, st.SearchStrategy[Any]] | None = None) -> st.SearchStrategy[bytes]:
    strategies = [
        st.binary(max_size=300),                                 # random bytes
        msgpack_values().map(_pack),                            # valid msgpack, wrong shape
        (st.lists(msgpack_values(3), max_size=3) | st.integers(INT64_MIN, UINT64_MAX) | st.floats()
         | st.text(max_size=20) | st.none()).map(_pack),
        st.dictionaries(st.integers(-5, 5), msgpack_values(3), min_size=1, max_size=3).map(_pack),  # non-str keys
        st.just(b""),
        st.integers(CONTROL_PAYLOAD_LIMIT + 1, 4 * CONTROL_PAYLOAD_LIMIT).map(lambda n: b"\x91" + b"\xc0" * n),
    ]
    if schema is not None:
        strategies += [shaped(schema, hints=hints).map(_pack)] * 6
        padding = st.integers(CONTROL_PAYLOAD_LIMIT, 3 * CONTROL_PAYLOAD_LIMIT)
        oversized = st.tuples(shaped(schema, hints=hints), padding)
        strategies.append(oversized.map(lambda parts: _pack({**parts[0], "padding": "p" * parts[1]})))
    return st.one_of(strategies)


def encodings(schema: type[Message] | None) -> st.SearchStrategy[zenoh.Encoding | None]:
    choices: list[zenoh.Encoding | None] = [None, zenoh.Encoding("application/msgpack;ad.Bogus"),
                                            zenoh.Encoding("text/plain"), encoding_of(SkillReport),
                                            zenoh.Encoding("application/msgpack;")]
    if schema is not None:
        choices += [encoding_of(schema)] * 3
    return st.sampled_from(choices)


# ---------------------------------------------------------------------------- endpoints


@dataclass(frozen=True)
class Queryable:
    key: str
    request: type[Message] | None  # None: a latest-value or status queryable that takes no payload
    optional: bool = False  # an empty payload is a valid request (all fields have defaults)
    # False where a well-formed request would change the run under test (pause, reset, ...):
    # those are covered by their own tests; here only malformed ones are sent.
    send_well_formed: bool = True

    def well_formed(self, payload: bytes) -> bool:
        if not payload:
            return self.request is None or self.optional
        if self.request is None:
            return False
        try:
            decode_as(payload, self.request)
        except DecodeError:
            return False
        return True


@dataclass(frozen=True)
class Subscribed:
    key: str
    schema: type[Message]
    hints: Mapping[str, st.SearchStrategy[Any]] = field(default_factory=dict)


@dataclass
class Tally:
    queries: int = 0
    malformed_queries: int = 0
    puts: int = 0
    problems: list[str] = field(default_factory=list)

    @property
    def messages(self) -> int:
        return self.queries + self.puts


# Strategies are built once per endpoint: a `flatmap` choosing them per draw is ~50x slower.
def query_strategy(queryables: Sequence[Queryable]) -> st.SearchStrategy[list[tuple[Queryable, bytes, Any]]]:
    one = st.one_of([st.tuples(st.just(q), payloads(q.request), encodings(q.request)) for q in queryables])
    return st.lists(one, min_size=BATCH, max_size=BATCH)


def put_strategy(keys: Sequence[Subscribed]) -> st.SearchStrategy[list[tuple[Subscribed, bytes, Any]]]:
    one = st.one_of([st.tuples(st.just(s), payloads(s.schema, s.hints), encodings(s.schema)) for s in keys])
    return st.lists(one, min_size=BATCH, max_size=BATCH)


def send_query(session: zenoh.Session, queryable: Queryable, payload: bytes, encoding: Any, tally: Tally) -> None:
    well_formed = queryable.well_formed(payload)
    if well_formed and not queryable.send_well_formed:
        return
    kwargs: dict[str, Any] = {"timeout": QUERY_TIMEOUT_S}
    if payload:
        kwargs["payload"] = payload
    if encoding is not None:
        kwargs["encoding"] = encoding
    replies = list(session.get(queryable.key, **kwargs))
    tally.queries += 1
    tally.malformed_queries += not well_formed
    shown = payload[:40]
    if len(replies) != 1:
        tally.problems.append(f"{queryable.key}: {len(replies)} replies to {shown!r} ({len(payload)} bytes)")
    elif not well_formed and replies[0].err is None:
        tally.problems.append(f"{queryable.key}: malformed {shown!r} ({len(payload)} bytes) got an ok reply")


def send_put(session: zenoh.Session, key: Subscribed, payload: bytes, encoding: Any, tally: Tally) -> None:
    if encoding is None:
        session.put(key.key, payload)
    else:
        session.put(key.key, payload, encoding=encoding)
    tally.puts += 1


def fuzz_queries(session: zenoh.Session, queryables: Sequence[Queryable], tally: Tally, *,
                 between: Callable[[], None] = lambda: None) -> None:
    @FUZZ_SETTINGS
    @given(batch=query_strategy(queryables))
    def run(batch: list[tuple[Queryable, bytes, Any]]) -> None:
        for queryable, payload, encoding in batch:
            send_query(session, queryable, payload, encoding, tally)
        between()

    run()


def fuzz_puts(session: zenoh.Session, keys: Sequence[Subscribed], tally: Tally, *,
              between: Callable[[], None] = lambda: None) -> None:
    @FUZZ_SETTINGS
    @given(batch=put_strategy(keys))
    def run(batch: list[tuple[Subscribed, bytes, Any]]) -> None:
        for key, payload, encoding in batch:
            send_put(session, key, payload, encoding, tally)
        between()

    run()


def assert_all_alive(system: System) -> None:
    for process in system.processes:
        assert process.poll() is None, f"{process.name} exited with {process.returncode}:\n{process.log_tail()}"


# ---------------------------------------------------------------------------- skills


@pytest.mark.scenario
def test_fuzzing_every_skill_endpoint(system: System) -> None:
    started = time.monotonic()
    system.start_skill("ticker")
    system.start_skill("tally")
    keys, session = system.keys, system.client.session
    queryables = [Queryable(keys.data("ticker", "count"), None), Queryable(keys.data("tally", "seen"), None)]
    for skill in ("ticker", "tally"):
        queryables += [Queryable(keys.ctl(skill, "activate", "fuzzer"), ActivationRequest),
                       Queryable(keys.ctl(skill, "deactivate", "fuzzer"), DeactivationRequest),
                       Queryable(keys.ctl(skill, "listeners", "fuzzer"), EventRegistration),
                       Queryable(keys.ctl(skill, "status"), None)]
    tally = Tally()
    fuzz_queries(session, queryables, tally)

    # tally's input and the report of the ticker it activated: subscribed while tally is active.
    for skill in ("tally", "ticker"):
        system.client.deactivate(skill)
    handle = [system.client.activate("tally", {"target": 2**62})]

    def keep_tally_active() -> None:
        if handle[0].final is not None:  # a fuzzed count beyond the target ended it
            handle[0].close()
            handle[0] = system.client.activate("tally", {"target": 2**62})

    subscribed = [Subscribed(keys.data("ticker", "count"), Count), Subscribed(keys.report("ticker"), SkillReport)]
    fuzz_puts(session, subscribed, tally, between=keep_tally_active)
    assert system.client.status("tally").state is SkillState.ACTIVE
    handle[0].deactivate()

    assert_all_alive(system)
    assert not tally.problems, "\n".join(tally.problems[:20])
    assert tally.messages >= 8000 and tally.malformed_queries >= 2000, tally
    # Valid calls still work: a fresh activation runs to its final report. (tally may start from
    # ticker's latest count of an earlier activation, so it may count past 5.)
    final = system.client.activate("tally", {"target": 5}).wait(timeout=10)
    assert final.state is SkillState.SUCCEEDED and "counted to" in final.detail
    print(f"\nskill fuzz: {tally.queries} queries ({tally.malformed_queries} malformed), {tally.puts} puts "
          f"in {time.monotonic() - started:.1f}s", file=sys.stderr)


# ---------------------------------------------------------------------------- simulator


def _simulator_available() -> bool:
    import importlib.util

    return all(importlib.util.find_spec(name) is not None for name in ("simulator.server", "simulator.remote"))


class RobotMonitor:
    """Every odometry, turret and truth sample of the run: finite, and within the robot's limits."""

    def __init__(self, session: zenoh.Session, keys: Any, limits: Any) -> None:
        from schemas.robot import GroundTruth, Odometry, TurretState

        self.limits = limits
        self.problems: list[str] = []
        self.samples = 0
        self.speed = 0.0  # the latest odometry v
        self.rejections: dict[tuple[str, str], int] = {}  # (cause, sender) -> commands rejected
        self._lock = threading.Lock()
        self._subs = [
            session.declare_subscriber(keys.sensor("odometry"), self._checker(Odometry, self._odometry)),
            session.declare_subscriber(keys.sensor("turret"), self._checker(TurretState, self._turret)),
            session.declare_subscriber(keys.sim_truth(), self._checker(GroundTruth, self._truth)),
            session.declare_subscriber(keys.sim_event("command_rejected"), self._on_rejection),
        ]

    def _on_rejection(self, sample: zenoh.Sample) -> None:
        from schemas.control import Event
        from schemas.sim import CommandRejected

        rejected = decode_as(sample.payload.to_bytes(), Event).payload
        if not isinstance(rejected, CommandRejected):
            self._problem(f"command_rejected event carries {type(rejected).__name__}")
            return
        with self._lock:
            key = (rejected.cause.value, rejected.sender)
            self.rejections[key] = self.rejections.get(key, 0) + 1

    def _checker(self, schema: type[Message], check: Callable[[Any], None]) -> Callable[[zenoh.Sample], None]:
        def on_sample(sample: zenoh.Sample) -> None:
            try:
                value = decode_as(sample.payload.to_bytes(), schema)
            except DecodeError as exc:  # NaN or inf in a sensor reading fails validation too
                self._problem(f"{sample.key_expr} did not validate: {exc}")
                return
            with self._lock:
                self.samples += 1
            check(value)
        return on_sample

    def _problem(self, text: str) -> None:
        with self._lock:
            if len(self.problems) < 50:
                self.problems.append(text)

    def _within(self, what: str, value: float, limit: float) -> None:
        # Odometry velocities come from noisy encoders: a little over the commanded limit is noise.
        if not math.isfinite(value) or abs(value) > limit * 1.1 + 0.02:
            self._problem(f"{what}={value!r} beyond its limit {limit}")

    def _odometry(self, odometry: Any) -> None:
        self.speed = odometry.v
        self._within("odometry v", odometry.v, self.limits.max_linear_speed)
        self._within("odometry omega", odometry.omega, self.limits.max_angular_speed)

    def _turret(self, turret: Any) -> None:
        self._within("pan_rate", turret.pan_rate, self.limits.max_pan_rate)
        self._within("tilt_rate", turret.tilt_rate, self.limits.max_tilt_rate)

    def _truth(self, truth: Any) -> None:
        if not all(math.isfinite(v) for v in (truth.robot.x, truth.robot.y, truth.robot.theta)):
            self._problem(f"robot pose {truth.robot} is not finite")

    def close(self) -> None:
        for sub in self._subs:
            sub.undeclare()


@pytest.mark.scenario
@pytest.mark.skipif(not _simulator_available(), reason="the simulator server is not in this tree yet")
def test_fuzzing_every_simulator_endpoint(system: System) -> None:
    from schemas.robot import ActuatorClaim, BaseVelocityCommand, TurretVelocityCommand
    from schemas.sim import (
        MoveObjectRequest,
        NoArguments,
        PlaceRobotRequest,
        SimResetRequest,
        SimStepRequest,
    )
    from simulator.remote import SimRemote

    started = time.monotonic()
    process = system.start("sim", [sys.executable, "-m", "simulator", "--mode", "realtime", "--camera-hz", "0",
                                   "--watchdog", "0.5"])
    system.wait_alive(system.keys.alive_sim(), process)
    keys, session = system.keys, system.client.session
    owner = SimRemote.for_client(system.client)
    assert owner.claim("base").granted and owner.claim("turret").granted
    info = owner.info()
    monitor = RobotMonitor(session, keys, info.limits)

    services: dict[str, type[Message]] = {"pause": NoArguments, "resume": NoArguments, "step": SimStepRequest,
                                          "reset": SimResetRequest, "move_object": MoveObjectRequest,
                                          "place_robot": PlaceRobotRequest}
    queryables = [Queryable(keys.sim_ctl(name), schema,
                            optional=all(not f.is_required() for f in schema.model_fields.values()),
                            send_well_formed=False) for name, schema in services.items()]
    queryables.append(Queryable(keys.sim_ctl("info"), NoArguments, optional=True))
    for actuator in ("base", "turret"):
        queryables += [Queryable(keys.actuator(actuator, "claim"), ActuatorClaim),
                       Queryable(keys.actuator(actuator, "state"), None)]
    queryables += [Queryable(keys.sensor(name), None) for name in info.sensors]
    queryables += [Queryable(keys.sim_clock(), None), Queryable(keys.sim_truth(), None)]

    tally = Tally()
    fuzz_queries(session, queryables, tally)
    sender = {"sender": st.just(owner.owner) | st.just(owner.owner) | st.text(max_size=10)}
    commands = [Subscribed(keys.actuator("base", "cmd"), BaseVelocityCommand, sender),
                Subscribed(keys.actuator("turret", "cmd"), TurretVelocityCommand, sender)]
    fuzz_puts(session, commands, tally)

    # The simulator keeps serving, and the owner still commands the robot.
    assert_all_alive(system)
    after = owner.info()
    assert not after.paused and after.world == info.world
    assert owner.state("base").owner == owner.owner and owner.claim("base").granted
    deadline = time.monotonic() + 10
    while monitor.speed < 0.05:  # commands at 20 Hz, within the watchdog, until odometry shows them
        assert time.monotonic() < deadline, f"the owner's valid command was not followed (v={monitor.speed})"
        owner.command_base(0.1, 0.0)
        time.sleep(0.05)  # readiness-ok: the 20 Hz command rate
    monitor.close()
    # The owner's own non-finite and out-of-range commands were among those rejected.
    assert monitor.rejections.get(("invalid", owner.owner), 0) > 100, monitor.rejections
    assert monitor.rejections.get(("out_of_range", owner.owner), 0) > 10, monitor.rejections
    assert not tally.problems, "\n".join(tally.problems[:20])
    assert not monitor.problems, "\n".join(monitor.problems)
    assert monitor.samples > 100, "the robot's sensors were not observed during the run"
    assert tally.messages >= 8000 and tally.malformed_queries >= 2000, tally
    print(f"\nsim fuzz: {tally.queries} queries ({tally.malformed_queries} malformed), {tally.puts} puts, "
          f"{monitor.samples} robot samples checked, owner commands rejected: "
          f"{ {c: n for (c, s), n in monitor.rejections.items() if s == owner.owner} } "
          f"in {time.monotonic() - started:.1f}s",
          file=sys.stderr)


def _has_non_finite(value: Any) -> bool:
    if isinstance(value, float):
        return not math.isfinite(value)
    if isinstance(value, dict):
        return any(_has_non_finite(v) for v in value.values())
    if isinstance(value, list):
        return any(_has_non_finite(v) for v in value)
    return False


def test_every_malformed_message_kind_is_generated() -> None:
    """The strategies reach each kind of bad message the fuzz tests rely on."""
    from schemas.robot import BaseVelocityCommand

    seen: dict[str, bool] = {"not_msgpack": False, "wrong_shape": False, "non_finite": False, "oversized": False,
                             "well_formed": False}
    probes = [Queryable("ad/x/skills/tally/ctl/activate/fuzzer", ActivationRequest),
              Queryable("ad/x/cmd", BaseVelocityCommand)]

    @settings(max_examples=500, database=None, derandomize=True, deadline=None,
              suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
    @given(payload=st.one_of([payloads(probe.request) for probe in probes]))
    def classify(payload: bytes) -> None:
        seen["oversized"] |= len(payload) > CONTROL_PAYLOAD_LIMIT
        try:
            value = msgpack.unpackb(payload, raw=False, strict_map_key=True)
        except (msgpack.UnpackException, ValueError, TypeError):
            seen["not_msgpack"] = True
            return
        seen["wrong_shape"] |= not isinstance(value, dict)
        seen["non_finite"] |= _has_non_finite(value)
        seen["well_formed"] |= any(probe.well_formed(payload) for probe in probes)

    classify()
    assert all(seen.values()), seen
