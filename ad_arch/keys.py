"""The key layout: every zenoh key expression ad_arch uses is built here, and only here.

    ad/<robot>/skills/<skill>/data/<object>     data object: publication + latest-value queryable
    ad/<robot>/skills/<skill>/events/<event>    events of the skill's event manager
    ad/<robot>/skills/<skill>/report            state reports while active, and the final one
    ad/<robot>/skills/<skill>/ctl/activate/<caller>     queryable: ActivationRequest -> ActivationReply
    ad/<robot>/skills/<skill>/ctl/deactivate/<caller>   queryable: DeactivationRequest -> SkillReport
    ad/<robot>/skills/<skill>/ctl/status                queryable: -> SkillStatus
    ad/<robot>/skills/<skill>/ctl/listeners/<caller>    queryable: EventRegistration -> Ack
    ad/<robot>/alive/skills/<skill>             liveliness token of a running skill
    ad/<robot>/alive/clients/<client>           liveliness token of a user or script
    ad/<robot>/alive/sim                        liveliness token of the sensor/actuator server
    ad/<robot>/sensors/<sensor>                 sensor publication + latest-value queryable
    ad/<robot>/actuators/<actuator>/cmd         movement commands (from the owner only)
    ad/<robot>/actuators/<actuator>/claim       queryable: claim / release ownership
    ad/<robot>/actuators/<actuator>/reflex      reflex overrides: win over the owner while they last
    ad/<robot>/actuators/<actuator>/state       owner, last command, saturation
    ad/<robot>/sim/clock                        simulation time
    ad/<robot>/sim/truth                        ground truth, for evaluation only
    ad/<robot>/sim/latency                      camera-to-actuator latency per hop (docs/latency.md)
    ad/<robot>/sim/events/<event>               simulator and actuator events (watchdog, errors)
    ad/<robot>/sim/ctl/<service>                pause, step, reset, move_object, ...
    ad/<robot>/memory/<...>                     long-term memory

The robot namespace lets several robots share one zenoh network. A request that acts for a
requester (activate, deactivate, register a listener) carries the requester's name in its key
too, and the server refuses one whose payload names someone else: the router's access rules
(secure profile) then bind the name to the caller's certificate, as they can see keys only.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

from .errors import KeyLayoutError

ROOT = "ad"
_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]*$")
CONTROL_OPS = ("activate", "deactivate", "status", "listeners")
CALLER_OPS = ("activate", "deactivate", "listeners")  # their keys end with the caller's name


def check_name(name: str, what: str) -> str:
    """A name usable as one key chunk: letters, digits, '_', '-', '.' (no '/', '*', '$', '?')."""
    if not isinstance(name, str) or not _NAME.match(name):
        raise KeyLayoutError(
            f"{what} {name!r} cannot be part of a key expression; use letters, digits, "
            "'_', '-' or '.', starting with a letter or digit"
        )
    return name


WILDCARDS = ("*", "**")


def _name_or_wildcard(name: str, what: str) -> str:
    return name if name in WILDCARDS else check_name(name, what)


def is_wildcard(key: str) -> bool:
    """Whether a key expression may match more than one key."""
    return any(chunk in WILDCARDS or "*" in chunk for chunk in key.split("/"))


@dataclass(frozen=True)
class KeyLayout:
    robot: str

    def __post_init__(self) -> None:
        check_name(self.robot, "robot name")

    @property
    def prefix(self) -> str:
        return f"{ROOT}/{self.robot}"

    # skills
    def skill(self, skill: str) -> str:
        return f"{self.prefix}/skills/{check_name(skill, 'skill name')}"

    def data(self, skill: str, obj: str) -> str:
        return f"{self.skill(skill)}/data/{check_name(obj, 'data object name')}"

    def event(self, skill: str, event: str) -> str:
        return f"{self.skill(skill)}/events/{check_name(event, 'event name')}"

    def events(self, skill: str) -> str:
        return f"{self.skill(skill)}/events/*"

    def report(self, skill: str) -> str:
        return f"{self.skill(skill)}/report"

    def ctl(self, skill: str, op: str, caller: str | None = None) -> str:
        """The key of a control request; activate, deactivate and listeners name their caller."""
        if op not in CONTROL_OPS:
            raise KeyLayoutError(f"unknown control operation {op!r}; use one of {CONTROL_OPS}")
        base = f"{self.skill(skill)}/ctl/{op}"
        if op not in CALLER_OPS:
            if caller is not None:
                raise KeyLayoutError(f"control operation {op!r} names no caller; call ctl({skill!r}, {op!r})")
            return base
        if caller is None:
            raise KeyLayoutError(f"control operation {op!r} names its caller, the requester: "
                                 f"ctl({skill!r}, {op!r}, caller=<requester name>)")
        return f"{base}/{check_name(caller, 'caller name')}"

    def ctl_served(self, skill: str, op: str) -> str:
        """The key expression a skill serves ``op`` on: every caller's key."""
        return f"{self.skill(skill)}/ctl/{op}/*" if op in CALLER_OPS else self.ctl(skill, op)

    @staticmethod
    def caller_of(key: str) -> str:
        """The caller named by a control request's key (its last chunk)."""
        return key.rsplit("/", 1)[-1]

    def all_status(self) -> str:
        return f"{self.prefix}/skills/*/ctl/status"

    # liveliness
    def alive_skill(self, skill: str) -> str:
        return f"{self.prefix}/alive/skills/{check_name(skill, 'skill name')}"

    def alive_skills(self) -> str:
        return f"{self.prefix}/alive/skills/*"

    def alive_client(self, client: str) -> str:
        return f"{self.prefix}/alive/clients/{check_name(client, 'client name')}"

    def alive_sim(self) -> str:
        return f"{self.prefix}/alive/sim"

    def alive_any(self) -> str:
        return f"{self.prefix}/alive/**"

    # sensor and actuator servers
    def sensor(self, sensor: str) -> str:
        return f"{self.prefix}/sensors/{check_name(sensor, 'sensor name')}"

    def actuator(self, actuator: str, part: str) -> str:
        if part not in ("cmd", "claim", "state", "reflex"):
            raise KeyLayoutError(f"unknown actuator key {part!r}; use cmd, claim, state or reflex")
        return f"{self.prefix}/actuators/{check_name(actuator, 'actuator name')}/{part}"

    # simulator
    def sim_clock(self) -> str:
        return f"{self.prefix}/sim/clock"

    def sim_truth(self) -> str:
        return f"{self.prefix}/sim/truth"

    def sim_latency(self) -> str:
        return f"{self.prefix}/sim/latency"

    def sim_event(self, event: str) -> str:
        return f"{self.prefix}/sim/events/{check_name(event, 'event name')}"

    def sim_events(self) -> str:
        return f"{self.prefix}/sim/events/*"

    def sim_ctl(self, service: str) -> str:
        return f"{self.prefix}/sim/ctl/{check_name(service, 'service name')}"

    # long-term memory
    def memory(self, *path: str) -> str:
        return "/".join([f"{self.prefix}/memory", *(check_name(p, "memory key") for p in path)])

    def resolve(self, ref: str) -> str:
        """A user's short reference to a full key expression.

        ``skill/object`` is a data object, ``sensors/<name>`` a sensor, ``memory/<path>`` a
        long-term memory record; ``sim/...`` and ``actuators/...`` are under the robot's prefix;
        anything starting with ``ad/`` is already a key expression. A name may be a wildcard,
        ``*`` (one chunk) or ``**`` (any): ``watch/*``, ``sensors/*``, ``*/status``.
        """
        if ref.startswith(f"{ROOT}/"):
            return ref
        head, sep, tail = ref.partition("/")
        if not sep or not tail:
            raise KeyLayoutError(
                f"cannot resolve {ref!r}: use SKILL/OBJECT (a data object), sensors/NAME, "
                f"or a full key starting with '{ROOT}/'"
            )
        if head == "sensors":
            return f"{self.prefix}/sensors/{_name_or_wildcard(tail, 'sensor name')}"
        if head == "sim":
            return f"{self.prefix}/sim/{tail}"
        if head == "actuators":
            return f"{self.prefix}/actuators/{tail}"
        if head == "memory":
            return f"{self.prefix}/memory/{tail}"
        skill = _name_or_wildcard(head, "skill name")
        if skill == "**":
            raise KeyLayoutError(f"cannot resolve {ref!r}: the skill of SKILL/OBJECT is a name or '*'")
        return f"{self.prefix}/skills/{skill}/data/{_name_or_wildcard(tail, 'data object name')}"

    def skill_of(self, key: str) -> str | None:
        """The skill name inside a key under ``ad/<robot>/skills/`` or ``alive/skills/``."""
        for marker in (f"{self.prefix}/skills/", f"{self.prefix}/alive/skills/"):
            if key.startswith(marker):
                return key[len(marker):].split("/", 1)[0]
        return None
