"""What ``ad record`` and ``ad replay`` select: refs as ``ad get`` takes them, with wildcards, as key expressions."""

from __future__ import annotations

from collections.abc import Sequence

from ..keys import ROOT, KeyLayout

_WILDCARDS = ("*", "$*")


def resolve_selection(keys: KeyLayout, refs: Sequence[str]) -> list[str]:
    """Refs as ``ad get`` takes them (``sensors/camera``, ``watch/*``, full keys) -> key expressions;
    none is the whole robot namespace."""
    if not refs:
        return [f"{keys.prefix}/**"]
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
