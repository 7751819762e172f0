"""Frames in a shared-memory ring: read in place on the publisher's host, inline elsewhere (ad_arch.frames)."""

import contextlib
import signal
import subprocess
import sys
import textwrap
import threading
from collections.abc import Callable, Iterator

import numpy as np
import pytest
import zenoh

from ad_arch.errors import FrameOverrun
from ad_arch.frame_ring import RING_DIR, RING_PREFIX, rings_supported
from ad_arch.frames import RECENT_FRAMES, FramePublisher, subscribe_frames
from ad_arch.testing import System
from ad_arch.zenoh_config import open_session
from schemas import encode
from schemas.robot import CameraImage

# Frames are dropped when a queue is full (ad_arch.delivery); these tests count every one.
BLOCK = zenoh.CongestionControl.BLOCK

pytestmark = pytest.mark.skipif(not rings_supported(), reason="frame rings need /dev/shm")


@pytest.fixture(scope="module")
def system():
    """One router for the module: each test has keys of its own."""
    with System() as running:
        yield running


class Received:
    """The frames a subscriber got, and its errors, with an event per arrival."""

    def __init__(self, hold: threading.Event | None = None) -> None:
        self.frames: list[CameraImage] = []
        self.errors: list[Exception] = []
        self.arrived = threading.Condition()
        self.hold = hold
        self.holding = threading.Event()

    def frame(self, key: str, image: CameraImage, provenance=None) -> None:
        hold = self.hold
        if hold is not None and not self.frames:
            self.holding.set()
            hold.wait(10)  # a slow reader: its first frame takes until the test lets go
        with self.arrived:
            self.frames.append(image)
            self.arrived.notify_all()

    def error(self, key: str, exc: Exception) -> None:
        with self.arrived:
            self.errors.append(exc)
            self.arrived.notify_all()

    def wait(self, frames: int, errors: int = 0, timeout: float = 10.0) -> None:
        with self.arrived:
            assert self.arrived.wait_for(lambda: len(self.frames) >= frames and len(self.errors) >= errors, timeout), \
                f"got {len(self.frames)} frames and {len(self.errors)} errors, waited for {frames} and {errors}"


