"""Camera frames on the wire: a packed header then the pixels, read as a view (schemas.frames)."""

import struct

import numpy as np
import pytest

from schemas import DecodeError, decode_as, decode_named, encode
from schemas.codec import mime_of
from schemas.frames import FRAME_HEADER, FRAME_MIME, HEADER_SIZE, MAGIC, FrameHeader, unpack_frame
from schemas.robot import CameraImage, PixelEncoding


def frame(height=240, width=320, seed=1):
    return np.random.default_rng(seed).integers(0, 255, (height, width, 3), dtype=np.uint8)


def test_a_frame_is_its_header_then_its_pixels_as_they_are():
    pixels = frame()
    image = CameraImage.from_array(pixels, stamp=2.0, frame=9, render_stamp=1700000000.25)
    wire = encode(image)
    assert len(wire) == HEADER_SIZE + pixels.nbytes and wire[HEADER_SIZE:] == pixels.tobytes()
    assert wire[:4] == MAGIC and mime_of(CameraImage) == f"{FRAME_MIME};ad.CameraImage"
    back = decode_as(wire, CameraImage)
    assert back == CameraImage(stamp=2.0, frame=9, render_stamp=1700000000.25, width=320, height=240,
                               data=pixels.tobytes())
    assert back.header == FrameHeader(frame=9, stamp=2.0, render_stamp=1700000000.25, width=320, height=240,
                                      encoding=PixelEncoding.RGB8, step=960)
    assert encode(back) is wire  # unchanged, it is re-published as it came
    assert encode(back.model_copy(update={"frame": 10}))[HEADER_SIZE:] == wire[HEADER_SIZE:]
    assert decode_named(wire, "ad.CameraImage") == back


def test_a_received_frame_is_a_read_only_view_of_the_payload():
    wire = encode(CameraImage.from_array(frame(), stamp=0.0))
    array = decode_as(wire, CameraImage).to_array()
    assert not array.flags.writeable and not array.flags.owndata
    assert np.shares_memory(array, np.frombuffer(wire, dtype=np.uint8))
    with pytest.raises(ValueError, match="read-only"):
        array[0, 0, 0] = 1


def test_a_handed_over_array_is_kept_read_only_and_copied_only_to_be_sent():
    pixels = frame(3, 4)
    image = CameraImage.from_array(pixels, stamp=0.5, frame=4, copy=False)
    assert np.shares_memory(image.to_array(), pixels) and not pixels.flags.writeable
    assert image == CameraImage.from_array(frame(3, 4), stamp=0.5, frame=4)
    assert decode_as(encode(image), CameraImage) == image


def test_rows_with_padding_are_read_by_their_step():
    pixels = frame(4, 5)
    padded = np.zeros((4, 16), dtype=np.uint8)
    padded[:, :15] = pixels.reshape(4, 15)
    image = CameraImage(stamp=0.0, frame=1, width=5, height=4, step=16, data=padded.tobytes())
    assert np.array_equal(decode_as(encode(image), CameraImage).to_array(), pixels)
    with pytest.raises(ValueError, match="step 12 is shorter than a row"):
        CameraImage(stamp=0.0, frame=1, width=5, height=4, step=12, data=bytes(48))


@pytest.mark.parametrize(("damage", "match"), [
    ("short", "starts with a 68-byte header"), ("magic", "not a frame payload"), ("pixels", "needs 230400"),
    ("encoding", "unknown pixel encoding code 7"), ("size", "bad frame size 0x240"), ("stamp", "finite"),
    ("step", r"step 959 \(rgb8\); .* step >= width \* 3"), ("render_stamp", "finite"),
])
def test_a_damaged_frame_says_what_is_wrong(damage, match):
    wire = bytearray(encode(CameraImage.from_array(frame(), stamp=0.0)))
    fields = list(FRAME_HEADER.unpack_from(wire))
    if damage == "short":
        wire = wire[:20]
    elif damage == "magic":
        wire[:4] = b"\x85\xa5stamp"[:4]
    elif damage == "pixels":
        wire = wire[:-1]
    else:
        index, value = {"encoding": (2, 7), "size": (4, 0), "stamp": (8, float("nan")), "step": (6, 959),
                        "render_stamp": (9, float("inf"))}[damage]
        fields[index] = value
        wire[:HEADER_SIZE] = FRAME_HEADER.pack(*fields)
    with pytest.raises(DecodeError, match=match):
        decode_as(bytes(wire), CameraImage)


def test_the_fast_construction_equals_a_validated_one():
    wire = encode(CameraImage.from_array(frame(3, 4), stamp=1.5, frame=2))
    fields, ring, pixels, _ = unpack_frame(wire)
    assert ring is None
    validated = CameraImage(**fields, data=bytes(pixels))
    decoded = decode_as(wire, CameraImage)
    assert decoded.__dict__.keys() == validated.__dict__.keys()
    assert decoded.model_dump() == validated.model_dump()
    assert decoded.model_fields_set == validated.model_fields_set
    assert struct.calcsize(FRAME_HEADER.format) == HEADER_SIZE
