"""Camera frames between processes: inline for anyone, in shared memory for readers on the host.

A frame publisher has two publications of the same frames (docs/frames.md):

- ``<key>``, the key every consumer knows (``sensors/camera``, a skill's data object): the frame
  inline, its header then its pixels (schemas.frames). It is published only while something
  subscribes to it (zenoh's matching status), so a robot whose readers all share its host pays
  nothing for it. A reader on another host, the recorder, ``ad sub`` and the web view read this.
- ``<key>/@shm``: the header alone, naming the slot of the publisher's shared-memory ring
  (ad_arch.frame_ring) that holds the pixels. ``@shm`` is a verbatim chunk: no wildcard matches
  it, so only readers that ask for it by name get these headers.

A frame publisher holds a liveliness token on ``<key>/@shm``. A reader (``subscribe_frames``, what
a skill's frame inputs use) subscribes to ``<key>/@shm`` and reads ``<key>`` inline too until a
publisher's token is there and one of its frames was read from its ring; so a publisher of inline
frames that knows nothing of rings (a replay, another driver) still reaches it. It maps the ring a
header names, once per ring. Mapping is how it knows it shares the publisher's host: the ring
must be there and carry the token the header names, which a file of the same name on another
machine or in another container does not. If it cannot map the ring, it keeps reading ``<key>``,
the pixels inline, for good. A publisher that has no ring (no ``/dev/shm``, or shared memory
turned off) sends its frames inline on ``<key>/@shm`` too.

A frame read in place is a read-only view of the ring slot, valid until the publisher has
written ``slots - 1`` more frames; ``CameraImage.intact()`` says whether it still is. A header
that arrives after its slot was reused is an overrun: the reader drops it, counts it and reports
it (a FrameOverrun to the subscriber's error handler: a skill's ``input_rejected`` event).
"""

from __future__ import annotations

import contextlib
import logging
import threading
from collections.abc import Callable
from pathlib import Path
from typing import Any, Generic, Protocol, TypeGuard, TypeVar

import zenoh

from schemas import Message
from schemas.codec import DecodeError, encode
from schemas.frames import CameraImage, RingSlot, pack_header, unpack_frame
from schemas.provenance import Provenance

from .delivery import Stream, declare_plain_publisher
from .errors import FrameOverrun
from .frame_ring import DEFAULT_SLOTS, RING_DIR, FrameRing, RingReader, RingUnavailable, SlotView, rings_supported
from .provenance import provenance_of, received, subscribe_traced
from .wire import SampleRejections

log = logging.getLogger("ad.frames")

F = TypeVar("F", bound=CameraImage)

RING_CHUNK = "@shm"


class Undeclarable(Protocol):
    def undeclare(self) -> None: ...

MAPPED_RINGS = 4  # rings a reader keeps mapped: a stream's frames may come from a relay's sources
# Frames a reader remembers having delivered, so that a copy coming the other way is not delivered
# again: while a reader switches, an inline copy may arrive after newer frames read in place.
RECENT_FRAMES = 16


def ring_key(key: str) -> str:
    """Where the slot headers of the frames on ``key`` go."""
    return f"{key}/{RING_CHUNK}"


def is_frame_schema(schema: type[Message]) -> TypeGuard[type[CameraImage]]:
    return issubclass(schema, CameraImage)


class _Matching:
    """Whether a publisher has subscribers, kept up to date by zenoh's matching listener."""

    def __init__(self, publisher: zenoh.Publisher) -> None:
        self.matching = False
        self._changes = threading.Condition()
        self._listener = publisher.declare_matching_listener(self._changed)
        initial: object = publisher.matching_status  # a MatchingStatus, whatever its stub says
        self._set(bool(getattr(initial, "matching", initial)))

    def _changed(self, status: zenoh.MatchingStatus) -> None:
        self._set(status.matching)

    def _set(self, matching: bool) -> None:
        with self._changes:
            self.matching = matching
            self._changes.notify_all()

    def wait(self, timeout: float) -> bool:
        with self._changes:
            return self._changes.wait_for(lambda: self.matching, timeout)

    def undeclare(self) -> None:
        with contextlib.suppress(Exception):  # zenoh raises its own error type when it is already gone
            self._listener.undeclare()