def frame(n: int) -> CameraImage:
    pixels = np.full((240, 320, 3), n % 256, dtype=np.uint8)
    pixels[0, 0] = (n % 256, n // 256, 7)
    return CameraImage.from_array(pixels, stamp=float(n), frame=n, render_stamp=1000.0 + n)


def prime(publisher: FramePublisher, received: Received, ready, first: int = 1) -> int:
    """Frames from ``first`` on, each waited for, until ``ready()``: a reader starts inline and moves to the
    ring once it has read a frame from it; the number of the last frame sent."""
    n = first - 1
    while not ready():
        n += 1
        assert n < first + 100, "the readers never got going"
        publisher.put(frame(n))
        with received.arrived:  # every frame is sent reliably, so each one arrives
            assert received.arrived.wait_for(lambda n=n: received.frames and received.frames[-1].frame == n, 10), \
                f"frame {n} never arrived"
    return n


def test_a_reader_on_the_host_reads_in_place_and_another_host_gets_the_pixels_inline(system, tmp_path):
    key = system.keys.data("frames", "hosts")
    publisher_session, local_session, remote_session = (open_session(system.options) for _ in range(3))
    local, remote = Received(), Received()
    publisher = FramePublisher(publisher_session, key, congestion_control=BLOCK)
    # Another host: its /dev/shm does not hold the publisher's ring (an empty directory stands in for it).
    subs = [subscribe_frames(local_session, key, CameraImage, local.frame, on_error=local.error),
            subscribe_frames(remote_session, key, CameraImage, remote.frame, on_error=remote.error,
                             ring_dir=tmp_path)]
    try:
        assert publisher.wait_for_readers(10)
        primed = prime(publisher, local, lambda: not subs[0].inline and subs[1].ring_unavailable)
        assert subs[1].inline  # it found the ring is not on its host, and reads inline for good
        for n in range(primed + 1, primed + 4):
            publisher.put(frame(n))
        for reader in (local, remote):
            with reader.arrived:
                assert reader.arrived.wait_for(lambda r=reader: r.frames and r.frames[-1].frame == primed + 3, 10)
        last = [primed + 1, primed + 2, primed + 3]
        assert [f.frame for f in local.frames][-3:] == last and [f.frame for f in remote.frames][-3:] == last
        for got in (local.frames[-1], remote.frames[-1]):
            assert got == frame(primed + 3) and got.render_stamp == 1003.0 + primed and got.intact()
            assert not got.to_array().flags.writeable
        assert all(f.from_ring for f in local.frames[-3:]) and not any(f.from_ring for f in remote.frames)
        assert local.errors == [] and remote.errors == []
        ring = RING_DIR / publisher.ring.name
        assert ring.exists()
    finally:
        for sub in subs:
            sub.undeclare()
        publisher.undeclare()
        for session in (publisher_session, local_session, remote_session):
            session.close()
    assert not ring.exists()  # a publisher that stops removes its ring


def test_a_slow_reader_is_overrun_and_says_so_and_never_sees_torn_pixels(system):
    key = system.keys.data("frames", "overrun")
    publisher_session, reader_session = open_session(system.options), open_session(system.options)
    slow = Received()
    publisher = FramePublisher(publisher_session, key, slots=2, congestion_control=BLOCK)
    sub = subscribe_frames(reader_session, key, CameraImage, slow.frame, on_error=slow.error)
    try:
        assert publisher.wait_for_readers(10)
        n = prime(publisher, slow, lambda: not sub.inline)
        slow.frames.clear()
        release = slow.hold = threading.Event()
        publisher.put(frame(n + 1))  # the reader holds on to it
        assert slow.holding.wait(10)
        for k in range(n + 2, n + 5):  # slots: frame n+1's and then frame n+2's are reused
            publisher.put(frame(k))
        release.set()
        slow.wait(frames=3, errors=1)
        first = slow.frames[0]
        assert first.frame == n + 1 and first.from_ring and not first.intact()  # its slot holds frame n+3
        assert [f.frame for f in slow.frames[1:]] == [n + 3, n + 4]
        assert all(f.intact() and f == frame(f.frame) for f in slow.frames[1:])
        assert isinstance(slow.errors[0], FrameOverrun) and f"frame {n + 2} " in str(slow.errors[0])
        assert sub.overruns == 1
    finally:
        sub.undeclare()
        publisher.undeclare()
        publisher_session.close()
        reader_session.close()


CRASHING_PUBLISHER = textwrap.dedent("""
    import sys, numpy as np
    from ad_arch.frames import FramePublisher
    from ad_arch.zenoh_config import ZenohOptions, open_session
    from schemas.robot import CameraImage
    session = open_session(ZenohOptions(mode="client", connect=(sys.argv[1],), robot=sys.argv[2]))
    publisher = FramePublisher(session, sys.argv[3])
    assert publisher.wait_for_readers(10)
    publisher.put(CameraImage.from_array(np.zeros((240, 320, 3), np.uint8), stamp=0.0, frame=1))
    print(publisher.ring.name, flush=True)
    sys.stdin.read()  # until it is killed
""")


def test_a_crashed_publishers_ring_is_removed_and_a_restarted_one_is_a_new_generation(system):
    key = system.keys.data("frames", "restart")
    reader_session = open_session(system.options)
    got = Received()
    sub = subscribe_frames(reader_session, key, CameraImage, got.frame, on_error=got.error)
    crashed = subprocess.Popen([sys.executable, "-c", CRASHING_PUBLISHER, system.endpoint, system.robot, key],
                               stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True, start_new_session=True)
    publisher_session = open_session(system.options)
    publisher = None
    try:
        old_ring = RING_DIR / crashed.stdout.readline().strip()
        got.wait(1)
        crashed.send_signal(signal.SIGKILL)
        crashed.wait(10)
        assert old_ring.name.startswith(RING_PREFIX) and old_ring.exists()  # a crash leaves it behind
        publisher = FramePublisher(publisher_session, key, congestion_control=BLOCK)
        assert publisher.wait_for_readers(10)
        prime(publisher, got, lambda: got.frames[-1].from_ring and got.frames[-1].frame > 1, first=2)
        assert not old_ring.exists()  # the new ring swept the dead one away
        assert got.frames[-1] == frame(got.frames[-1].frame) and got.errors == []
        assert publisher.ring.name != old_ring.name
    finally:
        if crashed.poll() is None:
            crashed.kill()
        crashed.wait(10)
        crashed.stdin.close()
        crashed.stdout.close()
        sub.undeclare()
        if publisher is not None:
            publisher.undeclare()
        publisher_session.close()
        reader_session.close()


def test_a_frame_passed_on_unchanged_is_passed_on_by_reference(system):
    source_key, relay_key = system.keys.data("frames", "source"), system.keys.data("frames", "relay")
    sessions = [open_session(system.options) for _ in range(3)]
    source = FramePublisher(sessions[0], source_key, congestion_control=BLOCK)
    relay = FramePublisher(sessions[1], relay_key, congestion_control=BLOCK)
    got = Received()
    subs = [subscribe_frames(sessions[1], source_key, CameraImage, lambda key, image, provenance: relay.put(image)),
            subscribe_frames(sessions[2], relay_key, CameraImage, got.frame, on_error=got.error)]
    try:
        assert source.wait_for_readers(10) and relay.wait_for_readers(10)
        n = prime(source, got, lambda: not subs[0].inline and not subs[1].inline)
        source.put(frame(n + 1))
        with got.arrived:
            assert got.arrived.wait_for(lambda: got.frames[-1].frame == n + 1, 10)
        passed_on = got.frames[-1]
        assert passed_on == frame(n + 1) and passed_on.from_ring and got.errors == []
        # The relay copied nothing: its reader reads the source's ring.
        assert passed_on.__pydantic_private__["_backing"].ring.token == source.ring.token
    finally:
        for sub in subs:
            sub.undeclare()
        relay.undeclare()
        source.undeclare()
        for session in sessions:
            session.close()


def test_frames_without_a_ring_and_from_a_plain_publisher_still_arrive(system):
    key, plain_key = system.keys.data("frames", "no_ring"), system.keys.data("frames", "plain")
    publisher_session, reader_session = open_session(system.options), open_session(system.options)
    ringless = FramePublisher(publisher_session, key, shared_memory=False, congestion_control=BLOCK)
    # A replay, a driver that knows no rings: inline frames, no token.
    plain = publisher_session.declare_publisher(plain_key, congestion_control=BLOCK)
    got, got_plain = Received(), Received()
    subs = [subscribe_frames(reader_session, key, CameraImage, got.frame),
            subscribe_frames(reader_session, plain_key, CameraImage, got_plain.frame)]
    try:
        assert ringless.wait_for_readers(10)
        prime(ringless, got, lambda: not subs[0].inline)  # it reads the inline frames on <key>/@shm
        assert ringless.ring is None and not got.frames[-1].from_ring and got.frames[-1] == frame(got.frames[-1].frame)
        plain.put(encode(frame(5)))
        unnumbered = CameraImage.from_array(np.zeros((2, 2, 3), np.uint8), stamp=0.0)  # frame 0: "not numbered"
        plain.put(encode(unnumbered))
        plain.put(encode(unnumbered))
        got_plain.wait(3)
        assert got_plain.frames == [frame(5), unnumbered, unnumbered] and subs[1].inline
    finally:
        for sub in subs:
            sub.undeclare()
        plain.undeclare()
        ringless.undeclare()
        publisher_session.close()
        reader_session.close()


def test_access_control_grants_the_slot_headers_beside_the_frames():
    from ad_arch.security.acl import Role, role_grants

    def allows(role, flow, message, key):
        return any(g.flow == flow and message in g.messages and zenoh.KeyExpr(k).includes(zenoh.KeyExpr(key))
                   for g in role_grants(role, "r1") for k in g.keys)

    sim, reader, writer = Role("sim", "sim"), Role("object_center", "skill"), Role("relay", "skill")
    # No wildcard matches the verbatim chunk @shm: without these grants a secure robot's readers get no frames.
    assert allows(sim, "ingress", "put", "ad/r1/sensors/camera/@shm")
    assert allows(reader, "ingress", "declare_subscriber", "ad/r1/sensors/camera/@shm")
    assert allows(reader, "egress", "put", "ad/r1/sensors/camera/@shm")
    assert allows(writer, "ingress", "put", "ad/r1/skills/relay/data/frames/@shm")
    assert allows(reader, "ingress", "declare_subscriber", "ad/r1/skills/relay/data/frames/@shm")
    assert not allows(reader, "ingress", "put", "ad/r1/skills/relay/data/frames/@shm")
    # The publishers' liveliness tokens there, which tell readers to read the slot headers.
    assert allows(sim, "ingress", "liveliness_token", "ad/r1/sensors/camera/@shm")
    assert allows(writer, "ingress", "liveliness_token", "ad/r1/skills/relay/data/frames/@shm")
    assert not allows(reader, "ingress", "liveliness_token", "ad/r1/skills/relay/data/frames/@shm")
    assert allows(reader, "ingress", "declare_liveliness_subscriber", "ad/r1/sensors/camera/@shm")


@contextlib.contextmanager
def frame_reader(system: System, name: str) -> Iterator[tuple[Callable[[CameraImage], None], Received]]:
    """A frame reader on its own session, and a way to drive its delivery directly."""
    key = system.keys.data("frames", name)
    session = open_session(system.options)
    got = Received()
    sub = subscribe_frames(session, key, CameraImage, got.frame)
    try:
        yield (lambda image: sub._deliver(key, image, None)), got
    finally:
        sub.undeclare()
        session.close()


def test_an_inline_copy_that_comes_after_newer_frames_is_not_delivered_again(system):
    # While a reader switches from inline to in place, a frame's inline copy may arrive after newer
    # frames read from the ring (seen in the relay test above under load); zenoh gives no way to
    # force that order, so the reader's delivery is driven directly here.
    with frame_reader(system, "late_copy") as (deliver, got):
        for n in (1, 2, 3, 1, 2, 4):
            deliver(frame(n))
    assert [f.frame for f in got.frames] == [1, 2, 3, 4]


def test_a_reader_remembers_its_last_numbered_frames_and_forgets_older_ones(system):
    newest = RECENT_FRAMES + 1
    with frame_reader(system, "recent") as (deliver, got):
        for n in [*range(1, newest + 1), 2, 1, newest, 0, 0]:
            deliver(frame(n))
    # 2 and the newest are remembered; 1 was forgotten, so its copy is delivered; unnumbered frames always are.
    assert [f.frame for f in got.frames] == [*range(1, newest + 1), 1, 0, 0]
