"""Camera frames on the wire: a fixed-size packed header, then the pixels, untouched.

A frame is the one message whose size is its pixels, so it is not a msgpack map: its payload is
``FRAME_HEADER`` (``HEADER_SIZE`` bytes, little-endian) followed by ``step * height`` pixel bytes,
and its zenoh encoding is ``application/ad-frame;<schema>``. A receiver copies the payload out of
zenoh once and reads the header with one ``struct`` call; the pixels stay where they are, and
``CameraImage.to_array()`` is a read-only numpy view of them. No msgpack or pydantic pass touches
the pixels.

The header is in the payload (not in a zenoh attachment) so that a payload is the whole frame:
the recorder keeps it as it came (lossless), a replay and ``ad get`` serve it as it is, and the
attachment stays free for per-sample transport metadata.

Header layout (``struct`` format ``FRAME_HEADER``)::

    magic        4s   b"ADF1"
    flags        H    FLAG_IN_RING: the pixels are in a shared-memory ring, not after the header
    encoding     B    index into PIXEL_ENCODINGS
    (reserved)   B
    width        I    px
    height       I    px
    step         I    bytes per row (>= width * channels)
    frame        Q    the camera's frame number
    stamp        d    capture time (the sensor's clock: sim time in the simulator)
    render_stamp d    wall-clock time (time.time()) the render completed; 0.0 when unknown
    ring_token   Q    the ring's generation token (0 unless FLAG_IN_RING)
    ring_pid     I    the ring's publisher process id (names the ring)
    slot         I    the ring slot holding the pixels
    slot_seq     Q    the slot's sequence number while it holds this frame

``frame`` and ``render_stamp`` are the frame's provenance: a result computed from a frame names
the frame it descends from by them.
"""

from __future__ import annotations

import enum
import struct
from collections.abc import Mapping
from math import isfinite
from typing import Any, ClassVar, NamedTuple, Protocol, Self, TypeVar

import numpy as np
from pydantic import ConfigDict, Field, PrivateAttr, model_validator

from .base import Binary, Message

FRAME_MIME = "application/ad-frame"
MAGIC = b"ADF1"
FRAME_HEADER = struct.Struct("<4sHBBIIIQddQIIQ")
HEADER_SIZE = FRAME_HEADER.size
FLAG_IN_RING = 1


class PixelEncoding(str, enum.Enum):
    RGB8 = "rgb8"
    BGR8 = "bgr8"
    MONO8 = "mono8"

    @property
    def channels(self) -> int:
        return 1 if self is PixelEncoding.MONO8 else 3


PIXEL_ENCODINGS: tuple[PixelEncoding, ...] = tuple(PixelEncoding)  # the header's encoding codes, in order
_CHANNELS: tuple[int, ...] = tuple(encoding.channels for encoding in PIXEL_ENCODINGS)  # by code


class FrameHeader(Message):
    """What a frame says about its pixels: size, layout, number and stamps (no pixels)."""

    frame: int = Field(ge=0)  # the camera's frame number, from 1 (0: not numbered)
    stamp: float  # capture time on the sensor's clock (sim time in the simulator)
    render_stamp: float = 0.0  # wall-clock time the render completed (time.time()); 0.0 when unknown
    width: int = Field(gt=0)
    height: int = Field(gt=0)
    encoding: PixelEncoding = PixelEncoding.RGB8
    step: int = Field(default=0, ge=0)  # bytes per row; 0 on input means packed rows (width * channels)

    @model_validator(mode="before")
    @classmethod
    def _packed_step(cls, data: object) -> object:
        if isinstance(data, dict) and not data.get("step"):
            encoding = PixelEncoding(data.get("encoding", PixelEncoding.RGB8))
            width = data.get("width")
            if isinstance(width, int):
                return {**data, "step": width * encoding.channels}
        return data

    @model_validator(mode="after")
    def _step_holds_a_row(self) -> FrameHeader:
        row = self.width * self.encoding.channels
        if self.step < row:
            raise ValueError(f"step {self.step} is shorter than a row of {self.width} {self.encoding.value} "
                             f"pixels ({row} bytes); set step >= {row}, or 0 for packed rows")
        return self


