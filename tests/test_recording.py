"""Recording and replay on a real system: the simulator (MuJoCo, real time) and object_center as processes.

Files are read back with the ``mcap`` reader itself; replays go into fresh robot namespaces on the
same router. Every wait is on samples or files with a timeout.
"""

from __future__ import annotations

import asyncio
import base64
import json
import queue
import signal
import struct
import subprocess
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import msgpack
import pytest
import websockets
from foxglove.messages import RawImage
from mcap.exceptions import McapError
from mcap.reader import NonSeekingReader, make_reader
from mcap.stream_reader import StreamReader
from mcap.writer import Writer

from ad_arch import testing
from ad_arch.client import Client
from ad_arch.errors import RecordingError, RecordingFileError, RecordingOutputError, RecordingSchemaMismatch
from ad_arch.keys import KeyLayout
from ad_arch.recording.reading import read_contents
from ad_arch.recording.recorder import Recorder
from ad_arch.recording.replayer import Replayer
from ad_arch.testing import System, ad_command, free_port
from ad_arch.wire import decode_sample_as, encoding_of
from experiments.training.launch import start_simulator, start_skills
from schemas import decode_as, encode
from schemas.robot import BaseVelocityCommand, CameraImage, Odometry, SimClock
from schemas.vision import ObjectCenter

WAIT_S = 15.0
FRAMES = 20
FOXGLOVE_SUBPROTOCOL = "foxglove.sdk.v1"  # what foxglove-sdk's server speaks (the Foxglove WebSocket protocol)


@pytest.fixture(scope="module")
def live(tmp_path_factory: pytest.TempPathFactory) -> Iterator[System]:
    with System(log_dir=tmp_path_factory.mktemp("logs")) as system:
        start_simulator(system, lockstep=False, start="paper")
        start_skills(system, ["object_center"], sim_clock=False)
        yield system


def wait_for(condition: Callable[[], object], what: str, timeout: float = WAIT_S) -> None:
    testing.wait_for(condition, what, timeout)


