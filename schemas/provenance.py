"""Where a message comes from: the camera frame it descends from and the wall stamps on its way.

A camera frame leaves the simulator with a :class:`Provenance` (its frame number, when its
render began and ended, and when it was sent); every skill whose step consumed it (or a message
descending from it) passes it on with two more hops, when the input was received and decoded
and when the output went out. The simulator adds its own receipt and the moment the command took
effect, and publishes the latencies between consecutive hops as ``sim/latency``
(:class:`schemas.sim.LatencyReport`).

Stamps are wall time (``time.time()``, seconds): they compare across the processes of one host,
and across hosts only as well as their clocks agree.
"""

from __future__ import annotations

import enum

from pydantic import Field, ValidationError

from .base import Message

# A message passes a handful of skills; one that claims more hops than this is not ours.
MAX_HOPS = 32


class HopEvent(str, enum.Enum):
    SENT = "sent"          # put on zenoh (after encoding)
    RECEIVED = "received"  # arrived and decoded
    APPLIED = "applied"    # a command took effect in the simulator


class Hop(Message):
    node: str = Field(min_length=1, max_length=64, description="the process or skill, e.g. 'watch'")
    event: HopEvent
    stamp: float = Field(description="wall time, s")


class Provenance(Message):
    """The frame a message descends from, and the hops since its render."""

    frame: int = Field(ge=0, description="the camera frame's number")
    render_started: float = Field(description="wall time the frame's render began, s")
    rendered: float = Field(description="wall time the frame's render completed, s")
    hops: list[Hop] = Field(default_factory=list, max_length=MAX_HOPS)

    def with_hop(self, node: str, event: HopEvent, stamp: float) -> Provenance:
        """This provenance one hop further (a new message: a provenance may be shared)."""
        # Validated construction rather than model_construct: pydantic's validator in C is the faster
        # of the two (about half the time, on every hop of a frame's way); the hops made are kept as they are.
        try:
            return Provenance(frame=self.frame, render_started=self.render_started, rendered=self.rendered,
                              hops=[*self.hops, Hop(node=node, event=event, stamp=stamp)])
        except ValidationError:  # past MAX_HOPS, or a node name too long: its next reader drops it, as ever
            return Provenance.model_construct(frame=self.frame, render_started=self.render_started,
                                              rendered=self.rendered, hops=[*self.hops, Hop.model_construct(
                                                  node=node, event=event, stamp=stamp)])
