"""The simulation loop's inbox: everything that arrives, handled in arrival order between iterations.

Zenoh's callbacks only decode, check the sender against the claim book and put an item here;
the loop, which owns the SimWorld, drains it.
"""

from __future__ import annotations

import threading
from collections import deque

from simulator.actuators import OwnerCommand, ReflexCommand, Rejection
from simulator.claims import ClaimChanged
from simulator.services import ServiceCall

InboxItem = OwnerCommand | ReflexCommand | Rejection | ServiceCall | ClaimChanged
# What may be handled while the loop waits for the wall clock: it touches only the actuators.
_COMMANDS = (OwnerCommand, ReflexCommand, Rejection)


class Inbox:
    def __init__(self) -> None:
        self._items: deque[InboxItem] = deque()
        self._ready = threading.Condition()

    def put(self, item: InboxItem) -> None:
        with self._ready:
            self._items.append(item)
            self._ready.notify()

    def drain(self) -> list[InboxItem]:
        with self._ready:
            items = list(self._items)
            self._items.clear()
            return items

    def _command_first(self) -> bool:
        return bool(self._items) and isinstance(self._items[0], _COMMANDS)

    def wait_for_commands(self, timeout: float) -> list[InboxItem]:
        """The commands (and rejected commands) at the head of the inbox, waiting up to ``timeout``
        seconds for one; what follows the first other item stays, in order, for the next drain."""
        with self._ready:
            self._ready.wait_for(self._command_first, timeout)
            commands: list[InboxItem] = []
            while self._command_first():
                commands.append(self._items.popleft())
            return commands

    def wait(self, timeout: float) -> None:
        """Return when an item is there, or after ``timeout`` seconds."""
        with self._ready:
            if not self._items:
                self._ready.wait(timeout)
