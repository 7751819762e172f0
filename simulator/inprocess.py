"""Skills run against a SimWorld in this process, one control period at a time, without zenoh.

:class:`WorldSkillRunner` runs the skills' own classes and hooks, each in an
:class:`ad_arch.testing.SkillHarness` (so every hook service, check and report is the harness's,
the server's rules), with one :class:`~ad_arch.testing.ManualClock` set to the world's time. The
sensors are sampled from the world with the simulator's own table (:mod:`simulator.sensors`)
and the commands go to the world through its actuators (:data:`simulator.actuators.ACTUATORS`):
a skill reads the messages it would read from the simulator process, in the same order, as in
the simulator's lockstep mode.

One step (:meth:`WorldSkillRunner.step`) is :meth:`~WorldSkillRunner.advance` then
:meth:`~WorldSkillRunner.react`:

- advance: the physics advance one control period; a command reaches its actuator
  ``actuation_delay`` into the period (0: at once, when the skill sends it);
- react: every sensor an active skill reads is sampled at the period's end; each input-driven
  skill whose trigger got a new value steps, in activation order, until none is left
  (camera -> object_center -> watch; turret -> orientation); then each rate-driven skill steps
  once. A skill's commands go to the world when it holds the actuator; a child's go to the
  combiner of the complex skill above it, which sends the combination (on each child command
  when its rule's timing says so).

As the server does, a skill just activated steps at once when it is rate-driven, or on the
latest value of its trigger (a sensor answers with its latest sample, taken now if there is
none); a skill that asks to finish ends once its step returns; a skill's actuators stop when
it ends. Sensors that are not the world's (the teacher's joystick, ``teacher_advice``) come
from ``sources``: called each period, None meaning no new sample. Long-term memory is an
:class:`~ad_arch.testing.InProcessMemory` unless ``memory_for`` gives each skill another.

:meth:`WorldSkillRunner.run` runs one skill from its activation to its final report (the
teaching sessions, the refinement benchmark).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

from ad_arch.errors import ActivationRefused, ActuatorUnavailable, HarnessError, SkillContractError
from ad_arch.memory import LongTermMemory
from ad_arch.refinement.skill import ADVICE_SENSOR
from ad_arch.registry import skill_class
from ad_arch.skill import Outcome, Params, Skill
from ad_arch.testing import InProcessMemory, ManualClock, SkillHarness
from schemas import Message
from schemas.control import Event, SkillReport, SkillState
from simulator.actuators import ACTUATORS
from simulator.sensors import SensorSampler
from simulator.world import SimWorld

# A sensor that is not the world's: called each period for its sample (None: no new sample).
Source = Callable[[], Message | None]


@dataclass
class RunResult:
    """How a run of one skill ended: the outcome, its steps, and what the skill sent and said."""

    outcome: Outcome
    steps: int
    duration: float
    reports: list[SkillReport] = field(default_factory=list)
    events: list[Event] = field(default_factory=list)
    # The latest message of every output (data object) the skill sent.
    outputs: dict[str, Message] = field(default_factory=dict)
    # True when the run, not the skill, ended it (the abort callback or max_duration).
    deactivated: bool = False


@dataclass
class _Active:
    harness: SkillHarness
    parent: str | None


class WorldSkillRunner:
    """Runs skills against ``world`` in this process; see the module docstring.

    ``skill_classes`` gives the class of a skill by name (default: the registered one);
    ``requester`` is who activates the skills activated through this runner.
    """

    def __init__(self, world: SimWorld, control_period: float, actuation_delay: float = 0.0, *,
                 skill_classes: Callable[[str], type[Skill]] | None = None,
                 memory_for: Callable[[Skill], LongTermMemory] | None = None,
                 sources: Mapping[str, Source] | None = None, requester: str = "in-process") -> None:
        timestep = world.config.timestep
        steps = control_period / timestep
        delay_steps = actuation_delay / timestep
        if not (0.0 <= actuation_delay < control_period
                and math.isclose(delay_steps, round(delay_steps), rel_tol=0.0, abs_tol=1e-6)):
            raise ValueError(
                f"actuation_delay: {actuation_delay} s must be a whole number of physics steps shorter than "
                f"the control period {control_period} s"
            )
        if not (control_period > 0.0 and math.isclose(steps, round(steps), rel_tol=0.0, abs_tol=1e-6)):
            raise ValueError(
                f"control_period: {control_period} s is not a whole number of physics steps of {timestep} s"
            )
        self.world = world
        self.control_period = control_period
        self.requester = requester
        self._period_steps = round(steps)
        self._delay_steps = round(delay_steps)
        self.clock = ManualClock(world.time)
        self.sources: dict[str, Source] = dict(sources or {})
        self._sensors = SensorSampler()
        self._classes = skill_classes or skill_class
        memory = InProcessMemory()
        self._memory_for = memory_for or (lambda skill: memory.for_writer(skill.name))
        self._instances: dict[str, Skill] = {}
        self._active: dict[str, _Active] = {}
        self._holders: dict[str, str] = {}
        self._pending: dict[str, Message] = {}
        self._fresh: set[str] = set()
        # The latest message of every source, by key: ``sensors/<name>`` and ``<skill>/<output>``.
        self.latest: dict[str, Message] = {}
        self.final_reports: dict[str, SkillReport] = {}
        self._finished: dict[str, SkillReport] = {}

    @property
    def period(self) -> float:
        """Seconds of simulated time per step."""
        return self._period_steps * self.world.config.timestep

    def active(self) -> list[str]:
        """The active skills, in the order they were activated."""
        return list(self._active)

    def harness(self, skill: str) -> SkillHarness:
        """The harness running ``skill`` in its current activation."""
        entry = self._active.get(skill)
        if entry is None:
            raise HarnessError(f"{skill} is not active; active: {sorted(self._active) or 'none'}")
        return entry.harness

    def take_finished(self) -> dict[str, SkillReport]:
        """The final reports of the skills that ended since the last call."""
        finished, self._finished = self._finished, {}
        return finished

    def reset(self, seed: int, start: str) -> None:
        """A new episode of the world; the latest samples are forgotten."""
        self.world.reset(seed, start)
        self.latest.clear()
        self._sync_clock()

    def close(self) -> None:
        """Deactivate the skills activated through the runner (their children go with them)."""
        for name in list(self._active):
            entry = self._active.get(name)
            if entry is not None and entry.parent is None:
                self.deactivate(name, reason="the run is over")

    # ------------------------------------------------------------------ activation
    def activate(self, skill: str | Skill, params: Params | Mapping[str, Any] | None = None, *,
                 activation_id: str | None = None) -> SkillHarness:
        """Activate a skill (by name, or an instance to run) as the runner's requester."""
        self._sync_clock()
        if isinstance(skill, Skill):
            return self._activate(skill.name, params, None, instance=skill, activation_id=activation_id)
        return self._activate(skill, params, None, activation_id=activation_id)

    def deactivate(self, skill: str, reason: str = "") -> SkillReport:
        """Deactivate ``skill``; one that already ended answers with its final report."""
        self._sync_clock()
        entry = self._active.get(skill)
        if entry is None:
            if skill in self.final_reports:
                return self.final_reports[skill]
            raise HarnessError(f"{skill} is not active; active: {sorted(self._active) or 'none'}")
        return entry.harness.deactivate(reason)

    def _instance(self, name: str) -> Skill:
        # One instance per name for the runner's life, as one skill process serves every activation.
        if name not in self._instances:
            self._instances[name] = self._classes(name)()
        return self._instances[name]

    def _chain(self, name: str | None) -> list[str]:
        chain = []
        while name is not None:
            chain.append(name)
            name = self._active[name].parent
        return chain

    def _activate(self, name: str, params: Message | Mapping[str, Any] | None, parent: str | None, *,
                  instance: Skill | None = None, activation_id: str | None = None) -> SkillHarness:
        if name in self._active:
            raise HarnessError(f"{name} is already active (activated by {self._active[name].parent or self.requester})")
        skill = instance if instance is not None else self._instance(name)
        chain = self._chain(parent)
        for actuator in type(skill).actuators:
            holder = self._holders.get(actuator)
            if holder is None:
                self._holders[actuator] = name
            elif holder not in chain:
                self._release_actuators(name)
                raise ActuatorUnavailable(
                    f"actuator {actuator!r} is held by {holder!r}, which did not activate {name!r}")
        harness = SkillHarness(skill, clock=self.clock, memory=self._memory_for(skill), children=self._run_child,
                               requester=parent or self.requester)
        harness.on_output(lambda out, message: self._on_output(name, out, message))
        harness.on_final(lambda report: self._on_final(name, report))
        self._active[name] = _Active(harness, parent)
        try:
            harness.activate(params.model_dump(mode="json") if isinstance(params, Message) else params,
                             activation_id=activation_id)
        except BaseException:
            if self._active.get(name) is not None and self._active[name].harness is harness:
                del self._active[name]
            self._release_actuators(name)
            harness.close()
            raise
        if not harness.active:
            return harness
        cls = type(skill)
        for spec in cls.inputs.values():
            if spec.sensor is not None and spec.source not in self.latest:
                self._sample(spec.sensor)
        if cls.rate_hz is not None or (cls.trigger is not None and cls.inputs[cls.trigger].source in self.latest):
            saved, self._fresh = self._fresh, set()
            try:
                self._step_skill(name)
            finally:
                self._fresh = saved
        return harness

    def _run_child(self, parent: SkillHarness, skill: str, params: Message | Mapping[str, Any] | None) -> SkillHarness:
        return self._activate(skill, params, parent.name)

    def _on_final(self, name: str, report: SkillReport) -> None:
        entry = self._active.get(name)
        if entry is None or entry.harness.final_report is not report:
            return
        del self._active[name]
        self._release_actuators(name)
        self.final_reports[name] = report
        self._finished[name] = report
        entry.harness.close()

    def _release_actuators(self, name: str) -> None:
        for actuator, holder in list(self._holders.items()):
            if holder == name:
                del self._holders[actuator]
                self._pending.pop(actuator, None)
                if actuator in ACTUATORS:
                    ACTUATORS[actuator].stop(self.world)

    # ------------------------------------------------------------------ stepping
    def step(self) -> None:
        """One control period: :meth:`advance`, then :meth:`react`."""
        self.advance()
        self.react()

    def advance(self) -> None:
        """The physics advance one control period, the commands sent reaching their actuators
        ``actuation_delay`` into it."""
        self.world.step(self._delay_steps)
        pending, self._pending = self._pending, {}
        for actuator, command in pending.items():
            self._apply(actuator, command)
        self.world.step(self._period_steps - self._delay_steps)
        self._sync_clock()

    def react(self) -> None:
        """The sensors are sampled now and every skill steps on what is new (see the module docstring)."""
        self._sync_clock()
        fresh: set[str] = set()
        self._fresh = fresh
        for sensor in self._sensors_needed():
            self._sample(sensor)
        stepped: set[str] = set()
        progress = True
        while progress:
            progress = False
            for name, entry in list(self._active.items()):
                cls = entry.harness.skill_cls
                if (name in stepped or name not in self._active or cls.trigger is None
                        or cls.inputs[cls.trigger].source not in fresh):
                    continue
                self._step_skill(name)
                stepped.add(name)
                progress = True
        for name, entry in list(self._active.items()):
            if entry.harness.skill_cls.rate_hz is not None and name in self._active:
                self._step_skill(name)

    def _sensors_needed(self) -> list[str]:
        needed: dict[str, None] = {}
        for entry in self._active.values():
            for spec in entry.harness.skill_cls.inputs.values():
                if spec.sensor is not None:
                    needed[spec.sensor] = None
        return list(needed)

    def _sample(self, sensor: str) -> None:
        source = self.sources.get(sensor)
        message = source() if source is not None else self._sensors.sample(self.world, sensor, self.world.time)
        if message is not None:
            key = f"sensors/{sensor}"
            self.latest[key] = message
            self._fresh.add(key)

    def _step_skill(self, name: str) -> None:
        harness = self._active[name].harness
        harness.step(**{input_name: self.latest.get(spec.source)
                        for input_name, spec in harness.skill_cls.inputs.items()})

    def _on_output(self, name: str, out: str, message: Message) -> None:
        key = f"{name}/{out}"
        self.latest[key] = message
        self._fresh.add(key)
        entry = self._active.get(name)
        if entry is not None and out in entry.harness.skill_cls.actuators:
            self._route(name, out, message)

    def _route(self, name: str, actuator: str, command: Message) -> None:
        """The holder's commands go to the world; a child's to the nearest combiner above it."""
        if self._holders.get(actuator) == name:
            if self._delay_steps:
                self._pending[actuator] = command
            else:
                self._apply(actuator, command)
            return
        parent = self._active[name].parent
        while parent is not None:
            above = self._active[parent].harness
            if above.combines(actuator):
                above.child_command(name, actuator, command)
                return
            parent = self._active[parent].parent

    def _apply(self, actuator: str, command: Message) -> None:
        target = ACTUATORS.get(actuator)
        if target is None or not isinstance(command, target.command_type):
            known = ", ".join(f"{a.name} ({a.command_type.__name__})" for a in ACTUATORS.values())
            raise SkillContractError(
                f"the robot has no actuator {actuator!r} taking {type(command).__name__}; it has {known}")
        target.apply(self.world, command)

    def _sync_clock(self) -> None:
        self.clock.set(self.world.time)

    # ------------------------------------------------------------------ one skill, start to end
    def run(self, skill: Skill, params: Params, *, max_duration: float,
            advice: Callable[[], Message | None] | None = None, abort: Callable[[], bool] | None = None,
            activation_id: str = "in-process") -> RunResult:
        """Run ``skill`` from its activation until it ends, ``abort()`` (asked after every period)
        is True (a requester's deactivation: the teacher stopping the robot) or ``max_duration``
        of sim time has passed (failed). ``advice`` supplies the ``teacher_advice`` sensor. The
        base stops at the end. A refused activation ends the run at once, failed ("refused: ...")."""
        if self._active:
            raise HarnessError(f"run() runs one skill on an idle runner; active: {sorted(self._active)}")
        self._sync_clock()
        # The world may have been reset or the robot moved since the last run: sample afresh.
        self.latest.clear()
        saved = self.sources.get(ADVICE_SENSOR)
        self.sources[ADVICE_SENSOR] = advice if advice is not None else (lambda: None)
        started = self.world.time
        outcome: Outcome | None = None
        deactivated = False
        try:
            try:
                harness = self._activate(skill.name, params, None, instance=skill, activation_id=activation_id)
            except ActivationRefused as exc:
                return RunResult(Outcome(SkillState.FAILED, detail=f"refused: {exc.reason}"), 0, 0.0)
            while harness.active:
                self.advance()
                if abort is not None and abort():
                    deactivated = True
                    report = self.deactivate(skill.name, reason="the teacher stopped the robot")
                    outcome = Outcome(report.state, report.error, report.detail)
                    break
                if self.world.time - started >= max_duration:
                    deactivated = True
                    detail = f"no final report within {max_duration:g} s"
                    self.deactivate(skill.name, reason=detail)
                    outcome = Outcome(SkillState.FAILED, detail=detail)
                    break
                self.react()
        finally:
            if saved is None:
                self.sources.pop(ADVICE_SENSOR, None)
            else:
                self.sources[ADVICE_SENSOR] = saved
            if skill.name in self._active:
                self._active[skill.name].harness.close()
            ACTUATORS["base"].stop(self.world)
        if outcome is None:
            final = harness.final_report
            assert final is not None
            outcome = Outcome(final.state, final.error, final.detail)
        return RunResult(outcome, harness.steps, self.world.time - started, list(harness.reports),
                         list(harness.events), {out: sent[-1] for out, sent in harness.outputs.items() if sent},
                         deactivated)
