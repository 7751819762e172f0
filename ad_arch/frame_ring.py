"""A shared-memory ring of frame slots: one writer (a frame publisher), readers on its host.

The ring is a file in ``/dev/shm`` named ``ad-frames-<pid>-<token>``: the writer's process id and
a random 64-bit token, new for every ring (a new generation when a publisher restarts or its
frames outgrow the slots). Layout::

    ring header   RING_HEADER: magic, token, pid, slots, slot capacity (bytes)
    slot i        at RING_HEADER.size + i * stride: SLOT_HEADER (seq, length), then the pixels

Each slot is a seqlock: the writer of its n-th frame sets the slot's ``seq`` to ``2n - 1`` (odd:
being written), copies the pixels, then sets it to ``2n`` and publishes the header naming slot
and ``2n``. A reader uses the slot only while its ``seq`` is still ``2n``: a frame read too late,
whose slot the writer has started to reuse, is an overrun, never torn pixels. The writer reuses
a slot after ``slots - 1`` more frames, so a reader's view is valid that long.

The writer holds an exclusive ``flock`` on the file while the ring lives; the kernel drops it when
the process dies however it dies. A new ring sweeps ``/dev/shm`` first and removes every
``ad-frames-*`` file whose lock it can take: the rings of crashed publishers.
Readers map the file read-only, so a reader cannot write into a publisher's frames.
"""

from __future__ import annotations

import contextlib
import fcntl
import logging
import mmap
import os
import secrets
import struct
from pathlib import Path
from typing import NamedTuple

log = logging.getLogger("ad.frames")

RING_DIR = Path("/dev/shm")
RING_PREFIX = "ad-frames-"
RING_MAGIC = b"ADRING1\0"
RING_HEADER = struct.Struct("<8sQIIQ")
SLOT_HEADER = struct.Struct("<QQ")
ALIGN = 64
DEFAULT_SLOTS = 8


class RingUnavailable(OSError):
    """The ring a frame names cannot be mapped here: another host (or container), or it is gone."""


def rings_supported(directory: Path = RING_DIR) -> bool:
    """Whether this host has the shared-memory directory rings live in."""
    return directory.is_dir() and os.access(directory, os.W_OK)


def ring_name(pid: int, token: int) -> str:
    return f"{RING_PREFIX}{pid}-{token:016x}"


