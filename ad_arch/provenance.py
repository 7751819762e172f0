"""The provenance of a sample, carried in its zenoh attachment (:class:`schemas.provenance.Provenance`).

The attachment leaves every message's schema as it is: a sample without one descends from no
camera frame (or from a publisher that does not trace), and reads the same. The framework carries
it, not the skills (see docs/latency.md):

- a typed subscription of the server stamps ``<skill> received`` on a sample's provenance once the
  sample is decoded, and keeps it with the input's latest value;
- a step's outputs go out with the newest provenance among the inputs it consumed (the latest
  render), stamped ``<skill> sent`` just before the put;
- a complex skill's combination on a child command goes out with that command's provenance; one
  at its step, with its step's;
- in a skill host, a hand-over between siblings (:mod:`ad_arch.server.local_bus`) carries the
  provenance object itself, stamped ``sent`` and ``received`` as a zenoh hop is.

An attachment that does not decode as a provenance leaves the sample valid: it carries no
provenance, and the first such attachment on each key is logged (the rest counted).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable
from typing import TypeVar, overload

import zenoh

from schemas import Message, decode_as, encode
from schemas.codec import DecodeError
from schemas.provenance import HopEvent, Provenance

from .wire import SampleRejections, SequencedSubscriber

M = TypeVar("M", bound=Message)

_rejected = SampleRejections("provenance attachment")


def provenance_of(sample: zenoh.Sample, key: str) -> Provenance | None:
    """The provenance a sample carries, or None (no attachment, or one that is not a provenance)."""
    attachment = sample.attachment
    return None if attachment is None else _read(attachment, key)


def _read(attachment: zenoh.ZBytes, key: str) -> Provenance | None:
    try:
        return decode_as(attachment.to_bytes(), Provenance)
    except DecodeError as exc:
        _rejected.reject(key, exc)
        return None


def received(sample: zenoh.Sample, key: str, node: str) -> Provenance | None:
    """The sample's provenance with the hop ``<node> received`` stamped now (call it once decoded)."""
    attachment = sample.attachment
    return None if attachment is None else with_received(_read(attachment, key), node)


def with_sent(provenance: Provenance | None, node: str) -> Provenance | None:
    """``provenance`` with the hop ``<node> sent`` stamped now (None stays None)."""
    return None if provenance is None else provenance.with_hop(node, HopEvent.SENT, time.time())


def sent(provenance: Provenance | None, node: str) -> bytes | None:
    """The attachment for an output of ``node`` that descends from ``provenance``, stamped now."""
    stamped = with_sent(provenance, node)
    return None if stamped is None else encode(stamped)


def with_received(provenance: Provenance | None, node: str) -> Provenance | None:
    """``provenance`` with the hop ``<node> received`` stamped now: a hand-over in a skill host."""
    return None if provenance is None else provenance.with_hop(node, HopEvent.RECEIVED, time.time())


def newest(provenances: Iterable[Provenance | None]) -> Provenance | None:
    """The provenance of the latest render among ``provenances`` (None if none has one)."""
    best: Provenance | None = None
    for provenance in provenances:
        if provenance is not None and (best is None or provenance.rendered > best.rendered):
            best = provenance
    return best


def rejected_attachments() -> int:
    """How many attachments this process could not read as a provenance."""
    return _rejected.count()


@overload
def subscribe_traced(session: zenoh.Session, key: str, schema: type[M],
                     callback: Callable[[str, M, Provenance | None], None], *, node: str,
                     on_error: Callable[[str, DecodeError], None], on_miss: None = None,
                     allowed_origin: zenoh.Locality | None = None) -> zenoh.Subscriber[None]: ...


@overload
def subscribe_traced(session: zenoh.Session, key: str, schema: type[M],
                     callback: Callable[[str, M, Provenance | None], None], *, node: str,
                     on_error: Callable[[str, DecodeError], None],
                     on_miss: Callable[[int, str], None],
                     allowed_origin: zenoh.Locality | None = None) -> SequencedSubscriber: ...


def subscribe_traced(session: zenoh.Session, key: str, schema: type[M],
                     callback: Callable[[str, M, Provenance | None], None], *, node: str,
                     on_error: Callable[[str, DecodeError], None],
                     on_miss: Callable[[int, str], None] | None = None,
                     allowed_origin: zenoh.Locality | None = None) -> zenoh.Subscriber[None] | SequencedSubscriber:
    """:func:`ad_arch.wire.subscribe_typed` on a concrete ``key``, the callback also given each
    sample's provenance with ``<node> received`` stamped once the sample is decoded; with
    ``on_miss``, also ``on_miss(count, publisher)`` for each gap in a publisher's sequence numbers.
    ``allowed_origin``: zenoh's, e.g. REMOTE for a skill host's (whose siblings hand over in process)."""
    concrete = str(zenoh.KeyExpr(key))

    def on_sample(sample: zenoh.Sample) -> None:
        try:
            message = decode_as(sample.payload.to_bytes(), schema)
        except DecodeError as exc:
            on_error(concrete, exc)
            return
        # Inline for a sample without an attachment (most data descends from no frame): no calls.
        attachment = sample.attachment
        callback(concrete, message, None if attachment is None else received(sample, concrete, node))
    if on_miss is None:
        if allowed_origin is None:
            return session.declare_subscriber(key, on_sample)
        return session.declare_subscriber(key, on_sample, allowed_origin=allowed_origin)
    return SequencedSubscriber(session, key, on_sample, on_miss=on_miss, allowed_origin=allowed_origin)
