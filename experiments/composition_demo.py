"""``ad demo fusion | sequence | reflex``: the three ways of making complex skills, in the simulator.

Each demonstration starts its own router, the simulator (world ``docking``: a 6 x 6 m room with
a movable crate) and the skills it needs, every one a real process, sets the scene through the
simulator's ``place_robot`` and ``move_object`` services, runs, prints what happened and
returns 0 when it went as it should:

- fusion: ``navigate`` adds goto_goal's and avoid_obstacles' commands (output addition) and
  reaches a goal past the crate without touching it;
- sequence: the ``sequencer`` skill runs a declarative sequence, turn to face the goal, then go
  to it, with back_off as the fallback: once on a clear path (it succeeds), once with the crate
  in the way (goto_goal fails on the bumper, back_off runs, the sequence fails as declared);
- reflex: goto_goal drives at the east wall toward a goal behind it; ``stop_reflex`` overrides
  it before the wall (reflex_on), lets go once backed off (reflex_off), the owner's commands
  apply again, and the robot never touches the wall.

Skills see odometry only; ground truth (``sim/truth``) is read here, for the evaluation.
``add_demo_arguments`` adds the three sub-commands; the handlers run with a fresh system.
"""

from __future__ import annotations

import argparse
import math
import sys
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Generic, TypeVar

import zenoh

from ad_arch.cli import add_json_argument, print_json, progress
from ad_arch.cli.failure import FAILED, OK
from ad_arch.errors import DemoFailed
from ad_arch.reflex import ReflexEvent
from ad_arch.testing import System
from ad_arch.wire import subscribe_typed
from schemas import Message
from schemas.composition import FusionDecision, InputUse, SequenceProgress
from schemas.control import Event, SkillReport, SkillState
from schemas.robot import ActuatorState, BumperState, GroundTruth
from simulator.robot import RobotGeometry

M = TypeVar("M", bound=Message)

WORLD = "docking"
WALL_X = 2.95  # the east wall's inner face in the docking world, m
CRATE_HALF = 0.2  # the crate's half side, m
BUMPER_RADIUS = RobotGeometry().bumper_radius  # the robot's outline, m
WAIT_S = 10.0  # longest wait for any one event, report or sample

if TYPE_CHECKING:
    from simulator.remote import SimRemote


class Recorder(Generic[M]):
    """Every sample of one key, decoded as ``cls``, kept in arrival order; waits by predicate."""

    def __init__(self, session: zenoh.Session, key: str, cls: type[M]) -> None:
        self.key = key
        self.samples: list[M] = []
        self._arrived = threading.Condition()
        self._sub = subscribe_typed(session, key, cls, lambda _key, message: self._add(message))

    def _add(self, sample: M) -> None:
        with self._arrived:
            self.samples.append(sample)
            self._arrived.notify_all()

    def __len__(self) -> int:
        with self._arrived:
            return len(self.samples)

    def wait_for(self, where: Callable[[M], bool], *, timeout: float = WAIT_S, what: str = "a sample",
                 after: int = 0) -> M:
        """The first sample from index ``after`` on for which ``where`` holds."""
        deadline = time.monotonic() + timeout
        index = after
        with self._arrived:
            while True:
                while index < len(self.samples):
                    sample = self.samples[index]
                    index += 1
                    if where(sample):
                        return sample
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    raise DemoFailed(f"no {what} on {self.key} within {timeout:g} s")
                self._arrived.wait(remaining)

    def close(self) -> None:
        self._sub.undeclare()


class EventLog:
    """A skill's events, as its event manager sends them (registered as a listener)."""

    def __init__(self, system: System, skill: str) -> None:
        self.events: list[Event] = []
        self._arrived = threading.Condition()
        self._subscription = system.client.events(skill, self._add)

    def _add(self, event: Event) -> None:
        with self._arrived:
            self.events.append(event)
            self._arrived.notify_all()

    def named(self, name: str) -> list[Event]:
        with self._arrived:
            return [e for e in self.events if e.name == name]

    def wait_for(self, name: str, *, count: int = 1, timeout: float = WAIT_S) -> Event:
        """The ``count``-th event called ``name``."""
        with self._arrived:
            if not self._arrived.wait_for(lambda: len([e for e in self.events if e.name == name]) >= count,
                                          timeout):
                raise DemoFailed(f"{name} was seen {len(self.named(name))} times, not {count}, "
                                 f"within {timeout:g} s")
            return [e for e in self.events if e.name == name][count - 1]

    def close(self) -> None:
        self._subscription.close()


# ------------------------------------------------------------------ the scene