def _stride(capacity: int) -> int:
    return -(-(SLOT_HEADER.size + capacity) // ALIGN) * ALIGN


def sweep_stale_rings(directory: Path = RING_DIR) -> list[str]:
    """Remove the rings whose writer is gone (their lock is free); the names removed."""
    removed = []
    for path in directory.glob(f"{RING_PREFIX}*"):
        try:
            fd = os.open(path, os.O_RDONLY)
        except OSError:
            continue  # gone already, or another user's
        try:
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                continue  # its writer is alive
            with contextlib.suppress(FileNotFoundError):
                path.unlink()
                removed.append(path.name)
                log.info("removed the frame ring %s left by a publisher that is gone", path.name)
        finally:
            os.close(fd)
    return removed


class FrameRing:
    """The writer's side: ``slots`` slots of ``capacity`` bytes in a new ring file."""

    def __init__(self, capacity: int, slots: int = DEFAULT_SLOTS, directory: Path = RING_DIR) -> None:
        if slots < 2:
            raise ValueError(f"a frame ring needs at least 2 slots (got {slots}); the default is {DEFAULT_SLOTS}")
        if capacity <= 0:
            raise ValueError(f"a ring slot holds at least one byte (got capacity {capacity})")
        sweep_stale_rings(directory)
        self.pid = os.getpid()
        self.token = secrets.randbits(64) | 1
        self.slots = slots
        self.capacity = capacity
        self._stride = _stride(capacity)
        self.name = ring_name(self.pid, self.token)
        self.path = directory / self.name
        size = RING_HEADER.size + slots * self._stride
        # Built under a name the sweep ignores, then renamed: a reader never maps half a ring, and a
        # sweep never takes a ring before its writer holds the lock.
        staging = directory / f".{self.name}"
        fd = os.open(staging, os.O_RDWR | os.O_CREAT | os.O_EXCL, 0o600)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            os.ftruncate(fd, size)
            self._map = mmap.mmap(fd, size)
            RING_HEADER.pack_into(self._map, 0, RING_MAGIC, self.token, self.pid, slots, capacity)
            os.rename(staging, self.path)
        except BaseException:
            os.close(fd)
            with contextlib.suppress(OSError):
                staging.unlink()
            raise
        self._fd = fd
        self._written = 0

    def write(self, pixels: memoryview | bytes) -> tuple[int, int]:
        """Copy ``pixels`` into the next slot; its ``(slot, seq)`` for the frame's header."""
        length = len(pixels)
        if length > self.capacity:
            raise ValueError(f"a frame of {length} bytes does not fit a slot of {self.capacity}")
        self._written += 1
        n = self._written
        slot = n % self.slots
        offset = RING_HEADER.size + slot * self._stride
        SLOT_HEADER.pack_into(self._map, offset, 2 * n - 1, length)
        start = offset + SLOT_HEADER.size
        self._map[start:start + length] = pixels
        SLOT_HEADER.pack_into(self._map, offset, 2 * n, length)
        return slot, 2 * n

    def close(self) -> None:
        """Remove the ring (readers that mapped it keep their mapping until they drop it)."""
        with contextlib.suppress(OSError):
            self.path.unlink()
        with contextlib.suppress(BufferError):
            self._map.close()
        os.close(self._fd)


class SlotView(NamedTuple):
    """A frame's pixels read in place, and whether its slot still holds them (a tuple: one is made
    for every frame read, and a frozen dataclass takes twice as long to make)."""

    ring: RingReader
    slot: int
    seq: int

    def intact(self) -> bool:
        return self.ring.seq(self.slot) == self.seq


class RingReader:
    """A reader's read-only mapping of one ring, opened by the pid and token a frame names."""

    def __init__(self, pid: int, token: int, directory: Path = RING_DIR) -> None:
        self.pid, self.token = pid, token
        name = ring_name(pid, token)
        try:
            fd = os.open(directory / name, os.O_RDONLY)
        except OSError as exc:
            raise RingUnavailable(f"frame ring {name} is not on this host ({exc.strerror})") from exc
        try:
            self._map = mmap.mmap(fd, 0, access=mmap.ACCESS_READ)
        except (OSError, ValueError) as exc:
            raise RingUnavailable(f"frame ring {name} cannot be mapped ({exc})") from exc
        finally:
            os.close(fd)
        if len(self._map) < RING_HEADER.size:
            raise RingUnavailable(f"frame ring {name} is too short to be one")
        magic, found, _, slots, capacity = RING_HEADER.unpack_from(self._map)
        if magic != RING_MAGIC or found != token:
            raise RingUnavailable(f"{name} is not the ring its frames name (another publisher's file)")
        self.slots, self.capacity = slots, capacity
        self._stride = _stride(capacity)
        self._view = memoryview(self._map)

    def seq(self, slot: int) -> int:
        seq: int = SLOT_HEADER.unpack_from(self._map, RING_HEADER.size + slot * self._stride)[0]
        return seq

    def view(self, slot: int, seq: int, length: int) -> memoryview | None:
        """The slot's pixels in place while it holds frame ``seq``; None once the writer reused it."""
        if slot >= self.slots or length > self.capacity:
            raise ValueError(f"slot {slot} of {length} bytes is outside a ring of {self.slots} slots of "
                             f"{self.capacity} bytes")
        offset = RING_HEADER.size + slot * self._stride
        found, written = SLOT_HEADER.unpack_from(self._map, offset)
        if found != seq:
            return None
        if written != length:
            raise ValueError(f"slot {slot} holds {written} bytes, its frame header says {length}")
        return self._view[offset + SLOT_HEADER.size: offset + SLOT_HEADER.size + length]
