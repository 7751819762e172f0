"""The active object (Fig. 4 of the AD paper): what calls a skill's ``step`` while it is active.

A rate-driven skill steps on the active object's thread. An input-driven skill steps as soon as
its trigger sample is delivered, on the delivery thread, whenever the skill is not busy (the
lifecycle lock is free); otherwise the active object's thread steps it. Skipping the thread
hand-off is what keeps a data-object hop near the raw zenoh hop (see bench/bench_hop.py). Such a
step must not make blocking calls (activate, deactivate, status, listen: do those in
on_activate); set ``step_on_delivery = False`` on a skill whose step needs them.

The thread also does the work zenoh callbacks hand over, as they may not take the lifecycle lock:
children that stopped, and a finish asked for on a delivery thread.
"""

from __future__ import annotations

import logging
import threading
import time
import traceback
from collections.abc import Callable

from schemas.control import InputStale, SkillReport, SkillState

from ..clock import Clock
from ..errors import SkillContractError
from ..skill import Outcome, Skill
from .activation import Activation, WakeUp
from .children import Children
from .events import EventManager
from .heartbeat import HeartbeatSender
from .inputs import Inputs
from .local_bus import LocalBus
from .outputs import DataObjects

log = logging.getLogger("ad.server")

# A step this long (wall time) after the one before follows a gap of the process itself, not of
# its inputs' sources (as the activation handle's watch judges nobody on its own stall).
STARVED_S = 0.25


