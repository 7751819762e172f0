"""The teacher of refined skills (Kaiser & Dillmann 1997, section 3.1): demonstrations, feedback,
refinement; scripted for the simulator and tests, or a person at the terminal (``ad teach``).

    ad teach docking --demonstrations 2 --trials 4            # scripted teacher, in the simulator
    ad teach docking --trials 1 --teacher interactive         # you answer the questions

A teaching session drives one refined skill (``ad_arch.refinement.skill``) through

* **demonstrations**: the skill runs in ``mode=demonstrate`` and executes the teacher's advice
  (:class:`~schemas.refinement.TeacherAdvice` on ``sensors/teacher_advice``, a joystick); it
  records the situations and actions; the task's builder turns the demonstrations into the skill
  model, which goes to long-term memory;
* **applications with refinement**: the skill runs its model with steps 1-8 on line (new clusters
  take the teacher's advice); the teacher stops the robot when it sees the goal or an error
  (deactivation); once the final report is in, the session loads the skill's
  :class:`~schemas.refinement.ApplicationRecord`, asks the teacher the questions of section 3.1
  (:func:`~ad_arch.refinement.srv.refine_after_application`: was the criterion right, is the final
  state a goal or an error, how good was it overall), refines C_s, r_s, t_s and e_s, and stores
  the refined model for the next activation.

The same session runs against the simulator process over zenoh (:class:`ZenohBackend`, the real
skill process) or against a :class:`~simulator.world.SimWorld` in this process
(:class:`WorldBackend`, for the benchmark). The scripted teacher (:class:`SimTeacher`) sees the
real pose (``sim/truth``) and the bumper, as a person watching the robot would; the skill never
does. What is specific to a task (when the goal is reached, how to demonstrate) is a
:class:`~ad_arch.refinement.teacher.TaskJudge`; docking's is ``skills.docking.DockingJudge``.
"""

from __future__ import annotations

import argparse
import logging
import sys
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Protocol, TextIO

import numpy as np

from ad_arch.cli.failure import UsageError
from ad_arch.errors import RequestTimeout, TeachingError
from ad_arch.memory import LongTermMemory
from ad_arch.refinement.arrays import FloatArray
from ad_arch.refinement.persistence import skill_from_state, skill_to_state
from ad_arch.refinement.region_list import RegionEditKind
from ad_arch.refinement.skill import (
    ADVICE_SENSOR,
    RefinedMode,
    RefinedSkill,
    application_key,
    demonstration_key,
)
from ad_arch.refinement.srv import (
    Application,
    ApplicationReport,
    ApplicationTrace,
    FinalStateLabel,
    FiredCriterion,
    RefinementConfig,
    TerminationCause,
    refine_after_application,
)
from ad_arch.refinement.teacher import TaskJudge, TeacherView
from schemas import Message
from schemas.control import SkillState
from schemas.refinement import (
    ApplicationRecord,
    DemonstrationRecord,
    RefinableSkillState,
    RefinementTrial,
    TeacherAdvice,
)
from schemas.robot import BumperState, GroundTruth, Odometry, Pose2D, RangeScan

if TYPE_CHECKING:
    import zenoh

    from ad_arch.client import Client
    from schemas.codec import DecodeError
    from simulator.inprocess import RunResult
    from simulator.remote import SimRemote
    from simulator.world import SimWorld

log = logging.getLogger("ad.teaching")


# ---- the teacher's feedback --------------------------------------------------------------------


class SimTeacher:
    """The feedback rules of section 3.1 answered from what the teacher sees (a TeacherView).

    The questions are asked once the application has ended, so the view is of the final state.
    """

    def __init__(self, judge: TaskJudge, view: Callable[[], TeacherView]) -> None:
        self.judge = judge
        self.view = view

    def aborts(self, state: FloatArray, actions_taken: int) -> bool:
        return self.judge.should_abort(self.view())

    def criterion_fired_correctly(self, criterion: FiredCriterion, state: FloatArray) -> bool:
        view = self.view()
        return self.judge.is_goal(view) if criterion is FiredCriterion.TERMINATION else self.judge.is_error(view)

    def classify_final_state(self, state: FloatArray) -> FinalStateLabel | None:
        view = self.view()
        if self.judge.is_goal(view):
            return FinalStateLabel.GOAL
        if self.judge.is_error(view):
            return FinalStateLabel.ERROR
        return FinalStateLabel.NEITHER

    def suggest_action(self, state: FloatArray) -> FloatArray | None:
        return self.judge.advise(self.view())

    def overall_evaluation(self, trace: ApplicationTrace, reached_goal: bool) -> float | None:
        return self.judge.overall_evaluation(int(trace.actions.shape[0]), reached_goal)


