"""What ``ad record`` and ``ad replay`` select: refs as ``ad get`` takes them, with wildcards, as key expressions."""

from __future__ import annotations

from collections.abc import Sequence

from ..keys import ROOT, KeyLayout

_WILDCARDS = ("*", "$*")


def robot_selection(keys: KeyLayout, *, commands: bool = True) -> list[str]:
    """Every key of the robot's layout that carries samples, as disjoint key expressions.

    Not ``ad/<robot>/**`` as one: under the secure profile the router's access rules grant a
    user subscriptions to these parts (and never to actuator commands, which only the simulator
    may receive), and a subscription to the whole namespace would be refused as one."""
    parts = [f"{keys.prefix}/skills/**", f"{keys.prefix}/sensors/*", f"{keys.prefix}/actuators/*/state"]
    if commands:
        parts += [f"{keys.prefix}/actuators/*/cmd", f"{keys.prefix}/actuators/*/reflex"]
    return [*parts, f"{keys.prefix}/sim/**", f"{keys.prefix}/memory/**"]


def resolve_selection(keys: KeyLayout, refs: Sequence[str]) -> list[str]:
    """Refs as ``ad get`` takes them (``sensors/camera``, ``watch/*``, full keys) -> key expressions;
    none is the whole robot namespace (:func:`robot_selection`)."""
    if not refs:
        return robot_selection(keys)
    exprs = []
    for ref in refs:
        head, sep, tail = ref.partition("/")
        if ref.startswith(f"{ROOT}/") or not any(w in ref for w in _WILDCARDS) or not sep or not tail:
            exprs.append(keys.resolve(ref))
        elif head in ("sensors", "sim", "actuators", "memory"):
            exprs.append(f"{keys.prefix}/{ref}")
        else:  # SKILL/OBJECT with wildcards: that skill's data objects
            exprs.append(f"{keys.prefix}/skills/{head}/data/{tail}")
    return exprs
