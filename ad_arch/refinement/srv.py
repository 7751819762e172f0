"""Skill application and refinement with stochastic real-valued exploration (section 3.1).

Exploration (Gullapalli's SRV units, Fig. 9): the action is drawn around the control function's
output, u ~ N(C_s(x), sigma), with sigma shrinking as the predicted reward r_hat approaches the
maximum reward:

    sigma_k = gamma_r,k * max(0, r_max - r_hat) / (r_max - r_min).

Fig. 9 prints sigma = gamma_r (r_max - r_hat). Gullapalli's rewards lie in [0, 1], where that is
the same thing; with the paper's final reinforcement in [-1, 1] the division keeps gamma_r what
its name says, the largest exploration width (reached when the critic predicts r_min). A
prediction above r_max (an approximation artefact) means no exploration, not a negative sigma;
one below r_min (the same artefact) means the largest width gamma_r, not more.
The exploration width comes from the demonstration, per action component:

    gamma_r,k = max_{i != j} |u_k(i) - u_k(j)|.

:class:`SRVUnit` is Gullapalli's unit on a feature vector phi (mean mu = theta^T phi, reward
predictor r_hat = w^T phi), with the updates

    theta += alpha (r - r_hat) ((a - mu) / sigma) phi,      w += rho (r - r_hat) phi.

:func:`apply_and_refine` is the 13-step application-and-refinement procedure with the RBF
networks as mean (C_s) and reward predictor (r_s), the region lists as t_s and e_s, and the
feedback rules of section 3.1 asked of a :class:`Teacher`:

1. If the teacher aborted (or the action budget ran out), the teacher says whether the final
   state is a goal or an error state and that criterion is taught the state (``include``).
2. Otherwise the teacher says whether the criterion that fired did so correctly. If it did,
   C_s is updated; if not, the state is excluded from that criterion, and the teacher's
   classification of the state is the "additional feedback" that updates C_s (a goal teaches
   t_s the state and counts as reached; an error teaches e_s; neither counts as not reached).
   A teacher that cannot classify the state (None) gives no additional feedback, and C_s and
   r_s are left alone.
3. Whenever C_s is updated, r_s is updated too.

Temporal credit (steps 9-13) uses a discounted adaptation rate: with r_final = r_max if the
goal was reached and r_min otherwise, and T the index of the last action,

    r_n(t) = gamma^(T - t) r_final,

where gamma solves gamma^T r_final = r_start if the teacher gives an overall evaluation
r_start, and is fixed otherwise. C_s is moved towards the executed action u(t) wherever
r_n(t) > r_hat(t) (step 12; eta = eta_0 sgn(r_n - r_hat) of the text, restricted to the
positive case as step 12 says), with rate eta_0 gamma^(T - t), so later actions, closer to the
outcome, are adapted more. r_s is moved towards r_n(t) at every step (step 13). Both are
normalised steps (:meth:`TimeDelayRBFNetwork.adapt_towards`): a rate of 1 would move the
network's output for that situation all the way to the target.

New situations (steps 2 and 5): where every C_s activation is below delta_s a cluster is
inserted with the teacher's suggested action or the nearest cluster's; where every r_s
activation is, a cluster predicting 0 is inserted.

The procedure is split where a running system splits it. :class:`OnlineApplication` is steps
1-8, fed one situation at a time: the shape of a skill's ``step()``, so the skill process runs
exactly this code. :func:`refine_after_application` is the teacher's feedback and steps 9-13,
run once the application has ended (by whoever holds the teacher: a teaching session).
:func:`apply_and_refine` drives both against an :class:`Environment`, in one process.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from enum import Enum
from typing import Protocol

import numpy as np
import numpy.typing as npt
from pydantic import BaseModel, ConfigDict, Field, model_validator

from ad_arch.refinement.arrays import FloatArray, as_matrix, as_vector
from ad_arch.refinement.region_list import ExclusionStrategy, RegionEdit
from ad_arch.refinement.skill_model import RefinableSkill


@dataclass(frozen=True)
class RewardRange:
    """[r_min, r_max], the range of the evaluation function r_s."""

    minimum: float = -1.0
    maximum: float = 1.0

    def __post_init__(self) -> None:
        if not (np.isfinite(self.minimum) and np.isfinite(self.maximum)) or self.minimum >= self.maximum:
            raise ValueError(f"RewardRange: needs finite minimum < maximum, got [{self.minimum}, {self.maximum}]")

    @property
    def span(self) -> float:
        return self.maximum - self.minimum

    def check(self, reward: float, field: str) -> float:
        if not (self.minimum <= reward <= self.maximum):
            raise ValueError(f"{field}: {reward} lies outside the reward range [{self.minimum}, {self.maximum}]")
        return float(reward)


def exploration_width_from_demonstration(actions: npt.ArrayLike) -> FloatArray:
    """gamma_r per action component: the largest difference between two demonstrated actions."""
    demonstrated = as_matrix(actions, "actions")
    if demonstrated.shape[0] < 2:
        raise ValueError("actions: the exploration width needs at least two demonstrated actions")
    return np.asarray(demonstrated.max(axis=0) - demonstrated.min(axis=0), dtype=np.float64)


def demonstration_reinforcement(steps: int, discount: float, final: float = 1.0) -> FloatArray:
    """r_n(t) = gamma^(T - t) r_final for the ``steps`` actions of a demonstration (T = steps - 1).

    These are the targets r_s is built from: a demonstration reaches the goal, so by default
    r_final = 1 and the same credit the refinement procedure gives applies.
    """
    if steps < 1:
        raise ValueError(f"steps: a demonstration has at least one action, got {steps}")
    if not 0.0 <= discount <= 1.0:
        raise ValueError(f"discount: gamma must lie in [0, 1], got {discount}")
    return np.asarray(final * discount ** (steps - 1 - np.arange(steps, dtype=np.float64)), dtype=np.float64)


def srv_sigma(predicted_reward: float, rewards: RewardRange, exploration_width: FloatArray) -> FloatArray:
    """Standard deviation of the exploration per action component (Fig. 9, normalised)."""
    if not np.isfinite(predicted_reward):
        raise ValueError(f"predicted_reward: must be finite, got {predicted_reward}")
    confidence_gap = min(1.0, max(0.0, rewards.maximum - predicted_reward) / rewards.span)
    return np.asarray(exploration_width * confidence_gap, dtype=np.float64)


# ---- Gullapalli's SRV unit ------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class SRVAction:
    """One stochastic action: what was done, around which mean, with which sigma and prediction."""

    action: FloatArray
    mean: FloatArray
    sigma: FloatArray
    predicted_reward: float


class SRVUnit:
    """A stochastic real-valued unit over a feature vector (Gullapalli 1990).

    Args:
        feature_dimension: length of phi.
        exploration_width: gamma_r, one entry per action component.
        rewards: the range the rewards lie in.
        mean_rate: alpha, the step of the mean weights theta.
        reward_rate: rho, the step of the reward-predictor weights w.
        initial_mean_weights: theta, shape (feature_dimension, action_dimension); zeros if omitted.
    """

    def __init__(
        self,
        feature_dimension: int,
        exploration_width: npt.ArrayLike,
        rewards: RewardRange,
        mean_rate: float,
        reward_rate: float,
        initial_mean_weights: npt.ArrayLike | None = None,
    ) -> None:
        if feature_dimension < 1:
            raise ValueError(f"feature_dimension: must be >= 1, got {feature_dimension}")
        self.exploration_width = as_vector(exploration_width, "exploration_width")
        if np.any(self.exploration_width < 0.0):
            raise ValueError(f"exploration_width: must be >= 0, got {self.exploration_width.tolist()}")
        for name, rate in (("mean_rate", mean_rate), ("reward_rate", reward_rate)):
            if not (np.isfinite(rate) and rate > 0.0):
                raise ValueError(f"{name}: must be a positive finite number, got {rate}")
        self.rewards = rewards
        self.mean_rate = float(mean_rate)
        self.reward_rate = float(reward_rate)
        action_dimension = self.exploration_width.shape[0]
        if initial_mean_weights is None:
            self.mean_weights = np.zeros((feature_dimension, action_dimension))
        else:
            self.mean_weights = np.array(initial_mean_weights, dtype=np.float64)
            if self.mean_weights.shape != (feature_dimension, action_dimension):
                raise ValueError(
                    f"initial_mean_weights: expected shape {(feature_dimension, action_dimension)}, "
                    f"got {self.mean_weights.shape}"
                )
        self.reward_weights = np.zeros(feature_dimension)

    def _features(self, features: npt.ArrayLike) -> FloatArray:
        return as_vector(features, "features", self.reward_weights.shape[0])

    def mean(self, features: npt.ArrayLike) -> FloatArray:
        return np.asarray(self._features(features) @ self.mean_weights, dtype=np.float64)

    def predicted_reward(self, features: npt.ArrayLike) -> float:
        return float(self._features(features) @ self.reward_weights)

    def act(self, features: npt.ArrayLike, rng: np.random.Generator) -> SRVAction:
        phi = self._features(features)
        mean = self.mean(phi)
        predicted = self.predicted_reward(phi)
        sigma = srv_sigma(predicted, self.rewards, self.exploration_width)
        action = mean + sigma * rng.standard_normal(mean.shape[0])
        return SRVAction(action=action, mean=mean, sigma=sigma, predicted_reward=predicted)

    def update(self, features: npt.ArrayLike, taken: SRVAction, reward: float) -> None:
        """Reinforce the deviation from the mean by how much better than predicted it did."""
        phi = self._features(features)
        surprise = self.rewards.check(reward, "reward") - taken.predicted_reward
        explored = taken.sigma > 0.0
        normalised_deviation = np.zeros_like(taken.action)
        normalised_deviation[explored] = (taken.action[explored] - taken.mean[explored]) / taken.sigma[explored]
        self.mean_weights += self.mean_rate * surprise * np.outer(phi, normalised_deviation)
        self.reward_weights += self.reward_rate * surprise * phi


# ---- the teacher and the environment --------------------------------------------------------


class FiredCriterion(Enum):
    TERMINATION = "termination"
    ERROR = "error"


class FinalStateLabel(Enum):
    """What the teacher says the final state of an application is."""

    GOAL = "goal"
    ERROR = "error"
    NEITHER = "neither"


class TerminationCause(Enum):
    TERMINATION_CRITERION = "termination_criterion"
    ERROR_CRITERION = "error_criterion"
    TEACHER_ABORT = "teacher_abort"
    ACTION_LIMIT = "action_limit"
    UNKNOWN_SITUATION = "unknown_situation"


@dataclass(frozen=True, eq=False)
class ApplicationTrace:
    """The situations x(0..T+1) visited, the actions u(0..T) taken and r_hat(0..T) predicted."""

    states: FloatArray
    actions: FloatArray
    predicted_rewards: FloatArray


class Teacher(Protocol):
    """The source of the feedback rules of section 3.1; an interactive teacher asks a human."""

    def aborts(self, state: FloatArray, actions_taken: int) -> bool:
        """Does the teacher stop the robot in this state?"""
        ...

    def criterion_fired_correctly(self, criterion: FiredCriterion, state: FloatArray) -> bool: ...

    def classify_final_state(self, state: FloatArray) -> FinalStateLabel | None:
        """Goal, error or neither; None if the teacher cannot tell."""
        ...

    def suggest_action(self, state: FloatArray) -> FloatArray | None:
        """An action for a new situation (step 2), or None to copy the nearest cluster's."""
        ...

    def overall_evaluation(self, trace: ApplicationTrace, reached_goal: bool) -> float | None:
        """r_start, the general evaluation of the application (step 10), or None."""
        ...


