"""What the web view shows, kept up to date from the zenoh network: :class:`SystemObserver`.

The observer is a zenoh client like any other: it subscribes to the robot's keys (skills' data,
reports and events, liveliness, sensors, actuators' state, the simulator's clock, truth and
events) and asks every skill's status twice a second. Callbacks only store what arrived (the
latest sample of a key, a counter for its rate, a log line); the page's views are built from
that store by the ``*_view`` methods, at the rate the server sends them, so a fast publisher
costs a counter increment, not a decode. Everything it reads goes through ``ad_arch.keys`` and
the typed messages of ``schemas``; the simulator is reached only through its keys.
"""

from __future__ import annotations

import contextlib
import math
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import zenoh

from schemas import Message
from schemas.codec import DecodeError
from schemas.composition import FusionDecision, SequenceProgress
from schemas.control import Event, SkillReport, SkillState, SkillStatus
from schemas.robot import ActuatorState, CameraImage, GroundTruth, Odometry, RangeScan, SimClock
from schemas.vision import ObjectCenter

from ..client import Client
from ..errors import ADError
from ..learning.messages import LearningStep, NetworkSummary
from ..wire import decode_any, payload_bytes

STATUS_PERIOD_S = 0.5
STATUS_TIMEOUT_S = 0.4
# A live skill that has not answered status for this long is marked not responding.
NOT_RESPONDING_S = 1.2
RATE_WINDOW_S = 2.0
LOG_LENGTH = 500
TRAIL_LENGTH = 600
TRAIL_MIN_STEP_M = 0.01
LEARNING_POINTS = 1500
SHOWN_SENSORS = ("camera", "odometry", "ranges")


@dataclass
class Latest:
    """The latest sample on one key, undecoded, and its arrival times (for the rate)."""

    payload: bytes
    encoding: str
    arrived: float
    count: int = 1
    arrivals: deque[float] = field(default_factory=lambda: deque(maxlen=400))

    def rate(self, now: float) -> float:
        recent = [t for t in self.arrivals if now - t <= RATE_WINDOW_S]
        if len(recent) < 2:
            return 0.0
        span = max(now - recent[0], 1e-3)
        return len(recent) / span


@dataclass(frozen=True)
class LogLine:
    seq: int
    stamp: float
    source: str
    kind: str  # "report", "event", "sim_event", "liveliness", "action"
    name: str
    text: str
    state: str | None = None


def _short(value: object, limit: int = 160) -> str:
    text = value.model_dump_json(exclude={"data"}) if isinstance(value, Message) else repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _finite(value: float | None) -> float | None:
    return value if value is not None and math.isfinite(value) else None


