"""Zenoh access control for the key layout: who may do what, on which keys, through the router.

Every process is a client of one router, so the router sees every message and is where the
rules apply (``access_control`` in its config only). Each process authenticates twice, with
its mTLS certificate (common name = its role) and its user name (= its role); an ACL subject
requires both, so a stolen password without the matching key, or the reverse, gets nothing.

Zenoh's rules, which shape everything below (zenoh 1.x ``authorization.rs``):

- ``default_permission: deny``: whatever no rule allows is dropped, silently.
- A rule allows a message only if one of its key expressions *includes* the message's key
  expression: a subscriber on ``ad/r/**`` needs a rule on ``ad/r/**``, not on its parts.
- ``ingress`` is what a process sends into the router, ``egress`` what the router sends on to
  a process. A put must be allowed ingress from the publisher and egress to each subscriber;
  a query ingress from the caller and egress to the queryable; the reply the other way round.
- Declarations and liveliness are messages too: a queryable that may not be declared never
  receives a query, a token that may not be sent to a caller is never seen by it.

The grants (``P`` is ``ad/<robot>``; "reads" are subscriptions and ``get``s):

- every role: liveliness queries and subscriptions on ``P/alive/**``, and sees every token;
- skill ``S``: publishes, serves and replies under ``P/skills/S/**`` and declares the token
  ``P/alive/skills/S``; reads other skills' data objects, events and reports, the sensors,
  the sim clock and events, and actuator states; asks every skill's ``ctl/status``, and
  activates, deactivates and registers as a listener only as itself (``ctl/<op>/S``: the
  request's requester must be the caller its key names, so the name is bound to the
  certificate); gets data objects, sensors and actuator states (a sensorimotor skill under a
  complex skill learns the holder from the state) and reads and writes long-term memory;
- an actuator's owner (``approach`` in the main system) may also claim that actuator and put
  on its ``cmd`` key, a reflex on its ``reflex`` key; nobody else may (so no skill can hold
  an actuator it cannot command, which would block the owner);
- ``sim``: publishes and serves sensors, ``P/sim/**`` and actuator states, serves the claim
  and ``sim/ctl`` queryables, and is the only role that may subscribe to (and receive)
  ``cmd`` and ``reflex`` keys; it declares ``P/alive/sim``;
- ``memory``: serves ``P/memory/**`` and declares ``P/alive/memory``;
- ``user`` (the ``ad`` CLI, scripts, tests): calls every skill's ``ctl/**`` under any caller
  name (users act for themselves and may stand in for anyone), the sim's
  services and memory, gets and subscribes to everything except ``cmd`` and ``reflex``
  keys, declares tokens under ``P/alive/clients/*``; it may not command an actuator.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Literal

from ..keys import CALLER_OPS

Flow = Literal["ingress", "egress"]
AclMessage = Literal[
    "put", "delete", "declare_subscriber", "query", "reply", "declare_queryable",
    "liveliness_token", "liveliness_query", "declare_liveliness_subscriber",
]
ACL_MESSAGES: tuple[AclMessage, ...] = (
    "put", "delete", "declare_subscriber", "query", "reply", "declare_queryable",
    "liveliness_token", "liveliness_query", "declare_liveliness_subscriber",
)

RoleKind = Literal["sim", "memory", "skill", "user"]


@dataclass(frozen=True)
class Grant:
    """Messages a role may exchange on some keys, in one direction through the router."""

    purpose: str
    flow: Flow
    messages: tuple[AclMessage, ...]
    keys: tuple[str, ...]


@dataclass(frozen=True)
class Role:
    """One identity: its certificate's common name and its user name are both ``name``."""

    name: str
    kind: RoleKind
    commands: tuple[str, ...] = ()  # actuators it may claim and put commands on
    reflexes: tuple[str, ...] = ()  # actuators whose reflex key it may put on


def _both_ways(purpose: str, sends: tuple[AclMessage, ...], receives: tuple[AclMessage, ...],
               keys: Sequence[str]) -> list[Grant]:
    """A grant in and its mirror out: what a role sends on keys, and what it gets back on them."""
    grants = [Grant(f"{purpose}-in", "ingress", sends, tuple(keys))]
    if receives:
        grants.append(Grant(f"{purpose}-out", "egress", receives, tuple(keys)))
    return grants