class InteractiveTeacher:
    """A person answers the questions of section 3.1 at the terminal."""

    def __init__(self, ask: Callable[[str], str] = input, say: Callable[[str], None] = print) -> None:
        self._ask = ask
        self._say = say

    def _choice(self, question: str, choices: dict[str, Any]) -> Any:
        keys = "/".join(choices)
        while True:
            answer = self._ask(f"{question} [{keys}] ").strip().lower()
            if answer in choices:
                return choices[answer]
            self._say(f"please answer one of {keys}")

    def aborts(self, state: FloatArray, actions_taken: int) -> bool:
        return False  # a person stops the robot by deactivating the skill (Enter in `ad teach`)

    def criterion_fired_correctly(self, criterion: FiredCriterion, state: FloatArray) -> bool:
        what = "the goal (t_s)" if criterion is FiredCriterion.TERMINATION else "an error (e_s)"
        return bool(self._choice(f"The skill stopped because it believes it reached {what}. Is that right?",
                                 {"y": True, "n": False}))

    def classify_final_state(self, state: FloatArray) -> FinalStateLabel | None:
        label: FinalStateLabel | None = self._choice(
            "Is the robot at the goal, in an error state, neither, or can you not tell?",
            {"g": FinalStateLabel.GOAL, "e": FinalStateLabel.ERROR, "n": FinalStateLabel.NEITHER, "?": None})
        return label

    def suggest_action(self, state: FloatArray) -> FloatArray | None:
        return None

    def overall_evaluation(self, trace: ApplicationTrace, reached_goal: bool) -> float | None:
        sign = "0..1" if reached_goal else "-1..0"
        while True:
            answer = self._ask(f"Overall evaluation of this application ({sign}, blank: none)? ").strip()
            if not answer:
                return None
            try:
                value = float(answer)
            except ValueError:
                self._say(f"{answer!r} is not a number")
                continue
            if (0.0 < value <= 1.0) if reached_goal else (-1.0 <= value < 0.0):
                return value
            self._say(f"give a number in {sign}: its sign must agree with the outcome")


# ---- where the skill runs ----------------------------------------------------------------------


@dataclass(frozen=True)
class RunOutcome:
    state: SkillState
    detail: str
    activation_id: str


class Backend(Protocol):
    """Where a teaching session runs the skill: the simulator process, or a world in this process."""

    store: LongTermMemory

    def place(self, pose: Pose2D) -> Pose2D:
        """Start a new episode with the robot at ``pose``; return the odometry origin (the pose)."""
        ...

    def view(self) -> TeacherView: ...

    def run(self, params: dict[str, Any], advice: Callable[[TeacherView], FloatArray | None],
            abort: Callable[[TeacherView], bool], timeout: float) -> RunOutcome: ...


class WorldBackend:
    """The skill's hooks and a SimWorld in this process (``WorldSkillRunner``); memory is in process."""

    def __init__(self, world: SimWorld, skill_cls: type[RefinedSkill], control_period: float,
                 seed: int = 0, actuation_delay: float = 0.0) -> None:
        from ad_arch.testing import InProcessMemory
        from simulator.inprocess import WorldSkillRunner

        self.world = world
        self.skill_cls = skill_cls
        self.runner = WorldSkillRunner(world, control_period, actuation_delay)
        self.store: LongTermMemory = InProcessMemory(writer="teacher")
        self.seed = seed
        self.runs = 0

    def place(self, pose: Pose2D) -> Pose2D:
        start = self.world.spec.starts[0] if "front" not in self.world.spec.starts else "front"
        self.world.reset(self.seed, start)
        self.world.place_robot(pose.x, pose.y, pose.theta)
        return pose

    def view(self) -> TeacherView:
        truth = self.world.truth()
        return TeacherView(self.world.time, Pose2D(x=truth.robot.x, y=truth.robot.y, theta=truth.robot.theta),
                           truth.v, self.world.bumper())

    def run(self, params: dict[str, Any], advice: Callable[[TeacherView], FloatArray | None],
            abort: Callable[[TeacherView], bool], timeout: float) -> RunOutcome:
        skill = self.skill_cls()
        skill.model_store = self.store
        self.runs += 1
        activation_id = f"run-{self.runs}"

        def advice_message() -> Message | None:
            view = self.view()
            action = advice(view)
            return None if action is None else TeacherAdvice(stamp=view.time, action=[float(a) for a in action])

        result: RunResult = self.runner.run(skill, skill.params.model_validate(params), max_duration=timeout,
                                            advice=advice_message, abort=lambda: abort(self.view()),
                                            activation_id=activation_id)
        return RunOutcome(result.outcome.state, result.outcome.detail, activation_id)