M = TypeVar("M", bound=Message)


def _assemble(cls: type[M], fields: dict[str, object], private: dict[str, object] | None = None) -> M:
    """An instance of ``cls`` from fields its caller has checked, without a validation pass.

    What ``model_construct`` does, without its per-field Python loop (~4x its cost, on every frame);
    tests/test_frames.py checks the result equals a validated construction.
    """
    message = cls.__new__(cls)
    object.__setattr__(message, "__dict__", fields)
    object.__setattr__(message, "__pydantic_fields_set__", set(fields))
    object.__setattr__(message, "__pydantic_extra__", None)
    object.__setattr__(message, "__pydantic_private__", private)
    return message


class RingSlot(NamedTuple):
    """Where a frame's pixels are when they are in a publisher's shared-memory ring."""

    token: int
    pid: int
    slot: int
    seq: int


class PixelBacking(Protocol):
    """What holds a frame's pixels when they are not its own bytes: it can tell they are still there."""

    def intact(self) -> bool: ...


class UnpackedFrame(NamedTuple):
    fields: dict[str, object]  # FrameHeader's fields, checked
    ring: RingSlot | None  # the pixels are in a ring (and ``pixels`` is empty)
    pixels: memoryview
    length: int  # the pixel bytes the header announces (step * height)


def pack_header(header: FrameHeader, ring: RingSlot | None = None) -> bytes:
    token, pid, slot, seq = ring or (0, 0, 0, 0)
    return FRAME_HEADER.pack(MAGIC, FLAG_IN_RING if ring else 0, PIXEL_ENCODINGS.index(header.encoding), 0,
                             header.width, header.height, header.step, header.frame, header.stamp,
                             header.render_stamp, token, pid, slot, seq)


def unpack_frame(payload: bytes) -> UnpackedFrame:
    """The header and the pixels (a view of ``payload``) of a frame payload.

    Raises ValueError saying what is wrong: too short, not a frame, an unknown encoding, bad
    numbers, or pixel bytes that do not match the header.
    """
    if len(payload) < HEADER_SIZE:
        raise ValueError(f"a frame payload starts with a {HEADER_SIZE}-byte header; got {len(payload)} bytes "
                         "(publish frames with ad_arch's codec: `encode(CameraImage(...))`)")
    (magic, flags, code, _, width, height, step, frame, stamp, render_stamp, token, pid, slot,
     seq) = FRAME_HEADER.unpack_from(payload)
    # One test for a good header (every frame of a stream), the reason found only for a bad one.
    if (magic != MAGIC or code >= len(_CHANNELS) or not width or not height or step < width * _CHANNELS[code]
            or not (isfinite(stamp) and isfinite(render_stamp))):
        raise ValueError(_bad_header(magic, code, width, height, step, stamp, render_stamp))
    encoding = PIXEL_ENCODINGS[code]
    fields: dict[str, object] = {"frame": frame, "stamp": stamp, "render_stamp": render_stamp, "width": width,
                                 "height": height, "encoding": encoding, "step": step}
    view = memoryview(payload)[HEADER_SIZE:]
    if flags & FLAG_IN_RING:
        if len(view):
            raise ValueError(f"a frame whose pixels are in a ring carries none inline (got {len(view)} bytes)")
        return UnpackedFrame(fields, RingSlot(token, pid, slot, seq), view, step * height)
    if len(view) != step * height:
        raise ValueError(f"frame {frame} has {len(view)} pixel bytes but {width}x{height} {encoding.value} with "
                         f"step {step} needs {step * height}")
    return UnpackedFrame(fields, None, view, step * height)