def role_grants(role: Role, robot: str) -> list[Grant]:
    """Every grant of ``role`` on robot ``robot``; see the module docstring for the design."""
    p = f"ad/{robot}"
    # ``<key>/@shm``: frames' slot headers (ad_arch.frames); no wildcard matches a verbatim chunk.
    reads_skills = [f"{p}/skills/*/data/*", f"{p}/skills/*/data/*/@shm", f"{p}/skills/*/events/*",
                    f"{p}/skills/*/report"]
    reads_robot = [f"{p}/sensors/*", f"{p}/sensors/*/@shm", f"{p}/sim/clock", f"{p}/sim/events/*",
                   f"{p}/actuators/*/state"]
    grants: list[Grant] = [
        # Liveliness: discovery and crash detection for everyone; a token itself says only
        # that a process of that name is up.
        Grant("liveliness-in", "ingress", ("liveliness_query", "declare_liveliness_subscriber"), (f"{p}/alive/**",)),
        Grant("liveliness-out", "egress", ("liveliness_token", "liveliness_query", "declare_liveliness_subscriber"),
              (f"{p}/alive/**",)),
        # A frame publisher's token on <key>/@shm tells readers to read the slot headers (ad_arch.frames).
        Grant("frames-liveliness-in", "ingress", ("liveliness_query", "declare_liveliness_subscriber"),
              (f"{p}/sensors/*/@shm", f"{p}/skills/*/data/*/@shm")),
        Grant("frames-liveliness-out", "egress",
              ("liveliness_token", "liveliness_query", "declare_liveliness_subscriber"),
              (f"{p}/sensors/*/@shm", f"{p}/skills/*/data/*/@shm")),
    ]
    if role.kind == "skill":
        own = f"{p}/skills/{role.name}/**"
        # Activate, deactivate and listen only as itself: those keys end with the caller's name.
        as_itself = [f"{p}/skills/*/ctl/{op}/{role.name}" for op in CALLER_OPS]
        calls = [f"{p}/skills/*/ctl/status", *as_itself, f"{p}/skills/*/data/*", f"{p}/sensors/*",
                 *(f"{p}/actuators/{a}/claim" for a in role.commands), f"{p}/actuators/*/state",
                 f"{p}/sim/clock", f"{p}/memory/**"]
        outputs = [own, f"{p}/skills/{role.name}/data/*/@shm", *(f"{p}/actuators/{a}/cmd" for a in role.commands),
                   *(f"{p}/actuators/{a}/reflex" for a in role.reflexes)]
        grants += [
            Grant("token", "ingress", ("liveliness_token",),
                  (f"{p}/alive/skills/{role.name}", f"{p}/skills/{role.name}/data/*/@shm")),
            *_both_ways("publish", ("put",), ("declare_subscriber",), outputs),
            *_both_ways("serve", ("declare_queryable", "reply"), ("query",), [own]),
            # `ad list` asks every skill's status with one wildcard query, `ad get` may read
            # data objects so; a query reaches a queryable only if a rule includes its key.
            Grant("serve-wildcards-out", "egress", ("query",), (f"{p}/skills/*/ctl/status", f"{p}/skills/*/data/*")),
            *_both_ways("subscribe", ("declare_subscriber",), ("put",), [*reads_skills, *reads_robot]),
            *_both_ways("call", ("query",), ("reply", "declare_queryable"), calls),
            # The queryables it calls as itself are declared for every caller (`ctl/<op>/*`).
            Grant("call-queryables-out", "egress", ("declare_queryable",), (f"{p}/skills/*/ctl/*/*",)),
        ]
    elif role.kind == "sim":
        served = [f"{p}/sensors/*", f"{p}/actuators/*/claim", f"{p}/actuators/*/state", f"{p}/sim/**"]
        grants += [
            Grant("token", "ingress", ("liveliness_token",), (f"{p}/alive/sim", f"{p}/sensors/*/@shm")),
            *_both_ways("publish", ("put",), ("declare_subscriber",),
                        [f"{p}/sensors/*", f"{p}/sensors/*/@shm", f"{p}/actuators/*/state", f"{p}/sim/**"]),
            *_both_ways("serve", ("declare_queryable", "reply"), ("query",), served),
            *_both_ways("commands", ("declare_subscriber",), ("put",),
                        [f"{p}/actuators/*/cmd", f"{p}/actuators/*/reflex"]),
        ]
    elif role.kind == "memory":
        grants += [
            Grant("token", "ingress", ("liveliness_token",), (f"{p}/alive/memory",)),
            *_both_ways("serve", ("declare_queryable", "reply"), ("query",), [f"{p}/memory/**"]),
        ]
    elif role.kind == "user":
        reads = [f"{p}/skills/**", f"{p}/sensors/*", f"{p}/actuators/*/state", f"{p}/sim/**", f"{p}/memory/**"]
        calls = [f"{p}/skills/*/ctl/status", f"{p}/skills/*/ctl/*/*", f"{p}/skills/*/data/*", f"{p}/sensors/*",
                 f"{p}/actuators/*/state", f"{p}/sim/**", f"{p}/memory/**"]
        grants += [
            Grant("token", "ingress", ("liveliness_token",), (f"{p}/alive/clients/*",)),
            *_both_ways("subscribe", ("declare_subscriber",), ("put",), reads),
            *_both_ways("call", ("query",), ("reply", "declare_queryable"), calls),
        ]
    else:  # pragma: no cover - RoleKind is closed
        raise ValueError(f"unknown role kind {role.kind!r}")
    return grants


def access_control(roles: Iterable[Role], robot: str) -> dict[str, Any]:
    """The router's ``access_control`` section: one subject and one policy per role."""
    rules: list[dict[str, Any]] = []
    subjects: list[dict[str, Any]] = []
    policies: list[dict[str, Any]] = []
    for role in roles:
        rule_ids = []
        for grant in role_grants(role, robot):
            rule_id = f"{role.name}:{grant.purpose}"
            rule_ids.append(rule_id)
            rules.append({"id": rule_id, "permission": "allow", "flows": [grant.flow],
                          "messages": list(grant.messages), "key_exprs": list(grant.keys)})
        subjects.append({"id": role.name, "cert_common_names": [role.name], "usernames": [role.name]})
        policies.append({"id": role.name, "rules": rule_ids, "subjects": [role.name]})
    return {"enabled": True, "default_permission": "deny", "rules": rules, "subjects": subjects,
            "policies": policies}


def roles_for(*, skills: Sequence[str], users: Sequence[str], actuator_owners: Mapping[str, Sequence[str]],
              reflex_owners: Mapping[str, Sequence[str]], sim: str = "sim", memory: str = "memory") -> list[Role]:
    """The roles of a system: the simulator, memory, each skill and each user."""
    def owned(table: Mapping[str, Sequence[str]], skill: str) -> tuple[str, ...]:
        return tuple(sorted(a for a, owners in table.items() if skill in owners))

    roles = [Role(sim, "sim"), Role(memory, "memory")]
    roles += [Role(s, "skill", commands=owned(actuator_owners, s), reflexes=owned(reflex_owners, s)) for s in skills]
    roles += [Role(u, "user") for u in users]
    return roles