StatePredicate = Callable[[FloatArray], bool]


@dataclass(frozen=True)
class ScriptedTeacher:
    """A teacher whose answers come from ground-truth predicates on the state."""

    is_goal: StatePredicate
    is_error: StatePredicate
    should_abort: StatePredicate | None = None
    action_advice: Callable[[FloatArray], FloatArray | None] | None = None
    evaluation: Callable[[ApplicationTrace, bool], float | None] | None = None

    def aborts(self, state: FloatArray, actions_taken: int) -> bool:
        return self.should_abort is not None and self.should_abort(state)

    def criterion_fired_correctly(self, criterion: FiredCriterion, state: FloatArray) -> bool:
        if criterion is FiredCriterion.TERMINATION:
            return self.is_goal(state)
        return self.is_error(state)

    def classify_final_state(self, state: FloatArray) -> FinalStateLabel | None:
        if self.is_goal(state):
            return FinalStateLabel.GOAL
        if self.is_error(state):
            return FinalStateLabel.ERROR
        return FinalStateLabel.NEITHER

    def suggest_action(self, state: FloatArray) -> FloatArray | None:
        return None if self.action_advice is None else self.action_advice(state)

    def overall_evaluation(self, trace: ApplicationTrace, reached_goal: bool) -> float | None:
        return None if self.evaluation is None else self.evaluation(trace, reached_goal)