class _Latest:
    def __init__(self) -> None:
        self.truth: GroundTruth | None = None
        self.odometry: Odometry | None = None
        self.bumper: BumperState | None = None
        self.ranges: RangeScan | None = None
        self.changed = threading.Condition()


class ZenohBackend:
    """The real skill process, the simulator process and long-term memory, over zenoh.

    The teacher's view comes from ``sim/truth``, ``sensors/odometry`` (speed) and
    ``sensors/bumper``; its advice goes out on ``sensors/teacher_advice`` with the simulator's
    time as stamp (run the skill with ``AD_CLOCK=sim`` so that it can tell fresh advice).
    """

    def __init__(self, client: Client, sim: SimRemote, skill: str, *, world_start: str = "front",
                 seed: int = 0, advice_hz: float = 20.0) -> None:
        from ad_arch.memory import MemoryClient
        from ad_arch.wire import encoding_of, subscribe_typed

        self.client = client
        self.sim = sim
        self.skill = skill
        self.world_start = world_start
        self.seed = seed
        self.advice_period = 1.0 / advice_hz
        self.store: LongTermMemory = MemoryClient(client.session, client.keys, f"teacher-{skill}")
        self._latest = _Latest()
        session: zenoh.Session = client.session
        keys = client.keys
        self._encoding = encoding_of(TeacherAdvice)
        self._advice_key = keys.sensor(ADVICE_SENSOR)

        def keep(key: str, attribute: str, cls: type[Message]) -> zenoh.Subscriber[None]:
            def on_message(sample_key: str, value: Message) -> None:
                with self._latest.changed:
                    setattr(self._latest, attribute, value)
                    self._latest.changed.notify_all()

            def on_error(sample_key: str, exc: DecodeError) -> None:
                log.warning("the teacher's view: %s sample on %s rejected: %s", attribute, sample_key, exc)
            return subscribe_typed(session, key, cls, on_message, on_error=on_error)

        self._subs = [
            keep(keys.sim_truth(), "truth", GroundTruth),
            keep(keys.sensor("odometry"), "odometry", Odometry),
            keep(keys.sensor("bumper"), "bumper", BumperState),
            keep(keys.sensor("ranges"), "ranges", RangeScan),
        ]
        self._publisher = session.declare_publisher(self._advice_key, encoding=self._encoding)
        # Like every sensor, the joystick answers `get` with its latest value: a skill activated
        # just now reads the advice for its first situation before the next sample is published.
        self._latest_advice: TeacherAdvice | None = None
        self._queryable = session.declare_queryable(self._advice_key, self._on_advice_query, complete=True)

    def _on_advice_query(self, query: zenoh.Query) -> None:
        from ad_arch.wire import reply, reply_error

        advice = self._latest_advice
        if advice is None:
            reply_error(query, "no_value", "the teacher is not advising right now")
        else:
            reply(query, self._advice_key, advice)

    def _advise(self, view: TeacherView, action: FloatArray | None) -> None:
        from schemas import encode

        if action is None:
            self._latest_advice = None
            return
        message = TeacherAdvice(stamp=view.time, action=[float(a) for a in action])
        self._latest_advice = message
        self._publisher.put(encode(message))

    def close(self) -> None:
        for sub in self._subs:
            sub.undeclare()
        self._queryable.undeclare()
        self._publisher.undeclare()

    def place(self, pose: Pose2D) -> Pose2D:
        self.sim.reset(seed=self.seed, start=self.world_start)
        placed = self.sim.place_robot(pose.x, pose.y, pose.theta)

        def current(view: TeacherView) -> bool:
            # Every sensor must have been published since the robot was put down: a skill
            # activated earlier would start from the scan of where the robot was before.
            ranges, odometry = self._latest.ranges, self._latest.odometry
            return (abs(view.pose.x - placed.robot.x) < 0.01 and abs(view.pose.y - placed.robot.y) < 0.01
                    and view.time > placed.stamp and ranges is not None and ranges.stamp > placed.stamp
                    and odometry is not None and odometry.stamp > placed.stamp)

        self._wait_view(current, timeout=5.0)
        return pose

    def _wait_view(self, ready: Callable[[TeacherView], bool], timeout: float) -> TeacherView:
        deadline = time.monotonic() + timeout
        with self._latest.changed:
            while True:
                view = self._view_locked()
                if view is not None and ready(view):
                    return view
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    raise RequestTimeout(f"the teacher saw no current sim/truth, odometry and bumper within "
                                        f"{timeout:g} s; is the simulator running on robot {self.client.robot!r}?")
                self._latest.changed.wait(remaining)

    def _view_locked(self) -> TeacherView | None:
        truth, odometry, bumper = self._latest.truth, self._latest.odometry, self._latest.bumper
        if truth is None or odometry is None or bumper is None:
            return None
        return TeacherView(truth.stamp, truth.robot, odometry.v, bumper.pressed)

    def view(self) -> TeacherView:
        with self._latest.changed:
            view = self._view_locked()
        if view is None:
            return self._wait_view(lambda _: True, timeout=5.0)
        return view

    def run(self, params: dict[str, Any], advice: Callable[[TeacherView], FloatArray | None],
            abort: Callable[[TeacherView], bool], timeout: float) -> RunOutcome:
        first = self.view()
        self._advise(first, advice(first))
        last_sent = first.time
        try:
            handle = self.client.activate(self.skill, params, timeout=5.0)
        except BaseException:
            self._latest_advice = None
            raise
        deadline = time.monotonic() + timeout
        try:
            while handle.final is None:
                with self._latest.changed:
                    self._latest.changed.wait(0.1)
                    view = self._view_locked()
                if view is None:
                    continue
                if view.time - last_sent >= self.advice_period - 1e-9:
                    self._advise(view, advice(view))
                    last_sent = view.time
                if handle.final is None and abort(view):
                    handle.deactivate(reason="the teacher stopped the robot")
                    break
                if time.monotonic() > deadline:
                    handle.deactivate(reason=f"no final report within {timeout:g} s")
                    raise TeachingError(f"{self.skill} did not finish within {timeout:g} s of wall time")
            final = handle.wait(timeout=10.0)
        finally:
            self._latest_advice = None
            handle.close()
        return RunOutcome(final.state, final.detail, handle.activation_id)


