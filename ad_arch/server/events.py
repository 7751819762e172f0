"""Events: the skill's event manager (its typed events and the skills registered for them), and its
subscriptions to other skills' events."""

from __future__ import annotations

import threading
from collections.abc import Callable, Mapping

import zenoh

from schemas import Message, encode
from schemas.control import Event

from ..client import Client, EventSubscription
from ..clock import Clock
from ..contract import BUILTIN_EVENTS, check_event
from ..delivery import Stream, declare_publisher
from ..keys import KeyLayout


class EventManager:
    """Publishes the skill's events (reliable) and keeps who registered for them (``ctl/listeners``)."""

    def __init__(self, session: zenoh.Session, keys: KeyLayout, skill: str,
                 events: Mapping[str, type[Message] | None], clock: Clock) -> None:
        self._skill = skill
        self._clock = clock
        self.declared: dict[str, type[Message] | None] = {**BUILTIN_EVENTS, **events}
        self._publishers = {
            event: declare_publisher(session, keys.event(skill, event), Event, Stream.EVENT)
            for event in self.declared}
        self._lock = threading.Lock()
        self._seq = 0
        self._listeners: set[str] = set()
        self._listeners_lock = threading.Lock()

    def emit(self, event: str, payload: Message | None = None) -> None:
        check_event(self._skill, self.declared, event, payload)
        with self._lock:
            self._seq += 1
            message = Event(name=event, source=self._skill, seq=self._seq, stamp=self._clock.now(), payload=payload)
            self._publishers[event].put(encode(message))

    def register(self, listener: str, subscribe: bool) -> None:
        with self._listeners_lock:
            if subscribe:
                self._listeners.add(listener)
            else:
                self._listeners.discard(listener)

    def forget(self, listener: str) -> None:
        """A listener whose process is gone."""
        self.register(listener, subscribe=False)

    def listeners(self) -> list[str]:
        return sorted(self._listeners)


class ListenedEvents:
    """The skill's registrations with other skills' event managers (``Skill.listen``), for one activation."""

    def __init__(self, client: Client) -> None:
        self._client = client
        self._lock = threading.Lock()
        self._subscriptions: list[EventSubscription] = []

    def listen(self, skill: str, event: str, callback: Callable[[Event], None]) -> None:
        subscription = self._client.events(skill, callback, event=event)
        with self._lock:
            self._subscriptions.append(subscription)

    def close_all(self) -> None:
        with self._lock:
            subscriptions, self._subscriptions = self._subscriptions, []
        for subscription in subscriptions:
            subscription.close()