class Environment(Protocol):
    """Where the skill acts: the situation x(0) after a reset, and x(t+1) after an action."""

    def reset(self) -> FloatArray: ...

    def step(self, action: FloatArray) -> FloatArray: ...


@dataclass(frozen=True)
class CallableEnvironment:
    """An :class:`Environment` made of two callables."""

    reset_fn: Callable[[], FloatArray]
    step_fn: Callable[[FloatArray], FloatArray]

    def reset(self) -> FloatArray:
        return self.reset_fn()

    def step(self, action: FloatArray) -> FloatArray:
        return self.step_fn(action)


# ---- the procedure --------------------------------------------------------------------------


class RefinementConfig(BaseModel):
    """Parameters of :func:`apply_and_refine`."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    max_actions: int = Field(gt=0, description="the action budget of one application (step 8)")
    reward_minimum: float = Field(default=-1.0, description="r_min; r_final when the goal is not reached")
    reward_maximum: float = Field(default=1.0, description="r_max; r_final when the goal is reached")
    control_rate: float = Field(gt=0.0, le=1.0, description="eta_0, the adaptation rate of C_s at the last action")
    critic_rate: float = Field(gt=0.0, le=1.0, description="the adaptation rate of r_s")
    discount: float = Field(ge=0.0, le=1.0, description="gamma when the teacher gives no overall evaluation")
    adaptation_enabled: bool = Field(default=True, description="insert clusters for new situations (step 2)")
    exploration_enabled: bool = Field(default=True, description="perturb actions following Fig. 9 (step 6)")
    exclusion_strategy: ExclusionStrategy = ExclusionStrategy.INSERT_UNLABELLED
    goal_label: str = "goal"
    taught_error_label: str = "taught_error"

    @model_validator(mode="after")
    def _range_ordered(self) -> RefinementConfig:
        RewardRange(self.reward_minimum, self.reward_maximum)
        return self

    @property
    def rewards(self) -> RewardRange:
        return RewardRange(self.reward_minimum, self.reward_maximum)


@dataclass(frozen=True, eq=False)
class ApplicationReport:
    """What one application did and what it changed (the columns of Table 1 and more)."""

    cause: TerminationCause
    final_label: FinalStateLabel | None
    trace: ApplicationTrace
    control_clusters_inserted: int
    evaluation_clusters_inserted: int
    termination_edits: tuple[RegionEdit, ...]
    error_edits: tuple[RegionEdit, ...]
    control_updates: int
    final_reinforcement: float | None
    discount: float | None

    @property
    def reached_goal(self) -> bool:
        return self.final_label is FinalStateLabel.GOAL

    @property
    def actions_taken(self) -> int:
        return int(self.trace.actions.shape[0])


def discount_from_overall_evaluation(overall: float, final: float, last_action: int) -> float:
    """gamma with gamma^T r_final = r_start (step 10)."""
    if last_action == 0:
        return 1.0
    ratio = overall / final
    if not 0.0 <= ratio <= 1.0:
        raise ValueError(
            f"overall_evaluation: r_start={overall} must have the sign of r_final={final} and not exceed it in "
            "size, so that gamma^T r_final = r_start has a gamma in [0, 1]"
        )
    return float(ratio ** (1.0 / last_action))


AdviceSource = Callable[[FloatArray], "FloatArray | None"]
"""Asked for an action when a new situation gets a cluster (step 2); None copies the nearest."""


@dataclass(frozen=True, eq=False)
class OnlineDecision:
    """What one situation led to: an action to execute, or the end of the application."""

    action: FloatArray | None
    cause: TerminationCause | None
    mean: FloatArray | None = None
    sigma: FloatArray | None = None
    predicted_reward: float | None = None
    control_cluster_inserted: bool = False
    evaluation_cluster_inserted: bool = False

    @property
    def finished(self) -> bool:
        return self.cause is not None


@dataclass(frozen=True, eq=False)
class Application:
    """The outcome of steps 1-8: why the application ended, what it did, what it inserted."""

    cause: TerminationCause
    trace: ApplicationTrace
    control_clusters_inserted: int
    evaluation_clusters_inserted: int

    @property
    def final_state(self) -> FloatArray:
        return np.asarray(self.trace.states[-1], dtype=np.float64)


class OnlineApplication:
    """Steps 1-8 for one application, fed the situations x(0), x(1), ... as they are observed.

    Each :meth:`decide` takes x(t). Once an action has been taken, x(t) is first checked against
    e_s and then t_s (the result of the previous action); then against the action budget; then
    the action for x(t) is computed: a new situation gets a C_s cluster (``adapt``) or ends the
    application as unknown (step 3), r_s gets a cluster predicting 0 where it has none (step 5),
    and the mean action is perturbed following Fig. 9 (``explore``). :meth:`abort` ends it from
    outside (the teacher stopped the robot); :meth:`application` is the record for step 9 on.
    """

    def __init__(
        self,
        skill: RefinableSkill,
        max_actions: int,
        rewards: RewardRange,
        adapt: bool,
        explore: bool,
        rng: np.random.Generator,
    ) -> None:
        if max_actions < 1:
            raise ValueError(f"max_actions: must be >= 1, got {max_actions}")
        self.skill = skill
        self.max_actions = max_actions
        self.rewards = rewards
        self.adapt = adapt
        self.explore = explore
        self._rng = rng
        self._states: list[FloatArray] = []
        self._actions: list[FloatArray] = []
        self._predicted: list[float] = []
        self._control_inserted = 0
        self._evaluation_inserted = 0
        self._cause: TerminationCause | None = None

    @property
    def cause(self) -> TerminationCause | None:
        return self._cause

    @property
    def actions_taken(self) -> int:
        return len(self._actions)

    def decide(self, state: npt.ArrayLike, advice: AdviceSource | None = None) -> OnlineDecision:
        """The action for situation x(t), or the cause that ends the application here."""
        if self._cause is not None:
            raise ValueError(f"the application already ended ({self._cause.value}); start a new one")
        skill = self.skill
        x = as_vector(state, "state", skill.control.input_dimension)
        self._states.append(x)
        if self._actions:
            if skill.error_regions(x) is not None:
                return self._end(TerminationCause.ERROR_CRITERION)
            if skill.termination_regions(x) is not None:
                return self._end(TerminationCause.TERMINATION_CRITERION)
        if len(self._actions) >= self.max_actions:
            return self._end(TerminationCause.ACTION_LIMIT)
        inserted_control = inserted_evaluation = False
        if skill.control.is_new_situation(x):
            if not self.adapt:
                return self._end(TerminationCause.UNKNOWN_SITUATION)
            skill.control.insert_cluster(x, advice(x) if advice is not None else None)
            self._control_inserted += 1
            inserted_control = True
        t = len(self._states) - 1
        history = np.stack(self._states)
        mean = skill.control.output(skill.control.window(history, t))
        if self.adapt and skill.evaluation.is_new_situation(x):
            skill.evaluation.insert_cluster(x, np.zeros(1))
            self._evaluation_inserted += 1
            inserted_evaluation = True
        predicted = float(skill.evaluation.output(skill.evaluation.window(history, t))[0])
        sigma = np.zeros_like(mean)
        action = mean
        if self.explore:
            sigma = srv_sigma(predicted, self.rewards, skill.exploration_width)
            action = mean + sigma * self._rng.standard_normal(mean.shape[0])
        self._actions.append(action)
        self._predicted.append(predicted)
        return OnlineDecision(action, None, mean, sigma, predicted, inserted_control, inserted_evaluation)

    def executed(self, action: npt.ArrayLike) -> None:
        """Record what was actually executed for the last decision (e.g. limited to the actuator's
        range), so that C_s is moved towards what the robot did, not what it was asked."""
        if not self._actions or len(self._actions) != len(self._states):
            raise ValueError("executed: no action is waiting for its execution; call decide() first")
        self._actions[-1] = as_vector(action, "action", self.skill.control.output_dimension)

    def abort(self, final_state: npt.ArrayLike | None = None) -> None:
        """End the application from outside (the teacher stopped the robot).

        ``final_state`` is the situation the last action led to, if it was observed; without it
        the last action leaves the trace and the last observed situation is the final state.
        """
        if self._cause is not None:
            return
        if final_state is not None:
            self._states.append(as_vector(final_state, "final_state", self.skill.control.input_dimension))
        elif self._actions and len(self._actions) == len(self._states):
            self._actions.pop()
            self._predicted.pop()
        self._cause = TerminationCause.TEACHER_ABORT

    def _end(self, cause: TerminationCause) -> OnlineDecision:
        self._cause = cause
        return OnlineDecision(None, cause)

    def application(self) -> Application:
        if self._cause is None:
            raise ValueError("the application is still running; wait for decide() to end it, or abort() it")
        if not self._states:
            raise ValueError("the application ended before observing any situation; there is nothing to refine")
        action_dim = self.skill.control.output_dimension
        trace = ApplicationTrace(
            states=np.stack(self._states),
            actions=np.stack(self._actions) if self._actions else np.zeros((0, action_dim)),
            predicted_rewards=np.asarray(self._predicted, dtype=np.float64),
        )
        return Application(self._cause, trace, self._control_inserted, self._evaluation_inserted)


def _run(
    skill: RefinableSkill,
    environment: Environment,
    teacher: Teacher | None,
    max_actions: int,
    rewards: RewardRange,
    extend: bool,
    explore: bool,
    rng: np.random.Generator,
) -> Application:
    """Steps 1-8 against an environment: act until a criterion fires, the teacher aborts or the
    budget is spent."""
    state_dim = skill.control.input_dimension
    online = OnlineApplication(skill, max_actions, rewards, extend, explore, rng)
    advice = teacher.suggest_action if teacher is not None else None
    state = as_vector(environment.reset(), "environment.reset()", state_dim)
    while True:
        decision = online.decide(state, advice)
        if decision.finished:
            return online.application()
        assert decision.action is not None
        state = as_vector(environment.step(decision.action), "environment.step()", state_dim)
        if (
            teacher is not None
            and skill.error_regions(state) is None
            and skill.termination_regions(state) is None
            and teacher.aborts(state, online.actions_taken)
        ):
            online.abort(state)
            return online.application()


def apply_skill(
    skill: RefinableSkill, environment: Environment, max_actions: int
) -> tuple[ApplicationTrace, TerminationCause]:
    """Apply the skill as it is: no exploration, no learning; stop at a new situation (step 3)."""
    if max_actions < 1:
        raise ValueError(f"max_actions: must be >= 1, got {max_actions}")
    application = _run(skill, environment, None, max_actions, RewardRange(), False, False, np.random.default_rng(0))
    return application.trace, application.cause


@dataclass
class _Feedback:
    """The outcome of the feedback rules: the final state's label and the criteria edits."""

    label: FinalStateLabel | None
    update_control: bool
    termination_edits: list[RegionEdit]
    error_edits: list[RegionEdit]