class FramePublisher:
    """Publishes frames on ``key``: in a shared-memory ring for readers on this host, inline for the rest.

    ``slots`` is the ring's length: a frame read in place stays valid for ``slots - 1`` later
    frames. ``shared_memory=False`` sends every frame inline on both keys.
    """

    def __init__(self, session: zenoh.Session, key: str, schema: type[CameraImage] = CameraImage, *,
                 slots: int = DEFAULT_SLOTS, shared_memory: bool = True, ring_dir: Path = RING_DIR,
                 **publisher_options: Any) -> None:
        if slots < 2:
            raise ValueError(f"a frame ring needs at least 2 slots (got {slots}); the default is {DEFAULT_SLOTS}")
        self.key = key
        self.slots = slots
        self._ring_dir = ring_dir
        self._use_ring = shared_memory and rings_supported(ring_dir)
        # Plain publishers, whose matching status says who listens (readers count lost frames by their numbers).
        self._inline = declare_plain_publisher(session, key, schema, Stream.FRAME, **publisher_options)
        self._slotted = declare_plain_publisher(session, ring_key(key), schema, Stream.FRAME, **publisher_options)
        self._inline_matching = _Matching(self._inline)
        self._slotted_matching = _Matching(self._slotted)
        # Tells readers a frame publisher serves the key: they read <key>/@shm, not <key>.
        self._token = session.liveliness().declare_token(ring_key(key))
        self._ring: FrameRing | None = None
        self._lock = threading.Lock()
        self.rings_made = 0  # ring generations: one, plus one per frame size the slots could not hold
        self.overruns = 0  # frames passed on from another ring that were overwritten before they were sent

    def put(self, frame: CameraImage, *, attachment: bytes | None = None) -> None:
        """Publish ``frame`` to whoever reads it, each the cheapest way it can (``attachment``: its
        provenance, ad_arch.provenance)."""
        with self._lock:
            if self._slotted_matching.matching:
                self._slotted.put(self._slot_header(frame), attachment=attachment)
            if self._inline_matching.matching:
                wire = encode(frame)
                if frame.intact():  # a frame passed on from a ring may have been overwritten meanwhile
                    self._inline.put(wire, attachment=attachment)
                else:
                    self.overruns += 1
                    log.warning("frame %d for %s was overwritten in its source's ring before it was sent "
                                "inline (%d so far); not sent", frame.frame, self.key, self.overruns)

    def _slot_header(self, frame: CameraImage) -> bytes:
        if not self._use_ring:
            return encode(frame)
        source = frame.__pydantic_private__["_backing"]  # type: ignore[index]
        if isinstance(source, SlotView):
            # Read in place from a ring on this host and passed on unchanged: passed on by reference,
            # valid as long as its source's slot is (its readers check that as they do for any slot).
            ring_of = source.ring
            return pack_header(frame, RingSlot(ring_of.token, ring_of.pid, source.slot, source.seq))
        size = len(frame.data)
        ring = self._ring
        try:
            if ring is None or size > ring.capacity:
                if ring is not None:
                    ring.close()
                ring = self._ring = FrameRing(size, self.slots, self._ring_dir)
                self.rings_made += 1
            slot, seq = ring.write(frame.data)
        except OSError as exc:  # /dev/shm full or gone: the frames go inline from now on
            log.warning("frame ring for %s failed (%s); publishing its frames inline", self.key, exc)
            self._use_ring = False
            return encode(frame)
        return pack_header(frame, RingSlot(ring.token, ring.pid, slot, seq))

    def wait_for_readers(self, timeout: float, *, inline: bool = False) -> bool:
        """Whether a reader subscribes (to the slot headers, or with ``inline`` to the inline key) within
        ``timeout`` s: zenoh's matching status, for a publisher that must not start before its readers."""
        return (self._inline_matching if inline else self._slotted_matching).wait(timeout)

    @property
    def ring(self) -> FrameRing | None:
        return self._ring

    def undeclare(self) -> None:
        with self._lock:
            with contextlib.suppress(Exception):
                self._token.undeclare()
            for matching in (self._inline_matching, self._slotted_matching):
                matching.undeclare()
            for publisher in (self._slotted, self._inline):
                with contextlib.suppress(Exception):
                    publisher.undeclare()
            if self._ring is not None:
                self._ring.close()
                self._ring = None


