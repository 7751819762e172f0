"""The messages of bench_hop.py: a ~200-byte sample, and camera frames (320x240 and 1920x1080 RGB)."""

from schemas import Message
from schemas.robot import CameraImage


class SmallSample(Message):
    schema_name = "bench.SmallSample"
    seq: int
    stamp: float
    values: list[float]


TYPED_KINDS: tuple[tuple[str, type[Message]], ...] = (
    ("small", SmallSample), ("image", CameraImage), ("hd", CameraImage))
IMAGE_SHAPES = {"image": (240, 320, 3), "hd": (1080, 1920, 3)}  # hd: 1920x1080