class SystemObserver:
    """Subscriptions on one robot's keys and the state the page shows; thread-safe."""

    def __init__(self, client: Client, *, status_period: float = STATUS_PERIOD_S) -> None:
        self.client = client
        self.keys = client.keys
        self.status_period = status_period
        self._lock = threading.Lock()
        self._latest: dict[str, Latest] = {}
        self._alive: set[str] = set()
        self._alive_since: dict[str, float] = {}
        self._steps: dict[str, str] = {}  # a sequencer's current step, from its step_entered events
        self._dead: dict[str, float] = {}
        self._status: dict[str, SkillStatus] = {}
        self._status_seen: dict[str, float] = {}
        self._reports: dict[str, tuple[SkillReport, float]] = {}
        self._log: deque[LogLine] = deque(maxlen=LOG_LENGTH)
        self._log_seq = 0
        self._trail: deque[tuple[float, float]] = deque(maxlen=TRAIL_LENGTH)
        self._truth_trail: deque[tuple[float, float]] = deque(maxlen=TRAIL_LENGTH)
        # odometry -> world (dx, dy, dtheta), from the first odometry seen with a ground truth: the
        # trail is drawn where the robot is, drift included from then on.
        self._align: tuple[float, float, float] | None = None
        self._learning: dict[str, deque[tuple[float, float | None, int]]] = {}
        self._camera_version = 0
        self._versions: dict[str, int] = {"skills": 0, "log": 0}
        self._stop = threading.Event()
        self._entities: list[Any] = []
        self._poller: threading.Thread | None = None
        # Called (on a zenoh thread) after each camera frame is stored: the server's wake-up.
        self.on_camera: Callable[[], None] | None = None

    # ------------------------------------------------------------------ lifecycle
    def start(self) -> None:
        session, keys = self.client.session, self.keys
        store = self._store
        self._entities = [
            # One subscription for every skill key (data, reports, events), split by key below: the
            # secure profile's access rules grant the user role ``skills/**``.
            session.declare_subscriber(f"{keys.prefix}/skills/**", self._on_skill_key),
            # The sensors the page draws (the others would only cost a callback each sample).
            *(session.declare_subscriber(keys.sensor(name), store) for name in SHOWN_SENSORS),
            session.declare_subscriber(f"{keys.prefix}/actuators/*/state", store),
            session.declare_subscriber(keys.sim_clock(), store),
            session.declare_subscriber(keys.sim_truth(), store),
            session.declare_subscriber(keys.sim_events(), self._on_event),
            session.liveliness().declare_subscriber(keys.alive_skills(), self._on_alive, history=True),
        ]
        self._poller = threading.Thread(target=self._poll_status, name="web-status", daemon=True)
        self._poller.start()

    def close(self) -> None:
        self._stop.set()
        if self._poller is not None:
            self._poller.join(timeout=2.0)
        for entity in self._entities:
            with contextlib.suppress(Exception):  # the session may already be closed
                entity.undeclare()
        self._entities = []

    # ------------------------------------------------------------------ callbacks (zenoh threads)
    def _on_skill_key(self, sample: zenoh.Sample) -> None:
        parts = str(sample.key_expr)[len(self.keys.prefix) + 1:].split("/")  # skills/<skill>/...
        if len(parts) == 4 and parts[2] == "data":
            self._store(sample)
        elif len(parts) == 3 and parts[2] == "report":
            self._on_report(sample)
        elif len(parts) == 4 and parts[2] == "events":
            self._on_event(sample)

    def _store(self, sample: zenoh.Sample) -> None:
        key = str(sample.key_expr)
        now = time.monotonic()
        payload = payload_bytes(sample.payload)
        encoding = str(sample.encoding)
        with self._lock:
            latest = self._latest.get(key)
            if latest is None:
                latest = self._latest[key] = Latest(payload, encoding, now)
            else:
                latest.payload, latest.encoding, latest.arrived = payload, encoding, now
                latest.count += 1
            latest.arrivals.append(now)
            is_camera = key == self.keys.sensor("camera")
            if is_camera:
                self._camera_version += 1
        if is_camera and self.on_camera is not None:
            self.on_camera()
        if key.endswith("/data/learning"):
            step = self._decode(key, payload, encoding)
            if isinstance(step, LearningStep):
                with self._lock:
                    series = self._learning.setdefault(step.skill, deque(maxlen=LEARNING_POINTS))
                    series.append((step.stamp, step.reinforcement, step.network_size))

    def _follow_odometry(self, odom: Odometry) -> None:
        align = self._align
        if align is None:
            truth = self.latest_as(self.keys.sim_truth(), GroundTruth)
            if truth is not None:
                dtheta = truth.robot.theta - odom.theta
                c, s = math.cos(dtheta), math.sin(dtheta)
                align = (truth.robot.x - (c * odom.x - s * odom.y), truth.robot.y - (s * odom.x + c * odom.y), dtheta)
        with self._lock:
            last = self._trail[-1] if self._trail else None
            step = None if last is None else math.hypot(odom.x - last[0], odom.y - last[1])
            if step is not None and step > 0.5:  # odometry restarted (a reset): a new trail
                self._trail.clear()
                self._truth_trail.clear()
                align = None
            if step is None or step >= TRAIL_MIN_STEP_M:
                self._trail.append((odom.x, odom.y))
            self._align = align

    def _on_report(self, sample: zenoh.Sample) -> None:
        report = self._decode(str(sample.key_expr), payload_bytes(sample.payload), str(sample.encoding))
        if not isinstance(report, SkillReport):
            return
        with self._lock:
            previous = self._reports.get(report.skill)
            self._reports[report.skill] = (report, time.monotonic())
            if report.final:
                self._steps.pop(report.skill, None)
            self._versions["skills"] += 1
            changed = (previous is None or previous[0].state != report.state or report.final
                       or previous[0].final)
        if changed:
            text = f"{report.state.value}{' (final)' if report.final else ''}"
            if report.detail:
                text += f": {report.detail}"
            self.log(report.skill, "report", report.state.value, text, state=report.state.value)

    def _on_event(self, sample: zenoh.Sample) -> None:
        key = str(sample.key_expr)
        event = self._decode(key, payload_bytes(sample.payload), str(sample.encoding))
        if isinstance(event, Event):
            kind = "sim_event" if event.source == "sim" else "event"
            if isinstance(event.payload, SequenceProgress):
                with self._lock:
                    self._steps[event.source] = event.payload.step
                    self._versions["skills"] += 1
            payload = "" if event.payload is None else _short(event.payload)
            self.log(event.source, kind, event.name, payload)

    def _on_alive(self, sample: zenoh.Sample) -> None:
        skill = self.keys.skill_of(str(sample.key_expr))
        if skill is None:
            return
        with self._lock:
            if sample.kind == zenoh.SampleKind.PUT:
                self._alive.add(skill)
                self._alive_since[skill] = time.monotonic()
                self._dead.pop(skill, None)
            else:
                self._alive.discard(skill)
                self._dead[skill] = time.time()
            self._versions["skills"] += 1
        self.log(skill, "liveliness", "alive" if sample.kind == zenoh.SampleKind.PUT else "dead",
                 "process is live" if sample.kind == zenoh.SampleKind.PUT else "process lost (liveliness token gone)")

    def _poll_status(self) -> None:
        while not self._stop.wait(self.status_period):
            # A status describes its skill at some time after the query went out: a report that
            # arrives later is newer than the status (see skills_view).
            now = time.monotonic()
            try:
                statuses = self.client.list_skills(timeout=STATUS_TIMEOUT_S)
            except (ADError, zenoh.ZError):
                continue  # one bad reply or a closing session: the next round asks again
            odom = self.latest_as(self.keys.sensor("odometry"), Odometry)
            if odom is not None:  # the trail grows with no browser connected too
                self._follow_odometry(odom)
            with self._lock:
                for status in statuses:
                    self._status[status.skill] = status
                    self._status_seen[status.skill] = now
                self._versions["skills"] += 1

    def _decode(self, key: str, payload: bytes, encoding: str) -> Message | object | None:
        try:
            return decode_any(zenoh.ZBytes(payload), zenoh.Encoding(encoding))
        except DecodeError:
            return None

    def log(self, source: str, kind: str, name: str, text: str, *, state: str | None = None) -> None:
        with self._lock:
            self._log_seq += 1
            self._log.append(LogLine(self._log_seq, time.time(), source, kind, name, text, state))
            self._versions["log"] += 1

    # ------------------------------------------------------------------ views (any thread)
    def version(self, topic: str) -> int:
        with self._lock:
            return self._camera_version if topic == "camera" else self._versions.get(topic, 0)

    def latest(self, key: str) -> Message | object | None:
        with self._lock:
            latest = self._latest.get(key)
            if latest is None:
                return None
            payload, encoding = latest.payload, latest.encoding
        return self._decode(key, payload, encoding)

    def latest_as(self, key: str, cls: type[Message]) -> Any:
        value = self.latest(key)
        return value if isinstance(value, cls) else None

    def camera(self) -> tuple[int, CameraImage | None, ObjectCenter | None]:
        version = self.version("camera")
        image = self.latest_as(self.keys.sensor("camera"), CameraImage)
        center = self.latest_as(self.keys.data("object_center", "center"), ObjectCenter)
        return version, image, center

    def status_of(self, skill: str) -> SkillStatus | None:
        with self._lock:
            return self._status.get(skill)

    def skills_view(self) -> dict[str, Any]:
        """Every skill seen: its status, liveness, data objects with rates, and the activation tree."""
        now = time.monotonic()
        with self._lock:
            names = sorted({*self._status, *self._alive, *self._dead})
            statuses = dict(self._status)
            seen = dict(self._status_seen)
            alive, dead = set(self._alive), dict(self._dead)
            alive_since = dict(self._alive_since)
            steps = dict(self._steps)
            reports = dict(self._reports)
            data = {k: (v.rate(now), v.count) for k, v in self._latest.items() if "/data/" in k}
        skills = []
        edges: list[dict[str, str]] = []
        for name in names:
            status = statuses.get(name)
            report, report_arrived = reports.get(name, (None, 0.0))
            if name in dead or (name not in alive and status is not None and now - seen.get(name, 0) > 3.0):
                liveness = "dead"
            elif now - max(seen.get(name, -1e9), alive_since.get(name, -1e9)) > NOT_RESPONDING_S:
                liveness = "not_responding"
            else:
                liveness = "alive"
            state = status.state.value if status is not None else None
            if report is not None and report_arrived > seen.get(name, -1e9):
                state = report.state.value  # newer than the last status answer
            if liveness == "dead":
                state = "dead"
            objects = []
            for out in status.outputs if status is not None else []:
                rate, count = data.get(out.key, (0.0, 0))
                objects.append({"name": out.name, "schema": out.schema_ref, "rate": round(rate, 1), "count": count,
                                "value": _short(self.latest(out.key), 120) if count else ""})
            entry: dict[str, Any] = {"name": name, "liveness": liveness, "state": state,
                                     "dead_since": dead.get(name), "step": steps.get(name)}
            if status is not None:
                entry.update(level=status.level.value, kind=status.kind.value, always_active=status.always_active,
                             activated_by=status.activated_by, params=status.params,
                             params_schema=status.params_schema, children=status.children,
                             actuators=[a.model_dump(mode="json") for a in status.actuators],
                             inputs=[{"name": i.name, "key": i.key} for i in status.inputs], data=objects,
                             steps=status.steps, pid=status.pid)
                if status.state is SkillState.ACTIVE and status.activated_by:
                    edges.append({"from": status.activated_by, "to": name})
                edges.extend({"from": name, "to": child} for child in status.children)
            if report is not None:
                entry["report"] = {"state": report.state.value, "final": report.final, "detail": report.detail,
                                   "progress": report.progress, "error": _finite(report.error)}
            skills.append(entry)
        unique = {(e["from"], e["to"]): e for e in edges}
        return {"skills": skills, "edges": list(unique.values())}

    def actuators_view(self) -> dict[str, Any]:
        with self._lock:
            keys = [k for k in self._latest if k.startswith(f"{self.keys.prefix}/actuators/")]
            fusion_keys = [k for k in self._latest if "/data/fusion_" in k]
        actuators: dict[str, Any] = {}
        for key in sorted(keys):
            state = self.latest_as(key, ActuatorState)
            if state is not None:
                actuators[state.actuator] = state.model_dump(mode="json")
        for key in sorted(fusion_keys):
            decision = self.latest_as(key, FusionDecision)
            if decision is not None:
                actuators.setdefault(decision.actuator, {"actuator": decision.actuator})["fusion"] = {
                    "skill": self.keys.skill_of(key), **decision.model_dump(mode="json")}
        for name, values in actuators.items():
            owner = self.status_of(values["owner"]) if values.get("owner") else None
            for use in owner.actuators if owner is not None else []:
                command = self.latest(use.data_key) if use.actuator == name else None
                if isinstance(command, Message):
                    values["last_command"] = command.model_dump(mode="json")
        return {"actuators": actuators}

    def robot_view(self) -> dict[str, Any]:
        """Top-down: the trail is sampled here, at the view's rate (odometry comes at 100 Hz)."""
        odom = self.latest_as(self.keys.sensor("odometry"), Odometry)
        if odom is not None:
            self._follow_odometry(odom)
        truth = self.latest_as(self.keys.sim_truth(), GroundTruth)
        ranges = self.latest_as(self.keys.sensor("ranges"), RangeScan)
        clock = self.latest_as(self.keys.sim_clock(), SimClock)
        with self._lock:
            if truth is not None:
                last = self._truth_trail[-1] if self._truth_trail else None
                if last is None or math.hypot(truth.robot.x - last[0], truth.robot.y - last[1]) >= TRAIL_MIN_STEP_M:
                    self._truth_trail.append((truth.robot.x, truth.robot.y))
            trail, truth_trail, align = list(self._trail), list(self._truth_trail), self._align
        dx, dy, dtheta = align or (0.0, 0.0, 0.0)
        c, s = math.cos(dtheta), math.sin(dtheta)

        def world(x: float, y: float) -> list[float]:
            return [round(dx + c * x - s * y, 3), round(dy + s * x + c * y, 3)]
        view: dict[str, Any] = {"trail": [world(x, y) for x, y in trail],
                                "truth_trail": [[round(x, 3), round(y, 3)] for x, y in truth_trail],
                                "aligned": align is not None}
        if odom is not None:
            view["odometry"] = {"x": world(odom.x, odom.y)[0], "y": world(odom.x, odom.y)[1],
                                "theta": odom.theta + dtheta, "v": odom.v, "omega": odom.omega}
        if truth is not None:
            view["truth"] = truth.robot.model_dump(mode="json")
            view["objects"] = [o.model_dump(mode="json") for o in truth.objects]
        if ranges is not None:
            view["ranges"] = {"angle_min": ranges.angle_min, "angle_increment": ranges.angle_increment,
                              "max_range": ranges.max_range, "ranges": [round(r, 3) for r in ranges.ranges]}
        if clock is not None:
            view["clock"] = clock.model_dump(mode="json")
        return view

    def learning_view(self) -> dict[str, Any]:
        """Per learning skill: (stamp, mean reinforcement over a window, network size) points."""
        with self._lock:
            series = {name: list(points) for name, points in self._learning.items()}
        curves: dict[str, Any] = {}
        for name, points in series.items():
            step = max(1, len(points) // 300)
            out = []
            window: deque[float] = deque(maxlen=50)
            for i, (stamp, reward, size) in enumerate(points):
                if reward is not None:
                    window.append(reward)
                if i % step == 0 or i == len(points) - 1:
                    mean = sum(window) / len(window) if window else None
                    out.append([round(stamp, 3), None if mean is None else round(mean, 4), size])
            summary = self.latest_as(self.keys.data(name, "network"), NetworkSummary)
            curves[name] = {"points": out, "origin": summary.origin.value if summary is not None else None}
        return {"learning": curves}

    def log_since(self, seq: int) -> list[dict[str, Any]]:
        with self._lock:
            lines = [line for line in self._log if line.seq > seq]
        return [{"seq": ln.seq, "stamp": ln.stamp, "source": ln.source, "kind": ln.kind, "name": ln.name,
                 "text": ln.text, "state": ln.state} for ln in lines]