def _apply_feedback_rules(
    skill: RefinableSkill, teacher: Teacher, cause: TerminationCause, final_state: FloatArray, config: RefinementConfig
) -> _Feedback:
    """Rules 1 and 2 of section 3.1: ask the teacher, correct t_s or e_s, decide on C_s."""
    feedback = _Feedback(None, False, [], [])

    def teach(label: FinalStateLabel | None) -> None:
        if label is FinalStateLabel.GOAL:
            feedback.termination_edits.append(skill.termination_regions.include(final_state, config.goal_label))
        elif label is FinalStateLabel.ERROR:
            feedback.error_edits.append(skill.error_regions.include(final_state, config.taught_error_label))

    if cause in (TerminationCause.TEACHER_ABORT, TerminationCause.ACTION_LIMIT):
        feedback.label = teacher.classify_final_state(final_state)
        teach(feedback.label)
        feedback.update_control = feedback.label is not None
    elif cause in (TerminationCause.TERMINATION_CRITERION, TerminationCause.ERROR_CRITERION):
        fired = FiredCriterion.TERMINATION if cause is TerminationCause.TERMINATION_CRITERION else FiredCriterion.ERROR
        if teacher.criterion_fired_correctly(fired, final_state):
            feedback.label = FinalStateLabel.GOAL if fired is FiredCriterion.TERMINATION else FinalStateLabel.ERROR
            feedback.update_control = True
        else:
            if fired is FiredCriterion.TERMINATION:
                edit = skill.termination_regions.exclude(final_state, config.exclusion_strategy)
                feedback.termination_edits.append(edit)
            else:
                feedback.error_edits.append(skill.error_regions.exclude(final_state, config.exclusion_strategy))
            feedback.label = teacher.classify_final_state(final_state)
            teach(feedback.label)
            feedback.update_control = feedback.label is not None
    return feedback


