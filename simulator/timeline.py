"""Where the served simulation is in time, counted in whole physics steps.

Sim time runs on across resets (so skills on ``AD_CLOCK=sim`` never see it go back); the
episode's steps restart at 0 on every reset and set the rate schedule.
"""

from __future__ import annotations


class Timeline:
    """Physics steps since the server started, and since the episode began."""

    def __init__(self, timestep: float) -> None:
        self.timestep = timestep
        self.total_steps = 0
        self.episode_start = 0  # the value of total_steps at the last reset

    @property
    def time(self) -> float:
        """Sim time in seconds since the server started."""
        # Rounded to the nanosecond so that stamps read 0.83, not 0.8300000000000001.
        return round(self.total_steps * self.timestep, 9)

    @property
    def episode_step(self) -> int:
        return self.total_steps - self.episode_start

    @property
    def episode_time(self) -> float:
        return self.episode_step * self.timestep

    def step_at(self, sim_time: float) -> int:
        """The server's step count at ``sim_time`` (a time of this timeline)."""
        return round(sim_time / self.timestep)

    def advance(self, steps: int) -> None:
        self.total_steps += steps

    def new_episode(self) -> None:
        self.episode_start = self.total_steps
