"""When each of the simulator's outputs is due, counted in whole physics steps of the episode.

Output ``name`` at ``rate`` Hz is due at the first step at or after ``k / rate`` seconds, for
k = 0, 1, 2, ...: every output is due at step 0 (the observation at reset), and counting whole
steps keeps the rates exact over long runs, where adding up float periods would drift.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

_ROUNDING = 1e-6  # of a step: k / rate that lands this close to a whole step is that step


def steps_for(seconds: float, timestep: float) -> int:
    """Whole physics steps covering ``seconds``: rounded up, unless within rounding of a step."""
    exact = seconds / timestep
    nearest = round(exact)
    return int(nearest) if abs(exact - nearest) < _ROUNDING else math.ceil(exact)


class RateSchedule:
    """Due steps of named outputs; a rate of 0 turns an output off."""

    def __init__(self, rates: Mapping[str, float], timestep: float) -> None:
        self._timestep = timestep
        self._periods: dict[str, float] = {}
        for name, rate in rates.items():
            if not math.isfinite(rate) or rate < 0.0:
                raise ValueError(f"{name} rate {rate!r} Hz: use a finite rate >= 0 (0 turns it off)")
            if rate > 1.0 / timestep * (1.0 + _ROUNDING):
                raise ValueError(
                    f"{name} rate {rate:g} Hz is faster than the physics ({1.0 / timestep:g} Hz at a "
                    f"{timestep:g} s timestep); use at most {1.0 / timestep:g} Hz or a smaller --timestep"
                )
            if rate > 0.0:
                self._periods[name] = 1.0 / rate
        self._count: dict[str, int] = {}
        self._next: dict[str, int] = {}
        self.restart()

    @property
    def outputs(self) -> tuple[str, ...]:
        """The outputs that are on."""
        return tuple(self._periods)

    def restart(self) -> None:
        """A new episode: everything is due at step 0."""
        self._count = dict.fromkeys(self._periods, 0)
        self._next = dict.fromkeys(self._periods, 0)

    def next_due(self) -> int | None:
        """The earliest step at which something is due; None when every output is off."""
        return min(self._next.values()) if self._next else None

    def pop_due(self, step: int) -> list[str]:
        """The outputs due at or before ``step``, each scheduled on to its next due step after it."""
        due = [name for name, at in self._next.items() if at <= step]
        for name in due:
            count = self._count[name]
            at = self._next[name]
            while at <= step:
                count += 1
                at = steps_for(count * self._periods[name], self._timestep)
            self._count[name], self._next[name] = count, at
        return due