@dataclass(frozen=True)
class _Credit:
    control_updates: int
    final_reinforcement: float
    discount: float


def _refine_from_outcome(
    skill: RefinableSkill, trace: ApplicationTrace, reached: bool, teacher: Teacher, config: RefinementConfig
) -> _Credit:
    """Steps 9-13: discounted credit for every action, then update C_s and r_s."""
    final_reinforcement = config.reward_maximum if reached else config.reward_minimum
    last = trace.actions.shape[0] - 1
    overall = teacher.overall_evaluation(trace, reached)
    if overall is None:
        discount = config.discount
    else:
        overall = config.rewards.check(overall, "overall_evaluation")
        discount = discount_from_overall_evaluation(overall, final_reinforcement, last)
    credit = discount ** (last - np.arange(last + 1, dtype=np.float64))
    reinforcement = credit * final_reinforcement
    acted_states = trace.states[: last + 1]
    control_updates = 0
    for t in range(last + 1):
        if reinforcement[t] > trace.predicted_rewards[t] and credit[t] > 0.0:
            window = skill.control.window(acted_states, t)
            skill.control.adapt_towards(window, trace.actions[t], config.control_rate * credit[t])
            control_updates += 1
    for t in range(last + 1):
        window = skill.evaluation.window(acted_states, t)
        skill.evaluation.adapt_towards(window, reinforcement[t : t + 1], config.critic_rate)
    return _Credit(control_updates, final_reinforcement, discount)


