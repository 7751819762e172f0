"""The real pipeline, driven one control period at a time through the simulator's lockstep mode.

Processes: the simulator (``--mode lockstep``, its sensors at the control rate), long-term
memory, and the skills, each its own ``ad run``. A step is one ``sim/ctl/step`` of one control
period: at its end the simulator publishes the camera frame and the turret's encoders, the
frame goes through object_center to watch, the encoders to orientation, and each skill puts its
command on the actuator (or in its data object, under approach) and publishes its ``learning``
record. The step returns once every record for that instant and the command each record names
have arrived here, and the simulator's actuator state says a command of that instant is in
force (zenoh orders samples per publisher only: a command can reach the simulator after a
later step request, and a record can overtake its command). No sleeps; as fast as the
processes go.

approach is rate-driven on sim time (``AD_CLOCK=sim``): it combines its children's commands as
they arrive and at each clock sample; a step waits for its status, not for its commands to be
in force, so an approach in lockstep is not exactly repeatable (watch and orientation cycles
are: the same as ``InProcessPipeline``'s, bit for bit).
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections.abc import Callable, Mapping
from typing import Any, Protocol, cast

import zenoh

from ad_arch.client import ActivationHandle, Client
from ad_arch.errors import ADError, ConfigError
from ad_arch.learning.messages import LearningStep
from ad_arch.skill import Params
from ad_arch.wire import subscribe_typed
from experiments.training.cycles import CycleError
from experiments.training.pipeline import DEFAULT_CONTROL_HZ, Tick
from schemas import Message
from schemas.codec import DecodeError
from schemas.control import SkillReport
from schemas.robot import BaseVelocityCommand, GroundTruth, Odometry, TurretVelocityCommand
from schemas.sim import SimInfo, SimMode
from schemas.vision import ApproachStatus, ObjectCenter
from simulator.remote import SimRemote

log = logging.getLogger("ad.training")
STEP_WAIT_S = 10.0  # longest wait for the records of one step: far more than a step takes
# Data objects are never dropped (docs/delivery.md), but on a loaded machine one can be late:
# after this long, ask for the latest value instead.
RECOVER_AFTER_S = 0.5
STAMP_TOLERANCE_S = 1e-6
LOCKSTEP_RATES = ("camera", "turret", "odometry", "bumper", "truth")
# What each activated skill publishes for every frame (its children included).
EXPECTED: dict[str, tuple[str, ...]] = {
    "watch": ("watch/learning", "object_center/center"),
    "orientation": ("orientation/learning",),
    "approach": ("approach/status", "watch/learning", "orientation/learning", "object_center/center"),
}
# The command each learning skill sends for its record, when it holds the actuator itself.
COMMANDS: dict[str, tuple[str, type[Message], tuple[str, ...]]] = {
    "watch": ("turret", TurretVelocityCommand, ("pan_rate", "tilt_rate")),
    "orientation": ("base", BaseVelocityCommand, ("omega",)),
}
RATE_DRIVEN = ("approach",)
# Actuators whose command of each instant a step waits to be in force; approach's combined
# commands are not waited for (it combines at its own ticks: its runs are not exactly repeatable).
OWNED: dict[str, tuple[str, ...]] = {"watch": ("turret",), "orientation": ("base",)}
STREAMS: dict[str, type[Message]] = {
    "watch/learning": LearningStep,
    "orientation/learning": LearningStep,
    "object_center/center": ObjectCenter,
    "approach/status": ApproachStatus,
    "sensors/odometry": Odometry,
    "sim/truth": GroundTruth,
}


class _Stamped(Protocol):
    stamp: float


def _stamp(message: Message) -> float:
    """The message's stamp, rounded to the microsecond: the key its instant is found by."""
    return round(float(cast(_Stamped, message).stamp), 6)


def _log_rejected(what: str) -> Callable[[str, DecodeError], None]:
    """Every bad sample is logged: in a training run each one costs a step its record."""
    def on_error(key: str, exc: DecodeError) -> None:
        log.warning("%s on %s rejected: %s", what, key, exc)
    return on_error


def lockstep_simulator_flags(control_hz: float = DEFAULT_CONTROL_HZ) -> list[str]:
    """Simulator flags for training: lockstep, the sensors the skills use at the control rate."""
    rate = f"{control_hz:g}"
    flags = ["--mode", "lockstep"]
    for output in (*LOCKSTEP_RATES, "clock"):
        flags += [f"--{output.replace('_', '-')}-hz", rate]
    for output in ("wheels", "ranges", "actuator_state"):
        flags += [f"--{output.replace('_', '-')}-hz", "0"]
    return flags


