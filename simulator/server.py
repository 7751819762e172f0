"""The simulator as the robot's sensor and actuator servers over zenoh (``ad sim``).

Keys (all from ``ad_arch.keys``):

    sensors/<name>                  camera, turret, wheels, odometry, ranges, bumper: each published
                                    at its rate of sim time, and its latest value answers ``get``
    actuators/<base|turret>/cmd     BaseVelocityCommand / TurretVelocityCommand, from the owner only
    actuators/<base|turret>/reflex  the same commands from a reflex (any sender with a live token):
                                    they override the owner's while they keep coming (see actuators.py)
    actuators/<base|turret>/claim   queryable: ActuatorClaim -> ClaimReply
    actuators/<base|turret>/state   ActuatorState (owner, reflex in force, ...), at its rate and on
                                    every change; answers ``get``
    sim/clock                       SimClock (sim time, real-time factor, paused); answers ``get``
    sim/truth                       GroundTruth, for evaluation only; answers ``get``
    sim/events/<name>               Event from source "sim" (payloads: schemas.sim.SIM_EVENT_PAYLOADS)
    sim/ctl/<service>               pause, resume, step, reset, move_object, place_robot, info
    alive/sim                       liveliness token, declared once all of the above is served

Sim time runs on across resets (so skills on ``AD_CLOCK=sim`` never see it go back); the episode
time restarts at 0 and sets the rate schedule, so every episode samples at the same instants.

One loop, run by the caller's thread, owns SimWorld: it steps the physics to the next due output
(or watchdog deadline), renders the camera when it is due, then publishes (in realtime mode, when
the wall clock reaches that time). Everything that arrives — commands, service calls, released
claims — goes through one inbox and is handled in arrival order between iterations. Zenoh's
callbacks only decode, check the sender against the claim book and enqueue; claims, which wait on
a liveliness query, are decided on their own thread.

Zenoh does not keep a put ordered before a later query, even from one session (measured through
a router: a few in a hundred arrive the other way round), so a command put just before a step
request may miss that step. A lockstep trainer that needs reproducible episodes puts its actions
in the step request itself (``SimStepRequest.base`` / ``.turret``).
"""

from __future__ import annotations

import logging
import queue
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Any, Self

import zenoh

from ad_arch.errors import KeyLayoutError, SimRequestRefused, SimulatorAlreadyRunning
from ad_arch.keys import KeyLayout
from ad_arch.wire import decode_query_as, encoding_of, payload_bytes, reply, reply_error
from ad_arch.zenoh_config import ZenohOptions, open_session
from schemas import Message, encode
from schemas.codec import DecodeError
from schemas.control import Event
from schemas.robot import ActuatorClaim, ActuatorState, GroundTruth, SimClock
from schemas.sim import (
    MAX_STEPS_PER_REQUEST,
    SIM_EVENT_PAYLOADS,
    ClaimReleased,
    CommandRejected,
    MoveObjectRequest,
    NoArguments,
    PlaceRobotRequest,
    RejectionCause,
    ReleaseCause,
    Saturation,
    SimInfo,
    SimMode,
    SimResetRequest,
    SimStepReply,
    SimStepRequest,
    WatchdogStop,
)
from simulator import messages
from simulator.actuators import ACTUATORS, ActuatorChannel, ActuatorCommand, ReflexOverride
from simulator.claims import ClaimBook, Released, decide_claim
from simulator.pacing import LoopMeter, WallPacer
from simulator.schedule import RateSchedule, steps_for
from simulator.sensors import SENSORS, SensorSampler
from simulator.settings import SimSettings
from simulator.world import SimWorld
from simulator.worlds import WORLDS

log = logging.getLogger("ad.sim")

SERVICES: dict[str, type[Message]] = {
    "pause": NoArguments,
    "resume": NoArguments,
    "step": SimStepRequest,
    "reset": SimResetRequest,
    "move_object": MoveObjectRequest,
    "place_robot": PlaceRobotRequest,
    "info": NoArguments,
}
_IDLE_WAIT_S = 0.02  # paused or lockstep: how often to look at the wall-clock watchdog and stop flag
_TOKEN_CHECK_TIMEOUT_S = 1.0
_TOKEN_PROPAGATION_S = 1.0  # how long a claim waits for a just-declared token to be seen
_DUPLICATE_PROBE_TIMEOUT_S = 1.0


# ------------------------------------------------------------------ inbox items


@dataclass(frozen=True)
class _ValidCommand:
    """A decoded command from the actuator's owner at arrival; its range is checked on applying."""

    actuator: str
    command: ActuatorCommand


