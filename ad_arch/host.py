"""What runs a skill: the services a skill's hooks call, and how a skill is bound to them.

A :class:`~ad_arch.skill.Skill` never talks to zenoh itself. Its services (``now``, ``report``,
``emit``, ``succeed``, ``fail``, ``activate``, ``listen``, ``memory`` ...) go to the
:class:`SkillHost` it is attached to. Two hosts exist, and nothing else attaches skills:

- :class:`ad_arch.server.SkillServer`: the skill as a process on the zenoh network;
- :class:`ad_arch.testing.SkillHarness`: the skill in-process, with a controllable clock, given
  inputs and captured outputs (unit tests, training, in-process experiments).

A host binds a skill with :func:`attach` (a ``with`` block) or :func:`bind` and :func:`release`
for as long as it runs it.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Mapping
from contextlib import contextmanager
from typing import TYPE_CHECKING, Any, Protocol

from schemas import Message

if TYPE_CHECKING:
    from schemas.control import Event, SkillStatus

    from .client import ActivationHandle
    from .memory import LongTermMemory
    from .skill import Outcome, Skill


class SkillHost(Protocol):
    """The services a running skill's hooks reach through ``Skill``'s methods."""

    @property
    def activation_id(self) -> str | None:
        """The current activation's id (None when not active)."""

    def now(self) -> float:
        """The skill's clock: wall time, or the simulator's clock when it runs in lockstep."""

    def publish_report(self, *, progress: float | None = None, error: float | None = None,
                       detail: str = "") -> None: ...

    def emit(self, event: str, payload: Message | None = None) -> None: ...

    def request_finish(self, outcome: Outcome) -> None: ...

    def activate_child(self, skill: str, params: Message | Mapping[str, Any] | None, *,
                       timeout: float) -> ActivationHandle: ...

    def deactivate_child(self, skill: str) -> None: ...

    def status_of(self, skill: str) -> SkillStatus: ...

    def listen_events(self, skill: str, event: str, callback: Callable[[Event], None]) -> None: ...

    def unlisten_all(self) -> None: ...

    def memory_for(self, skill: Skill) -> LongTermMemory:
        """The long-term memory client this skill reads and writes records with."""


def bind(skill: Skill, host: SkillHost) -> None:
    """Make ``host`` serve ``skill``'s hooks until :func:`release`; one host at a time."""
    skill._bind(host)


def release(skill: Skill) -> None:
    """Unbind ``skill`` from its host; its services then raise until it is bound again."""
    skill._bind(None)


@contextmanager
def attach(skill: Skill, host: SkillHost) -> Iterator[Skill]:
    """Bind ``skill`` to ``host`` for the ``with`` block."""
    bind(skill, host)
    try:
        yield skill
    finally:
        release(skill)
