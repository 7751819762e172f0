"""Coordination skills: choosing the best elementary skill per context (section 3.2, Fig. 11).

Q(C, s) estimates how appropriate skill s is in context C. After an application with
evaluation r the simple rule is

    Q(C, s) <- (1 - alpha) Q(C, s) + alpha r,

and, when the feedback accumulates over a sequence of contexts (Watkins' Q-learning),

    Q(C, s) <- (1 - alpha) Q(C, s) + alpha (r + gamma max_b Q(C*, b)),

C* being the context active after s succeeded (max_b Q(C*, b) = 0 if there is none). The set of
contexts for which Q values exist is the coordination skill's error criterion: selecting in an
unknown context is an error. Skills are drawn from the Boltzmann distribution

    P(s | C) = exp(Q(C, s) / T) / sum_b exp(Q(C, b) / T).

Reading of the temperature (the paper prints T = 50 for Fig. 11). With Q in [0, 1] and T = 50
every exp(Q / T) lies in [1, 1.02], so P(s_opt | C) <= e^(1/50) / (e^(1/50) + N - 1), about 1/N:
the convergence criterion P(s_opt | C) > 0.9 can never be met, so T = 50 cannot be what was
run. Two readings make it reachable:

* T = 1/50, i.e. 50 is the inverse temperature in exp(50 Q). This keeps the printed number,
  but with it the learner locks out an optimal skill whose random initial Q is low: once the
  other Q values settle near their mean of 0.5, exp(50 (Q_opt - 0.5)) is ~1e-9 and s_opt is
  never tried again. With 5-9 skills and alpha <= 0.5, 2 to 24 of 100 runs (seed 0) did not
  converge within 20 000 trials, so the 100-run averages of Fig. 11 would not exist.
* T = 0.1 (chosen, :data:`FIG11_TEMPERATURE`): every run converges for 5-9 skills and all
  alpha in [0.1, 1]; the trial counts fall with alpha and grow with the number of skills, as
  in Fig. 11, and stay within the ~0-700 range of its left panel. For alpha = 1 the two
  readings are within a factor of about 2 of each other up to 100 skills. The limit of this
  reading: P(s_opt | C) > 0.9 needs Q_opt - Q_b >= T ln(9 (N - 1)) against every other skill
  b, which for several hundred skills approaches the whole Q range, so the trial counts
  explode there (the right panel is drawn up to 200 skills).

A "trial" is one selection, application and update; a run's count is the first trial after
which P(s_opt | C) > 0.9 (0 if the random initialisation already satisfies it).
"""

from __future__ import annotations

import difflib
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from ad_arch.refinement.arrays import FloatArray, as_vector

FIG11_TEMPERATURE = 0.1
"""The temperature this module reads Fig. 11's "T = 50" as (see the module docstring)."""

INVERSE_READING_TEMPERATURE = 1.0 / 50.0
"""The alternative reading: 50 as the inverse temperature."""

CONVERGENCE_PROBABILITY = 0.9


def _positive_temperature(temperature: float) -> float:
    if not (math.isfinite(temperature) and temperature > 0.0):
        raise ValueError(f"temperature: must be a positive finite number, got {temperature}")
    return float(temperature)


def _learning_rate(rate: float) -> float:
    if not (0.0 < rate <= 1.0):
        raise ValueError(f"learning_rate: alpha must lie in (0, 1], got {rate}")
    return float(rate)


def boltzmann_probabilities(q_values: npt.ArrayLike, temperature: float) -> FloatArray:
    """P(s | C) for every skill; rows are contexts if ``q_values`` is 2-D."""
    q = np.asarray(q_values, dtype=np.float64)
    if q.ndim not in (1, 2) or q.shape[-1] == 0:
        raise ValueError(f"q_values: expected a vector or a matrix of Q values, got shape {q.shape}")
    if not np.all(np.isfinite(q)):
        raise ValueError("q_values: contains NaN or infinity")
    t = _positive_temperature(temperature)
    # Subtracting the maximum leaves the distribution unchanged and keeps exp from overflowing.
    scaled = np.exp((q - q.max(axis=-1, keepdims=True)) / t)
    return np.asarray(scaled / scaled.sum(axis=-1, keepdims=True), dtype=np.float64)


def simple_q_update(q: float | FloatArray, reward: float | FloatArray, learning_rate: float) -> float | FloatArray:
    """(1 - alpha) Q + alpha r."""
    alpha = _learning_rate(learning_rate)
    return (1.0 - alpha) * q + alpha * reward


