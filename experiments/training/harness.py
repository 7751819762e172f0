"""The skills' own classes and step() code, run in this process against a SimWorld.

The same route as the processes in the simulator's lockstep mode, without zenoh in between:
each step advances the physics by one control period, samples the sensors at its end (the
messages the simulator server would publish, from ``simulator.messages``), steps every
input-driven skill whose trigger got a new value (camera -> object_center -> watch;
turret -> orientation), then every rate-driven skill once (a complex skill combines its
children's commands with the framework's own ``Combiner``, also on each child command when its
rule's timing says so), and applies the commands for the next period. As the server does, a
skill just activated steps once on the latest value of its trigger (a sensor answers with its
sample of the reset), and a rate-driven one at once. Long-term memory is the real memory
server, on a zenoh session private to this process. Hooks get the framework services they use (``now``, ``report``, ``emit``, ``succeed``,
``fail``, ``activate``, ``deactivate``); asking for another skill's status or events is refused.

For the benchmark's speed and its proportional controllers (which are not registered skills):
the lockstep pipeline gives the same watch and orientation cycles, bit for bit
(tests/test_approach.py checks it).
"""

from __future__ import annotations

import json
import tempfile
import uuid
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import zenoh

from schemas import Message
from schemas.control import Requester, SkillReport, SkillState
from schemas.robot import BaseVelocityCommand, TurretVelocityCommand
from schemas.vision import ApproachStatus, ObjectCenter
from simulator import messages
from simulator.schedule import steps_for
from simulator.world import SimConfig, SimWorld

from ad_arch.composition import Combiner, ComplexSkill
from ad_arch.errors import ActuatorUnavailable, SkillContractError
from ad_arch.keys import KeyLayout
from ad_arch.learning.messages import LearningStep
from ad_arch.host import bind, release
from ad_arch.memory import MemoryClient, MemoryServer, MemoryStore
from ad_arch.registry import skill_class
from ad_arch.skill import Outcome, Params, Skill
from experiments.training.pipeline import DEFAULT_CONTROL_HZ, Tick

SENSORS = ("camera", "turret", "odometry", "bumper", "ranges", "wheels")


class _WorldClock:
    def __init__(self, world: SimWorld) -> None:
        self._world = world

    def now(self) -> float:
        return self._world.time


class _ChildHandle:
    def __init__(self, pipeline: InProcessPipeline, skill: str) -> None:
        self._pipeline, self.skill = pipeline, skill

    def deactivate(self, *, timeout: float = 2.0, reason: str = "") -> SkillReport:
        return self._pipeline.deactivate(self.skill)


class _HarnessServer:
    """The part of SkillServer a skill's hooks reach through ``Skill._running()``."""

    def __init__(self, pipeline: InProcessPipeline, skill: Skill) -> None:
        self._pipeline = pipeline
        self.skill = skill
        self.name = skill.name
        self.session = pipeline.session
        self.keys = pipeline.keys
        self.clock = _WorldClock(pipeline.world)
        self.now = self.clock.now
        self.activation_id: str | None = "in-process"
        self.requester = Requester(name=skill.name, level=skill.level)
        self.pending_finish: Outcome | None = None
        self.reports: list[SkillReport] = []
        self.events: list[tuple[str, Message | None]] = []

    def publish_report(self, *, progress: float | None = None, error: float | None = None,
                       detail: str = "", final: bool = False, state: SkillState = SkillState.ACTIVE) -> SkillReport:
        report = SkillReport(skill=self.name, activation_id=None, seq=len(self.reports) + 1, stamp=self.clock.now(),
                             state=state, final=final, progress=progress, error=error, detail=detail)
        self.reports.append(report)
        return report

    def emit(self, event: str, payload: Message | None = None) -> None:
        declared = type(self.skill).events
        if event not in declared:
            raise SkillContractError(f"{self.name} emitted undeclared event {event!r}; declared: {sorted(declared)}")
        self.events.append((event, payload))

    def request_finish(self, outcome: Outcome) -> None:
        if self.pending_finish is None:
            self.pending_finish = outcome

    def activate_child(self, skill: str, params: Message | Mapping[str, Any] | None, *,
                       timeout: float) -> _ChildHandle:
        self._pipeline._activate(skill, params, parent=self.name)
        return _ChildHandle(self._pipeline, skill)

    def deactivate_child(self, skill: str) -> None:
        self._pipeline.deactivate(skill)

    def _unsupported(self, what: str) -> SkillContractError:
        return SkillContractError(f"{self.name} called {what}, which the in-process harness does not provide; "
                                  "run it through processes (experiments.training.lockstep)")

    def status_of(self, skill: str) -> Any:
        raise self._unsupported(f"skill_status({skill!r})")

    def listen_events(self, skill: str, event: str, callback: Any) -> None:
        raise self._unsupported(f"listen({skill!r}, {event!r})")

    def unlisten_all(self) -> None:
        pass

    def memory_for(self, skill: Skill) -> MemoryClient:
        return MemoryClient(self.session, self.keys, writer=skill.name)