def refine_after_application(
    skill: RefinableSkill, application: Application, teacher: Teacher, config: RefinementConfig
) -> ApplicationReport:
    """The teacher's feedback on an ended application, then steps 9-13."""
    trace = application.trace
    if trace.states.shape[1] != skill.control.input_dimension:
        raise ValueError(
            f"application: its situations have {trace.states.shape[1]} components but the skill takes "
            f"{skill.control.input_dimension}; refine the skill the application was run with"
        )
    feedback = _apply_feedback_rules(skill, teacher, application.cause, application.final_state, config)
    credit: _Credit | None = None
    if feedback.update_control and trace.actions.shape[0] > 0:
        credit = _refine_from_outcome(skill, trace, feedback.label is FinalStateLabel.GOAL, teacher, config)
    return ApplicationReport(
        cause=application.cause,
        final_label=feedback.label,
        trace=trace,
        control_clusters_inserted=application.control_clusters_inserted,
        evaluation_clusters_inserted=application.evaluation_clusters_inserted,
        termination_edits=tuple(feedback.termination_edits),
        error_edits=tuple(feedback.error_edits),
        control_updates=0 if credit is None else credit.control_updates,
        final_reinforcement=None if credit is None else credit.final_reinforcement,
        discount=None if credit is None else credit.discount,
    )


def apply_and_refine(
    skill: RefinableSkill,
    environment: Environment,
    teacher: Teacher,
    config: RefinementConfig,
    rng: np.random.Generator,
) -> ApplicationReport:
    """One application of the skill with exploration, feedback and refinement (steps 1-13)."""
    application = _run(
        skill,
        environment,
        teacher,
        config.max_actions,
        config.rewards,
        config.adaptation_enabled,
        config.exploration_enabled,
        rng,
    )
    return refine_after_application(skill, application, teacher, config)