def start_robot(system: System, skills: Sequence[str], *, sim_flags: Sequence[str] = ()) -> SimRemote:
    """The simulator (docking world, realtime) and ``skills``, started together; returns once all are live."""
    from simulator.remote import SimRemote

    sim = system.start("sim", [sys.executable, "-m", "simulator", "--world", WORLD, "--start", "front",
                               "--mode", "realtime", *sim_flags])
    processes = [(system.start_skill(skill, wait=False), skill) for skill in skills]
    system.wait_alive(system.keys.alive_sim(), sim)
    for process, skill in processes:
        system.wait_alive(system.keys.alive_skill(skill), process)
    return SimRemote.for_client(system.client)


def set_scene(sim: SimRemote, robot: tuple[float, float, float], crate: tuple[float, float]) -> None:
    """A new episode with the robot at ``robot`` (world x, y, heading) and the crate at ``crate``.

    The odometry restarts with the episode and the robot is placed before it moves, so the
    odometry frame is the robot's pose here: x ahead of it, y to its left.
    """
    sim.reset(world=WORLD, start="front")
    sim.move_object("crate", *crate)
    sim.place_robot(*robot)


def odometry_point(robot: tuple[float, float, float], world: tuple[float, float]) -> tuple[float, float]:
    """A world point in the odometry frame of a robot placed at ``robot``."""
    x, y, theta = robot
    dx, dy = world[0] - x, world[1] - y
    return (math.cos(theta) * dx + math.sin(theta) * dy, -math.sin(theta) * dx + math.cos(theta) * dy)


def crate_clearance(truth: GroundTruth) -> float:
    """Distance between the robot's outline and the crate's sides (ground truth), m."""
    crate = next(o for o in truth.objects if o.name == "crate")
    dx = max(abs(truth.robot.x - crate.x) - CRATE_HALF, 0.0)
    dy = max(abs(truth.robot.y - crate.y) - CRATE_HALF, 0.0)
    return math.hypot(dx, dy) - BUMPER_RADIUS


@contextmanager
def watching(system: System) -> Iterator[tuple[Recorder[GroundTruth], Recorder[BumperState]]]:
    session, keys = system.client.session, system.keys
    truth = Recorder(session, keys.sim_truth(), GroundTruth)
    bumper = Recorder(session, keys.sensor("bumper"), BumperState)
    try:
        yield truth, bumper
    finally:
        truth.close()
        bumper.close()


def _say(text: str) -> None:
    print(text, flush=True)


Say = Callable[[str], None]


@dataclass(frozen=True)
class CompositionDemo:
    """A demonstration's verdict and what it measured, by run (``ad demo NAME --json`` prints both)."""

    name: str
    ok: bool
    measured: dict[str, object]

    def summary(self) -> dict[str, object]:
        return {"demo": self.name, "ok": self.ok, **self.measured}


# ------------------------------------------------------------------ fusion


FUSION_ROBOT = (-2.0, 0.0, 0.0)
FUSION_CRATE = (-0.4, 0.12)
FUSION_GOAL = (1.4, 0.0)


@dataclass
class FusionResult:
    final: SkillReport
    seconds: float
    end_error: float  # ground-truth distance from the goal at the end, m
    closest_to_crate: float  # m between outlines; < 0 would be a collision
    bumper_pressed: bool
    decisions: int
    avoiding: int  # decisions in which avoid_obstacles' command was used and not zero
    example: FusionDecision | None = None


