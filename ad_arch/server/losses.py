"""Samples lost on a skill's inputs, and on the child commands a complex skill combines: counted
per stream (its status), logged, and told as the ``samples_lost`` event, at most once per
``EVENT_INTERVAL_S`` per stream so a lossy stream cannot flood the event stream (what is lost in
between is added up into the next event)."""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field

from schemas.control import SamplesLost

from .events import EventManager

log = logging.getLogger("ad.server")

EVENT_INTERVAL_S = 1.0


@dataclass
class _Untold:
    key: str
    count: int = 0
    sources: set[str] = field(default_factory=set)


class LostSamples:
    """The lost-sample count of every input, and the events that tell of them."""

    def __init__(self, events: EventManager, inputs: Iterable[str] = (), interval: float = EVENT_INTERVAL_S) -> None:
        self._events = events
        self._interval = interval
        self._lock = threading.Lock()
        # Streams known in advance (a skill's inputs) count from 0; others from their first gap.
        self._totals = dict.fromkeys(inputs, 0)
        self._untold: dict[str, _Untold] = {}
        self._told_at: dict[str, float] = {}
        self._timers: dict[str, threading.Timer] = {}

    def counter(self, name: str, key: str) -> Callable[[int, str], None]:
        """What the subscriber of input ``name`` calls with each gap: ``(count, source)``."""
        def on_miss(count: int, source: str) -> None:
            self.record(name, key, count, source)
        return on_miss

    def record(self, name: str, key: str, count: int, source: str) -> None:
        with self._lock:
            first = self._totals.get(name, 0) == 0
            self._totals[name] = self._totals.get(name, 0) + count
            untold = self._untold.setdefault(name, _Untold(key))
            untold.count += count
            untold.sources.add(source)
            wait = self._told_at.get(name, -self._interval) + self._interval - time.monotonic()
            if wait > 0:
                if name not in self._timers:
                    timer = self._timers[name] = threading.Timer(wait, self._tell, (name,))
                    timer.daemon = True
                    timer.start()
                return
        if first:
            log.warning("input %s lost %d sample(s) on %s from %s (later losses are counted in `ad status` "
                        "and told as samples_lost events)", name, count, key, source)
        self._tell(name)

    def _tell(self, name: str) -> None:
        with self._lock:
            self._timers.pop(name, None)
            untold = self._untold.pop(name, None)
            if untold is None:
                return
            self._told_at[name] = time.monotonic()
            total = self._totals[name]
        self._events.emit("samples_lost", SamplesLost(input=name, key=untold.key, count=untold.count, total=total,
                                                      sources=sorted(untold.sources)))

    def total(self, name: str) -> int:
        with self._lock:
            return self._totals.get(name, 0)

    def flush(self) -> None:
        """Tell now what is still untold (the inputs are released: no later event would tell it)."""
        with self._lock:
            timers, self._timers = self._timers, {}
        for name, timer in timers.items():
            timer.cancel()
            self._tell(name)
