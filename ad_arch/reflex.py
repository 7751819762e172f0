"""Reflex actions (section 2.2 of the AD paper): involuntary, priority responses to a stimulus.

A reflex is an always-active automatic skill. Each step it looks at its inputs and returns a
response for the actuators it overrides, or None when there is no stimulus. While responses
keep coming, the actuator server applies them instead of the owner's commands, whoever the
owner is; when they stop (for longer than the server's reflex timeout) the owner's commands
apply again. The response's intensity and duration follow the stimulus because it is
recomputed from the stimulus every step.

Reflexes report as events: ``reflex_on`` when the stimulus appears, ``reflex_off`` when it
is gone, each with the stimulus and the response.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, ClassVar

from pydantic import Field

from schemas import Message
from schemas.control import SkillKind

from .skill import Skill


class ReflexEvent(Message):
    reflex: str
    stimulus: float
    detail: str = ""
    intensity: float = Field(ge=0.0, le=1.0)


class Reflex(Skill):
    """Base of reflexes. Implement ``respond`` and ``stimulus_of``; declare ``overrides``."""

    kind = SkillKind.SENSORIMOTOR
    always_active = True
    overrides: ClassVar[Mapping[str, type[Message]]] = {}
    events = {"reflex_on": ReflexEvent, "reflex_off": ReflexEvent}

    _engaged = False

    def respond(self, **inputs: Any) -> tuple[float, float, Mapping[str, Message]] | None:
        """Return (stimulus, intensity in [0, 1], {actuator: command}) while stimulated, else None."""
        raise NotImplementedError

    def step(self, **inputs: Any) -> Mapping[str, Message] | None:
        response = self.respond(**inputs)
        if response is None:
            if self._engaged:
                self._engaged = False
                self.emit("reflex_off", ReflexEvent(reflex=self.name, stimulus=0.0, intensity=0.0,
                                                    detail="stimulus gone"))
            return None
        stimulus, intensity, commands = response
        if not self._engaged:
            self._engaged = True
            self.emit("reflex_on", ReflexEvent(reflex=self.name, stimulus=stimulus, intensity=intensity,
                                               detail=", ".join(sorted(commands))))
        return commands
