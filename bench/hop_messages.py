"""The messages of bench_hop.py: a ~200-byte sample, and the camera frame."""

from schemas import Message
from schemas.robot import CameraImage


class SmallSample(Message):
    schema_name = "bench.SmallSample"
    seq: int
    stamp: float
    values: list[float]


TYPED_KINDS: tuple[tuple[str, type[Message]], ...] = (("small", SmallSample), ("image", CameraImage))