def watkins_q_update(q: float, reward: float, best_next_q: float, learning_rate: float, discount: float) -> float:
    """(1 - alpha) Q + alpha (r + gamma max_b Q(C*, b))."""
    alpha = _learning_rate(learning_rate)
    if not (0.0 <= discount <= 1.0):
        raise ValueError(f"discount: gamma must lie in [0, 1], got {discount}")
    return (1.0 - alpha) * q + alpha * (reward + discount * best_next_q)


class CoordinationSkill:
    """Q(C, s) over named contexts and a fixed set of alternative skills, with Boltzmann selection."""

    def __init__(self, skills: Sequence[str], temperature: float) -> None:
        if not skills:
            raise ValueError("skills: a coordination skill needs at least one skill to choose from")
        if len(set(skills)) != len(skills):
            raise ValueError(f"skills: names must be unique, got {list(skills)}")
        self.skills = tuple(skills)
        self.temperature = _positive_temperature(temperature)
        self._q: dict[str, FloatArray] = {}

    @property
    def contexts(self) -> tuple[str, ...]:
        return tuple(self._q)

    def knows(self, context: str) -> bool:
        return context in self._q

    def add_context(self, context: str, q_values: npt.ArrayLike) -> None:
        if context in self._q:
            raise ValueError(f"context: {context!r} already has Q values")
        self._q[context] = as_vector(q_values, f"q_values for {context!r}", len(self.skills)).copy()

    def add_random_context(self, context: str, rng: np.random.Generator) -> None:
        """A new context with Q values drawn uniformly from [0, 1] (the paper's initialisation)."""
        self.add_context(context, rng.uniform(0.0, 1.0, len(self.skills)))

    def _row(self, context: str) -> FloatArray:
        if context not in self._q:
            close = difflib.get_close_matches(context, list(self._q), n=3)
            hint = f"; did you mean {', '.join(repr(c) for c in close)}?" if close else "; add it with add_context"
            raise ValueError(f"context: {context!r} has no Q values, so no skill is known for it{hint}")
        return self._q[context]

    def _index(self, skill: str) -> int:
        if skill not in self.skills:
            close = difflib.get_close_matches(skill, list(self.skills), n=3)
            hint = f"; did you mean {', '.join(repr(s) for s in close)}?" if close else ""
            raise ValueError(f"skill: {skill!r} is not one of {list(self.skills)}{hint}")
        return self.skills.index(skill)

    def q_values(self, context: str) -> FloatArray:
        return self._row(context).copy()

    def q_value(self, context: str, skill: str) -> float:
        return float(self._row(context)[self._index(skill)])

    def best_value(self, context: str) -> float:
        """Q_max(C) = max_s Q(C, s)."""
        return float(self._row(context).max())

    def probabilities(self, context: str) -> FloatArray:
        return boltzmann_probabilities(self._row(context), self.temperature)

    def probability(self, context: str, skill: str) -> float:
        return float(self.probabilities(context)[self._index(skill)])

    def select(self, context: str, rng: np.random.Generator) -> str:
        return self.skills[int(rng.choice(len(self.skills), p=self.probabilities(context)))]

    def best(self, context: str) -> str:
        return self.skills[int(np.argmax(self._row(context)))]

    def simple_update(self, context: str, skill: str, reward: float, learning_rate: float) -> float:
        """Apply the immediate-evaluation rule; return the new Q(C, s)."""
        row, index = self._row(context), self._index(skill)
        row[index] = float(simple_q_update(float(row[index]), reward, learning_rate))
        return float(row[index])

    def watkins_update(
        self, context: str, skill: str, reward: float, next_context: str | None, learning_rate: float, discount: float
    ) -> float:
        """Apply Watkins' rule with C* = ``next_context`` (None: no successor, max term 0)."""
        row, index = self._row(context), self._index(skill)
        best_next = 0.0 if next_context is None else self.best_value(next_context)
        row[index] = watkins_q_update(float(row[index]), reward, best_next, learning_rate, discount)
        return float(row[index])


# ---- the experiment of Fig. 11 --------------------------------------------------------------


@dataclass(frozen=True)
class ConvergencePoint:
    """Trials until P(s_opt | C) > 0.9, averaged over runs, for one skill count and alpha.

    Runs that had not converged after ``max_trials`` count as ``max_trials`` in the mean, so a
    point with ``unconverged_runs > 0`` is a lower bound.
    """

    skill_count: int
    learning_rate: float
    mean_trials: float
    runs: int
    unconverged_runs: int
    max_trials: int


