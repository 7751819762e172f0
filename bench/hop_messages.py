"""The ~200-byte message of bench_hop.py."""

from schemas import Message


class SmallSample(Message):
    schema_name = "bench.SmallSample"
    seq: int
    stamp: float
    values: list[float]