def check_lockstep(info: SimInfo, control_hz: float) -> None:
    """Refuse a simulator that cannot give one sample of each sensor per step."""
    if info.mode is not SimMode.LOCKSTEP:
        raise ConfigError(f"the simulator runs in {info.mode.value} mode; training drives it step by step: restart it "
                          f"with {' '.join(lockstep_simulator_flags(control_hz))}")
    rates = info.rates.model_dump()
    wrong = {name: rates[name] for name in LOCKSTEP_RATES if not math.isclose(rates[name], control_hz)}
    if wrong:
        raise ConfigError(f"the simulator's rates {wrong} Hz must equal the control rate {control_hz:g} Hz, so that "
                          f"every step ends with one sample of each; restart it with "
                          f"{' '.join(lockstep_simulator_flags(control_hz))}")


class LockstepPipeline:
    """Drives a running system (simulator in lockstep mode, memory, skills) from this client."""

    def __init__(self, client: Client, *, control_hz: float = DEFAULT_CONTROL_HZ) -> None:
        self.client = client
        self.sim = SimRemote.for_client(client, timeout=STEP_WAIT_S)
        info = self.sim.info()
        check_lockstep(info, control_hz)
        self._period = 1.0 / control_hz
        self._changed = threading.Condition()
        self._received: dict[str, dict[float, Message]] = {ref: {} for ref in STREAMS}
        self._handles: dict[str, ActivationHandle] = {}
        self._finished: dict[str, SkillReport] = {}
        self._now = info.time
        self.recovered = 0  # samples late (or lost) on the way and taken from their data object
        self._expect_rate_driven = True
        self._commands: dict[str, list[Message]] = {actuator: [] for actuator, _, _ in COMMANDS.values()}
        # A bad sample is logged and dropped here; its record is then missing and recovered by query.
        self._subscribers: list[zenoh.Subscriber[None]] = [
            subscribe_typed(client.session, client.keys.resolve(ref), schema, self._receiver(ref),
                            on_error=_log_rejected(f"{ref} sample"))
            for ref, schema in STREAMS.items()]
        self._subscribers += [
            subscribe_typed(client.session, client.keys.actuator(actuator, "cmd"), schema,
                            self._command_receiver(actuator), on_error=_log_rejected(f"{actuator} command"))
            for actuator, schema, _ in COMMANDS.values()]

    @property
    def period(self) -> float:
        return self._period

    def _receiver(self, ref: str) -> Callable[[str, Message], None]:
        def on_message(key: str, message: Message) -> None:
            with self._changed:
                self._received[ref][_stamp(message)] = message
                self._changed.notify_all()
        return on_message

    def _command_receiver(self, actuator: str) -> Callable[[str, Message], None]:
        def on_command(key: str, command: Message) -> None:
            with self._changed:
                self._commands[actuator].append(command)
                self._changed.notify_all()
        return on_command

    def _on_final(self, skill: str) -> Callable[[SkillReport], None]:
        def on_final(report: SkillReport) -> None:
            with self._changed:
                self._finished[skill] = report
                self._changed.notify_all()
        return on_final

    def reset(self, seed: int, start: str) -> None:
        # Sim time does not move at a reset: the episode's first samples share the stamp of the
        # last step's, which must not be taken for them.
        with self._changed:
            for stream in self._received.values():
                stream.clear()
            for commands in self._commands.values():
                commands.clear()
        info = self.sim.reset(seed=seed, start=start)
        self._now = info.time

    def activate(self, skill: str, params: Params | Mapping[str, Any]) -> None:
        with self._changed:
            self._finished.pop(skill, None)
        self._handles[skill] = self.client.activate(skill, params, timeout=STEP_WAIT_S, on_final=self._on_final(skill))

    def deactivate(self, skill: str) -> SkillReport:
        handle = self._handles.pop(skill, None)
        if handle is None:
            if skill in self._finished:
                return self._finished[skill]
            raise CycleError(f"{skill} was not activated by this run")
        try:
            return handle.deactivate(timeout=STEP_WAIT_S, reason="end of the cycle")
        finally:
            handle.close()

    def step(self) -> Tick:
        with self._changed:
            already = set(self._finished)
            for commands in self._commands.values():
                commands.clear()
        reply = self.sim.step(duration=self._period)
        self._now = reply.time
        return self._wait(already)

    def settle(self) -> Tick:
        """As ``Pipeline.settle``; approach, rate-driven, may only tick at the next clock sample."""
        with self._changed:
            already = {skill for skill in self._finished if skill not in self._handles}
        return self._wait(already, settling=True)

    def _wait(self, already: set[str], *, settling: bool = False) -> Tick:
        """The tick at ``_now`` once every record of it has arrived (or its skill has ended)."""
        stamp = round(self._now, 6)
        started = time.monotonic()
        self._expect_rate_driven = not settling
        # After a reset sim time stands still: an earlier activation's last value can carry this
        # very stamp, so only a step's values (a new instant) are taken from the data objects.
        recovered = settling
        while missing := self._await(stamp, started + (STEP_WAIT_S if recovered else RECOVER_AFTER_S)):
            if recovered:
                raise CycleError(f"no {', '.join(missing)} for t={self._now:.3f} s within {STEP_WAIT_S:g} s; "
                                 f"check the skills' logs (`ad status SKILL`) and the simulator's rates")
            self._recover(missing, stamp)
            recovered = True
        self._await_applied(started + STEP_WAIT_S)
        with self._changed:
            tick = self._tick(self._now, stamp, {k: v for k, v in self._finished.items() if k not in already})
            for stream in self._received.values():
                for old in [s for s in stream if s < stamp - 10 * self._period]:
                    del stream[old]
        for skill in tick.finished:
            handle = self._handles.pop(skill, None)
            if handle is not None:
                handle.close()
        return tick

    def _await_applied(self, until: float) -> None:
        """Wait until the simulator has applied a command of this instant on every actuator a
        running skill of ours commands. zenoh orders samples per publisher only, so a command
        seen here may still reach the simulator after the next step request."""
        if any(skill in RATE_DRIVEN for skill in self._running()):
            return  # watch and orientation under approach: their commands go through it
        actuators = {actuator for skill in self._running() for actuator in OWNED.get(skill, ())}
        for actuator in sorted(actuators):
            while (age := self.sim.state(actuator).last_command_age) is None or age > 0.0:
                if time.monotonic() > until:
                    raise CycleError(f"the simulator did not apply a {actuator} command at t={self._now:.3f} s "
                                     f"(last command {age} s old)")

    def _await(self, stamp: float, until: float) -> list[str]:
        """Wait until every record of ``stamp`` is in, or ``until``; what is still missing."""
        with self._changed:
            while (missing := self._missing(stamp)) and time.monotonic() < until:
                self._changed.wait(until - time.monotonic())
            return missing

    def _recover(self, missing: list[str], stamp: float) -> None:
        """Ask for the latest value of each missing stream; a sample late on the way is there."""
        for ref in missing:
            try:
                value = self.client.get(ref, timeout=1.0)
            except ADError:
                continue
            if isinstance(value, STREAMS[ref]) and _stamp(value) == stamp:
                log.warning("the %s sample of t=%.3f s was not here within %g s; took it from the data object",
                            ref, self._now, RECOVER_AFTER_S)
                self.recovered += 1
                with self._changed:
                    self._received[ref][stamp] = value

    def _running(self) -> list[str]:
        """Our activations still running whose outputs this step waits for."""
        return [skill for skill in self._handles if skill not in self._finished
                and (self._expect_rate_driven or skill not in RATE_DRIVEN)]

    def _missing(self, stamp: float) -> list[str]:
        needed = {"sim/truth", "sensors/odometry"}
        for skill in self._running():
            needed.update(EXPECTED.get(skill, ()))
        if not self._expect_rate_driven:
            needed.discard("approach/status")
        missing = [ref for ref in needed if self._at(ref, stamp) is None]
        for skill, (actuator, _, channels) in COMMANDS.items():
            record = self._at(f"{skill}/learning", stamp) if skill in self._handles else None
            if record is not None and skill not in self._finished and not any(
                    [float(getattr(c, channel)) for channel in channels] == record.action
                    for c in self._commands[actuator]):
                missing.append(f"actuators/{actuator}/cmd")
        return sorted(missing)

    def _at(self, ref: str, stamp: float) -> Any:
        stream = self._received[ref]
        if ref == "approach/status":  # rate-driven: its latest tick at or after the frame
            later = [s for s in stream if s >= stamp - STAMP_TOLERANCE_S]
            return stream[max(later)] if later else None
        return stream.get(stamp)

    def _tick(self, time_: float, stamp: float, finished: dict[str, SkillReport]) -> Tick:
        learning = {ref.split("/")[0]: self._at(ref, stamp) for ref in ("watch/learning", "orientation/learning")}
        return Tick(time=time_, learning={k: v for k, v in learning.items() if v is not None},
                    center=self._at("object_center/center", stamp), approach=self._at("approach/status", stamp),
                    truth=self._at("sim/truth", stamp), odometry=self._at("sensors/odometry", stamp),
                    finished=finished)

    def close(self) -> None:
        for skill in list(self._handles):
            try:
                self.deactivate(skill)
            except ADError as exc:  # the system may be going down already; nothing else to release
                log.warning("could not deactivate %s: %s", skill, exc)
        for subscriber in self._subscribers:
            subscriber.undeclare()
