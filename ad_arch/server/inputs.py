"""A skill's inputs while it is active: a typed subscription per input, and each input's latest value.

Each subscription counts the samples missing from its publishers' numbered sequences
(:mod:`ad_arch.delivery`): the count per input is in the skill's status, and the
``samples_lost`` event tells of them (:mod:`.losses`)."""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass

import zenoh

from schemas import Message
from schemas.codec import DecodeError
from schemas.control import InputRejected
from schemas.provenance import Provenance

from ..clock import Clock
from ..frames import is_frame_schema, subscribe_frames
from ..keys import KeyLayout
from ..provenance import newest
from ..skill import Input, Skill
from ..wire import decode_sample_as
from .activation import Undeclarable, WakeUp
from .events import EventManager
from .local_bus import LocalBus, subscribe_data
from .losses import LostSamples

log = logging.getLogger("ad.server")


def input_key(keys: KeyLayout, spec: Input) -> str:
    """Where an input is read: its sensor, or its skill's data object."""
    return keys.sensor(spec.sensor) if spec.sensor else keys.data(spec.skill or "", spec.obj or "")


class Latest:
    """The latest value of an input, its provenance, how many samples arrived (the active object
    waits on it) and when the last one did, on the skill's clock."""

    __slots__ = ("arrived", "count", "provenance", "value")

    def __init__(self) -> None:
        self.value: Message | None = None
        self.provenance: Provenance | None = None
        self.count = 0
        self.arrived = 0.0


@dataclass(frozen=True)
class Stale:
    """An input with ``stale_after`` that has had no sample for longer than that."""

    input: str
    source: str
    silent_for: float
    stale_after: float


