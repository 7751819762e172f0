"""The heartbeat of an active skill: how its activator tells a hung skill from a quiet one.

While an activation is ready, a thread of the server publishes a :class:`schemas.control.Heartbeat`
on the data key ``<skill>/data/heartbeat`` every ``period`` s (wall time, so a paused simulator
clock does not silence it), unless a step has been running for longer than the stall limit (a
deadlock, a ``step`` that never returns). A stopped process (SIGSTOP) sends none either. The
activator's :class:`ad_arch.client.ActivationHandle` takes the skill as not responding after
``timeout`` s without one, synthesises a failed final report, and a complex parent drops it from
its combinations.

The other side of it: when the process runs again after such a gap, its activation has been
ended by its activator. The first of the heartbeat thread or a step to see the gap marks the
activation expired, so nothing more is sent for it (no stale command), and the skill returns to
idle with a final report saying why.

An idle skill sends nothing and its heartbeat thread sleeps until the next activation is ready
(no timer runs while idle: an idle skill costs no CPU).
"""

from __future__ import annotations

import threading
import time

import zenoh

from schemas import encode
from schemas.control import Heartbeat, SkillState

from ..contract import HEARTBEAT_OBJECT
from ..delivery import Stream, declare_publisher
from ..keys import KeyLayout
from ..skill import Outcome
from ..zenoh_config import HEARTBEAT_MISSES, HEARTBEAT_PERIOD_S
from .activation import Activation, WakeUp

# A step may run this long (or two periods of the skill's rate, if longer) before the skill is stuck.
STALL_LIMIT_S = 0.5
# The process takes its own activation as ended after a gap of this share of the timeout (a little
# less than the activator waits, so that both sides agree despite the network's delay).
EXPIRY_SHARE = 0.8


def heartbeat_timing(rate_hz: float | None) -> tuple[float, float, float]:
    """(period, timeout, stall limit) in s for a skill stepping at ``rate_hz`` (None: on its trigger)."""
    stall = max(STALL_LIMIT_S, 2.0 / rate_hz) if rate_hz else STALL_LIMIT_S
    return HEARTBEAT_PERIOD_S, HEARTBEAT_PERIOD_S * HEARTBEAT_MISSES, stall


class HeartbeatSender:
    """Publishes the heartbeat of the current activation, and says when that activation has expired."""

    def __init__(self, session: zenoh.Session, keys: KeyLayout, skill: str, rate_hz: float | None,
                 activation: Activation, wake: WakeUp, stop: threading.Event) -> None:
        self._skill = skill
        self._activation = activation
        self._wake = wake
        self._stop = stop
        self.period, self.timeout, self.stall = heartbeat_timing(rate_hz)
        self._expiry = self.timeout * EXPIRY_SHARE
        self._pub = declare_publisher(session, keys.data(skill, HEARTBEAT_OBJECT), Heartbeat, Stream.HEARTBEAT)
        self._seq = 0
        self._lock = threading.Lock()
        # monotonic time of the last heartbeat sent in this activation (or of its start)
        self.last = time.monotonic()
        # when the step now running began, or None (set by the active object, read here)
        self.busy_since: float | None = None
        self._generation = -1
        # Set while an activation is ready (and to let the thread see a stop): the thread waits on it.
        self._armed = threading.Event()

    def start(self) -> None:
        """The activation is ready: its first heartbeat goes out now (lifecycle lock held)."""
        with self._lock:
            self._generation = self._activation.generation
            self._armed.set()
        self.last = time.monotonic()
        self.busy_since = None
        self._beat()

    def wake(self) -> None:
        """Let the thread see that the server stops (after its stop event is set)."""
        with self._lock:
            self._armed.set()

    def expired(self, now: float | None = None) -> bool:
        """Whether the current activation went unheard for longer than its activator waits (the
        process was stopped): then nothing more may be sent for it. On the hot path: cheap
        (``now``: a ``time.monotonic()`` reading just taken, if the caller has one)."""
        if (time.monotonic() if now is None else now) - self.last <= self._expiry:
            return False
        return self._expire()

    def _expire(self) -> bool:
        activation = self._activation
        if not activation.ready or activation.generation != self._generation:
            return False
        gap = time.monotonic() - self.last
        activation.expired = True
        if activation.pending_finish is None:
            activation.pending_finish = Outcome(
                SkillState.IDLE, detail=f"{self._skill} was not responding for {gap:.2f} s (more than its "
                                        f"heartbeat timeout of {self.timeout:g} s): its activator has ended "
                                        "this activation")
        self._wake.notify()
        return True

    def run(self) -> None:
        activation = self._activation
        while True:
            self._armed.wait()
            if self._stop.wait(self.period):
                return
            if not activation.ready or activation.generation != self._generation:
                self._disarm()
                continue
            if activation.expired:
                continue
            if self.expired():
                continue
            busy = self.busy_since
            if busy is not None and time.monotonic() - busy > self.stall:
                continue  # stuck in a step: the silence tells the activator
            self._beat()

    def _disarm(self) -> None:
        """The activation ended: sleep until the next one is ready (unless it already is)."""
        activation = self._activation
        with self._lock:
            if not self._stop.is_set() and not (activation.ready and activation.generation == self._generation):
                self._armed.clear()

    def _beat(self) -> None:
        with self._lock:
            self._seq += 1
            self.last = time.monotonic()
            message = Heartbeat(skill=self._skill, activation_id=self._activation.id, seq=self._seq,
                                stamp=time.time(), period=self.period, timeout=self.timeout)
            self._pub.put(encode(message))

    def undeclare(self) -> None:
        self._pub.undeclare()
