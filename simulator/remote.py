"""A typed client of a running simulator: its services, its actuators and its latest outputs.

    with Client.connect(ZenohOptions.from_env()) as client:
        sim = SimRemote.for_client(client)
        sim.reset(seed=3, start="paper")
        sim.claim("base")
        sim.command_base(0.3, 0.0)
        sim.step(duration=0.5)                 # lockstep mode, or paused
        print(sim.latest("sim/truth", GroundTruth).robot)

Commands go out as plain puts; the claim names the owner and the owner's liveliness token, so
the simulator frees the actuator if this process goes away.
"""

from __future__ import annotations

from typing import TypeVar

import zenoh

from ad_arch.client import Client
from ad_arch.errors import RemoteError, RequestTimeout, SchemaError
from ad_arch.keys import KeyLayout
from ad_arch.wire import decode_any, decode_sample_as, encoding_of, error_of
from schemas import Message, encode
from schemas.codec import DecodeError
from schemas.robot import (
    ActuatorClaim,
    ActuatorState,
    BaseVelocityCommand,
    ClaimReply,
    GroundTruth,
    SimClock,
    TurretVelocityCommand,
)
from schemas.sim import (
    MoveObjectRequest,
    NoArguments,
    PlaceRobotRequest,
    SimInfo,
    SimResetRequest,
    SimStepReply,
    SimStepRequest,
)

M = TypeVar("M", bound=Message)


class SimRemote:
    def __init__(self, session: zenoh.Session, keys: KeyLayout, *, owner: str, liveliness_key: str,
                 timeout: float = 5.0) -> None:
        self.session = session
        self.keys = keys
        self.owner = owner
        self.liveliness_key = liveliness_key
        self.timeout = timeout

    @classmethod
    def for_client(cls, client: Client, *, timeout: float = 5.0) -> SimRemote:
        """Commands and claims in the name of ``client``'s requester, backed by its liveliness token."""
        name = client.requester.name
        token = client.keys.alive_client(name) if client.requester.is_user else client.keys.alive_skill(name)
        return cls(client.session, client.keys, owner=name, liveliness_key=token, timeout=timeout)

    # ------------------------------------------------------------------ queries

    def call(self, key: str, request: Message | None, reply_cls: type[M], *, timeout: float | None = None) -> M:
        """The one answer to ``key``; an error reply raises RemoteError, silence RequestTimeout."""
        wait = self.timeout if timeout is None else timeout
        if request is None:
            answers = self.session.get(key, timeout=wait)
        else:
            answers = self.session.get(key, timeout=wait, payload=encode(request), encoding=encoding_of(type(request)))
        for answer in answers:
            if answer.ok is not None:
                try:
                    return decode_sample_as(answer.ok, reply_cls)
                except DecodeError as exc:
                    raise SchemaError(f"reply on {key} did not decode as {reply_cls.__name__}: {exc}") from exc
            assert answer.err is not None
            err = error_of(answer.err)
            raise RemoteError(key, err.code, err.message)
        raise RequestTimeout(f"nothing answered {key}; is the simulator running on robot {self.keys.robot!r} "
                             f"(`ad sim`, token {self.keys.alive_sim()})?")

    def service(self, name: str, request: Message, reply_cls: type[M], *, timeout: float | None = None) -> M:
        return self.call(self.keys.sim_ctl(name), request, reply_cls, timeout=timeout)

    def pause(self) -> SimClock:
        return self.service("pause", NoArguments(), SimClock)

    def resume(self) -> SimClock:
        return self.service("resume", NoArguments(), SimClock)

    def step(self, steps: int | None = None, *, duration: float | None = None,
             base: tuple[float, float] | None = None, turret: tuple[float, float] | None = None,
             publish_all: bool = False, timeout: float | None = None) -> SimStepReply:
        """Advance (lockstep mode, or paused); ``base=(v, omega)`` and ``turret=(pan_rate, tilt_rate)``
        are applied first, in this process's name: the way to act reproducibly, since a command put
        just before this query may reach the simulator after it."""
        request = SimStepRequest(
            steps=steps, duration=duration, publish_all=publish_all,
            base=None if base is None else BaseVelocityCommand(v=base[0], omega=base[1], sender=self.owner),
            turret=None if turret is None else TurretVelocityCommand(
                pan_rate=turret[0], tilt_rate=turret[1], sender=self.owner))
        return self.service("step", request, SimStepReply, timeout=timeout)

    def reset(self, seed: int | None = None, start: str | None = None, world: str | None = None) -> SimInfo:
        return self.service("reset", SimResetRequest(seed=seed, start=start, world=world), SimInfo)

    def move_object(self, name: str, x: float, y: float, z: float | None = None) -> GroundTruth:
        return self.service("move_object", MoveObjectRequest(name=name, x=x, y=y, z=z), GroundTruth)

    def place_robot(self, x: float, y: float, theta: float) -> GroundTruth:
        return self.service("place_robot", PlaceRobotRequest(x=x, y=y, theta=theta), GroundTruth)

    def info(self) -> SimInfo:
        return self.service("info", NoArguments(), SimInfo)

    def latest(self, ref: str, cls: type[M]) -> M:
        """The latest value of an output: ``sensors/<name>``, ``sim/clock``, ``sim/truth`` or a key."""
        key = self.keys.resolve(ref)
        for answer in self.session.get(key, timeout=self.timeout):
            if answer.ok is not None:
                value = decode_any(answer.ok.payload, answer.ok.encoding)
                if not isinstance(value, cls):
                    raise SchemaError(f"{key} holds {type(value).__name__}, not {cls.__name__}")
                return value
            assert answer.err is not None
            err = error_of(answer.err)
            raise RemoteError(key, err.code, err.message)
        raise RequestTimeout(f"nothing answered {key}")

    # ------------------------------------------------------------------ actuators

    def claim(self, actuator: str) -> ClaimReply:
        return self.call(self.keys.actuator(actuator, "claim"),
                         ActuatorClaim(owner=self.owner, liveliness_key=self.liveliness_key), ClaimReply)

    def release(self, actuator: str) -> ClaimReply:
        return self.call(self.keys.actuator(actuator, "claim"),
                         ActuatorClaim(owner=self.owner, liveliness_key=self.liveliness_key, release=True), ClaimReply)

    def state(self, actuator: str) -> ActuatorState:
        return self.call(self.keys.actuator(actuator, "state"), None, ActuatorState)

    def command_base(self, v: float, omega: float) -> None:
        self.send("base", BaseVelocityCommand(v=v, omega=omega, sender=self.owner))

    def command_turret(self, pan_rate: float, tilt_rate: float) -> None:
        self.send("turret", TurretVelocityCommand(pan_rate=pan_rate, tilt_rate=tilt_rate, sender=self.owner))

    def send(self, actuator: str, command: Message) -> None:
        self.session.put(self.keys.actuator(actuator, "cmd"), encode(command), encoding=encoding_of(type(command)))