@dataclass(frozen=True)
class _ReflexCommand:
    """A decoded command from a live reflex; its range is checked on applying."""

    actuator: str
    command: ActuatorCommand


@dataclass(frozen=True)
class _Rejection:
    payload: CommandRejected


@dataclass(frozen=True)
class _ServiceCall:
    service: str
    query: zenoh.Query
    request: Message


@dataclass(frozen=True)
class _ClaimChanged:
    """Ownership changed: publish the state; if it was freed, stop it and say why."""

    actuator: str
    released: Released | None = None
    cause: ReleaseCause | None = None
    detail: str = ""


_InboxItem = _ValidCommand | _ReflexCommand | _Rejection | _ServiceCall | _ClaimChanged


class _Inbox:
    def __init__(self) -> None:
        self._items: deque[_InboxItem] = deque()
        self._ready = threading.Condition()

    def put(self, item: _InboxItem) -> None:
        with self._ready:
            self._items.append(item)
            self._ready.notify()

    def drain(self) -> list[_InboxItem]:
        with self._ready:
            items = list(self._items)
            self._items.clear()
            return items

    def wait(self, timeout: float) -> None:
        with self._ready:
            if not self._items:
                self._ready.wait(timeout)


@dataclass(frozen=True)
class _Output:
    key: str
    schema: type[Message]
    sample: Callable[[float], Message]


