"""The simulator's services on ``sim/ctl/<service>``: pause, resume, step, reset, move_object,
place_robot and info.

A request is decoded on zenoh's thread and served by the simulation loop, in arrival order with
the commands (``ServiceCall`` through the server's inbox); a request that cannot be carried out
gets an error reply with its reason and changes nothing.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING, Any

import zenoh

from ad_arch.errors import SimRequestRefused
from ad_arch.wire import decode_query_as, payload_bytes, reply, reply_error
from schemas import Message
from schemas.codec import DecodeError
from schemas.robot import GroundTruth, SimClock
from schemas.sim import (
    MAX_STEPS_PER_REQUEST,
    MoveObjectRequest,
    NoArguments,
    PlaceRobotRequest,
    SimInfo,
    SimMode,
    SimResetRequest,
    SimStepReply,
    SimStepRequest,
)
from simulator import messages
from simulator.actuators import ACTUATORS, OwnerCommand
from simulator.schedule import steps_for
from simulator.sensors import SENSORS
from simulator.world import SimWorld
from simulator.worlds import WORLDS

if TYPE_CHECKING:
    from simulator.server import SimServer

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


@dataclass(frozen=True)
class ServiceCall:
    service: str
    query: zenoh.Query
    request: Message


class SimServices:
    """Serves the ``sim/ctl`` requests on ``server``'s loop; ``put`` hands a decoded call to it."""

    def __init__(self, server: SimServer, put: Callable[[ServiceCall], None]) -> None:
        self._server = server
        self._put = put

    def receiver(self, service: str) -> Callable[[zenoh.Query], None]:
        """The callback of ``sim/ctl/<service>``: decode, then queue for the loop."""
        request_type = SERVICES[service]
        key = self._server.keys.sim_ctl(service)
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
            self._put(ServiceCall(service, query, request))
        return on_query

    def serve(self, call: ServiceCall) -> None:
        key = self._server.keys.sim_ctl(call.service)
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
        if self._server.settings.mode is SimMode.LOCKSTEP:
            raise SimRequestRefused("wrong_mode", (
                f"{service} does nothing in lockstep mode, which advances only through "
                f"{self._server.keys.sim_ctl('step')}; run the simulator with --mode realtime or fast to run freely"))

    def _pause(self, _: NoArguments) -> SimClock:
        self._refuse_in_lockstep("pause")
        server = self._server
        server.paused = True
        server.publishing.publish(server.publishing.sample(server.world, ["clock"]))
        return server.clock_message(server.timeline.time)

    def _resume(self, _: NoArguments) -> SimClock:
        self._refuse_in_lockstep("resume")
        server = self._server
        server.paused = False
        server.restart_pacing()
        server.publishing.publish(server.publishing.sample(server.world, ["clock"]))
        return server.clock_message(server.timeline.time)

    def _step(self, request: SimStepRequest) -> SimStepReply:
        server, timeline = self._server, self._server.timeline
        if server.settings.mode is not SimMode.LOCKSTEP and not server.paused:
            raise SimRequestRefused("wrong_mode", (
                f"the simulator is running freely ({server.settings.mode.value} mode); pause it first "
                f"({server.keys.sim_ctl('pause')}), or run it with --mode lockstep"))
        if request.steps is not None:
            steps = request.steps
        elif request.duration is not None:
            steps = steps_for(request.duration, timeline.timestep)
        else:
            steps = 1
        if steps > MAX_STEPS_PER_REQUEST:
            raise SimRequestRefused("bad_request", (
                f"duration {request.duration} s is {steps} steps of {timeline.timestep} s; ask for at most "
                f"{MAX_STEPS_PER_REQUEST} steps per request"))
        self._apply_step_commands(request)
        end = timeline.episode_step + steps
        while timeline.episode_step < end:
            if server.stop_requested:
                raise SimRequestRefused("stopping", "the simulator is shutting down")
            server.iterate(paced=False, limit=end)
        if request.publish_all:
            server.publishing.publish_all(server.world)
        else:
            server.publishing.publish(server.publishing.sample(server.world, ["clock"]))
        return SimStepReply(time=timeline.time, episode_time=timeline.episode_time, steps=steps)

    def _apply_step_commands(self, request: SimStepRequest) -> None:
        """Both of the request's commands, or (refusing the request with the reason) neither."""
        commands = [OwnerCommand(name, command)
                    for name, command in (("base", request.base), ("turret", request.turret)) if command is not None]
        refusal = self._server.actuators.apply_together(self._server.world, commands)
        if refusal is not None:
            raise SimRequestRefused("command_rejected", f"nothing was stepped: {refusal.reason}")

    def _reset(self, request: SimResetRequest) -> SimInfo:
        server = self._server
        world = server.world
        try:
            if request.world is not None and request.world != world.spec.name:
                config = replace(world.config, world=request.world, start=request.start,
                                 seed=world.seed if request.seed is None else request.seed)
                server.replace_world(SimWorld(config))
            else:
                world.reset(request.seed, request.start)
        except ValueError as exc:
            raise SimRequestRefused("bad_request", f"{exc}; the current episode goes on unchanged") from None
        server.new_episode()
        return self.info()

    def _move_object(self, request: MoveObjectRequest) -> GroundTruth:
        try:
            self._server.world.move_object(request.name, request.x, request.y, request.z)
        except ValueError as exc:
            raise SimRequestRefused("bad_request", str(exc)) from None
        return self._publish_truth()

    def _place_robot(self, request: PlaceRobotRequest) -> GroundTruth:
        try:
            self._server.world.place_robot(request.x, request.y, request.theta)
        except ValueError as exc:
            raise SimRequestRefused("bad_request", str(exc)) from None
        return self._publish_truth()

    def _publish_truth(self) -> GroundTruth:
        server = self._server
        truth = messages.ground_truth(server.world, server.timeline.time)
        server.publishing.publish([("truth", truth)])
        return truth

    def info(self) -> SimInfo:
        server = self._server
        world, settings, timeline = server.world, server.settings, server.timeline
        return SimInfo(
            world=world.spec.name, worlds=sorted(WORLDS), seed=world.seed, start=world.start,
            starts=list(world.spec.starts), movable_objects=list(world.spec.movable_objects),
            mode=settings.mode, paused=server.paused, time=timeline.time,
            episode_time=timeline.episode_time, timestep=timeline.timestep, rates=settings.rates,
            camera_width=world.config.camera_width, camera_height=world.config.camera_height,
            watchdog_timeout=settings.watchdog_timeout, watchdog_clock=settings.watchdog_clock,
            reflex_timeout=settings.reflex_timeout,
            limits=messages.sim_limits(world), sensors=list(SENSORS), actuators=list(ACTUATORS),
            real_time_factor=server.meter.real_time_factor(), loop_busy_fraction=server.meter.busy_fraction())
