import base64
import math

import msgpack
import numpy as np
import pytest
from pydantic import ValidationError

from schemas import DecodeError, decode_as, decode_map, decode_named, encode, registered_schemas
from schemas.control import ActivationRequest, Event, InputRejected, Requester, SkillReport, SkillState
from schemas.demo import Count
from schemas.robot import BaseVelocityCommand, CameraImage, PixelEncoding, TurretVelocityCommand


def test_round_trip_every_field():
    report = SkillReport(skill="tally", activation_id="a1", seq=3, stamp=1.5, state=SkillState.SUCCEEDED,
                         final=True, progress=1.0, error=0.25, detail="done")
    assert decode_as(encode(report), SkillReport) == report


def test_wire_is_a_plain_msgpack_map():
    wire = msgpack.unpackb(encode(Count(value=4, stamp=2.0)))
    assert wire == {"value": 4, "stamp": 2.0}


def test_unknown_fields_are_rejected():
    with pytest.raises(ValidationError, match="extra"):
        Count(value=1, stamp=0.0, colour="red")


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_non_finite_commands_are_rejected(bad):
    with pytest.raises(ValidationError, match="finite"):
        BaseVelocityCommand(v=bad, omega=0.0)
    with pytest.raises(DecodeError, match="pan_rate"):
        decode_as(msgpack.packb({"pan_rate": bad, "tilt_rate": 0.0}), TurretVelocityCommand)


def test_malformed_msgpack_names_the_problem():
    with pytest.raises(DecodeError, match="not valid msgpack"):
        decode_map(b"\xc1\xff")
    with pytest.raises(DecodeError, match="must be a msgpack map"):
        decode_as(msgpack.packb([1, 2]), Count)


def test_validation_error_names_the_field():
    with pytest.raises(DecodeError, match=r"requester\.name"):
        decode_as(msgpack.packb({"requester": {"name": ""}, "activation_id": "x"}), ActivationRequest)


def test_image_travels_as_raw_bytes_with_a_small_header():
    pixels = np.random.default_rng(0).integers(0, 255, (240, 320, 3), dtype=np.uint8)
    image = CameraImage.from_array(pixels, stamp=1.0, frame=7)
    wire = encode(image)
    assert len(wire) - pixels.nbytes < 100
    back = decode_as(wire, CameraImage)
    assert np.array_equal(back.to_array(), pixels)
    assert back.encoding is PixelEncoding.RGB8


def test_a_read_only_view_is_kept_and_encodes_like_bytes():
    pixels = bytes(range(256)) * 900
    view = memoryview(pixels)[: 320 * 240 * 3]
    image = CameraImage(stamp=0.0, frame=0, width=320, height=240, data=view)
    assert image.data is view
    assert encode(image) == encode(CameraImage(stamp=0.0, frame=0, width=320, height=240, data=bytes(view)))


def test_an_image_in_json_carries_its_pixels_as_base64():
    pixels = np.arange(12, dtype=np.uint8).reshape(2, 2, 3) + 200  # not valid UTF-8
    image = CameraImage.from_array(pixels, stamp=0.0)
    viewed = CameraImage(stamp=0.0, frame=0, width=2, height=2, data=memoryview(pixels.tobytes()))
    assert base64.b64decode(image.model_dump(mode="json")["data"]) == pixels.tobytes()
    assert base64.b64decode(viewed.model_dump(mode="json")["data"]) == pixels.tobytes()


def test_a_writable_buffer_is_copied_into_a_frozen_message():
    pixels = bytearray(320 * 240 * 3)
    image = CameraImage(stamp=0.0, frame=0, width=320, height=240, data=memoryview(pixels))
    pixels[0] = 255
    assert isinstance(image.data, bytes) and image.data[0] == 0


def test_image_size_must_match_header():
    with pytest.raises(ValidationError, match="needs 230400"):
        CameraImage(stamp=0.0, frame=0, width=320, height=240, data=b"\x00" * 10)


def test_event_payload_is_typed_by_its_schema_name():
    event = Event(name="input_rejected", source="watch", seq=1, stamp=0.0,
                  payload=InputRejected(input="target", key="k", reason="r"))
    back = decode_as(encode(event), Event)
    assert back.payload_schema == "ad.InputRejected"
    assert isinstance(back.payload, InputRejected)


def test_event_with_unknown_payload_schema_keeps_the_map():
    wire = msgpack.packb({"name": "x", "source": "s", "seq": 0, "stamp": 0.0,
                          "payload_schema": "other.Thing", "payload": {"a": 1}})
    assert decode_as(wire, Event).payload == {"a": 1}


def test_decode_by_name_and_unknown_name():
    assert decode_named(encode(Count(value=1, stamp=0.0)), "ad.Count") == Count(value=1, stamp=0.0)
    assert decode_named(encode(Count(value=1, stamp=0.0)), "nobody.Knows") == {"value": 1, "stamp": 0.0}


def test_requester_without_level_is_a_user():
    assert Requester(name="me").is_user
    assert "ad.ActivationRequest" in registered_schemas()


def test_a_value_msgpack_cannot_pack_leaves_the_threads_packer_clean():
    from schemas.codec import pack

    with pytest.raises(TypeError):
        pack({"seq": 1, "when": object()})
    assert msgpack.unpackb(pack({"seq": 2})) == {"seq": 2}