# ---- the session --------------------------------------------------------------------------------


ModelBuilder = Callable[[Sequence[DemonstrationRecord]], RefinableSkillState]


@dataclass
class TrialResult:
    row: RefinementTrial
    report: ApplicationReport
    outcome: RunOutcome


@dataclass
class TeachingSession:
    """Demonstrate, apply and refine one refined skill with a teacher (see the module docstring)."""

    backend: Backend
    skill: str
    judge: TaskJudge
    config: RefinementConfig
    base_params: dict[str, Any] = field(default_factory=dict)
    run_timeout: float = 120.0
    trials: list[TrialResult] = field(default_factory=list)

    def view(self) -> TeacherView:
        return self.backend.view()

    def demonstrate(self, start: Pose2D) -> DemonstrationRecord:
        origin = self.backend.place(start)
        params = {**self.base_params, "mode": RefinedMode.DEMONSTRATE.value,
                  "odometry_origin": origin.model_dump(), "max_actions": self.config.max_actions}
        outcome = self.backend.run(params, self.judge.demonstrate, lambda v: self.judge.demonstrate(v) is None,
                                   self.run_timeout)
        record = self.backend.store.load(demonstration_key(self.skill), DemonstrationRecord)
        if record is None or record.activation_id != outcome.activation_id:
            raise TeachingError(
                f"{self.skill} stored no demonstration for activation {outcome.activation_id} "
                f"({outcome.state.value}: {outcome.detail}); is long-term memory running (`ad memory`)?")
        return record.model_copy(update={"reached_goal": self.judge.is_goal(self.view())})

    def build(self, demonstrations: Sequence[DemonstrationRecord], builder: ModelBuilder,
              key: str) -> RefinableSkillState:
        state = builder(demonstrations)
        self.backend.store.store(key, state)
        return state

    def apply(self, start: Pose2D, seed: int, teacher: Any | None = None) -> TrialResult:
        """One application with on-line refinement, then the teacher's feedback and steps 9-13."""
        origin = self.backend.place(start)
        params = {**self.base_params, "mode": RefinedMode.APPLY.value, "refine": True, "seed": seed,
                  "odometry_origin": origin.model_dump(), "max_actions": self.config.max_actions}
        outcome = self.backend.run(params, self.judge.advise, self.judge.should_abort, self.run_timeout)
        record = self.backend.store.load(application_key(self.skill), ApplicationRecord)
        if record is None or record.activation_id != outcome.activation_id:
            raise TeachingError(
                f"{self.skill} stored no application record for activation {outcome.activation_id} "
                f"({outcome.state.value}: {outcome.detail}); if it was refused, its reason is above")
        chosen = teacher if teacher is not None else SimTeacher(self.judge, self.view)
        report = self.refine(record, chosen)
        row = trial_row(len(self.trials) + 1, record, report)
        result = TrialResult(row, report, outcome)
        self.trials.append(result)
        return result

    def refine(self, record: ApplicationRecord, teacher: Any) -> ApplicationReport:
        refinable = skill_from_state(record.model)
        application = application_from_record(record)
        report = refine_after_application(refinable, application, teacher, self.config)
        self.backend.store.store(record.model_key,
                                 skill_to_state(refinable, record.model.situation, record.model.revision + 1))
        return report


