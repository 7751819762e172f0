"""Long-term memory as a real process: typed records, wildcards, persistence across kill -9."""

import re
import signal
import threading

import msgpack
import pytest

from ad_arch.errors import MemoryError_, RemoteError
from ad_arch.memory import MemoryClient, MemoryStore, atomic_write
from ad_arch.testing import ad_command
from ad_arch.wire import error_of
from schemas.demo import Count
from schemas.memory import MemoryRecord


def start_memory(system, directory):
    process = system.start("memory", ad_command("memory", "--dir", str(directory)))
    system.wait_alive(f"{system.keys.prefix}/alive/memory", process)
    return process


@pytest.fixture
def memory(system, tmp_path):
    start_memory(system, tmp_path / "memory")
    return MemoryClient(system.client.session, system.keys, writer="test")


def test_store_and_load_typed_values(memory):
    first = memory.store("skills/watch/weights", Count(value=3, stamp=1.0))
    second = memory.store("skills/watch/weights", Count(value=4, stamp=2.0))
    assert (first.version, second.version) == (1, 2)
    assert memory.load("skills/watch/weights", Count) == Count(value=4, stamp=2.0)
    assert memory.load("skills/nothing/here", Count) is None


def test_wildcard_reads_every_matching_record(memory, system):
    for name in ("a", "b", "c"):
        memory.store(f"maps/{name}", Count(value=1, stamp=0.0))
    keys = sorted(str(r.ok.key_expr) for r in system.client.session.get(system.keys.memory("maps") + "/*", timeout=2))
    assert keys == [system.keys.memory("maps", n) for n in ("a", "b", "c")]
    assert list(system.client.session.get(system.keys.memory("roads") + "/*", timeout=2)) == []


def test_a_missing_record_is_told_apart_from_a_missing_memory(system, tmp_path):
    client = MemoryClient(system.client.session, system.keys, writer="test")
    with pytest.raises(MemoryError_, match=r"no long-term memory answered .* `ad memory --dir DIR`"):
        client.load("skills/watch/network", Count, timeout=0.5)
    start_memory(system, tmp_path / "memory")
    assert client.load("skills/watch/network", Count) is None
    replies = list(system.client.session.get(system.keys.memory("skills", "watch", "network"), timeout=2))
    assert error_of(replies[0].err).code == "no_value"


def test_wrong_type_and_bad_writes_are_refused(memory, system):
    memory.store("x", Count(value=1, stamp=0.0))
    with pytest.raises(MemoryError_, match=re.escape("holds ad.Count, not ad.MemoryRecord")):
        memory.load("x", MemoryRecord)
    replies = list(system.client.session.get(system.keys.memory("x"), payload=b"\xc1", timeout=2))
    assert replies[0].err is not None and b"not valid msgpack" in replies[0].err.payload.to_bytes()
    with pytest.raises(RemoteError, match="needs a value"):
        memory._write("x", __import__("schemas.memory", fromlist=["MemoryWrite"]).MemoryWrite.model_construct(
            writer="t", value=None, value_schema=None, delete=False), 2.0)


def test_records_survive_kill_9_at_any_moment(system, tmp_path):
    directory = tmp_path / "memory"
    process = start_memory(system, directory)
    client = MemoryClient(system.client.session, system.keys, writer="writer")
    acknowledged: dict[str, int] = {}
    stop = threading.Event()

    def write_forever():
        value = 0
        while not stop.is_set():
            value += 1
            try:
                client.store(f"counters/c{value % 5}", Count(value=value, stamp=0.0), timeout=1.0)
                acknowledged[f"c{value % 5}"] = value
            except (MemoryError_, RemoteError):
                return

    writer = threading.Thread(target=write_forever)
    writer.start()
    while len(acknowledged) < 5 or min(acknowledged.values()) < 50:
        writer.join(0.01)
    process.signal(signal.SIGKILL)
    process.wait(timeout=10)
    stop.set()
    writer.join()
    # the router may still hold the dead process's token; a restart must not be mistaken for it
    system.wait_gone(f"{system.keys.prefix}/alive/memory")
    store = MemoryStore(directory)  # reads every file; a torn one would be quarantined
    assert not list(directory.rglob("*.corrupt"))
    for name, value in acknowledged.items():
        record = store.get(f"counters/{name}")
        assert record is not None and isinstance(record.value, Count)
        # at its acknowledged value, or at the one write that was in flight when it died
        assert record.value.value in (value, value + 5)
    restarted = system.start("memory-again", ad_command("memory", "--dir", str(directory)))
    system.wait_alive(f"{system.keys.prefix}/alive/memory", restarted)
    assert client.load("counters/c1", Count).value >= acknowledged["c1"]


def test_atomic_write_leaves_no_temporary_files(tmp_path):
    target = tmp_path / "deep" / "record.msgpack"
    atomic_write(target, msgpack.packb({"a": 1}))
    atomic_write(target, msgpack.packb({"a": 2}))
    assert msgpack.unpackb(target.read_bytes()) == {"a": 2}
    assert [p.name for p in target.parent.iterdir()] == ["record.msgpack"]


def test_deleting_a_key_never_written_is_harmless(memory):
    record = memory.delete("never/written/here")
    assert record.deleted and memory.load("never/written/here", Count) is None
