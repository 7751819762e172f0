"""A skill's report stream: the numbered reports of its activations, and the last one, for its status."""

from __future__ import annotations

import threading

import zenoh

from schemas import encode
from schemas.control import SkillReport, SkillState

from ..clock import Clock
from ..delivery import Stream, declare_publisher
from ..keys import KeyLayout
from .activation import Activation


class Reports:
    """Publishes ``report`` (reliable, never dropped: an activator waits on the final one)."""

    def __init__(self, session: zenoh.Session, keys: KeyLayout, skill: str, activation: Activation,
                 clock: Clock) -> None:
        self._skill = skill
        self._activation = activation
        self._clock = clock
        self._lock = threading.Lock()
        self._seq = 0
        self.last: SkillReport | None = None
        self._pub = declare_publisher(session, keys.report(skill), SkillReport, Stream.REPORT)

    def make(self, state: SkillState, *, final: bool = False, progress: float | None = None,
             error: float | None = None, detail: str = "") -> SkillReport:
        """The next report of the current activation, not published."""
        self._seq += 1
        return SkillReport(skill=self._skill, activation_id=self._activation.id, seq=self._seq,
                           stamp=self._clock.now(), state=state, final=final, progress=progress,
                           error=error, detail=detail)

    def publish(self, *, progress: float | None = None, error: float | None = None, detail: str = "",
                final: bool = False) -> SkillReport:
        with self._lock:
            report = self.make(self._activation.state, final=final, progress=progress, error=error, detail=detail)
            self.last = report
            self._pub.put(encode(report))
            return report