class FrameSubscriber(Generic[F]):
    """Frames of ``key`` for ``callback(key, frame)``: read in place when on the publisher's host, else inline.

    Undeclare it like a zenoh subscriber. ``overruns`` counts frames dropped because their slot
    was reused before they were read; ``inline`` says whether it reads the inline key now: while
    no frame publisher of ad_arch serves the key (a replay, another driver), or for good once the
    ring is not on this host.
    """

    def __init__(self, session: zenoh.Session, key: str, schema: type[F],
                 callback: Callable[[str, F, Provenance | None], None], *, node: str = "",
                 on_error: Callable[[str, DecodeError], None] | None = None,
                 on_miss: Callable[[int, str], None] | None = None, shared_memory: bool = True,
                 ring_dir: Path = RING_DIR) -> None:
        self.key = str(zenoh.KeyExpr(key))
        self._session = session
        self._schema = schema
        self._callback = callback
        self._node = node
        self._on_error = on_error or SampleRejections(f"frame subscriber of {key}").reject
        self._on_miss = on_miss
        self._ring_dir = ring_dir
        self._readers: dict[int, RingReader] = {}
        self._mode = threading.Condition()
        self._delivered = threading.Lock()
        self._last: tuple[int, float] = (0, 0.0)  # the frame delivered last
        # Not to deliver one twice: the last RECENT_FRAMES delivered, oldest first (a dict keeps
        # the order and looks a frame up without a scan).
        self._recent: dict[tuple[int, float], None] = {}
        self.overruns = 0
        self._ring_failed = not shared_memory
        self._ring_publisher = False  # a FramePublisher's liveliness token is on <key>/@shm
        self._ring_read = False  # a frame of that publisher was read from its ring
        self._inline_sub: Undeclarable | None = None
        self._slotted_sub: zenoh.Subscriber[None] | None = None
        self._alive_sub: zenoh.Subscriber[None] | None = None
        self._closed = False
        self._update()  # inline until a ring publisher is known
        if shared_memory:
            self._slotted_sub = session.declare_subscriber(ring_key(key), self._on_slotted)
            self._alive_sub = session.liveliness().declare_subscriber(ring_key(key), self._on_token, history=True)

    @property
    def inline(self) -> bool:
        return self._inline_sub is not None

    @property
    def ring_unavailable(self) -> bool:
        """Whether it found the publisher's ring is not on this host (it reads inline for good)."""
        return self._ring_failed

    def wait_inline(self, inline: bool, timeout: float) -> bool:
        """Whether it reads inline (``inline``) or in place (not) within ``timeout`` s."""
        with self._mode:
            return self._mode.wait_for(lambda: self.inline is inline, timeout)

    def _on_token(self, sample: zenoh.Sample) -> None:
        self._ring_publisher = sample.kind == zenoh.SampleKind.PUT
        if not self._ring_publisher:
            self._ring_read = False  # the next publisher's ring must be read before inline is let go
            with self._delivered:
                self._recent.clear()  # a restarted publisher numbers its frames from 1 again
        self._update()

    def _update(self, reason: RingUnavailable | None = None) -> None:
        """Subscribe to the inline key while it is needed, and only then."""
        retired: list[Undeclarable] = []
        with self._mode:
            if self._closed:
                return
            if reason is not None and not self._ring_failed:
                self._ring_failed = True
                log.info("frames of %s come inline: %s", self.key, reason)
                if self._slotted_sub is not None:
                    retired.append(self._slotted_sub)
                    self._slotted_sub = None
            # Inline until a ring publisher's frame was read in place: no gap while it switches.
            want_inline = self._ring_failed or not (self._ring_publisher and self._ring_read)
            if want_inline and self._inline_sub is None:
                self._inline_sub = subscribe_traced(self._session, self.key, self._schema, self._deliver,
                                                    node=self._node or "frames", on_error=self._on_error,
                                                    on_miss=self._on_miss)
            elif not want_inline and self._inline_sub is not None:
                retired.append(self._inline_sub)
                self._inline_sub = None
            self._mode.notify_all()
        for sub in retired:
            # Not from zenoh's own callback thread, which may be delivering to it right now.
            threading.Thread(target=_undeclare, args=(sub,), name="frames-switch", daemon=True).start()

    def _deliver(self, key: str, frame: F, provenance: Provenance | None, *, counted: bool = False) -> None:
        # While it switches, a frame may come both ways, and the inline copy may come after newer
        # frames read in place: a copy of one delivered lately is dropped (a numbered one: frame 0
        # is "not numbered", and every such frame is delivered).
        number = frame.frame
        seen = (number, frame.stamp)
        with self._delivered:
            last = self._last[0]
            if number:  # only numbered frames are remembered: an unnumbered one is never a copy
                recent = self._recent
                if seen in recent:
                    return
                if len(recent) == RECENT_FRAMES:
                    del recent[next(iter(recent))]  # forget the oldest
                recent[seen] = None
            self._last = seen
        if counted and self._on_miss is not None and last and number > last + 1:
            self._on_miss(number - last - 1, key)  # frames numbered past the last one read: lost
        self._callback(self.key, frame, provenance)

    def _provenance(self, sample: zenoh.Sample) -> Provenance | None:
        if sample.attachment is None:  # most frames here: no calls to find there is nothing to read
            return None
        return received(sample, self.key, self._node) if self._node else provenance_of(sample, self.key)

    def _on_slotted(self, sample: zenoh.Sample) -> None:
        if self._ring_failed:
            return
        payload = sample.payload.to_bytes()
        try:
            fields, ring, pixels, length = unpack_frame(payload)
        except ValueError as exc:
            self._on_error(self.key, DecodeError(f"invalid {self._schema.schema_name}: {exc}"))
            return
        if ring is None:  # a publisher without a ring sends its frames inline here too
            self._deliver(self.key, self._schema.of_payload(fields, payload, pixels), self._provenance(sample),
                          counted=True)
            if not self._ring_read:
                self._read_here()
            return
        reader = self._readers.get(ring.token)
        if reader is None:
            try:
                reader = RingReader(ring.pid, ring.token, self._ring_dir)
            except RingUnavailable as exc:
                self._update(exc)
                return
            if len(self._readers) >= MAPPED_RINGS:
                # The oldest: a generation its publisher replaced (it restarted, or its frames grew).
                del self._readers[next(iter(self._readers))]
            self._readers[ring.token] = reader
        try:
            view = reader.view(ring.slot, ring.seq, length)
        except ValueError as exc:
            self._on_error(self.key, DecodeError(f"invalid {self._schema.schema_name}: {exc}"))
            return
        if view is None:
            self.overruns += 1
            self._on_error(self.key, FrameOverrun(
                f"frame {fields['frame']} on {self.key} was overwritten in the publisher's ring before this reader "
                f"got to it ({self.overruns} so far): the reader is more than {reader.slots - 1} frames behind; "
                "make its step faster or give the publisher more slots"))
            return
        self._deliver(self.key, self._schema.of_ring_slot(fields, view, SlotView(reader, ring.slot, ring.seq)),
                      self._provenance(sample), counted=True)
        if not self._ring_read:
            self._read_here()

    def _read_here(self) -> None:
        """A frame publisher's frame came on <key>/@shm: <key> is no longer needed."""
        if not self._ring_read:
            self._ring_read = True
            self._update()

    def undeclare(self) -> None:
        with self._mode:
            self._closed = True
            subs = [s for s in (self._alive_sub, self._slotted_sub, self._inline_sub) if s is not None]
            self._alive_sub = self._slotted_sub = self._inline_sub = None
        for sub in subs:
            _undeclare(sub)


def _undeclare(entity: Undeclarable) -> None:
    with contextlib.suppress(Exception):  # zenoh raises its own error type when it is already gone
        entity.undeclare()


def subscribe_frames(session: zenoh.Session, key: str, schema: type[F],
                     callback: Callable[[str, F, Provenance | None], None], *, node: str = "",
                     on_error: Callable[[str, DecodeError], None] | None = None,
                     on_miss: Callable[[int, str], None] | None = None, **options: Any) -> FrameSubscriber[F]:
    """``subscribe_traced`` for frames: in place from a ring on this host, inline otherwise; each frame
    with its provenance (``<node> received`` stamped, with a ``node``), lost frames to ``on_miss``."""
    return FrameSubscriber(session, key, schema, callback, node=node, on_error=on_error, on_miss=on_miss, **options)