def application_from_record(record: ApplicationRecord) -> Application:
    states = np.asarray(record.states, dtype=np.float64)
    actions = np.asarray(record.actions, dtype=np.float64).reshape(len(record.actions), -1)
    if actions.shape[0] == 0:
        actions = np.zeros((0, len(record.model.exploration_width)))
    trace = ApplicationTrace(states=states, actions=actions,
                             predicted_rewards=np.asarray(record.predicted_rewards, dtype=np.float64))
    return Application(TerminationCause(record.cause.value), trace, record.control_clusters_inserted,
                       record.evaluation_clusters_inserted)


def trial_row(trial: int, record: ApplicationRecord, report: ApplicationReport) -> RefinementTrial:
    added = sum(1 for e in report.termination_edits
                if e.label is not None and e.kind in (RegionEditKind.INSERTED, RegionEditKind.GREW))
    return RefinementTrial(
        trial=trial,
        control_clusters_inserted=record.control_clusters_inserted,
        evaluation_clusters_inserted=record.evaluation_clusters_inserted,
        termination_regions_added=added,
        error_region_edits=sum(1 for e in report.error_edits if e.kind is not RegionEditKind.UNCHANGED),
        goal_reached=report.reached_goal,
        terminated_by_skill=report.cause is TerminationCause.TERMINATION_CRITERION,
        actions=report.actions_taken,
        cause=record.cause,
    )


def trial_verdict(row: RefinementTrial) -> str:
    """A trial in the teacher's words: where the robot ended, and whether t_s knew it."""
    if row.success:
        return "goal reached, and t_s said so"
    if row.goal_reached:
        extended = "; t_s was extended to it" if row.termination_regions_added else ""
        return f"goal reached, but t_s did not fire there{extended}"
    if row.terminated_by_skill:
        return "t_s fired short of the goal"
    return f"goal not reached ({row.cause.value.replace('_', ' ')})"


def format_table1(rows: Sequence[RefinementTrial]) -> str:
    """Table 1 of the paper, one column per trial."""
    header = "Function " + " ".join(f"T{r.trial:<3d}" for r in rows)
    lines = [
        header,
        "C_s      " + " ".join(f"{r.control_clusters_inserted:<4d}" for r in rows),
        "r_s      " + " ".join(f"{r.evaluation_clusters_inserted:<4d}" for r in rows),
        "t_s      " + " ".join(f"{r.termination_regions_added:<4d}" for r in rows),
        "e_s      " + " ".join(f"{r.error_region_edits:<4d}" for r in rows),
        "Goal     " + " ".join(f"{int(r.goal_reached):<4d}" for r in rows),
        "Success  " + " ".join(f"{int(r.success):<4d}" for r in rows),
        "Actions  " + " ".join(f"{r.actions:<4d}" for r in rows),
    ]
    return "\n".join(lines)


# ---- `ad teach` ---------------------------------------------------------------------------------