class SimServer:
    """Serves one SimWorld over zenoh. ``start()`` connects, ``run()`` loops until ``request_stop()``."""

    def __init__(self, settings: SimSettings, options: ZenohOptions) -> None:
        self.settings = settings
        self.options = options
        self.keys = KeyLayout(options.robot)
        self.timestep = settings.world.timestep
        self._world: SimWorld | None = None
        self._paused = settings.start_paused
        self._stop_requested = False
        self._total_steps = 0  # physics steps since the server started
        self._episode_start = 0  # the value of _total_steps at the last reset
        self._schedule = RateSchedule(settings.rates.model_dump(), self.timestep)
        self._pacer = WallPacer()
        self._meter = LoopMeter()
        self._inbox = _Inbox()
        self._claims = ClaimBook(ACTUATORS)
        self._channels = {name: ActuatorChannel(actuator) for name, actuator in ACTUATORS.items()}
        self._claim_queue: queue.Queue[tuple[str, zenoh.Query] | None] = queue.Queue()
        self._claim_thread: threading.Thread | None = None
        self._latest: dict[str, bytes] = {}
        self._event_seq = 0
        self._session: zenoh.Session | None = None
        self._publishers: dict[str, zenoh.Publisher] = {}
        self._declared: list[Any] = []
        self._token: zenoh.LivelinessToken | None = None
        keys = self.keys
        self._sensors = SensorSampler()
        self._outputs: dict[str, _Output] = {
            name: _Output(keys.sensor(name), spec.schema, self._sensor_sample(name)) for name, spec in SENSORS.items()
        }
        self._outputs["clock"] = _Output(keys.sim_clock(), SimClock, self._clock)
        self._outputs["truth"] = _Output(keys.sim_truth(), GroundTruth, lambda t: messages.ground_truth(self.world, t))

    # ------------------------------------------------------------------ time

    @property
    def world(self) -> SimWorld:
        if self._world is None:
            raise RuntimeError("the simulator has not been started; call start() first")
        return self._world

    @property
    def time(self) -> float:
        # Rounded to the nanosecond so that stamps read 0.83, not 0.8300000000000001.
        return round(self._total_steps * self.timestep, 9)

    @property
    def episode_step(self) -> int:
        return self._total_steps - self._episode_start

    def _command_clock(self) -> float:
        return time.monotonic() if self.settings.watchdog_clock == "wall" else self.time

    # ------------------------------------------------------------------ start / stop

    def start(self) -> None:
        """Build the world, declare every key, publish the observation at time 0, then go live."""
        # A world that cannot be built fails here, before anything is served.
        self._world = SimWorld(self.settings.world)
        self._session = session = open_session(self.options)
        try:
            self._refuse_duplicate(session)
            self._declare(session)
            self._claim_thread = threading.Thread(target=self._claim_worker, name="sim-claims", daemon=True)
            self._claim_thread.start()
            self._publish(self._sample(self._schedule.pop_due(0)))
            self._publish_states()
            self._pacer.restart(self.time)
            self._token = session.liveliness().declare_token(self.keys.alive_sim())
        except BaseException:
            self.close()
            raise
        cfg = self.settings.world
        log.info("sim serving world %s (start %s, seed %d) in %s mode%s on robot %r; camera %dx%d",
                 cfg.world, self.world.start, self.world.seed, self.settings.mode.value,
                 " (paused)" if self._paused else "", self.options.robot, cfg.camera_width, cfg.camera_height)

    def _refuse_duplicate(self, session: zenoh.Session) -> None:
        replies = session.liveliness().get(self.keys.alive_sim(), timeout=_DUPLICATE_PROBE_TIMEOUT_S)
        if any(r.ok is not None for r in replies):
            raise SimulatorAlreadyRunning(
                f"a simulator already serves robot {self.options.robot!r} ({self.keys.alive_sim()} is live); "
                "stop it first, or run this one with another --robot / AD_ROBOT")

    def _declare(self, session: zenoh.Session) -> None:
        keys = self.keys
        for name, output in self._outputs.items():
            self._publishers[name] = session.declare_publisher(output.key, encoding=encoding_of(output.schema))
            self._declared.append(session.declare_queryable(output.key, self._latest_replier(name), complete=True))
        for event in SIM_EVENT_PAYLOADS:
            self._publishers[f"event:{event}"] = session.declare_publisher(
                keys.sim_event(event), encoding=encoding_of(Event),
                congestion_control=zenoh.CongestionControl.BLOCK, reliability=zenoh.Reliability.RELIABLE)
        for actuator in ACTUATORS:
            state_key = keys.actuator(actuator, "state")
            self._publishers[f"state:{actuator}"] = session.declare_publisher(
                state_key, encoding=encoding_of(ActuatorState),
                congestion_control=zenoh.CongestionControl.BLOCK, reliability=zenoh.Reliability.RELIABLE)
            self._declared.append(session.declare_queryable(state_key, self._state_replier(actuator), complete=True))
            self._declared.append(session.declare_subscriber(keys.actuator(actuator, "cmd"), self._command_receiver(actuator)))
            self._declared.append(session.declare_subscriber(keys.actuator(actuator, "reflex"),
                                                             self._reflex_receiver(actuator)))
            self._declared.append(session.declare_queryable(
                keys.actuator(actuator, "claim"), self._claim_receiver(actuator), complete=True))
        for service, request_type in SERVICES.items():
            self._declared.append(session.declare_queryable(
                keys.sim_ctl(service), self._service_receiver(service, request_type), complete=True))
        self._declared.append(session.liveliness().declare_subscriber(keys.alive_any(), self._on_liveliness,
                                                                      history=True))

    def request_stop(self) -> None:
        """Ask the loop to end; safe from a signal handler (it only sets a flag)."""
        self._stop_requested = True

    def close(self) -> None:
        """Withdraw the token first (so owners see the robot gone), then everything else."""
        self._stop_requested = True
        if self._token is not None:
            self._token.undeclare()
            self._token = None
        if self._claim_thread is not None:
            self._claim_queue.put(None)
            self._claim_thread.join(timeout=2.0)
            self._claim_thread = None
        for entity in [*reversed(self._declared), *self._publishers.values()]:
            try:
                entity.undeclare()
            except Exception:  # zenoh raises its own error type when the entity is already gone
                log.debug("undeclaring %s failed", entity, exc_info=True)
        self._declared.clear()
        self._publishers.clear()
        if self._session is not None:
            self._session.close()
            self._session = None
        if self._world is not None:
            self._world.close()
            self._world = None

    def __enter__(self) -> Self:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ------------------------------------------------------------------ the loop

    def run(self) -> None:
        """The simulation loop; returns once ``request_stop()`` was called."""
        while not self._stop_requested:
            self._handle_inbox()
            if self._stop_requested:
                break
            if self.settings.mode is not SimMode.LOCKSTEP and not self._paused:
                self._iterate(paced=self.settings.mode is SimMode.REALTIME)
            else:
                self._idle()

    def _idle(self) -> None:
        started = time.monotonic()
        self._inbox.wait(_IDLE_WAIT_S)
        self._meter.waited(time.monotonic() - started)
        self._meter.sample(self.time)
        self._enforce_reflexes()
        self._enforce_watchdog()

    def _iterate(self, *, paced: bool, limit: int | None = None) -> None:
        """Step to the next due output, reflex or watchdog deadline, or ``limit``; sample; publish."""
        self._enforce_reflexes()
        self._enforce_watchdog()
        world = self.world
        current = self.episode_step
        deadlines = (self._schedule.next_due(), self._reflex_deadline(), self._watchdog_deadline(), limit)
        stops = [s for s in deadlines if s is not None]
        # With every output off and no limit, advance in chunks of 10 ms so that commands are seen.
        target = min(stops) if stops else current + steps_for(0.01, self.timestep)
        steps = max(1, target - current)
        world.step(steps)
        self._total_steps += steps
        self._enforce_reflexes()
        self._enforce_watchdog()
        self._update_saturation()
        samples = self._sample(self._schedule.pop_due(self.episode_step))
        if paced:
            self._meter.waited(self._pacer.wait_until(self.time, lambda: self._stop_requested))
        self._publish(samples)
        self._meter.sample(self.time)

    def _handle_inbox(self) -> None:
        for item in self._inbox.drain():
            try:
                if isinstance(item, _ValidCommand):
                    self._apply_command(item)
                elif isinstance(item, _ReflexCommand):
                    self._apply_reflex(item)
                elif isinstance(item, _Rejection):
                    self._emit("command_rejected", item.payload)
                elif isinstance(item, _ServiceCall):
                    self._serve(item)
                else:
                    self._claim_changed(item)
            except Exception:  # a bug in one command must not stop the robot's servers
                log.exception("handling %s failed", type(item).__name__)

    # ------------------------------------------------------------------ sampling and publishing

    def _sample(self, names: list[str]) -> list[tuple[str, Message]]:
        stamp = self.time
        samples: list[tuple[str, Message]] = [(name, self._outputs[name].sample(stamp))
                                              for name in names if name != "actuator_state"]
        if "actuator_state" in names:
            samples.extend((f"state:{a}", self._actuator_state(a)) for a in ACTUATORS)
        return samples

    def _publish(self, samples: list[tuple[str, Message]]) -> None:
        for name, message in samples:
            payload = encode(message)
            self._publishers[name].put(payload)
            self._latest[name] = payload

    def _publish_all(self) -> None:
        self._publish(self._sample([*self._outputs, "actuator_state"]))

    def _publish_states(self, *actuators: str) -> None:
        self._publish([(f"state:{a}", self._actuator_state(a)) for a in (actuators or ACTUATORS)])

    def _sensor_sample(self, name: str) -> Callable[[float], Message]:
        return lambda stamp: self._sensors.sample(self.world, name, stamp)

    def _clock(self, stamp: float) -> SimClock:
        return SimClock(time=stamp, real_time_factor=self._meter.real_time_factor(), paused=self._paused)

    def _emit(self, event: str, payload: Message) -> None:
        self._event_seq += 1
        message = Event(name=event, source="sim", seq=self._event_seq, stamp=self.time, payload=payload)
        self._publishers[f"event:{event}"].put(encode(message))

    def _latest_replier(self, name: str) -> Callable[[zenoh.Query], None]:
        key = self._outputs[name].key

        def on_query(query: zenoh.Query) -> None:
            if payload_bytes(query.payload):
                reply_error(query, "bad_request", f"{key} answers its latest value and takes no payload (got "
                            f"{len(payload_bytes(query.payload))} bytes); send an empty query (`ad get`)")
                return
            latest = self._latest.get(name)
            if latest is None:
                reply_error(query, "no_value", f"{key} is off (its rate is 0) or has not been published yet")
                return
            query.reply(key, latest, encoding=encoding_of(self._outputs[name].schema))
        return on_query

    # ------------------------------------------------------------------ actuators

    def _actuator_state(self, actuator: str) -> ActuatorState:
        channel = self._channels[actuator]
        holder = self._claims.holder(actuator)
        last = channel.last_valid_at
        return ActuatorState(
            actuator=actuator, stamp=self.time, owner=holder.owner if holder else None,
            last_command_age=None if last is None else max(0.0, self._command_clock() - last),
            stopped_by_watchdog=channel.stopped_by_watchdog, saturated=bool(channel.saturated),
            reflex=channel.reflex.sender if channel.reflex is not None else None)

    def _state_replier(self, actuator: str) -> Callable[[zenoh.Query], None]:
        key = self.keys.actuator(actuator, "state")

        def on_query(query: zenoh.Query) -> None:
            if payload_bytes(query.payload):
                reply_error(query, "bad_request", f"{key} takes no payload; send an empty query (`ad get`)")
                return
            reply(query, key, self._actuator_state(actuator))
        return on_query

    def _owner_refusal(self, actuator: str, sender: str) -> CommandRejected | None:
        """Why a decoded command from ``sender`` may not drive ``actuator`` now, or None."""
        holder = self._claims.holder(actuator)
        if holder is None:
            return CommandRejected(actuator=actuator, sender=sender, holder=None, cause=RejectionCause.NOT_CLAIMED,
                                   reason=f"nobody holds {actuator}; claim it on "
                                          f"{self.keys.actuator(actuator, 'claim')} before commanding it")
        if sender != holder.owner:
            return CommandRejected(actuator=actuator, sender=sender, holder=holder.owner,
                                   cause=RejectionCause.NOT_OWNER, reason=(
                f"{actuator} is held by {holder.owner!r}, so the command from {sender or '(no sender)'!r} "
                f"was ignored; set sender to the owner's name, or have {holder.owner!r} release it"))
        return None

    def _command_receiver(self, actuator: str) -> Callable[[zenoh.Sample], None]:
        handler = ACTUATORS[actuator]

        def on_sample(sample: zenoh.Sample) -> None:
            decoded = handler.decode(payload_bytes(sample.payload))
            if decoded.command is None:
                holder = self._claims.holder(actuator)
                self._inbox.put(_Rejection(CommandRejected(
                    actuator=actuator, sender=decoded.sender, holder=holder.owner if holder else None,
                    cause=RejectionCause.INVALID,
                    reason=f"{decoded.problem}; {actuator} keeps its last valid command")))
                return
            # The owner is checked now, in arrival order with claims and releases: an owner's last
            # command sent just before its release is still its own.
            refusal = self._owner_refusal(actuator, decoded.sender)
            self._inbox.put(_ValidCommand(actuator, decoded.command) if refusal is None else _Rejection(refusal))
        return on_sample

    def _reflex_receiver(self, actuator: str) -> Callable[[zenoh.Sample], None]:
        handler = ACTUATORS[actuator]

        def on_sample(sample: zenoh.Sample) -> None:
            decoded = handler.decode(payload_bytes(sample.payload))
            holder = self._claims.holder(actuator)
            if decoded.command is None:
                self._inbox.put(_Rejection(CommandRejected(
                    actuator=actuator, sender=decoded.sender, holder=holder.owner if holder else None,
                    cause=RejectionCause.INVALID,
                    reason=f"reflex command: {decoded.problem}; {actuator} keeps the command in force")))
                return
            if not self._sender_is_live(decoded.sender):
                self._inbox.put(_Rejection(CommandRejected(
                    actuator=actuator, sender=decoded.sender, holder=holder.owner if holder else None,
                    cause=RejectionCause.NOT_LIVE, reason=(
                        f"reflex command from {decoded.sender or '(no sender)'!r}, which has no live token at "
                        f"{self.keys.prefix}/alive/skills/<sender> or alive/clients/<sender>; a reflex names "
                        "itself in `sender` and runs as a skill (ad_arch.reflex.Reflex does both)"))))
                return
            self._inbox.put(_ReflexCommand(actuator, decoded.command))
        return on_sample

    def _sender_is_live(self, sender: str) -> bool:
        try:
            candidates = (self.keys.alive_skill(sender), self.keys.alive_client(sender))
        except KeyLayoutError:
            return False
        return any(self._claims.token_live(key) for key in candidates)

    def _range_refusal(self, item: _ValidCommand) -> CommandRejected | None:
        problem = self._channels[item.actuator].actuator.check_limits(self.world.limits, item.command)
        if problem is None:
            return None
        holder = self._claims.holder(item.actuator)
        return CommandRejected(
            actuator=item.actuator, sender=item.command.sender,
            holder=holder.owner if holder else None, cause=RejectionCause.OUT_OF_RANGE,
            reason=f"{problem}; {item.actuator} keeps its last valid command (see sim/ctl/info for the limits)")

    def _apply_command(self, item: _ValidCommand) -> None:
        """Put a command from the owner in force (kept back while a reflex overrides it), or
        publish why not (beyond the limits)."""
        rejection = self._range_refusal(item)
        if rejection is not None:
            self._emit("command_rejected", rejection)
            return
        channel = self._channels[item.actuator]
        channel.owner_command = item.command
        channel.last_valid_at = self._command_clock()
        if channel.reflex is not None:
            return
        channel.actuator.apply(self.world, item.command)
        if channel.stopped_by_watchdog:
            channel.stopped_by_watchdog = False
            self._publish_states(item.actuator)
        self._update_saturation(item.actuator)

    def _apply_reflex(self, item: _ReflexCommand) -> None:
        """Put a reflex's command in force over the owner's, or publish why not (beyond the limits)."""
        rejection = self._range_refusal(_ValidCommand(item.actuator, item.command))
        if rejection is not None:
            self._emit("command_rejected", rejection.model_copy(
                update={"reason": f"reflex command: {rejection.reason}"}))
            return
        channel = self._channels[item.actuator]
        before = channel.reflex
        channel.reflex = ReflexOverride(item.command.sender, item.command, self._command_clock())
        channel.actuator.apply(self.world, item.command)
        channel.stopped_by_watchdog = False
        if before is None or before.sender != item.command.sender:
            log.info("%s: reflex override by %s", item.actuator, item.command.sender)
            self._publish_states(item.actuator)
        self._update_saturation(item.actuator)

    def _reflex_deadline(self) -> int | None:
        """The episode step at which a sim-time reflex override lapses, if one is in force."""
        if self.settings.watchdog_clock != "sim":
            return None
        deadlines = [self._reflex_lapse_total(c.reflex) - self._episode_start
                     for c in self._channels.values() if c.reflex is not None]
        return min(deadlines) if deadlines else None

    def _reflex_lapse_total(self, override: ReflexOverride) -> int:
        return round(override.received_at / self.timestep) + steps_for(self.settings.reflex_timeout, self.timestep)

    def _enforce_reflexes(self) -> None:
        """End the overrides whose reflex went quiet: the owner's latest command applies again."""
        for name, channel in self._channels.items():
            override = channel.reflex
            if override is None:
                continue
            if self.settings.watchdog_clock == "sim":
                expired = self._total_steps >= self._reflex_lapse_total(override)
            else:
                expired = time.monotonic() - override.received_at >= self.settings.reflex_timeout
            if not expired:
                continue
            channel.reflex = None
            if channel.owner_command is not None and self._claims.holder(name) is not None:
                # The watchdog, enforced next, stops it if the owner itself has gone quiet.
                channel.actuator.apply(self.world, channel.owner_command)
            else:
                channel.actuator.stop(self.world)
            log.info("%s: reflex override by %s ended", name, override.sender)
            self._publish_states(name)
            self._update_saturation(name)

    def _watchdog_deadline(self) -> int | None:
        """The episode step at which the sim-time watchdog stops something, if it will."""
        if self.settings.watchdog_clock != "sim":
            return None
        deadlines = [self._sim_deadline_total(c) - self._episode_start for c in self._channels.values()
                     if c.last_valid_at is not None and c.reflex is None and c.actuator.is_moving(self.world)]
        return min(deadlines) if deadlines else None

    def _sim_deadline_total(self, channel: ActuatorChannel) -> int:
        assert channel.last_valid_at is not None
        return round(channel.last_valid_at / self.timestep) + steps_for(self.settings.watchdog_timeout, self.timestep)

    def _enforce_watchdog(self) -> None:
        timeout = self.settings.watchdog_timeout
        for name, channel in self._channels.items():
            # A reflex in force answers to the reflex timeout, not to the owner's watchdog.
            if channel.last_valid_at is None or channel.reflex is not None or not channel.actuator.is_moving(self.world):
                continue
            if self.settings.watchdog_clock == "sim":
                expired = self._total_steps >= self._sim_deadline_total(channel)
            else:
                expired = time.monotonic() - channel.last_valid_at >= timeout
            if not expired:
                continue
            channel.actuator.stop(self.world)
            channel.stopped_by_watchdog = True
            channel.saturated = frozenset()
            holder = self._claims.holder(name)
            self._emit("watchdog_stop", WatchdogStop(
                actuator=name, owner=holder.owner if holder else None, timeout=timeout,
                last_command_age=self._command_clock() - channel.last_valid_at,
                clock=self.settings.watchdog_clock))
            self._publish_states(name)

    def _update_saturation(self, *actuators: str) -> None:
        for name in actuators or ACTUATORS:
            channel = self._channels[name]
            found = channel.actuator.saturation(self.world)
            axes = frozenset(f.axis for f in found)
            if axes == channel.saturated:
                continue
            for axis in found:
                if axis.axis not in channel.saturated:
                    self._emit("saturation", Saturation(actuator=name, axis=axis.axis, command=axis.command,
                                                        limit=axis.limit, detail=axis.detail))
            channel.saturated = axes
            self._publish_states(name)

    # ------------------------------------------------------------------ claims

    def _claim_receiver(self, actuator: str) -> Callable[[zenoh.Query], None]:
        def on_query(query: zenoh.Query) -> None:
            self._claim_queue.put((actuator, query))
        return on_query

    def _claim_worker(self) -> None:
        while True:
            item = self._claim_queue.get()
            if item is None:
                return
            actuator, query = item
            try:
                self._decide(actuator, query)
            except Exception as exc:  # a bug here must not stop the claim thread
                log.exception("claim of %s failed", actuator)
                reply_error(query, "internal", f"{type(exc).__name__}: {exc}")
            finally:
                query.drop()

    def _decide(self, actuator: str, query: zenoh.Query) -> None:
        key = self.keys.actuator(actuator, "claim")
        try:
            request = decode_query_as(query, ActuatorClaim)
        except DecodeError as exc:
            reply_error(query, "bad_request", f"{key}: {exc}")
            return
        answer, released = decide_claim(self._claims, self.keys, actuator, request, self._token_exists)
        if released is not None:
            self._inbox.put(_ClaimChanged(actuator, released, ReleaseCause.RELEASED, f"released by {request.owner}"))
        elif answer.granted and not request.release:
            self._inbox.put(_ClaimChanged(actuator))
        reply(query, key, answer)

    def _token_exists(self, liveliness_key: str) -> bool:
        # A token declared a few milliseconds ago can be missing from a liveliness query's
        # answer (its declaration is still on its way through the router), so the history
        # subscriber's view counts too, and a short wait lets a fresh token arrive.
        if self._claims.token_live(liveliness_key):
            return True
        assert self._session is not None
        replies = self._session.liveliness().get(liveliness_key, timeout=_TOKEN_CHECK_TIMEOUT_S)
        if any(r.ok is not None for r in replies):
            return True
        return self._claims.wait_for_token(liveliness_key, _TOKEN_PROPAGATION_S)

    def _on_liveliness(self, sample: zenoh.Sample) -> None:
        key = str(sample.key_expr)
        if sample.kind != zenoh.SampleKind.DELETE:
            self._claims.token_seen(key)
            return
        for released in self._claims.token_gone(key):
            self._inbox.put(_ClaimChanged(released.actuator, released, ReleaseCause.OWNER_LOST,
                                          f"the liveliness token {key} of {released.claim.owner!r} disappeared"))

    def _claim_changed(self, item: _ClaimChanged) -> None:
        if item.released is not None and item.cause is not None:
            channel = self._channels[item.actuator]
            channel.actuator.stop(self.world)
            channel.forget_owner()
            if channel.reflex is not None:
                channel.actuator.apply(self.world, channel.reflex.command)
            self._emit("claim_released", ClaimReleased(actuator=item.actuator, owner=item.released.claim.owner,
                                                       cause=item.cause, detail=f"{item.detail}; {item.actuator} stopped"))
        self._publish_states(item.actuator)

    # ------------------------------------------------------------------ services

    def _service_receiver(self, service: str, request_type: type[Message]) -> Callable[[zenoh.Query], None]:
        key = self.keys.sim_ctl(service)
        optional = all(not f.is_required() for f in request_type.model_fields.values())

        def on_query(query: zenoh.Query) -> None:
            try:
                if optional and not payload_bytes(query.payload):
                    request = request_type()
                else:
                    request = decode_query_as(query, request_type)
            except DecodeError as exc:
                reply_error(query, "bad_request", f"{key}: {exc}; see schemas.sim.{request_type.__name__} "
                            "(or `ad schemas export`) for the fields")
                return
            self._inbox.put(_ServiceCall(service, query, request))
        return on_query

    def _serve(self, call: _ServiceCall) -> None:
        key = self.keys.sim_ctl(call.service)
        handlers: dict[str, Callable[[Any], Message]] = {
            "pause": self._pause, "resume": self._resume, "step": self._step, "reset": self._reset,
            "move_object": self._move_object, "place_robot": self._place_robot, "info": lambda _: self.info(),
        }
        try:
            answer = handlers[call.service](call.request)
        except SimRequestRefused as exc:
            reply_error(call.query, exc.code, f"{key}: {exc}")
        except Exception as exc:  # a bug in one request must not stop the robot's servers
            log.exception("service %s failed", call.service)
            reply_error(call.query, "internal", f"{key}: {type(exc).__name__}: {exc}")
        else:
            reply(call.query, key, answer)
        finally:
            call.query.drop()

    def _refuse_in_lockstep(self, service: str) -> None:
        if self.settings.mode is SimMode.LOCKSTEP:
            raise SimRequestRefused("wrong_mode", (
                f"{service} does nothing in lockstep mode, which advances only through "
                f"{self.keys.sim_ctl('step')}; run the simulator with --mode realtime or fast to run freely"))

    def _pause(self, _: NoArguments) -> SimClock:
        self._refuse_in_lockstep("pause")
        self._paused = True
        self._publish(self._sample(["clock"]))
        return self._clock(self.time)

    def _resume(self, _: NoArguments) -> SimClock:
        self._refuse_in_lockstep("resume")
        self._paused = False
        self._pacer.restart(self.time)
        self._meter.restart()
        self._publish(self._sample(["clock"]))
        return self._clock(self.time)

    def _step(self, request: SimStepRequest) -> SimStepReply:
        if self.settings.mode is not SimMode.LOCKSTEP and not self._paused:
            raise SimRequestRefused("wrong_mode", (
                f"the simulator is running freely ({self.settings.mode.value} mode); pause it first "
                f"({self.keys.sim_ctl('pause')}), or run it with --mode lockstep"))
        if request.steps is not None:
            steps = request.steps
        elif request.duration is not None:
            steps = steps_for(request.duration, self.timestep)
        else:
            steps = 1
        if steps > MAX_STEPS_PER_REQUEST:
            raise SimRequestRefused("bad_request", (
                f"duration {request.duration} s is {steps} steps of {self.timestep} s; ask for at most "
                f"{MAX_STEPS_PER_REQUEST} steps per request"))
        self._apply_step_commands(request)
        end = self.episode_step + steps
        while self.episode_step < end:
            if self._stop_requested:
                raise SimRequestRefused("stopping", "the simulator is shutting down")
            self._iterate(paced=False, limit=end)
        if request.publish_all:
            self._publish_all()
        else:
            self._publish(self._sample(["clock"]))
        return SimStepReply(time=self.time, episode_time=self.episode_step * self.timestep, steps=steps)

    def _apply_step_commands(self, request: SimStepRequest) -> None:
        """Both of the request's commands, or (refusing the request with the reason) neither."""
        commands = [_ValidCommand(name, command) for name, command in (("base", request.base), ("turret", request.turret))
                    if command is not None]
        for item in commands:
            refusal = self._owner_refusal(item.actuator, item.command.sender) or self._range_refusal(item)
            if refusal is not None:
                self._emit("command_rejected", refusal)
                raise SimRequestRefused("command_rejected", f"nothing was stepped: {refusal.reason}")
        for item in commands:
            self._apply_command(item)

    def _reset(self, request: SimResetRequest) -> SimInfo:
        world = self.world
        try:
            if request.world is not None and request.world != world.spec.name:
                config = replace(world.config, world=request.world, start=request.start,
                                 seed=world.seed if request.seed is None else request.seed)
                replacement = SimWorld(config)
                world.close()
                self._world = replacement
            else:
                world.reset(request.seed, request.start)
        except ValueError as exc:
            raise SimRequestRefused("bad_request", f"{exc}; the current episode goes on unchanged") from None
        self._episode_start = self._total_steps
        self._schedule.restart()
        for channel in self._channels.values():
            channel.forget()
        self._pacer.restart(self.time)
        self._meter.restart()
        self._publish(self._sample(self._schedule.pop_due(0)))
        self._publish_states()
        return self.info()

    def _move_object(self, request: MoveObjectRequest) -> GroundTruth:
        try:
            self.world.move_object(request.name, request.x, request.y, request.z)
        except ValueError as exc:
            raise SimRequestRefused("bad_request", str(exc)) from None
        return self._publish_truth()

    def _place_robot(self, request: PlaceRobotRequest) -> GroundTruth:
        try:
            self.world.place_robot(request.x, request.y, request.theta)
        except ValueError as exc:
            raise SimRequestRefused("bad_request", str(exc)) from None
        return self._publish_truth()

    def _publish_truth(self) -> GroundTruth:
        truth = messages.ground_truth(self.world, self.time)
        self._publish([("truth", truth)])
        return truth

    def info(self) -> SimInfo:
        world, settings = self.world, self.settings
        return SimInfo(
            world=world.spec.name, worlds=sorted(WORLDS), seed=world.seed, start=world.start,
            starts=list(world.spec.starts), movable_objects=list(world.spec.movable_objects),
            mode=settings.mode, paused=self._paused, time=self.time,
            episode_time=self.episode_step * self.timestep, timestep=self.timestep, rates=settings.rates,
            camera_width=world.config.camera_width, camera_height=world.config.camera_height,
            watchdog_timeout=settings.watchdog_timeout, watchdog_clock=settings.watchdog_clock,
            reflex_timeout=settings.reflex_timeout,
            limits=messages.sim_limits(world), sensors=list(SENSORS), actuators=list(ACTUATORS),
            real_time_factor=self._meter.real_time_factor(), loop_busy_fraction=self._meter.busy_fraction())
