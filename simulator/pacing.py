"""Wall-clock pacing of the simulation loop, and the figures that say how it keeps up.

``WallPacer`` maps simulation time to the wall clock in realtime mode. ``LoopMeter`` measures,
over a sliding window of wall time, the real-time factor (simulated seconds per wall second) and
the busy fraction (the share of wall time the loop spent working rather than waiting), so that
headroom is visible: busy 0.3 at factor 1.0 means the loop could run about three times faster.
"""

from __future__ import annotations

import time
from collections import deque
from collections.abc import Callable

# Behind the wall clock by more than this, the pacer gives up catching up and restarts from now:
# bursting through the backlog would publish a second of sensor data at once.
MAX_LAG_S = 0.25
_WAIT_SLICE_S = 0.05  # longest single sleep, so a stop request is seen promptly


class WallPacer:
    """Realtime pacing: simulation time ``t`` is due at wall time ``anchor_wall + (t - anchor_sim)``."""

    def __init__(self) -> None:
        self._anchor_wall = time.monotonic()
        self._anchor_sim = 0.0

    def restart(self, sim_time: float) -> None:
        """From now on, ``sim_time`` is due now (after a reset, a pause or a lag)."""
        self._anchor_wall = time.monotonic()
        self._anchor_sim = sim_time

    def wait_until(self, sim_time: float, stop_requested: Callable[[], bool],
                   sleep: Callable[[float], None] = time.sleep) -> float:
        """Sleep (``sleep(seconds)``, which may return early) until ``sim_time`` is due on the wall
        clock; returns the seconds slept."""
        due = self._anchor_wall + (sim_time - self._anchor_sim)
        start = time.monotonic()
        if start - due > MAX_LAG_S:
            self.restart(sim_time)
            return 0.0
        now = start
        while now < due and not stop_requested():
            sleep(min(due - now, _WAIT_SLICE_S))
            now = time.monotonic()
        return now - start


class LoopMeter:
    """Real-time factor and busy fraction over the last ``window`` seconds of wall time."""

    def __init__(self, window: float = 1.0) -> None:
        self._window = window
        # (wall time, sim time, seconds spent waiting since the previous sample)
        self._samples: deque[tuple[float, float, float]] = deque()
        self._waited = 0.0

    def waited(self, seconds: float) -> None:
        self._waited += seconds

    def sample(self, sim_time: float) -> None:
        now = time.monotonic()
        self._samples.append((now, sim_time, self._waited))
        self._waited = 0.0
        while len(self._samples) > 2 and now - self._samples[1][0] >= self._window:
            self._samples.popleft()

    def restart(self) -> None:
        """Forget the history (the sim time jumped, or it was paused)."""
        self._samples.clear()
        self._waited = 0.0

    def real_time_factor(self) -> float:
        if len(self._samples) < 2:
            return 0.0
        wall = self._samples[-1][0] - self._samples[0][0]
        simulated = self._samples[-1][1] - self._samples[0][1]
        return max(0.0, simulated / wall) if wall > 0.0 else 0.0

    def busy_fraction(self) -> float:
        if len(self._samples) < 2:
            return 0.0
        wall = self._samples[-1][0] - self._samples[0][0]
        waited = sum(s[2] for s in list(self._samples)[1:])
        return min(1.0, max(0.0, 1.0 - waited / wall)) if wall > 0.0 else 0.0
