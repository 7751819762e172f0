"""Size limits on control requests: in the router (secure profile) and in each server (always).

A control request is small (an activation with its parameters, a claim, a sim service call),
so a large one is a bug or an attack: it costs decoding and validation time on the server's
control thread, and memory on every hop. Two layers bound it:

- zenoh's ``low_pass_filter`` in the router's config drops oversized queries and puts on
  control keys before they reach a server (the link stays up; the caller sees no reply);
- :func:`check_control_payload`, called first by a server's control queryables, answers an
  oversized request with a ``too_large`` error reply, so a system without the secure profile
  is bounded too, and a caller that reaches a server directly learns why.
"""

from __future__ import annotations

from typing import Any

import zenoh

from ..errors import ConfigError
from ..wire import reply_error

CONTROL_PAYLOAD_LIMIT = 64 * 1024
"""Bytes of payload plus attachment a control request may carry (activation parameters included)."""


def control_keys(robot: str) -> list[str]:
    """The keys whose requests are control requests, bounded by :data:`CONTROL_PAYLOAD_LIMIT`."""
    p = f"ad/{robot}"
    return [f"{p}/skills/*/ctl/**", f"{p}/actuators/*/claim", f"{p}/sim/ctl/*"]


def low_pass_filter(robot: str, limit: int = CONTROL_PAYLOAD_LIMIT) -> list[dict[str, Any]]:
    """The router's ``low_pass_filter`` section: oversized control requests are dropped on entry.

    Actuator commands are bounded as well (a velocity command is a few dozen bytes), so an
    oversized one never reaches the simulator's decoder.
    """
    if limit < 1024:
        raise ConfigError(f"control payload limit {limit} is below 1024 bytes, too small for an activation; "
                          "use --control-payload-limit 1024 or more")
    p = f"ad/{robot}"
    return [
        {"id": "control-requests", "flows": ["ingress"], "messages": ["query"],
         "key_exprs": control_keys(robot), "size_limit": limit},
        {"id": "actuator-commands", "flows": ["ingress"], "messages": ["put"],
         "key_exprs": [f"{p}/actuators/*/cmd", f"{p}/actuators/*/reflex"], "size_limit": 4096},
    ]


def control_payload_size(query: zenoh.Query) -> int:
    size = 0 if query.payload is None else len(query.payload)
    if query.attachment is not None:
        size += len(query.attachment)
    return size


def check_control_payload(query: zenoh.Query, limit: int = CONTROL_PAYLOAD_LIMIT) -> bool:
    """True if ``query`` may be processed; otherwise it has been answered with a ``too_large`` error.

    Call it first in a control queryable's callback and return at once on False::

        if not check_control_payload(query):
            return
    """
    size = control_payload_size(query)
    if size <= limit:
        return True
    reply_error(query, "too_large",
                f"{query.key_expr} takes at most {limit} bytes of payload and attachment, got {size}; "
                "send a smaller request (large data belongs in a data object or in long-term memory)")
    return False