def _bad_header(magic: bytes, code: int, width: int, height: int, step: int, stamp: float,
                render_stamp: float) -> str:
    """What is wrong with a frame header that ``unpack_frame`` refused."""
    if magic != MAGIC:
        return f"not a frame payload (it starts {magic!r}, a frame starts {MAGIC!r})"
    if code >= len(PIXEL_ENCODINGS):
        return (f"unknown pixel encoding code {code}; known: "
                + ", ".join(f"{i}={e.value}" for i, e in enumerate(PIXEL_ENCODINGS)))
    encoding = PIXEL_ENCODINGS[code]
    if width == 0 or height == 0 or step < width * encoding.channels:
        return (f"bad frame size {width}x{height} step {step} ({encoding.value}); width and height "
                f"must be > 0 and step >= width * {encoding.channels}")
    return f"frame stamps must be finite (got stamp {stamp}, render_stamp {render_stamp})"


class CameraImage(FrameHeader):
    """A frame: its header and the raw pixel bytes (``step * height`` of them, row-major).

    ``data`` is bytes or a read-only view: of the payload it came in, or of a publisher's
    shared-memory ring (then ``intact()`` says whether the ring still holds it; see
    ad_arch.frames). ``to_array()`` is a read-only numpy view, never a copy.
    """

    wire_mime: ClassVar[str] = FRAME_MIME
    model_config = ConfigDict(json_schema_extra={
        "x-ad-wire": f"{FRAME_MIME}: a {HEADER_SIZE}-byte packed header (schemas.frames.FRAME_HEADER), then the "
                     "pixels; not a msgpack map"})

    data: Binary
    # The payload this frame was decoded from or built as (header and pixels), while ``data`` is its
    # pixel view: re-publishing the frame unchanged sends it without building it again.
    _wire: bytes | None = PrivateAttr(default=None)
    _wire_pixels: memoryview | None = PrivateAttr(default=None)
    _backing: PixelBacking | None = PrivateAttr(default=None)

    def __eq__(self, other: object) -> bool:
        # The same frame whichever way it was made: the payload cache is not part of it.
        return type(other) is type(self) and self.__dict__ == other.__dict__

    __hash__ = Message.__hash__

    @model_validator(mode="after")
    def _size_matches(self) -> CameraImage:
        expected = self.step * self.height
        if len(self.data) != expected:
            raise ValueError(
                f"data has {len(self.data)} bytes but {self.width}x{self.height} "
                f"{self.encoding.value} (step {self.step}) needs {expected}"
            )
        return self

    @classmethod
    def from_array(cls, pixels: np.ndarray, *, stamp: float, frame: int = 0, render_stamp: float = 0.0,
                   copy: bool = True) -> CameraImage:
        """A frame of a uint8 HxW (mono8) or HxWx3 (rgb8) array, its payload built with one copy.

        ``copy=False`` hands the array over instead (a renderer's fresh image): the frame keeps it,
        made read-only so that nobody changes the pixels under its readers, and copies it only when
        it is sent inline (a publisher on the readers' host copies it once, into its ring).
        """
        if pixels.dtype != np.uint8 or pixels.ndim not in (2, 3) or (pixels.ndim == 3 and pixels.shape[2] != 3):
            raise ValueError(f"expected a uint8 HxW or HxWx3 array, got {pixels.dtype} {pixels.shape}")
        if frame < 0 or not (isfinite(stamp) and isfinite(render_stamp)):
            raise ValueError(f"a frame needs frame >= 0 and finite stamps (got frame {frame}, stamp {stamp}, "
                             f"render_stamp {render_stamp})")
        encoding = PixelEncoding.MONO8 if pixels.ndim == 2 else PixelEncoding.RGB8
        height, width = pixels.shape[:2]
        if width == 0 or height == 0:
            raise ValueError(f"a frame needs at least one pixel, got shape {pixels.shape}")
        step = width * encoding.channels
        fields: dict[str, object] = {"frame": frame, "stamp": stamp, "render_stamp": render_stamp, "width": width,
                                     "height": height, "encoding": encoding, "step": step}
        if not copy:
            owned = np.ascontiguousarray(pixels)
            owned.flags.writeable = False
            fields["data"] = owned.data.cast("B")
            return _assemble(cls, fields, {"_wire": None, "_wire_pixels": None, "_backing": None})
        header = FRAME_HEADER.pack(MAGIC, 0, PIXEL_ENCODINGS.index(encoding), 0, width, height, step, frame, stamp,
                                   render_stamp, 0, 0, 0, 0)
        wire = b"".join((header, np.ascontiguousarray(pixels).data))
        return cls.of_payload(fields, wire, memoryview(wire)[HEADER_SIZE:])

    def model_copy(self, *, update: Mapping[str, Any] | None = None, deep: bool = False) -> Self:
        copied = super().model_copy(update=update, deep=deep)
        if update:  # another frame now: the payload it was built as is not its own
            copied.__pydantic_private__ = {**(self.__pydantic_private__ or {}), "_wire": None, "_wire_pixels": None}
        return copied

    @classmethod
    def of_payload(cls, fields: dict[str, object], wire: bytes, pixels: memoryview) -> Self:
        """The frame of checked header ``fields`` (``unpack_frame``) whose pixels are ``pixels``, a view of ``wire``."""
        fields["data"] = pixels
        return _assemble(cls, fields, {"_wire": wire, "_wire_pixels": pixels, "_backing": None})

    @classmethod
    def of_ring_slot(cls, fields: dict[str, object], pixels: memoryview, backing: PixelBacking) -> Self:
        """A frame of checked header ``fields`` (``unpack_frame``) whose ``pixels`` are a read-only view of a
        shared-memory ring slot (ad_arch.frames)."""
        fields["data"] = pixels
        return _assemble(cls, fields, {"_wire": None, "_wire_pixels": None, "_backing": backing})

    @property
    def header(self) -> FrameHeader:
        return _assemble(FrameHeader, {name: self.__dict__[name] for name in FrameHeader.model_fields})

    @property
    def from_ring(self) -> bool:
        """Whether the pixels are read in place from a publisher's shared-memory ring."""
        return self.__pydantic_private__["_backing"] is not None  # type: ignore[index]

    def intact(self) -> bool:
        """Whether the pixels are still this frame's: always for a frame in its own bytes; for one read in
        place from a shared-memory ring, until the publisher reuses the slot (see docs/frames.md)."""
        backing: PixelBacking | None = self.__pydantic_private__["_backing"]  # type: ignore[index]
        return backing is None or backing.intact()

    def to_array(self) -> np.ndarray:
        """The pixels as a read-only HxW or HxWx3 uint8 view (``.copy()`` to keep or change them)."""
        channels = self.encoding.channels
        rows = np.frombuffer(self.data, dtype=np.uint8, count=self.step * self.height).reshape(self.height, self.step)
        if self.step != self.width * channels:
            rows = rows[:, :self.width * channels]
        pixels = rows.reshape((self.height, self.width, 3) if channels == 3 else (self.height, self.width))
        pixels.flags.writeable = False
        return pixels


def encode_frame(image: CameraImage) -> bytes:
    """The payload of ``image``: its header, then its pixels (one copy, none if it is unchanged)."""
    private = image.__pydantic_private__  # a dict lookup: a private attribute's is ~20x slower
    wire: bytes | None = private["_wire"]  # type: ignore[index]
    # A frame is frozen and model_copy(update=...) drops the payload: the same pixels are the same frame.
    if wire is not None and image.data is private["_wire_pixels"]:  # type: ignore[index]
        return wire
    return b"".join((pack_header(image), image.data))


def decode_frame(payload: bytes, cls: type[CameraImage]) -> CameraImage:
    """The frame in ``payload``, its ``data`` a view of it; ValueError says what is wrong."""
    fields, ring, pixels, _ = unpack_frame(payload)
    if ring is not None:
        raise ValueError(f"frame {fields['frame']}'s pixels are in a shared-memory ring, which only a reader on "
                         "the publisher's host maps; read frames with ad_arch.frames.subscribe_frames")
    return cls.of_payload(fields, payload, pixels)