class Inputs:
    """Subscribes to the inputs for an activation; a sample that does not decode is rejected
    (logged, and the ``input_rejected`` event) and the input keeps its last good value."""

    def __init__(self, session: zenoh.Session, keys: KeyLayout, skill_cls: type[Skill], wake: WakeUp,
                 events: EventManager, clock: Clock, *, bus: LocalBus | None = None) -> None:
        self._session = session
        self._bus = bus
        self._clock = clock
        self._keys = keys
        self._node = skill_cls.name
        self._specs = skill_cls.inputs
        self._trigger = skill_cls.trigger
        self._wake = wake
        self._events = events
        self.latest: dict[str, Latest] = {name: Latest() for name in skill_cls.inputs}
        self._latest_items = tuple(self.latest.items())  # take() runs on every step: no view to build
        self._trigger_latest = self.latest.get(self._trigger or "")
        # The inputs that can go stale, checked on every step (most skills declare none).
        self._stale_specs = tuple((name, spec, self.latest[name]) for name, spec in self._specs.items()
                                  if spec.stale_after is not None)
        # The trigger's sample count at the last step: a step is due when the count is past it.
        self.stepped_count = 0
        # The newest provenance among the values the last take() returned: the step's outputs descend from it.
        self.taken_provenance: Provenance | None = None
        self._subs: list[Undeclarable] = []
        self.losses = LostSamples(events, skill_cls.inputs)

    def reset(self) -> None:
        """A new activation starts with no value on any input (and their silence from now)."""
        now = self._clock.now()
        with self._wake.condition:
            for latest in self.latest.values():
                latest.value, latest.provenance, latest.count, latest.arrived = None, None, 0, now
            self.stepped_count = 0

    def connect(self, on_trigger: Callable[[], None]) -> None:
        """Subscribe to every input; ``on_trigger`` runs on the delivery thread after each trigger sample."""
        for name, spec in self._specs.items():
            key = input_key(self._keys, spec)
            receiver = self._receiver(name, on_trigger if name == self._trigger else None)
            schema = spec.schema
            if is_frame_schema(schema) and self._bus is None:  # in place from a ring on the publisher's host
                self._subs.append(subscribe_frames(self._session, key, schema, receiver, node=self._node,
                                                   on_error=self._rejecter(name, key),
                                                   on_miss=self.losses.counter(name, key)))
            else:
                self._subs.append(subscribe_data(self._session, self._bus, key, schema, receiver, node=self._node,
                                                 on_error=self._rejecter(name, key),
                                                 on_miss=self.losses.counter(name, key)))
            # A late joiner starts from the data object's latest value rather than waiting;
            # the first step sees it once on_activate has run.
            for answer in self._session.get(key, timeout=0.5):
                if answer.ok is not None:
                    try:
                        value = decode_sample_as(answer.ok, spec.schema)
                    except DecodeError as exc:
                        self._reject(name, key, str(answer.ok.key_expr), exc)
                    else:
                        self._store(self.latest[name], value)
                    break

    def _receiver(self, name: str, on_trigger: Callable[[], None] | None
                  ) -> Callable[[str, Message, Provenance | None], None]:
        latest = self.latest[name]
        lock = self._wake.lock
        now = self._clock.now
        if on_trigger is None:
            def store(sample_key: str, value: Message, provenance: Provenance | None) -> None:
                with lock:
                    latest.value, latest.provenance = value, provenance
                    latest.count, latest.arrived = latest.count + 1, now()
            return store

        def store_and_trigger(sample_key: str, value: Message, provenance: Provenance | None) -> None:
            with lock:
                latest.value, latest.provenance = value, provenance
                latest.count, latest.arrived = latest.count + 1, now()
            on_trigger()
        return store_and_trigger

    def _rejecter(self, name: str, key: str) -> Callable[[str, DecodeError], None]:
        def on_error(sample_key: str, exc: DecodeError) -> None:
            self._reject(name, key, sample_key, exc)
        return on_error

    def _store(self, latest: Latest, value: Message) -> None:
        with self._wake.lock:
            latest.value, latest.provenance, latest.count, latest.arrived = (
                value, None, latest.count + 1, self._clock.now())

    def _reject(self, name: str, key: str, sample_key: str, exc: DecodeError) -> None:
        log.warning("input %s on %s rejected: %s", name, key, exc)
        self._events.emit("input_rejected", InputRejected(input=name, key=sample_key, reason=str(exc)))

    def take(self) -> dict[str, Message | None]:
        """The latest value of every input, for a step (which consumes the trigger's samples so far);
        their newest provenance is left in ``taken_provenance``."""
        with self._wake.lock:
            values = {name: latest.value for name, latest in self._latest_items}
            self.taken_provenance = newest([latest.provenance for _, latest in self._latest_items])
            if self._trigger_latest is not None:
                self.stepped_count = self._trigger_latest.count
        return values

    def stale(self, now: float) -> Stale | None:
        """The first input that declares ``stale_after`` and has been silent for longer, or None."""
        for name, spec, latest in self._stale_specs:
            limit = spec.stale_after
            if limit is not None and (silent := now - latest.arrived) > limit:
                return Stale(name, spec.source, silent, limit)
        return None

    @property
    def can_go_stale(self) -> bool:
        """Whether any input declares ``stale_after`` (else ``stale`` needs no clock reading)."""
        return bool(self._stale_specs)

    def trigger_due(self) -> bool:
        """Whether a trigger sample arrived since the last step (read under the wake-up lock)."""
        return self.latest[self._trigger or ""].count > self.stepped_count

    def forget_from(self, skill: str) -> None:
        """A skill that is (re)activated starts afresh: its data from an earlier activation is stale."""
        with self._wake.condition:
            for name, spec in self._specs.items():
                if spec.skill == skill:
                    self.latest[name].value = None
                    self.latest[name].provenance = None
                    if name == self._trigger:
                        self.stepped_count = self.latest[name].count

    def release(self) -> None:
        subs, self._subs = self._subs, []
        for sub in subs:
            sub.undeclare()
        self.losses.flush()