def trials_to_find_optimal_skill(
    skill_count: int,
    learning_rate: float,
    runs: int,
    rng: np.random.Generator,
    temperature: float = FIG11_TEMPERATURE,
    max_trials: int = 20_000,
) -> tuple[npt.NDArray[np.int64], npt.NDArray[np.bool_]]:
    """Simulate ``runs`` independent learners of one context; return trials and converged flags.

    Q starts uniform in [0, 1]; the optimal skill (index 0) earns a reward uniform in [0.9, 1],
    every other skill one uniform in [0, 1]; each trial selects by the Boltzmann distribution
    and applies the simple update.
    """
    if skill_count < 2:
        raise ValueError(f"skill_count: finding the best skill needs at least 2, got {skill_count}")
    if runs < 1:
        raise ValueError(f"runs: must be >= 1, got {runs}")
    if max_trials < 1:
        raise ValueError(f"max_trials: must be >= 1, got {max_trials}")
    _learning_rate(learning_rate)
    q = rng.uniform(0.0, 1.0, (runs, skill_count))
    trials = np.full(runs, max_trials, dtype=np.int64)
    converged = boltzmann_probabilities(q, temperature)[:, 0] > CONVERGENCE_PROBABILITY
    trials[converged] = 0
    active = np.flatnonzero(~converged)
    for trial in range(1, max_trials + 1):
        if active.size == 0:
            break
        probabilities = boltzmann_probabilities(q[active], temperature)
        draws = rng.random(active.size)[:, None]
        chosen = np.minimum((probabilities.cumsum(axis=1) < draws).sum(axis=1), skill_count - 1)
        rewards = np.where(chosen == 0, rng.uniform(0.9, 1.0, active.size), rng.uniform(0.0, 1.0, active.size))
        q[active, chosen] = simple_q_update(q[active, chosen], rewards, learning_rate)
        done = boltzmann_probabilities(q[active], temperature)[:, 0] > CONVERGENCE_PROBABILITY
        trials[active[done]] = trial
        converged[active[done]] = True
        active = active[~done]
    return trials, converged


def _point(
    skill_count: int, learning_rate: float, runs: int, seed: int, temperature: float, max_trials: int
) -> ConvergencePoint:
    # Each point has its own stream, so adding or removing points leaves the others unchanged.
    rng = np.random.default_rng([seed, skill_count, round(learning_rate * 1_000_000)])
    trials, converged = trials_to_find_optimal_skill(skill_count, learning_rate, runs, rng, temperature, max_trials)
    return ConvergencePoint(
        skill_count=skill_count,
        learning_rate=learning_rate,
        mean_trials=float(trials.mean()),
        runs=runs,
        unconverged_runs=int((~converged).sum()),
        max_trials=max_trials,
    )


def fig11_learning_rate_sweep(
    learning_rates: Sequence[float] = (0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 1.0),
    skill_counts: Sequence[int] = (5, 7, 9),
    runs: int = 100,
    seed: int = 0,
    temperature: float = FIG11_TEMPERATURE,
    max_trials: int = 20_000,
) -> tuple[ConvergencePoint, ...]:
    """Fig. 11 left: mean trials against alpha, one curve per number of skills."""
    return tuple(_point(n, rate, runs, seed, temperature, max_trials) for n in skill_counts for rate in learning_rates)


def fig11_skill_count_sweep(
    skill_counts: Sequence[int] = (2, 3, 5, 7, 10, 20, 50, 100, 200),
    learning_rate: float = 1.0,
    runs: int = 100,
    seed: int = 0,
    temperature: float = FIG11_TEMPERATURE,
    max_trials: int = 20_000,
) -> tuple[ConvergencePoint, ...]:
    """Fig. 11 right: mean trials against the number of available skills (alpha = 1)."""
    return tuple(_point(n, learning_rate, runs, seed, temperature, max_trials) for n in skill_counts)


@dataclass(frozen=True)
class Fig11Result:
    """Both sweeps of Fig. 11 (``experiments.refinement_figures.write_fig11`` draws them)."""

    learning_rate_sweep: tuple[ConvergencePoint, ...]
    skill_count_sweep: tuple[ConvergencePoint, ...]
    temperature: float
    runs: int


def run_fig11(
    runs: int = 100,
    seed: int = 0,
    temperature: float = FIG11_TEMPERATURE,
    max_trials: int = 20_000,
) -> Fig11Result:
    """Run both sweeps of Fig. 11 with their default points, ``runs`` runs per point."""
    by_rate = fig11_learning_rate_sweep(runs=runs, seed=seed, temperature=temperature, max_trials=max_trials)
    by_count = fig11_skill_count_sweep(runs=runs, seed=seed, temperature=temperature, max_trials=max_trials)
    return Fig11Result(by_rate, by_count, temperature, runs)
