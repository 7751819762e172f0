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
(or watchdog deadline), renders the camera when it is due, then publishes (in realtime mode, a
rendered frame at once, the rest when the wall clock reaches their time). Everything that
arrives — commands, service calls, released claims — goes through one inbox and is handled in
arrival order between iterations. Zenoh's callbacks only decode, check the sender against the
claim book and enqueue; claims, which wait on a liveliness query, are decided on their own thread.

The parts, by concern: ``publishing`` (outputs and their latest values), ``actuators`` (commands,
reflex overrides, watchdog), ``claims`` (ownership), ``services`` (``sim/ctl``), ``inbox``; this
module composes them and owns the loop.

Zenoh does not keep a put ordered before a later query, even from one session (measured through
a router: a few in a hundred arrive the other way round), so a command put just before a step
request may miss that step. A lockstep trainer that needs reproducible episodes puts its actions
in the step request itself (``SimStepRequest.base`` / ``.turret``).
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from typing import Any, Self

import zenoh

from ad_arch.errors import SimulatorAlreadyRunning
from ad_arch.keys import KeyLayout
from ad_arch.provenance import received
from ad_arch.wire import payload_bytes
from ad_arch.zenoh_config import ZenohOptions, open_session
from schemas.provenance import HopEvent
from schemas.robot import SimClock
from schemas.sim import SimInfo, SimMode
from simulator.actuators import ACTUATORS, ActuatorControl, OwnerCommand, ReflexCommand, Rejection
from simulator.claims import ClaimBook, ClaimChanged, ClaimDesk
from simulator.inbox import Inbox, InboxItem
from simulator.latency import LatencyMeter
from simulator.pacing import LoopMeter, WallPacer
from simulator.publishing import SimPublishing
from simulator.schedule import RateSchedule, steps_for
from simulator.sensors import SENSORS
from simulator.services import SERVICES, ServiceCall, SimServices
from simulator.settings import SimSettings
from simulator.timeline import Timeline
from simulator.world import SimWorld

__all__ = ["SENSORS", "SERVICES", "SimServer"]

log = logging.getLogger("ad.sim")

_IDLE_WAIT_S = 0.02  # paused or lockstep: how often to look at the wall-clock watchdog and stop flag
_DUPLICATE_PROBE_TIMEOUT_S = 1.0
_LATENCY_PERIOD_S = 1.0  # sim/latency, in wall time, while commands with a provenance take effect


def sent_at(sample: zenoh.Sample) -> float | None:
    """When a command was sent (wall time, s): its zenoh timestamp, the sender's or else the first router's."""
    stamp = sample.timestamp
    return stamp.get_time().timestamp() if stamp is not None else None