@dataclass
class _Active:
    skill: Skill
    server: _HarnessServer
    parent: str | None
    children: list[str] = field(default_factory=list)
    combiners: dict[str, Combiner] = field(default_factory=dict)
    stepped_on: set[str] = field(default_factory=set)


def _private_session() -> zenoh.Session:
    config = zenoh.Config()
    for key, value in (("mode", "peer"), ("scouting/multicast/enabled", False),
                       ("listen/endpoints", []), ("connect/endpoints", [])):
        config.insert_json5(key, json.dumps(value))
    return zenoh.open(config)


class InProcessPipeline:
    """A SimWorld and the skills, stepped together; see the module docstring.

    ``skills`` maps a skill name to its class where it should not be the registered one
    (the benchmark's proportional controllers take the names watch and orientation).
    """

    def __init__(self, config: SimConfig | None = None, *, control_hz: float = DEFAULT_CONTROL_HZ,
                 memory_dir: Path | None = None, skills: Mapping[str, type[Skill]] | None = None) -> None:
        config = config or SimConfig()
        self.world = SimWorld(config)
        self._physics_steps = steps_for(1.0 / control_hz, config.timestep)
        self._period = self._physics_steps * config.timestep
        self._classes = dict(skills or {})
        self._instances: dict[str, Skill] = {}
        self._active: dict[str, _Active] = {}
        self._holders: dict[str, str] = {}
        self._latest: dict[str, Message] = {}
        self._frame = 0
        self._memory_tmp = None if memory_dir is not None else tempfile.TemporaryDirectory(prefix="ad-memory-")
        self.memory_dir = memory_dir if memory_dir is not None else Path(self._memory_tmp.name)  # type: ignore[union-attr]
        self.session = _private_session()
        self.keys = KeyLayout(f"inprocess-{uuid.uuid4().hex[:8]}")
        self._memory = MemoryServer(self.session, self.keys, MemoryStore(self.memory_dir))
        self._final_reports: dict[str, SkillReport] = {}
        self._finished: dict[str, SkillReport] = {}

    @property
    def period(self) -> float:
        return self._period

    def close(self) -> None:
        for name in list(self._active):
            if self._active.get(name) is not None and self._active[name].parent is None:
                self.deactivate(name)
        self._memory.close()
        self.session.close()
        self.world.close()
        if self._memory_tmp is not None:
            self._memory_tmp.cleanup()

    def __enter__(self) -> InProcessPipeline:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ------------------------------------------------------------------ lifecycle
    def reset(self, seed: int, start: str) -> None:
        self.world.reset(seed, start)
        self._latest.clear()

    def _instance(self, name: str) -> Skill:
        if name not in self._instances:
            cls = self._classes.get(name) or skill_class(name)
            self._instances[name] = cls()
        return self._instances[name]

    def activate(self, skill: str, params: Params | Mapping[str, Any]) -> None:
        self._activate(skill, params, parent=None)

    def _activate(self, name: str, params: Message | Mapping[str, Any] | None, parent: str | None) -> None:
        if name in self._active:
            raise SkillContractError(f"{name} is already active (activated by {self._active[name].parent or 'the run'})")
        skill = self._instance(name)
        values = params.model_dump(mode="json") if isinstance(params, Message) else dict(params or {})
        validated = type(skill).params.model_validate(values)
        server = _HarnessServer(self, skill)
        entry = _Active(skill, server, parent)
        chain = self._chain(parent)
        for actuator in type(skill).actuators:
            holder = self._holders.get(actuator)
            if holder is None:
                self._holders[actuator] = name
            elif holder not in chain:
                raise ActuatorUnavailable(f"actuator {actuator!r} is held by {holder!r}, which did not activate {name!r}")
        if isinstance(skill, ComplexSkill):
            entry.combiners = {a: Combiner(a, schema, skill.combination(a, validated), name)
                               for a, schema in type(skill).actuators.items()}
        self._active[name] = entry
        if parent is not None:
            self._active[parent].children.append(name)
        release(skill)  # a re-activation gets a fresh host
        bind(skill, server)  # type: ignore[arg-type]
        skill.on_activate(validated)
        # As the server does: a late joiner's first step, on the latest value of its trigger
        # (sensors answer with their latest sample); a rate-driven skill steps at once.
        cls = type(skill)
        for spec in cls.inputs.values():
            if spec.sensor is not None and spec.source not in self._latest:
                self._latest[spec.source] = self._sample(spec.sensor, self.world.time)
        if cls.rate_hz is not None or (cls.trigger is not None and cls.inputs[cls.trigger].source in self._latest):
            self._step_skill(name, set())

    def _chain(self, name: str | None) -> list[str]:
        chain = []
        while name is not None:
            chain.append(name)
            name = self._active[name].parent
        return chain

    def deactivate(self, skill: str) -> SkillReport:
        if skill not in self._active:
            if skill in self._final_reports:
                return self._final_reports[skill]
            raise SkillContractError(f"{skill} is not active")
        entry = self._active[skill]
        outcome = entry.skill.on_deactivate()
        return self._finish(skill, outcome or Outcome(SkillState.IDLE, detail="deactivated"))

    def _finish(self, name: str, outcome: Outcome) -> SkillReport:
        entry = self._active.pop(name)
        for child in list(entry.children):
            if child in self._active:
                self.deactivate(child)
        for actuator, holder in list(self._holders.items()):
            if holder == name:
                del self._holders[actuator]
                self._stop(actuator)
        if entry.parent is not None and entry.parent in self._active:
            self._active[entry.parent].children.remove(name)
            for combiner in self._active[entry.parent].combiners.values():
                combiner.forget(name)
        report = entry.server.publish_report(error=outcome.error, detail=outcome.detail, final=True,
                                             state=outcome.state)
        self._final_reports[name] = report
        self._finished[name] = report
        return report

    # ------------------------------------------------------------------ stepping
    def _sensors_needed(self) -> set[str]:
        return {spec.sensor for entry in self._active.values() for spec in type(entry.skill).inputs.values()
                if spec.sensor is not None}

    def _sample(self, sensor: str, stamp: float) -> Message:
        world = self.world
        if sensor == "camera":
            self._frame += 1
            return messages.camera_image(world, stamp, self._frame)
        samplers = {"turret": messages.turret_state, "odometry": messages.odometry, "bumper": messages.bumper_state,
                    "ranges": messages.range_scan, "wheels": messages.wheel_encoders}
        if sensor not in samplers:
            raise SkillContractError(f"the in-process harness has no sensor {sensor!r}; it has {SENSORS}")
        return samplers[sensor](world, stamp)

    def step(self) -> Tick:
        self.world.step(self._physics_steps)
        stamp = self.world.time
        fresh: set[str] = set()
        for sensor in self._sensors_needed():
            self._latest[f"sensors/{sensor}"] = self._sample(sensor, stamp)
            fresh.add(f"sensors/{sensor}")
        stepped: set[str] = set()
        progress = True
        while progress:
            progress = False
            for name, entry in list(self._active.items()):
                cls = type(entry.skill)
                if name in stepped or cls.trigger is None or cls.inputs[cls.trigger].source not in fresh:
                    continue
                self._step_skill(name, fresh)
                stepped.add(name)
                progress = True
        for name, entry in list(self._active.items()):
            if type(entry.skill).rate_hz is not None and name in self._active:
                self._step_skill(name, fresh)
        for name in list(self._active):
            finishing = self._active.get(name)
            if finishing is not None and finishing.server.pending_finish is not None:
                outcome = finishing.server.pending_finish
                finishing.skill.on_deactivate()
                self._finish(name, outcome)
        return self._tick(stamp)

    def settle(self) -> Tick:
        """The system now, without advancing: what the skills did on the latest samples."""
        return self._tick(self.world.time)

    def _step_skill(self, name: str, fresh: set[str]) -> None:
        entry = self._active[name]
        cls = type(entry.skill)
        values = {input_name: self._latest.get(spec.source) for input_name, spec in cls.inputs.items()}
        result = entry.skill.step(**values)
        outputs = _validated(cls, result)
        if entry.combiners:
            now = self.world.time
            for actuator, combiner in entry.combiners.items():
                own = outputs.get(actuator)
                if own is not None:
                    combiner.offer(name, own, now)
                command, decision = combiner.combine(now)
                outputs[actuator] = command
                outputs[f"fusion_{actuator}"] = decision
        for out, message in outputs.items():
            key = f"{name}/{out}"
            self._latest[key] = message
            fresh.add(key)
            if out in cls.actuators:
                self._route(name, out, message)

    def _route(self, name: str, actuator: str, command: Message) -> None:
        holder = self._holders.get(actuator)
        if holder == name:
            self._apply(actuator, command)
            return
        parent = self._active[name].parent
        while parent is not None:
            combiner = self._active[parent].combiners.get(actuator)
            if combiner is not None:
                combiner.offer(name, command, self.world.time)
                if combiner.on_child_command:
                    combined, decision = combiner.combine(self.world.time)
                    self._latest[f"{parent}/{actuator}"] = combined
                    self._latest[f"{parent}/fusion_{actuator}"] = decision
                    self._apply(actuator, combined)
                return
            parent = self._active[parent].parent

    def _apply(self, actuator: str, command: Message) -> None:
        if isinstance(command, BaseVelocityCommand):
            self.world.set_base_velocity(command.v, command.omega)
        elif isinstance(command, TurretVelocityCommand):
            self.world.set_turret_velocity(command.pan_rate, command.tilt_rate)
        else:
            raise SkillContractError(f"the in-process harness cannot apply {type(command).__name__} to {actuator!r}")

    def _stop(self, actuator: str) -> None:
        if actuator == "base":
            self.world.set_base_velocity(0.0, 0.0)
        elif actuator == "turret":
            self.world.set_turret_velocity(0.0, 0.0)

    def _tick(self, stamp: float) -> Tick:
        learning = {key.split("/")[0]: value for key, value in self._latest.items()
                    if key.endswith("/learning") and isinstance(value, LearningStep) and value.stamp == stamp}
        center = self._latest.get("object_center/center")
        approach = self._latest.get("approach/status")
        return Tick(time=stamp, learning=learning,
                    center=center if isinstance(center, ObjectCenter) and center.stamp == stamp else None,
                    approach=approach if isinstance(approach, ApproachStatus) and approach.stamp == stamp else None,
                    truth=messages.ground_truth(self.world, stamp), odometry=messages.odometry(self.world, stamp),
                    finished=self._take_finished())

    def _take_finished(self) -> dict[str, SkillReport]:
        finished, self._finished = self._finished, {}
        return finished


def _validated(cls: type[Skill], result: object) -> dict[str, Message]:
    declared = {**cls.outputs, **cls.actuators}
    if result is None:
        return {}
    if isinstance(result, Message):
        if len(declared) != 1:
            raise SkillContractError(f"{cls.name}.step returned one message but declares {sorted(declared)}")
        return {next(iter(declared)): result}
    if not isinstance(result, Mapping):
        raise SkillContractError(f"{cls.name}.step returned {type(result).__name__}")
    for out, message in result.items():
        if out not in declared or not isinstance(message, declared[out]):
            raise SkillContractError(f"{cls.name}.step returned {type(message).__name__} for {out!r}; "
                                     f"declared {sorted(declared)}")
    return dict(result)