def fusion(system: System, sim: SimRemote, *, method: str = "weighted_sum") -> FusionResult:
    """navigate fuses goto_goal and avoid_obstacles past the crate (the skills must be running)."""
    set_scene(sim, FUSION_ROBOT, FUSION_CRATE)
    goal = odometry_point(FUSION_ROBOT, FUSION_GOAL)
    decisions = Recorder(system.client.session, system.keys.data("navigate", "fusion_base"), FusionDecision)
    with watching(system) as (truth, bumper):
        started = time.monotonic()
        handle = system.client.activate("navigate", {"x": goal[0], "y": goal[1], "method": method})
        final = handle.wait(timeout=60.0)
        seconds = time.monotonic() - started
        handle.close()
        end = sim.latest("sim/truth", GroundTruth)
        closest = min((crate_clearance(t) for t in truth.samples), default=math.inf)
        pressed = any(b.pressed for b in bumper.samples)
    decisions.close()

    def avoided(decision: FusionDecision) -> bool:
        return any(i.child == "avoid_obstacles" and i.use is InputUse.USED and any(c.value != 0.0 for c in i.command)
                   for i in decision.inputs)

    avoiding = [d for d in decisions.samples if avoided(d)]
    return FusionResult(final=final, seconds=seconds,
                        end_error=math.hypot(end.robot.x - FUSION_GOAL[0], end.robot.y - FUSION_GOAL[1]),
                        closest_to_crate=closest, bumper_pressed=pressed, decisions=len(decisions.samples),
                        avoiding=len(avoiding), example=avoiding[len(avoiding) // 2] if avoiding else None)


def describe_decision(decision: FusionDecision) -> str:
    parts = []
    for entry in decision.inputs:
        command = ", ".join(f"{c.channel}={c.value:+.2f}" for c in entry.command) or "-"
        rule = (f"weights {', '.join(f'{w.channel}:{w.weight:g}' for w in entry.weights)}" if entry.weights
                else f"priority {entry.priority}")
        parts.append(f"{entry.child} {entry.use.value} ({command}; {rule})")
    result = ", ".join(f"{c.channel}={c.value:+.2f}" for c in decision.result)
    joiner = " + " if decision.method.value == "weighted_sum" else " | "
    return f"{joiner.join(parts)} -> {result}"


def run_fusion_demo(*, log_dir: Path | None = None, say: Say = _say) -> CompositionDemo:
    with System(robot="demo-fusion", log_dir=log_dir) as system:
        say(f"router on {system.endpoint}; starting the simulator ({WORLD}) and "
             "navigate, goto_goal, avoid_obstacles")
        sim = start_robot(system, ["goto_goal", "avoid_obstacles", "navigate"])
        say(f"robot at {FUSION_ROBOT[:2]} facing east, crate at {FUSION_CRATE}, goal {FUSION_GOAL} beyond it")
        result = fusion(system, sim)
    say(f"navigate {result.final.state.value} after {result.seconds:.1f} s: {result.final.detail}")
    say(f"{result.decisions} fusion decisions; in {result.avoiding} avoid_obstacles' command was added")
    if result.example is not None:
        say(f"  e.g. {describe_decision(result.example)}")
    say(f"ground truth: {result.end_error:.2f} m from the goal at the end; closest to the crate "
         f"{result.closest_to_crate:.2f} m; bumper {'pressed' if result.bumper_pressed else 'never pressed'}")
    ok = (result.final.state is SkillState.SUCCEEDED and result.avoiding > 0 and result.closest_to_crate > 0.0
          and not result.bumper_pressed)
    say("fusion demo: OK" if ok else "fusion demo: FAILED")
    return CompositionDemo("fusion", ok, {"result": result})


# ------------------------------------------------------------------ sequence


SEQUENCE_ROBOT = (-2.0, -1.0, math.pi / 2)  # facing north; the goal is to the east
SEQUENCE_GOAL = (1.0, -1.0)
SEQUENCE_CRATE_AWAY = (-2.2, 2.2)
SEQUENCE_CRATE_IN_THE_WAY = (-0.5, -1.0)


def turn_go_fallback(goal: tuple[float, float]) -> list[dict[str, object]]:
    """The declarative sequence: turn to face the goal, go to it; back off if either fails."""
    x, y = goal
    return [
        {"name": "turn", "skills": [{"skill": "turn_to_goal", "params": {"x": x, "y": y}}],
         "on_success": "go", "on_failure": "fallback"},
        {"name": "go", "skills": [{"skill": "goto_goal", "params": {"x": x, "y": y, "max_speed": 0.4}}],
         "on_success": "succeed", "on_failure": "fallback", "timeout": 30.0, "on_timeout": "fallback"},
        {"name": "fallback", "skills": [{"skill": "back_off", "params": {"distance": 0.3}}],
         "on_success": "fail", "on_failure": "fail"},
    ]


@dataclass
class SequenceResult:
    final: SkillReport
    steps: list[str]  # the steps entered, in order
    skill_finals: dict[str, SkillReport] = field(default_factory=dict)
    end_error: float = math.inf  # ground truth distance from the goal at the end, m
    bumper_pressed: bool = False


def sequence(system: System, sim: SimRemote, crate: tuple[float, float]) -> SequenceResult:
    """One run of turn_go_fallback with the crate at ``crate``."""
    set_scene(sim, SEQUENCE_ROBOT, crate)
    steps = EventLog(system, "sequencer")
    reports = {skill: Recorder(system.client.session, system.keys.report(skill), SkillReport)
               for skill in ("turn_to_goal", "goto_goal", "back_off")}
    with watching(system) as (_, bumper):
        handle = system.client.activate("sequencer", {"steps": turn_go_fallback(
            odometry_point(SEQUENCE_ROBOT, SEQUENCE_GOAL))})
        final = handle.wait(timeout=60.0)
        handle.close()
        pressed = any(b.pressed for b in bumper.samples)
    finals = {}
    for skill, recorder in reports.items():
        recorder.close()
        ends = [r for r in recorder.samples if r.final]
        if ends:
            finals[skill] = ends[-1]
    entered = [e.payload.step for e in steps.named("step_entered") if isinstance(e.payload, SequenceProgress)]
    steps.close()
    end = sim.latest("sim/truth", GroundTruth)
    return SequenceResult(final=final, steps=entered, skill_finals=finals, bumper_pressed=pressed,
                          end_error=math.hypot(end.robot.x - SEQUENCE_GOAL[0], end.robot.y - SEQUENCE_GOAL[1]))


def run_sequence_demo(*, log_dir: Path | None = None, say: Say = _say) -> CompositionDemo:
    with System(robot="demo-sequence", log_dir=log_dir) as system:
        say(f"router on {system.endpoint}; starting the simulator ({WORLD}) and "
             "sequencer, turn_to_goal, goto_goal, back_off")
        sim = start_robot(system, ["sequencer", "turn_to_goal", "goto_goal", "back_off"])
        say(f"robot at {SEQUENCE_ROBOT[:2]} facing north, goal {SEQUENCE_GOAL} to its right")
        say("sequence: turn (turn_to_goal) -> go (goto_goal) -> succeed; on failure: fallback (back_off) -> fail")
        clear = sequence(system, sim, SEQUENCE_CRATE_AWAY)
        say(f"1. clear path: steps {' -> '.join(clear.steps)}; sequencer {clear.final.state.value}: "
             f"{clear.final.detail}")
        say(f"   ground truth: {clear.end_error:.2f} m from the goal")
        blocked = sequence(system, sim, SEQUENCE_CRATE_IN_THE_WAY)
        say(f"2. crate at {SEQUENCE_CRATE_IN_THE_WAY} in the way: steps {' -> '.join(blocked.steps)}; "
             f"sequencer {blocked.final.state.value}: {blocked.final.detail}")
        for skill in ("goto_goal", "back_off"):
            report = blocked.skill_finals.get(skill)
            if report is not None:
                say(f"   {skill} {report.state.value}: {report.detail}")
    ok = (clear.final.state is SkillState.SUCCEEDED and clear.steps == ["turn", "go"]
          and blocked.final.state is SkillState.FAILED and blocked.steps == ["turn", "go", "fallback"]
          and blocked.skill_finals.get("back_off") is not None
          and blocked.skill_finals["back_off"].state is SkillState.SUCCEEDED)
    say("sequence demo: OK" if ok else "sequence demo: FAILED")
    return CompositionDemo("sequence", ok, {"clear": clear, "blocked": blocked})


# ------------------------------------------------------------------ reflex


REFLEX_ROBOT = (1.0, -1.0, 0.0)  # facing the east wall
REFLEX_GOAL = (4.0, -1.0)  # behind it


@dataclass
class ReflexResult:
    reflex_on: list[Event]
    reflex_off: list[Event]
    overridden: ActuatorState  # the actuator state while the reflex had the base
    resumed: ActuatorState  # the state once the owner's commands applied again
    goto_final: SkillReport
    closest_to_wall: float  # m between the robot's outline and the wall (ground truth)
    bumper_pressed: bool
    started: float  # when goto_goal was activated, on the skills' clock


def wall_clearance(truth: GroundTruth) -> float:
    return WALL_X - (truth.robot.x + BUMPER_RADIUS)


def reflex(system: System, sim: SimRemote) -> ReflexResult:
    """goto_goal at the wall with stop_reflex running; two reflex episodes, then goto_goal is stopped."""
    set_scene(sim, REFLEX_ROBOT, SEQUENCE_CRATE_AWAY)
    events = EventLog(system, "stop_reflex")
    states = Recorder(system.client.session, system.keys.actuator("base", "state"), ActuatorState)
    goal = odometry_point(REFLEX_ROBOT, REFLEX_GOAL)
    try:
        with watching(system) as (truth, bumper):
            handle = system.client.activate("goto_goal", {"x": goal[0], "y": goal[1]})
            started = handle.next_report(WAIT_S).stamp
            events.wait_for("reflex_on")
            overridden = states.wait_for(lambda s: s.reflex == "stop_reflex" and s.owner == "goto_goal",
                                         what="state with stop_reflex overriding goto_goal")
            events.wait_for("reflex_off")
            resumed = states.wait_for(lambda s: s.reflex is None and s.owner == "goto_goal",
                                      after=len(states), what="state with the reflex gone")
            # goto_goal drives at the wall again, and the reflex fires again.
            events.wait_for("reflex_on", count=2)
            goto_final = handle.deactivate(reason="the goal is behind a wall")
            handle.close()
            events.wait_for("reflex_off", count=2)
            closest = min((wall_clearance(t) for t in truth.samples), default=math.inf)
            pressed = any(b.pressed for b in bumper.samples)
    finally:
        states.close()
        events.close()
    return ReflexResult(reflex_on=events.named("reflex_on"), reflex_off=events.named("reflex_off"),
                        overridden=overridden, resumed=resumed, goto_final=goto_final, closest_to_wall=closest,
                        bumper_pressed=pressed, started=started)


def run_reflex_demo(*, log_dir: Path | None = None, say: Say = _say) -> CompositionDemo:
    with System(robot="demo-reflex", log_dir=log_dir) as system:
        say(f"router on {system.endpoint}; starting the simulator ({WORLD}) and goto_goal, stop_reflex")
        sim = start_robot(system, ["goto_goal", "stop_reflex"])
        say(f"robot at {REFLEX_ROBOT[:2]} facing the east wall (x = {WALL_X}); goto_goal to {REFLEX_GOAL}, behind it")
        result = reflex(system, sim)
    timeline = sorted([*result.reflex_on, *result.reflex_off], key=lambda e: e.stamp)
    for event in timeline:
        payload = event.payload
        seen = f"nearest echo ahead {payload.stimulus:.2f} m, intensity {payload.intensity:.2f}" \
            if isinstance(payload, ReflexEvent) and event.name == "reflex_on" else "the way ahead is clear"
        say(f"  +{event.stamp - result.started:5.2f} s  {event.name:10s} {seen}")
    say(f"while it fired: base owner {result.overridden.owner}, reflex in force {result.overridden.reflex}")
    say(f"after it let go: base owner {result.resumed.owner}, reflex in force {result.resumed.reflex}")
    say(f"goto_goal deactivated: {result.goto_final.state.value}, {result.goto_final.detail}")
    say(f"ground truth: closest to the wall {result.closest_to_wall:.2f} m; "
         f"bumper {'pressed' if result.bumper_pressed else 'never pressed'}")
    ok = (len(result.reflex_on) >= 2 and len(result.reflex_off) >= 2 and result.closest_to_wall > 0.0
          and not result.bumper_pressed and result.goto_final.error is not None and result.goto_final.error > 0.5)
    say("reflex demo: OK" if ok else "reflex demo: FAILED")
    return CompositionDemo("reflex", ok, {"result": result})


# ------------------------------------------------------------------ command line


def add_demo_arguments(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """``fusion``, ``sequence`` and ``reflex`` under ``ad demo`` (each sets ``handler``)."""
    demos: dict[str, tuple[Callable[[argparse.Namespace], int], str]] = {
        "fusion": (cmd_demo_fusion, "output addition: navigate fuses goto_goal and avoid_obstacles past a crate"),
        "sequence": (cmd_demo_sequence, "sequencing: turn_to_goal then goto_goal, back_off as the fallback"),
        "reflex": (cmd_demo_reflex, "a reflex: stop_reflex overrides goto_goal before a wall"),
    }
    measured = {"fusion": "result (navigate's final report, seconds, end_error, closest_to_crate, bumper_pressed, "
                          "decisions, avoiding)",
                "sequence": "clear and blocked (each: final, steps, skill_finals, end_error, bumper_pressed)",
                "reflex": "result (reflex_on and reflex_off events, goto_final, closest_to_wall, bumper_pressed)"}
    for name, (handler, help_text) in demos.items():
        parser = subparsers.add_parser(name, help=help_text, description=help_text)
        parser.add_argument("--log-dir", type=Path, default=None, help="keep every process's log here")
        add_json_argument(parser, f"demo, ok, {measured[name]}")
        parser.set_defaults(handler=handler)


def _run(demo: Callable[..., CompositionDemo], args: argparse.Namespace) -> int:
    outcome = demo(log_dir=args.log_dir, say=progress(args.json))
    if args.json:
        print_json(outcome.summary())
    return OK if outcome.ok else FAILED


def cmd_demo_fusion(args: argparse.Namespace) -> int:
    return _run(run_fusion_demo, args)


def cmd_demo_sequence(args: argparse.Namespace) -> int:
    return _run(run_sequence_demo, args)


def cmd_demo_reflex(args: argparse.Namespace) -> int:
    return _run(run_reflex_demo, args)