@pytest.fixture(scope="module")
def recording(live: System, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The whole robot namespace recorded while object_center is activated and sees FRAMES frames."""
    path = tmp_path_factory.mktemp("rec") / "approach.mcap"
    centres: list[ObjectCenter] = []
    sub = live.client.session.declare_subscriber(
        live.keys.data("object_center", "center"), lambda s: centres.append(decode_sample_as(s, ObjectCenter)))
    recorder = Recorder(live.client.session, path, [f"{live.keys.prefix}/**"], keys=live.keys)
    recorder.start()
    handle = live.client.activate("object_center", {"tag": "rec"})
    # a command nobody may send (no claim): the sim refuses it, and a replay must leave it out
    live.client.session.put(live.keys.actuator("base", "cmd"), encode(BaseVelocityCommand(v=0.0, omega=0.0)),
                            encoding=encoding_of(BaseVelocityCommand))
    wait_for(lambda: sum(c.tag == "rec" for c in centres) >= FRAMES, f"{FRAMES} centres")
    handle.deactivate()
    summary = recorder.stop()
    sub.undeclare()
    assert summary.samples > FRAMES
    return path


def test_each_key_is_a_lossless_channel_with_its_schema_and_foxglove_views(recording: Path, live: System) -> None:
    with open(recording, "rb") as stream:
        reader = make_reader(stream)
        summary = reader.get_summary()
        assert summary is not None and summary.statistics is not None
        channels = {c.topic: c for c in summary.channels.values()}
        schemas = summary.schemas
        counts = summary.statistics.channel_message_counts
        camera_key = live.keys.sensor("camera")
        camera = channels[camera_key]
        assert camera.message_encoding == "application/ad-frame" and camera.metadata["zenoh_key"] == camera_key
        assert schemas[camera.schema_id].name == "ad.CameraImage"
        assert schemas[camera.schema_id].encoding == "jsonschema"
        for sensor in ("odometry", "ranges", "turret", "wheels", "bumper"):
            assert counts[channels[live.keys.sensor(sensor)].id] > 0, sensor
        for key in (live.keys.sim_clock(), live.keys.sim_truth(), live.keys.data("object_center", "center"),
                    live.keys.report("object_center"), live.keys.ctl("object_center", "status")):
            assert counts[channels[key].id] > 0, key
        foxglove = {topic: schemas[c.schema_id].name for topic, c in channels.items() if topic.startswith("/")}
        assert foxglove[f"/{camera_key}"] == "foxglove.RawImage"
        assert foxglove[f"/{live.keys.sensor('odometry')}"] == "foxglove.PoseInFrame"
        assert foxglove[f"/{live.keys.sim_truth()}"] == "foxglove.PoseInFrame"
        assert foxglove["/tf"] == "foxglove.FrameTransform"
        assert foxglove[f"/{live.keys.sensor('ranges')}"] == "foxglove.LaserScan"
        assert foxglove[f"/{live.keys.prefix}/log"] == "foxglove.Log"
        assert counts[channels[f"/{camera_key}"].id] == counts[camera.id]
        frames = 0
        for _, _, message in reader.iter_messages(topics=[camera_key]):
            image = decode_as(message.data, CameraImage)  # the original payload, lossless
            assert message.publish_time == int(image.stamp * 1e9) and message.log_time > message.publish_time
            frames += 1
        assert frames == counts[camera.id] >= FRAMES - 1  # the first centre may be of a frame sent before


def test_replayed_camera_gives_object_center_in_a_fresh_namespace_the_recorded_centres(
        recording: Path, live: System) -> None:
    fresh = KeyLayout(f"fresh-{live.robot}")
    live.start_skill("object_center", env={"AD_ROBOT": fresh.robot}, name="object_center-fresh", wait=False)
    live.wait_alive(fresh.alive_skill("object_center"))
    recorded: dict[int, ObjectCenter] = {}
    with open(recording, "rb") as stream:
        for _, _, message in make_reader(stream).iter_messages(topics=[live.keys.data("object_center", "center")]):
            centre = decode_as(message.data, ObjectCenter)
            if centre.tag == "rec":
                recorded[centre.frame] = centre
    replayed: queue.Queue[ObjectCenter] = queue.Queue()
    client = Client.connect(live.options.with_overrides(robot=fresh.robot))
    try:
        sub = client.session.declare_subscriber(fresh.data("object_center", "center"),
                                                lambda s: replayed.put(decode_sample_as(s, ObjectCenter)))
        client.activate("object_center", {"tag": "replay"})
        with Replayer(client.session, recording, robot=fresh.robot, only=["sensors/camera"], rate=2.0) as replayer:
            stats = replayer.run()
        assert stats.per_key == {fresh.sensor("camera"): stats.published}
        matched = 0
        deadline = time.monotonic() + WAIT_S
        while matched < FRAMES and time.monotonic() < deadline:
            try:
                centre = replayed.get(timeout=0.5)
            except queue.Empty:
                continue
            original = recorded.get(centre.frame)
            if centre.tag != "replay" or original is None:
                continue
            assert centre.found == original.found and centre.stamp == original.stamp
            if centre.found:
                assert original.x is not None and original.y is not None
                assert centre.x is not None and centre.y is not None
                assert abs(centre.x - original.x) <= 1.0 and abs(centre.y - original.y) <= 1.0
            matched += 1
        sub.undeclare()
        assert matched >= FRAMES - 2, f"only {matched} replayed frames matched recorded centres"
    finally:
        client.close()


def test_replay_serves_latest_values_and_leaves_commands_out(recording: Path, live: System) -> None:
    target = KeyLayout(f"again-{live.robot}")
    client = Client.connect(live.options.with_overrides(robot=target.robot))
    try:
        with Replayer(client.session, recording, robot=target.robot, rate=4.0,
                      only=["sensors/odometry", "actuators/**", "sim/clock",
                            f"{target.prefix}/skills/*/ctl/status"]) as replayer:
            stats = replayer.run()
            assert stats.published > 0 and target.sensor("odometry") in stats.per_key
            assert stats.commands_left_out >= 1 and not any(k.endswith(("/cmd", "/reflex")) for k in stats.per_key)
            latest = client.get("sensors/odometry", timeout=2.0)  # what `ad get` asks
            assert type(latest).__name__ == "Odometry"
            clock = client.get("sim/clock", timeout=2.0)  # the sim clock is replayed, and served
            assert isinstance(clock, SimClock) and clock.time == last_clock(recording, live.keys.sim_clock())
            listed = client.list_skills(timeout=2.0)  # what `ad list` asks: the recorded statuses answer
            assert [s.skill for s in listed] == ["object_center"] and listed[0].robot == live.robot
        lateness = sorted(stats.lateness_s)
        # bench/bench_record.py measures the inter-arrival times on a quiet machine (goal: 1 ms median);
        # here, on cores shared with the simulator and the other tests, twice that
        assert lateness[len(lateness) // 2] < 0.002, f"median lateness {lateness[len(lateness) // 2] * 1e3:.2f} ms"
        commands: list[str] = []
        sub = client.session.declare_subscriber(target.actuator("base", "cmd"),
                                                lambda s: commands.append(str(s.key_expr)))
        with Replayer(client.session, recording, robot=target.robot, rate=20.0, only=["actuators/base/cmd"],
                      with_commands=True) as replayer:
            assert replayer.run().per_key == {target.actuator("base", "cmd"): 1}
        wait_for(lambda: commands, "the replayed command")
        sub.undeclare()
    finally:
        client.close()


def last_clock(path: Path, key: str) -> float:
    with open(path, "rb") as stream:
        messages = [m for _, _, m in make_reader(stream).iter_messages(topics=[key])]
    return decode_as(messages[-1].data, SimClock).time


def test_info_shows_channels_counts_and_span(recording: Path) -> None:
    done = subprocess.run(ad_command("info", str(recording)), capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    alias = subprocess.run(ad_command("record", "--info", str(recording)), capture_output=True, text=True, timeout=60)
    assert alias.returncode == 0 and alias.stdout == done.stdout
    contents = read_contents(recording)
    assert not contents.truncated and contents.duration > 0
    assert "ad.CameraImage" in done.stdout and "foxglove.RawImage" in done.stdout
    assert f"messages:  {contents.messages}" in done.stdout


def test_sigterm_finishes_the_file_and_sigkill_leaves_its_complete_chunks(live: System, tmp_path: Path) -> None:
    finished, killed = tmp_path / "finished.mcap", tmp_path / "killed.mcap"
    # overlapping selections: a sample is recorded once
    runs = {path: live.start(path.stem, ad_command("record", "sensors/camera", "sensors/*", "-o", str(path)))
            for path in (finished, killed)}
    for path, run in runs.items():  # a chunk is closed at least every second, a progress line printed
        wait_for(lambda p=path: p.exists() and p.stat().st_size > 200_000, f"{path.name} to grow")  # type: ignore[misc]
        wait_for(lambda r=run: "MB/s" in r.log_tail(), f"the progress line of {path.name}")  # type: ignore[misc]
    runs[finished].signal(signal.SIGTERM)
    runs[killed].signal(signal.SIGKILL)
    assert runs[finished].wait(timeout=WAIT_S) == 0
    runs[killed].wait(timeout=WAIT_S)
    with open(finished, "rb") as stream:
        summary = make_reader(stream).get_summary()
    assert summary is not None and summary.statistics is not None and summary.statistics.message_count > 0
    with open(finished, "rb") as stream:
        payloads = [m.data for _, _, m in make_reader(stream).iter_messages(topics=[live.keys.sensor("camera")])]
    assert len(payloads) == len(set(payloads)) > 0
    output = runs[finished].log_tail()
    assert "CHANNEL" in output and "samples in" in output  # the table of channels at the end
    with open(killed, "rb") as stream, pytest.raises(McapError):
        make_reader(stream).get_summary()  # no footer: the recorder never finished it
    read = 0
    with open(killed, "rb") as stream:
        try:
            for _ in NonSeekingReader(stream).iter_messages(log_time_order=False):
                read += 1
        except McapError:
            pass  # the chunk it was writing is cut short
    assert read > 0
    contents = read_contents(killed)
    assert contents.truncated and contents.messages == read
    assert read_contents(finished).messages == summary.statistics.message_count


def test_bad_input_gets_a_clear_error(live: System, recording: Path, tmp_path: Path) -> None:
    with pytest.raises(RecordingOutputError, match=str(tmp_path)):
        Recorder(live.client.session, tmp_path, ["ad/x/**"], keys=live.keys).start()  # a directory
    not_mcap = tmp_path / "notes.mcap"
    not_mcap.write_text("hello, not a recording\n")
    with pytest.raises(RecordingFileError, match="is not an MCAP file"):
        read_contents(not_mcap)
    with pytest.raises(RecordingFileError, match="no recording at"):
        read_contents(tmp_path / "missing.mcap")
    with pytest.raises(RecordingError, match="--rate"):
        Replayer(live.client.session, recording, rate=0.0)
    with pytest.raises(RecordingError, match="--only"):
        Replayer(live.client.session, recording, only=["nosuch/thing"])
    done = subprocess.run(ad_command("record", "object_center", "-o", str(tmp_path / "x.mcap"),
                                     "--connect", live.endpoint), capture_output=True, text=True, timeout=60)
    assert done.returncode == 2 and "cannot resolve 'object_center'" in done.stderr
    nowhere = tmp_path / "no-such-dir" / "x.mcap"
    done = subprocess.run(ad_command("record", "-o", str(nowhere), "--duration", "1", "--connect", live.endpoint),
                          capture_output=True, text=True, timeout=60)
    assert done.returncode == 2 and f"cannot write the recording to {nowhere}" in done.stderr
    # half a recording: read up to its last complete chunk, and said to be cut short
    cut = tmp_path / "cut.mcap"
    data = recording.read_bytes()
    cut.write_bytes(data[: len(data) // 2])
    contents = read_contents(cut)
    assert contents.truncated and 0 < contents.messages < read_contents(recording).messages
    with Replayer(live.client.session, cut, robot=f"cut-{live.robot}", only=["sensors/odometry"], rate=50.0) as replay:
        assert replay.run().published > 0  # a file cut short replays up to its last complete chunk
    with open(cut, "rb") as stream:
        records = StreamReader(stream).records
        # Where the cut falls inside a record's length fields, the mcap reader fails in struct itself.
        with pytest.raises((McapError, struct.error)):
            for _ in records:
                pass


def test_a_foxglove_websocket_client_subscribes_to_the_camera_and_receives_frames(live: System) -> None:
    port = free_port()
    live.start("foxglove", ad_command("foxglove", "--listen", f"127.0.0.1:{port}"))
    topic = f"/{live.keys.sensor('camera')}"

    async def first_frame() -> tuple[dict[str, object], bytes]:
        deadline = time.monotonic() + WAIT_S
        while True:  # until the bridge listens
            try:
                ws = await websockets.connect(f"ws://127.0.0.1:{port}", subprotocols=[FOXGLOVE_SUBPROTOCOL],
                                              max_size=None)
                break
            except OSError:
                if time.monotonic() > deadline:
                    raise
                await asyncio.sleep(0.05)  # readiness-ok: a port starting to serve sends no signal
        async with ws:
            camera: dict[str, object] | None = None
            while camera is None:  # the bridge advertises a channel when its first sample arrives
                message = await asyncio.wait_for(ws.recv(), WAIT_S)
                if isinstance(message, str) and json.loads(message)["op"] == "advertise":
                    camera = next((c for c in json.loads(message)["channels"] if c["topic"] == topic), None)
            await ws.send(json.dumps({"op": "subscribe", "subscriptions": [{"id": 1, "channelId": camera["id"]}]}))
            while True:
                message = await asyncio.wait_for(ws.recv(), WAIT_S)
                if isinstance(message, bytes) and message[0] == 0x01:  # opcode: message data
                    return camera, message

    camera, frame = asyncio.run(first_frame())
    assert camera["schemaName"] == "foxglove.RawImage" and camera["encoding"] == "protobuf"
    subscription, _log_time = struct.unpack_from("<IQ", frame, 1)
    assert subscription == 1
    assert len(frame) - 13 > 320 * 240 * 3  # a whole rgb8 frame, in a foxglove.RawImage
    assert base64.b64decode(str(camera["schema"])) == RawImage.get_schema().data


def test_an_old_recording_whose_schema_no_longer_validates_is_refused_naming_the_channel(
        live: System, tmp_path: Path) -> None:
    """A file as an older ad_arch would have written it: Odometry without ``omega``, under an older schema."""
    old = tmp_path / "old.mcap"
    key = "ad/old-robot/sensors/odometry"
    with open(old, "wb") as stream:
        writer = Writer(stream)
        writer.start()
        writer.add_metadata("ad_arch.recording", {"robot": "old-robot", "selection": "[]"})
        schema = Odometry.model_json_schema()
        del schema["properties"]["omega"]
        schema["required"].remove("omega")
        schema_id = writer.register_schema("ad.Odometry", "jsonschema", json.dumps(schema).encode())
        channel = writer.register_channel(key, "msgpack", schema_id, {
            "zenoh_key": key, "zenoh_encoding": "application/msgpack;ad.Odometry"})
        payload = msgpack.packb({"stamp": 1.0, "x": 0.0, "y": 0.0, "theta": 0.0, "v": 0.0})
        writer.add_message(channel, log_time=1_000_000_000, data=payload, publish_time=1_000_000_000)
        writer.finish()
    assert read_contents(old).messages == 1
    with pytest.raises(RecordingSchemaMismatch, match=f"channel {key} .*omega"):
        Replayer(live.client.session, old, robot=f"old-{live.robot}")
    done = subprocess.run(ad_command("replay", str(old), "--connect", live.endpoint, "--robot", f"old-{live.robot}"),
                          capture_output=True, text=True, timeout=60)
    assert done.returncode == 2 and key in done.stderr and "--only" in done.stderr


def test_replay_windows_and_loops(recording: Path, live: System) -> None:
    contents = read_contents(recording)
    key = live.keys.sensor("bumper")
    with open(recording, "rb") as stream:
        times = [m.log_time for _, _, m in make_reader(stream).iter_messages(topics=[key])]
    start, end = 0.3, min(0.9, contents.duration)
    inside = sum(contents.start_ns + start * 1e9 <= t < contents.start_ns + end * 1e9 for t in times)
    target = f"window-{live.robot}"
    with Replayer(live.client.session, recording, robot=target, only=["sensors/bumper"], start=start, end=end,
                  rate=10.0) as replayer:
        assert replayer.run().published == inside > 0
    with Replayer(live.client.session, recording, robot=target, only=["sensors/bumper"], rate=50.0,
                  loop=True) as replayer:
        replayer.on_message = lambda _key, _time: replayer.stop() if replayer.stats.published > len(times) else None
        stats = replayer.run()
    assert stats.loops >= 1 and stats.published > len(times)
    with pytest.raises(RecordingError, match="--end"):
        Replayer(live.client.session, recording, start=2.0, end=1.0)
