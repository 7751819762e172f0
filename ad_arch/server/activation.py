"""What the parts of a skill server share: the current activation, the active object's wake-up,
and how a skill's hooks are run."""

from __future__ import annotations

import logging
import threading
import traceback
from collections.abc import Callable
from typing import Protocol

from schemas import Message
from schemas.control import SkillState

from ..contract import hook_error
from ..skill import Outcome

log = logging.getLogger("ad.server")


class Undeclarable(Protocol):
    """A zenoh entity the server declared and undeclares when it stops."""

    def undeclare(self) -> None: ...


class Activation:
    """The state of the skill's current activation.

    ``lock`` is the lifecycle lock: activating, stepping and finishing hold it. It is held across
    network calls (a hook may activate other skills), so a zenoh callback never waits for it: a
    callback reads these fields, or tries the lock without blocking (stepping on delivery).
    """

    def __init__(self) -> None:
        self.lock = threading.RLock()
        self.state = SkillState.IDLE
        self.holder: str | None = None
        # Requested detached: the holder's liveliness token going away does not end it.
        self.detached = False
        self.id: str | None = None
        self.params: Message | None = None
        # The activators above this skill, its own activator last: who may hold its actuators.
        self.chain: list[str] = []
        # Bumped when an activation starts and ends: callbacks of an earlier one are ignored.
        self.generation = 0
        # True between a successful on_activate and the end of the activation: only then may step run.
        self.ready = False
        self.pending_finish: Outcome | None = None
        # The process went unheard for longer than its activator waits (see .heartbeat): the
        # activation is over for the activator, so nothing more is sent for it.
        self.expired = False

    @property
    def active(self) -> bool:
        return self.state is SkillState.ACTIVE


class WakeUp:
    """What the active object waits on. Callbacks change what it waits for (input counts, notices)
    under ``lock``; the hot paths take ``lock`` itself, a C lock without the condition's frames."""

    def __init__(self) -> None:
        self.lock = threading.Lock()
        self.condition = threading.Condition(self.lock)

    def notify(self) -> None:
        with self.condition:
            self.condition.notify_all()


def run_hook(skill: str, fn: Callable[[], object], hook: str) -> str | None:
    """Run one of the skill's hooks: None, or what it raised as a message (logged with its traceback)."""
    try:
        fn()
    except Exception as exc:
        log.error("%s.%s raised:\n%s", skill, hook, traceback.format_exc())
        return hook_error(hook, exc)
    return None