def add_teach_arguments(subparsers: Any) -> argparse.ArgumentParser:
    """``ad teach SKILL`` (handler: :func:`cmd_teach`)."""
    from ad_arch.cli import add_json_argument, whole_number
    from ad_arch.zenoh_config import add_zenoh_arguments

    parser: argparse.ArgumentParser = subparsers.add_parser(
        "teach", help="demonstrate and refine a refined skill with a teacher (Kaiser & Dillmann 1997)",
        description="Demonstrate a refined skill, then apply and refine it trial by trial. Needs the simulator "
                    "(`ad sim --world docking`), long-term memory (`ad memory`) and the skill (`AD_CLOCK=sim ad run "
                    "docking`).")
    add_zenoh_arguments(parser)
    parser.add_argument("skill", choices=["docking"], help="the refined skill to teach")
    parser.add_argument("--demonstrations", type=whole_number(0), default=0,
                        help="demonstrations to record first (builds a new model; 0 keeps the stored one)")
    parser.add_argument("--trials", type=whole_number(0), default=4, help="applications with refinement")
    parser.add_argument("--teacher", choices=["scripted", "interactive"], default="scripted",
                        help="scripted: judged from sim/truth; interactive: you answer the questions")
    parser.add_argument("--seed", type=int, default=0, help="simulator seed (odometry errors, sonar noise)")
    parser.add_argument("--timeout", type=float, default=120.0, help="longest wall time of one application")
    add_json_argument(parser, "skill, demonstrations (actions, docked), model (clusters built, or null), trials "
                              "(Table 1's row of each, its verdict, the skill's final state and detail); "
                              "an interactive teacher's questions go to stderr")
    parser.set_defaults(handler=cmd_teach)
    return parser


def _asker(stream: TextIO) -> Callable[[str], str]:
    """Ask a question on ``stream`` and read the answer from stdin (``--json`` keeps stdout for the JSON)."""
    def ask(question: str) -> str:
        stream.write(question)
        stream.flush()
        line = sys.stdin.readline()
        if not line:
            raise UsageError("stdin closed before the teacher answered; answer at a terminal, "
                             "or use `--teacher scripted`")
        return line.rstrip("\n")
    return ask


def cmd_teach(args: argparse.Namespace) -> int:
    from ad_arch.cli import print_json, progress
    from ad_arch.client import Client
    from ad_arch.zenoh_config import ZenohOptions
    from simulator.remote import SimRemote
    from skills.docking import docking_task

    say = progress(args.json)
    task = docking_task()
    demonstrations: list[dict[str, Any]] = []
    model: dict[str, Any] | None = None
    with Client.connect(ZenohOptions.from_args(args)) as client:
        sim = SimRemote.for_client(client)
        backend = ZenohBackend(client, sim, args.skill, seed=args.seed)
        try:
            session = TeachingSession(backend, args.skill, task.judge, task.refinement, task.base_params,
                                      run_timeout=args.timeout)
            if args.demonstrations:
                demos = []
                for start in task.demonstration_starts[: args.demonstrations]:
                    demo = session.demonstrate(start)
                    say(f"demonstration: {len(demo.actions)} actions, docked: {demo.reached_goal}")
                    demonstrations.append({"actions": len(demo.actions), "docked": demo.reached_goal})
                    demos.append(demo)
                built = task.build(demos)
                backend.store.store(task.model_key, built)
                model = {"control_clusters": len(built.control.centres),
                         "evaluation_clusters": len(built.evaluation.centres), "situation": built.situation}
                say(f"model built: {model['control_clusters']} C_s clusters, "
                    f"{model['evaluation_clusters']} r_s clusters, situation {built.situation}")
            stream = sys.stderr if args.json else sys.stdout
            teacher = InteractiveTeacher(ask=_asker(stream), say=lambda text: print(text, file=stream)) \
                if args.teacher == "interactive" else None
            starts = task.trial_starts
            for index in range(args.trials):
                start = starts[index % len(starts)]
                if teacher is not None:
                    _asker(stream)(f"trial {index + 1}: the robot goes to {start}; press Enter to start")
                result = session.apply(start, seed=index, teacher=teacher)
                say(f"trial {index + 1}: {trial_verdict(result.row)}; the skill ended {result.outcome.state.value} "
                    f"({result.outcome.detail})")
            if session.trials:
                say(format_table1([t.row for t in session.trials]))
        finally:
            backend.close()
    if args.json:
        print_json({"skill": args.skill, "demonstrations": demonstrations, "model": model,
                    "trials": [{**t.row.model_dump(mode="json"), "verdict": trial_verdict(t.row),
                                "state": t.outcome.state, "detail": t.outcome.detail} for t in session.trials]})
    return 0
