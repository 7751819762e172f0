"""Messages with large binary fields (camera frames): one copy on the way out, none on the way in.

The payload is the same msgpack map a generic encoder would write (the large ``bin`` values go
last), so any msgpack client decodes it; this module only avoids copying the large values.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import msgpack

# A binary value this large travels by reference: decode hands out a read-only memoryview of the
# received payload instead of a copy.
LARGE_BINARY = 16 * 1024
# The small fields before a large one fit in this many bytes (else the generic decoder runs).
_HEADER_WINDOW = 4096
_BIN_HEADERS = {0xC4: 1, 0xC5: 2, 0xC6: 4}


def is_large_binary(value: object) -> bool:
    return isinstance(value, (bytes, memoryview)) and _nbytes(value) >= LARGE_BINARY


def _nbytes(value: bytes | memoryview) -> int:
    return value.nbytes if isinstance(value, memoryview) else len(value)


def pack_with_large_binaries(fields: Mapping[str, Any]) -> bytes:
    packer = msgpack.Packer(use_bin_type=True)
    head: list[bytes | memoryview] = [packer.pack_map_header(len(fields))]
    tail: list[bytes | memoryview] = []
    for key, value in fields.items():
        if is_large_binary(value):
            tail += (packer.pack(key), b"\xc6" + _nbytes(value).to_bytes(4, "big"), value)
        else:
            head += (packer.pack(key), packer.pack(value))
    return b"".join(head + tail)


def _map_header(view: memoryview) -> tuple[int, int] | None:
    first = view[0]
    if 0x80 <= first <= 0x8F:
        return first & 0x0F, 1
    if first == 0xDE and len(view) >= 3:
        return int.from_bytes(view[1:3], "big"), 3
    if first == 0xDF and len(view) >= 5:
        return int.from_bytes(view[1:5], "big"), 5
    return None


def _large_bin_at(view: memoryview, pos: int) -> tuple[int, int] | None:
    width = _BIN_HEADERS.get(view[pos]) if pos < len(view) else None
    if width is None or pos + 1 + width > len(view):
        return None
    size = int.from_bytes(view[pos + 1 : pos + 1 + width], "big")
    start = pos + 1 + width
    if size < LARGE_BINARY or start + size > len(view):
        return None
    return start, start + size


def unpack_with_large_binaries(payload: bytes) -> dict[str, Any] | None:
    """The top-level map, its large bins as memoryviews; None when the generic decoder must run
    (not a map, not that layout, or malformed: the generic decoder says what is wrong)."""
    if len(payload) < LARGE_BINARY:
        return None
    view = memoryview(payload)
    header = _map_header(view)
    if header is None:
        return None
    count, pos = header
    result: dict[str, Any] = {}
    unpacker: msgpack.Unpacker | None = None
    base = pos
    try:
        for _ in range(count):
            if unpacker is None:
                base = pos
                unpacker = msgpack.Unpacker(raw=False, strict_map_key=True)
                unpacker.feed(view[pos : pos + _HEADER_WINDOW])
            key = unpacker.unpack()
            pos = base + unpacker.tell()
            large = _large_bin_at(view, pos)
            if large is not None:
                value: Any = view[large[0] : large[1]]
                pos, unpacker = large[1], None
            else:
                value = unpacker.unpack()
                pos = base + unpacker.tell()
            if not isinstance(key, str) or key in result:
                return None
            result[key] = value
    except (msgpack.OutOfData, msgpack.UnpackException, ValueError, TypeError):
        return None
    return result if pos == len(view) else None