class ActiveObject:
    """Steps the skill at its rate or on its trigger, and drains what callbacks handed over."""

    def __init__(self, skill: Skill, activation: Activation, wake: WakeUp, clock: Clock, stop: threading.Event, *,
                 inputs: Inputs, outputs: DataObjects, events: EventManager, combining: Children | None,
                 on_child_stopped: Callable[[str, SkillReport], None],
                 finish: Callable[[Outcome], SkillReport], heartbeat: HeartbeatSender,
                 bus: LocalBus | None = None) -> None:
        cls = type(skill)
        self._skill = skill
        self._name = cls.name
        self._rate = cls.rate_hz
        self._step_on_delivery = cls.step_on_delivery
        self._activation = activation
        self._wake = wake
        self._clock = clock
        self._stop = stop
        self._inputs = inputs
        self._outputs = outputs
        self._events = events
        # A complex skill's step goes out combined with its children's commands.
        self._combining = combining
        self._on_child_stopped = on_child_stopped
        self._finish = finish
        self._heartbeat = heartbeat
        self._bus = bus
        self._notices: list[tuple[str, SkillReport]] = []
        self._last_step = 0.0  # monotonic time of the last step's start
        self._delivery = threading.local()
        self.steps = 0

    # ------------------------------------------------------------------ from callbacks
    def hand_over(self, child: str, report: SkillReport) -> None:
        """A child stopped (a zenoh callback): tell the skill on the active object's thread."""
        with self._wake.condition:
            self._notices.append((child, report))
            self._wake.condition.notify_all()

    def on_trigger(self) -> None:
        """A trigger sample was stored (on its delivery thread): step now if the skill is free."""
        activation = self._activation
        if not activation.ready:
            return
        if self._bus is not None and self._bus.publishing(self._name):
            self._wake.notify()  # a data cycle in a skill host came back to this skill: step on its own thread
            return
        if self._step_on_delivery and activation.lock.acquire(blocking=False):
            try:
                self._delivery.active = True
                self._step_locked(activation.generation)
            finally:
                self._delivery.active = False
                activation.lock.release()
            if activation.pending_finish is not None:
                self._wake.notify()
        else:
            self._wake.notify()

    def refuse_on_delivery(self, what: str) -> None:
        """Raise if a step on a delivery thread makes the blocking call ``what``."""
        if getattr(self._delivery, "active", False):
            raise SkillContractError(
                f"{self._name}.step() called {what}, a blocking call, while stepping on its trigger's delivery "
                f"thread; call it from on_activate, or set `step_on_delivery = False` on {type(self._skill).__name__}")

    # ------------------------------------------------------------------ the thread
    def run(self) -> None:
        activation, condition = self._activation, self._wake.condition
        while not self._stop.is_set():
            with condition:
                while not activation.active and not self._notices and not self._stop.is_set():
                    condition.wait()
            self._drain()
            if self._stop.is_set():
                return
            generation = activation.generation
            if not activation.active:
                continue
            if self._rate:
                self._run_at_rate(generation, 1.0 / self._rate)
            else:
                self._run_on_trigger(generation)

    def _drain(self) -> None:
        """Work handed over by callbacks: children that stopped, a finish requested on delivery."""
        with self._wake.condition:
            notices, self._notices = self._notices, []
        activation = self._activation
        with activation.lock:
            for child, report in notices:
                self._on_child_stopped(child, report)
            if activation.pending_finish is not None and activation.active:
                self._finish(activation.pending_finish)

    def _run_at_rate(self, generation: int, period: float) -> None:
        deadline = self._clock.now()
        while self._activation.generation == generation and not self._stop.is_set():
            self._drain()
            self._step_once(generation)
            deadline += period
            now = self._clock.now()
            if deadline < now:  # overran: keep the rate, skip the missed ticks
                deadline = now
            if not self._clock.wait_until(deadline, self._stop):
                return

    def _run_on_trigger(self, generation: int) -> None:
        activation, condition, inputs = self._activation, self._wake.condition, self._inputs
        while True:
            with condition:
                while (not inputs.trigger_due() and activation.generation == generation
                       and activation.pending_finish is None and not self._notices and not self._stop.is_set()):
                    condition.wait()
            self._drain()
            if activation.generation != generation or self._stop.is_set():
                return
            if inputs.trigger_due():
                self._step_once(generation)

    # ------------------------------------------------------------------ one step
    def _step_once(self, generation: int) -> None:
        activation = self._activation
        with activation.lock:
            self._step_locked(generation)
            if activation.pending_finish is not None and activation.active:
                self._finish(activation.pending_finish)

    def _step_locked(self, generation: int) -> None:
        """One step (lifecycle lock held). A finish it asks for is left for the active object."""
        activation = self._activation
        if (activation.generation != generation or activation.state is not SkillState.ACTIVE
                or not activation.ready or activation.pending_finish):
            return
        beat, inputs = self._heartbeat, self._inputs
        started = time.monotonic()  # one reading for the checks below: this runs on every sample
        if beat.expired(started):  # resumed after its activator gave up on it: nothing stale goes out
            return
        resumed = started - self._last_step > STARVED_S
        self._last_step = started
        # After a gap of its own (this process stopped or starved) the samples that waited for it
        # may not be delivered yet: the inputs are judged at the next step, not on that gap.
        stale = None if resumed or not inputs.can_go_stale else inputs.stale(self._clock.now())
        if stale is not None:  # no step on an input whose source went quiet: it would command on old data
            self._events.emit("input_stale", InputStale(input=stale.input, source=stale.source,
                                                         silent_for=stale.silent_for, stale_after=stale.stale_after))
            activation.pending_finish = Outcome(SkillState.FAILED, detail=(
                f"input {stale.input} from {stale.source} is stale: no sample for {stale.silent_for:.2f} s (more "
                f"than its stale_after of {stale.stale_after:g} s); is its source running and reachable?"))
            return
        values = inputs.take()
        beat.busy_since = started
        try:
            result = self._skill.step(**values)
            outputs = self._outputs.validate(result)
            self.steps += 1
        except Exception as exc:
            log.error("%s.step raised:\n%s", self._name, traceback.format_exc())
            activation.pending_finish = Outcome(SkillState.FAILED, detail=f"step raised {type(exc).__name__}: {exc}")
            return
        finally:
            beat.busy_since = None
        if beat.expired():  # the step itself outlasted the activator's patience
            return
        provenance = inputs.taken_provenance
        if self._combining is None:
            self._outputs.send(outputs, provenance)
            return
        failure = self._combining.send_step(outputs, provenance)
        if failure is not None:
            activation.pending_finish = failure