class SimServer:
    """Serves one SimWorld over zenoh. ``start()`` connects, ``run()`` loops until ``request_stop()``."""

    def __init__(self, settings: SimSettings, options: ZenohOptions) -> None:
        self.settings = settings
        self.options = options
        self.keys = KeyLayout(options.robot)
        self.timeline = Timeline(settings.world.timestep)
        self.paused = settings.start_paused
        self.pacer = WallPacer()
        self.meter = LoopMeter()
        self._world: SimWorld | None = None
        self._stop_requested = False
        self._schedule = RateSchedule(settings.rates.model_dump(), self.timeline.timestep)
        self._inbox = Inbox()
        claims = ClaimBook(ACTUATORS)
        self._claims = ClaimDesk(claims, self.keys, self._inbox.put)
        self.latency = LatencyMeter()
        self.publishing = SimPublishing(self.keys, self.timeline, self.clock_message,
                                        lambda actuator: self.actuators.state(actuator), self.latency.report)
        self.actuators = ActuatorControl(settings, self.keys, claims, self.timeline,
                                         self.publishing.emit, self.publishing.publish_states)
        self._services = SimServices(self, self._inbox.put)
        self._latency_due = 0.0
        self._latency_new = False
        self._session: zenoh.Session | None = None
        self._declared: list[Any] = []
        self._token: zenoh.LivelinessToken | None = None

    # ------------------------------------------------------------------ state

    @property
    def world(self) -> SimWorld:
        if self._world is None:
            raise RuntimeError("the simulator has not been started; call start() first")
        return self._world

    @property
    def time(self) -> float:
        return self.timeline.time

    @property
    def episode_step(self) -> int:
        return self.timeline.episode_step

    @property
    def stop_requested(self) -> bool:
        return self._stop_requested

    def clock_message(self, stamp: float) -> SimClock:
        return SimClock(time=stamp, real_time_factor=self.meter.real_time_factor(), paused=self.paused)

    def replace_world(self, world: SimWorld) -> None:
        """Serve ``world`` from now on (a reset to another world); the old one is closed."""
        self.world.close()
        self._world = world

    def restart_pacing(self) -> None:
        self.pacer.restart(self.time)
        self.meter.restart()

    def new_episode(self) -> None:
        """After a reset of the world: the schedule and commands start over, the observation is published."""
        self.timeline.new_episode()
        self._schedule.restart()
        self.actuators.forget()
        self.restart_pacing()
        self.publishing.publish(self.publishing.sample(self.world, self._schedule.pop_due(0)))
        self.publishing.publish_states()

    def info(self) -> SimInfo:
        """What ``sim/ctl/info`` answers."""
        return self._services.info()

    # ------------------------------------------------------------------ start / stop

    def start(self) -> None:
        """Build the world, declare every key, publish the observation at time 0, then go live."""
        # A world that cannot be built fails here, before anything is served.
        self._world = SimWorld(self.settings.world)
        self._session = session = open_session(self.options)
        try:
            self._refuse_duplicate(session)
            self._declare(session)
            self._claims.start(session)
            self.publishing.publish(self.publishing.sample(self.world, self._schedule.pop_due(0)))
            self.publishing.publish_states()
            self.pacer.restart(self.time)
            self._token = session.liveliness().declare_token(self.keys.alive_sim())
        except BaseException:
            self.close()
            raise
        cfg = self.settings.world
        log.info("sim serving world %s (start %s, seed %d) in %s mode%s on robot %r; camera %dx%d",
                 cfg.world, self.world.start, self.world.seed, self.settings.mode.value,
                 " (paused)" if self.paused else "", self.options.robot, cfg.camera_width, cfg.camera_height)

    def _refuse_duplicate(self, session: zenoh.Session) -> None:
        replies = session.liveliness().get(self.keys.alive_sim(), timeout=_DUPLICATE_PROBE_TIMEOUT_S)
        if any(r.ok is not None for r in replies):
            raise SimulatorAlreadyRunning(
                f"a simulator already serves robot {self.options.robot!r} ({self.keys.alive_sim()} is live); "
                "stop it first, or run this one with another --robot / AD_ROBOT")

    def _declare(self, session: zenoh.Session) -> None:
        keys = self.keys
        self.publishing.declare(session)
        for actuator in ACTUATORS:
            self._declared.append(session.declare_subscriber(
                keys.actuator(actuator, "cmd"), self._command_receiver(actuator)))
            self._declared.append(session.declare_subscriber(
                keys.actuator(actuator, "reflex"), self._receiver(actuator, self.actuators.receive_reflex)))
            self._declared.append(session.declare_queryable(
                keys.actuator(actuator, "claim"), self._claims.receiver(actuator), complete=True))
        for service in SERVICES:
            self._declared.append(session.declare_queryable(
                keys.sim_ctl(service), self._services.receiver(service), complete=True))
        self._declared.append(session.liveliness().declare_subscriber(keys.alive_any(), self._claims.on_liveliness,
                                                                      history=True))

    def _receiver(self, actuator: str,
                  decide: Callable[[str, bytes, float | None], InboxItem]) -> Callable[[zenoh.Sample], None]:
        """A subscriber callback: the payload decided at arrival (with its age), into the inbox."""
        def on_sample(sample: zenoh.Sample) -> None:
            self._inbox.put(decide(actuator, payload_bytes(sample.payload), sent_at(sample)))
        return on_sample

    def _command_receiver(self, actuator: str) -> Callable[[zenoh.Sample], None]:
        """The owner's commands: decided at arrival with their provenance, into the inbox."""
        key = self.keys.actuator(actuator, "cmd")

        def on_sample(sample: zenoh.Sample) -> None:
            payload = payload_bytes(sample.payload)
            provenance = received(sample, key, "sim")
            self._inbox.put(self.actuators.receive_command(actuator, payload, provenance, sent_at(sample)))
        return on_sample

    def request_stop(self) -> None:
        """Ask the loop to end; safe from a signal handler (it only sets a flag)."""
        self._stop_requested = True

    def close(self) -> None:
        """Withdraw the token first (so owners see the robot gone), then everything else."""
        self._stop_requested = True
        if self._token is not None:
            self._token.undeclare()
            self._token = None
        self._claims.close()
        for entity in reversed(self._declared):
            try:
                entity.undeclare()
            except Exception:  # zenoh raises its own error type when the entity is already gone
                log.debug("undeclaring %s failed", entity, exc_info=True)
        self._declared.clear()
        self.publishing.undeclare()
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
            if self.settings.mode is not SimMode.LOCKSTEP and not self.paused:
                self.iterate(paced=self.settings.mode is SimMode.REALTIME)
            else:
                self._idle()

    def _idle(self) -> None:
        started = time.monotonic()
        self._inbox.wait(_IDLE_WAIT_S)
        self.meter.waited(time.monotonic() - started)
        self.meter.sample(self.time)
        self.actuators.enforce_reflexes(self.world)
        self.actuators.enforce_watchdog(self.world)

    def iterate(self, *, paced: bool, limit: int | None = None) -> None:
        """Step to the next due output, reflex or watchdog deadline, or ``limit``; sample; publish."""
        actuators, world = self.actuators, self.world
        actuators.enforce_reflexes(world)
        actuators.enforce_watchdog(world)
        current = self.episode_step
        deadlines = (self._schedule.next_due(), actuators.reflex_deadline(), actuators.watchdog_deadline(world), limit)
        stops = [s for s in deadlines if s is not None]
        # With every output off and no limit, advance in chunks of 10 ms so that commands are seen.
        target = min(stops) if stops else current + steps_for(0.01, self.timeline.timestep)
        steps = max(1, target - current)
        world.step(steps)
        self.timeline.advance(steps)
        actuators.enforce_reflexes(world)
        actuators.enforce_watchdog(world)
        actuators.update_saturation(world)
        samples = self.publishing.sample(world, self._schedule.pop_due(self.episode_step))
        if paced:
            # A frame goes out as soon as it is rendered: what it shows is fixed, and holding it until
            # its sim time on the wall clock only delayed its readers (docs/latency.md). The rest waits.
            frames, samples = self.publishing.split_rendered(samples)
            self.publishing.publish(frames)
            self.meter.waited(self.pacer.wait_until(self.time, lambda: self._stop_requested,
                                                    self._wait_applying_commands))
        self.publishing.publish(samples)
        self.meter.sample(self.time)

    def _wait_applying_commands(self, seconds: float) -> None:
        """The pacer's sleep: a command that arrives meanwhile takes effect at once (the physics
        stand at the time being published), not after the wait (docs/latency.md)."""
        for item in self._inbox.wait_for_commands(seconds):
            self._handle(item)

    def _publish_latency(self) -> None:
        now = time.monotonic()
        if self._latency_new and now >= self._latency_due:
            self._latency_due, self._latency_new = now + _LATENCY_PERIOD_S, False
            self.publishing.publish_latency(self.latency.report())

    def _handle_inbox(self) -> None:
        self._publish_latency()
        for item in self._inbox.drain():
            self._handle(item)

    def _handle(self, item: InboxItem) -> None:
        try:
            if isinstance(item, OwnerCommand):
                if self.actuators.apply_command(self.world, item) and item.provenance is not None:
                    self.latency.record(item.actuator,
                                        item.provenance.with_hop("sim", HopEvent.APPLIED, time.time()))
                    self._latency_new = True
            elif isinstance(item, ReflexCommand):
                self.actuators.apply_reflex(self.world, item)
            elif isinstance(item, Rejection):
                self.publishing.emit("command_rejected", item.payload)
            elif isinstance(item, ServiceCall):
                self._services.serve(item)
            elif isinstance(item, ClaimChanged):
                self.actuators.claim_changed(self.world, item)
        except Exception:  # a bug in one command must not stop the robot's servers
            log.exception("handling %s failed", type(item).__name__)
