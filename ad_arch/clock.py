"""Time for a skill's active object: the wall clock, or the simulator's clock.

In the simulator's lockstep mode time runs faster than the wall clock, so rate-driven skills
must pace themselves on sim time (``AD_CLOCK=sim``), not on ``time.sleep``.
"""

from __future__ import annotations

import logging
import os
import threading
import time
from typing import Protocol

import zenoh

from schemas.codec import DecodeError
from schemas.robot import SimClock as SimClockMessage

from .errors import ConfigError
from .keys import KeyLayout
from .wire import subscribe_typed

log = logging.getLogger("ad.clock")


class Clock(Protocol):
    def now(self) -> float: ...

    def wait_until(self, deadline: float, stop: threading.Event) -> bool:
        """Block until ``now() >= deadline``; False if ``stop`` was set first."""
        ...

    def close(self) -> None: ...


class WallClock:
    def now(self) -> float:
        return time.time()

    def wait_until(self, deadline: float, stop: threading.Event) -> bool:
        remaining = deadline - time.time()
        if remaining > 0:
            return not stop.wait(remaining)
        return not stop.is_set()

    def close(self) -> None:
        pass


class SimTimeClock:
    """Follows ``ad/<robot>/sim/clock``; before the first sample, time is 0."""

    def __init__(self, session: zenoh.Session, keys: KeyLayout) -> None:
        self._time = 0.0
        self._changed = threading.Condition()
        self._sub = subscribe_typed(session, keys.sim_clock(), SimClockMessage, self._on_clock,
                                    on_error=self._on_rejected)

    def _on_rejected(self, key: str, exc: DecodeError) -> None:
        log.warning("sim clock sample on %s rejected, the clock stays at %.3f s: %s", key, self._time, exc)

    def _on_clock(self, key: str, message: SimClockMessage) -> None:
        with self._changed:
            self._time = message.time
            self._changed.notify_all()

    def now(self) -> float:
        return self._time

    def wait_until(self, deadline: float, stop: threading.Event) -> bool:
        with self._changed:
            while self._time < deadline:
                if stop.is_set():
                    return False
                # Wake now and then to notice `stop`, which has no link to this condition.
                self._changed.wait(0.05)
        return not stop.is_set()

    def close(self) -> None:
        self._sub.undeclare()


def clock_from_env(session: zenoh.Session, keys: KeyLayout, value: str | None = None) -> Clock:
    choice = (value or os.environ.get("AD_CLOCK") or "wall").lower()
    if choice == "wall":
        return WallClock()
    if choice == "sim":
        return SimTimeClock(session, keys)
    raise ConfigError(f"AD_CLOCK={choice!r} is not a clock; use 'wall' or 'sim'")
