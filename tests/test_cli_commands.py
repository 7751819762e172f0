"""`ad` against a real system: wildcards, new commands, JSON errors, exit codes, no tracebacks."""

import json
import os
import signal
import subprocess
import sys
import threading
from typing import Any

import pytest

from ad_arch.testing import System, ad_command


@pytest.fixture(scope="module")
def ticking(tmp_path_factory):
    with System(log_dir=tmp_path_factory.mktemp("logs")) as system:
        system.start_skill("ticker")
        handle = system.client.activate("ticker", {})
        yield system
        handle.close()


def ad(system: System, *args: str, timeout: float = 30) -> subprocess.CompletedProcess[str]:
    result = subprocess.run(ad_command(*args), capture_output=True, text=True, timeout=timeout,
                            env={**os.environ, **system.env})
    assert "Traceback" not in result.stderr, result.stderr
    return result


def test_short_refs_take_wildcards(ticking):
    got = ad(ticking, "get", "*/count", "--json")
    assert got.returncode == 0, got.stderr
    assert json.loads(got.stdout)[ticking.keys.data("ticker", "count")]["value"] > 0
    sub = ad(ticking, "sub", "ticker/*", "--count", "2", "--json")
    assert sub.returncode == 0, sub.stderr
    assert all(json.loads(line)["key"].startswith(ticking.keys.skill("ticker")) for line in sub.stdout.splitlines())


def test_an_unknown_data_object_lists_the_skills_at_once(ticking):
    result = ad(ticking, "get", "ticker/nope", "--timeout", "20", timeout=10)
    assert result.returncode == 2
    assert "no data object 'nope'; its data objects: count" in result.stderr


def test_a_typo_is_not_repeated_in_the_advice(ticking):
    result = ad(ticking, "status", "tikcer")
    assert result.returncode == 3
    assert "Did you mean 'ticker'?" in result.stderr and "ad run tikcer" not in result.stderr


def test_errors_are_json_objects_with_json(ticking):
    for args, code in ((("activate", "ticker", "--params-json", "{bad"), 2),
                       (("get", "nobody/count", "--timeout", "0.3"), 3),
                       (("pub", "actuators/base/cmd", "vx=1"), 2),
                       (("get",), 2)):
        result = ad(ticking, *args, "--json")
        assert result.returncode == code, (args, result.stderr)
        error = json.loads(result.stderr.strip().splitlines()[-1])
        assert error["error"] and error["hint"] and error["exit"] == code


def test_pub_validates_against_the_keys_schema_and_refuses_actuators(ticking):
    good = ad(ticking, "pub", "ticker/count", "value=3", "stamp=1.0", "--json")
    assert good.returncode == 0, good.stderr
    assert json.loads(good.stdout) == {"key": ticking.keys.data("ticker", "count"), "schema": "ad.Count", "sent": 1}
    bad = ad(ticking, "pub", "ticker/count", "value=-3", "stamp=1.0")
    assert bad.returncode == 2 and "value" in bad.stderr
    actuator = ad(ticking, "pub", "actuators/base/cmd", "vx=1")
    assert actuator.returncode == 2 and "--claim" in actuator.stderr


def test_pub_on_an_actuator_needs_its_claim_and_claim_takes_it(tmp_path):
    from ad_arch.wire import subscribe_typed
    from schemas.robot import ActuatorClaim, ActuatorState, ClaimReply

    with System(log_dir=tmp_path) as system:
        sim = system.start("sim", [sys.executable, "-m", "simulator", "--camera-hz", "0"])
        system.wait_alive(system.keys.alive_sim(), sim)
        owners: list[str | None] = []
        changed = threading.Condition()

        def on_state(_key: str, state: ActuatorState) -> None:
            with changed:
                owners.append(state.owner)
                changed.notify_all()

        sub = subscribe_typed(system.client.session, system.keys.actuator("base", "state"), ActuatorState, on_state)
        command = ("pub", "actuators/base/cmd", "v=0.1", "omega=0", "--schema", "BaseVelocityCommand")
        unclaimed = ad(system, *command)
        assert unclaimed.returncode == 2 and "nobody holds it: `--claim` takes it" in unclaimed.stderr
        driven = ad(system, *command, "--claim", "--rate", "20", "--count", "3", "--json")
        assert driven.returncode == 0, driven.stderr
        summary = json.loads(driven.stdout)
        assert summary["sent"] == 3
        with changed:  # the command held the claim, then gave it back
            assert changed.wait_for(lambda: summary["claimed_as"] in owners and owners[-1] is None, timeout=10), owners
        sub.undeclare()
        me = system.client.requester.name
        [reply] = system.client.query(system.keys.actuator("base", "claim"), ActuatorClaim(
            owner=me, liveliness_key=system.keys.alive_client(me)), ClaimReply, timeout=5)
        assert reply.granted
        taken = ad(system, *command, "--claim", "--json")
        assert taken.returncode == 1
        assert f"held by {me!r}, so `--claim` cannot take it" in json.loads(taken.stderr.splitlines()[-1])["error"]
        held = ad(system, *command)
        assert held.returncode == 2 and f"it is held by {me!r}" in held.stderr


def test_hz_keys_call_and_schemas_show(ticking):
    hz = ad(ticking, "hz", "ticker/count", "--duration", "1.5", "--json")
    assert hz.returncode == 0, hz.stderr
    assert 15 < json.loads(hz.stdout.splitlines()[-1])["rate"] < 25  # ticker runs at 20 Hz
    keys = ad(ticking, "keys", "--json")
    assert {"key": ticking.keys.data("ticker", "count"), "schema": "ad.Count",
            "publisher": "skill ticker"} in json.loads(keys.stdout)
    call = ad(ticking, "call", "ticker/status", "--json")
    assert call.returncode == 0 and json.loads(call.stdout)["skill"] == "ticker"
    sim = ad(ticking, "call", "sim/reset", "start=paper", "--timeout", "0.3")
    assert sim.returncode == 3 and "ad alive sim" in sim.stderr
    schema = ad(ticking, "schemas", "show", "Count")
    assert json.loads(schema.stdout)["$id"] == "ad.Count"


def test_binary_fields_are_their_size_on_one_line():
    import numpy as np

    from ad_arch.cli.output import one_line
    from schemas import decode_as, encode
    from schemas.robot import CameraImage

    frame = decode_as(encode(CameraImage.from_array(np.zeros((240, 320, 3), np.uint8), stamp=1.0)), CameraImage)
    assert json.loads(one_line(frame))["data"] == "<230400 bytes>"


def test_zenoh_short_options_and_no_rust_paths():
    from ad_arch.cli import build_parser
    from ad_arch.cli.failure import clean

    args = build_parser("get").parse_args(["get", "x/y", "-m", "peer", "-e", "tcp/a:1", "-l", "tcp/b:2",
                                           "-c", "z.json5"])
    assert (args.zenoh_mode, args.connect, args.listen, args.zenoh_config) == ("peer", ["tcp/a:1"], ["tcp/b:2"],
                                                                              "z.json5")
    assert build_parser("up").parse_args(["up", "-f", "a.yaml"]).file[0].name == "a.yaml"  # up keeps its -f
    assert clean("Unable to connect! at /root/.cargo/zenoh/src/net/runtime/orchestrator.rs:447.") == \
        "Unable to connect!"


def test_a_broken_pipe_is_silent(ticking):
    with subprocess.Popen(ad_command("status", "ticker"), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                          env={**os.environ, **ticking.env}) as reader:
        assert reader.stdout is not None and reader.stderr is not None
        reader.stdout.close()  # the reader is gone before anything is written: every write fails
        assert reader.wait(timeout=20) == 0
        assert reader.stderr.read() == b""


def test_every_core_command_takes_bad_input_without_traceback(ticking):
    from ad_arch.cli import main
    from ad_arch.cli.core import CORE_NAMES

    for name in sorted(CORE_NAMES):  # in this process: argparse's exit, no traceback
        with pytest.raises(SystemExit) as exited:
            main([name, "--bogus-option"])
        assert exited.value.code == 2, name
    for args in (("activate", "ticker", "increment=0"), ("activate", "ticker", "--params-json", "[1]"),
                 ("get", "a b"), ("sub", "sensors/a*b"), ("run", "nosuchskill"), ("hz", "x/y", "--window", "1"),
                 ("call", "sim/nothing"), ("schemas", "show", "ad.Nothing"), ("config", "-f", "/nonexistent.yaml"),
                 ("alive", "skills/a b"), ("completion", "fish"), ("pub", "ticker/count", "value=1", "--claim"),
                 ("pub", "actuators/base/reflex", "v=1"), ("activate", "ticker", "--detach", "--wait"),
                 ("logs", "-p", "no-such-project", "--json"), ("certs", "/proc/nowhere", "--json")):
        result = ad(ticking, *args)
        assert result.returncode in (1, 2, 3), (args, result.stderr)


def test_version_from_the_package_metadata():
    from importlib.metadata import version

    import ad_arch

    assert ad_arch.__version__ == version("ad_arch")
    result = subprocess.run(ad_command("--version"), capture_output=True, text=True, timeout=30)
    assert result.stdout.strip() == f"ad {ad_arch.__version__}"


def test_config_prints_the_merged_compose_files(tmp_path):
    import yaml

    (tmp_path / "compose.yaml").write_text("services:\n  a:\n    command: ad run ${SKILL:-ticker}\n")
    (tmp_path / "over.yaml").write_text("services:\n  a:\n    environment:\n      X: '1'\n")
    files = ("-f", str(tmp_path / "compose.yaml"), "-f", str(tmp_path / "over.yaml"))
    result = subprocess.run(ad_command("config", *files), capture_output=True, text=True, timeout=30,
                            env={**os.environ, "SKILL": "tally"})
    assert result.returncode == 0, result.stderr
    merged = yaml.safe_load(result.stdout)
    assert merged["services"]["a"]["command"] == "ad run tally" and merged["services"]["a"]["environment"]["X"] == "1"


def test_the_client_connects_from_the_environment_and_a_handle_deactivates_on_exit(monkeypatch):
    from ad_arch import Client, SkillState, ZenohOptions

    assert ZenohOptions.__module__ == "ad_arch.zenoh_config"
    with System() as system:
        system.start_skill("ticker")
        for name, value in system.env.items():
            monkeypatch.setenv(name, value)
        with Client.connect() as client:
            assert client.robot == system.robot
            with client.activate("ticker", {}) as handle:
                assert client.status("ticker").state is SkillState.ACTIVE
            assert handle.final is not None and handle.final.final
            assert client.status("ticker").state is not SkillState.ACTIVE


def test_subscribe_gives_decoded_values_and_rejects_the_rest_apart(ticking):
    from ad_arch.wire import encoding_of
    from schemas.demo import Count

    key = ticking.keys.data("nobody", "count")
    values, errors = [], []
    both = threading.Event()

    def keep(into: list) -> Any:
        def callback(_key: str, item: Any) -> None:
            into.append(item)
            if values and errors:
                both.set()
        return callback

    sub = ticking.client.subscribe(key, keep(values), on_error=keep(errors))
    try:
        ticking.client.session.put(key, b"\xc1 not msgpack", encoding=encoding_of(Count))
        ticking.client.session.put(key, __import__("schemas").encode(Count(value=1, stamp=0.0)),
                                   encoding=encoding_of(Count))
        assert both.wait(5), (values, errors)
    finally:
        sub.undeclare()
    assert values == [Count(value=1, stamp=0.0)] and len(errors) == 1


def test_the_training_progress_line_is_rewritten_on_a_terminal_only():
    import io
    from types import SimpleNamespace

    from experiments.training.cli import ProgressLine

    class Terminal(io.StringIO):
        def isatty(self) -> bool:
            return True

    cycle = SimpleNamespace(index=1, steps_to_reach=40, outcome=None, network_size=7)
    log, terminal = io.StringIO(), Terminal()
    ProgressLine("watch", enabled=True, stream=log)(cycle, 2)
    ProgressLine("watch", enabled=True, stream=terminal)(cycle, 2)
    assert log.getvalue() == "watch cycle 1/2: goal in 40 steps, nodes 7\n"
    assert terminal.getvalue().startswith("\rwatch [")


def test_the_healthchecks_and_listings_print_json_too(ticking, tmp_path):
    ping = ad(ticking, "ping", "--json")
    assert ping.returncode == 0 and json.loads(ping.stdout)["router"]
    alive = ad(ticking, "alive", "skills/ticker", "--json")
    assert alive.returncode == 0 and json.loads(alive.stdout) == {"key": ticking.keys.alive_skill("ticker"),
                                                                  "alive": True}
    gone = ad(ticking, "alive", "skills/nobody", "--json", "--timeout", "0.3")
    assert gone.returncode == 1 and json.loads(gone.stdout)["alive"] is False
    listed = ad(ticking, "run", "--list", "--json")
    assert {"name": "ticker", "installed": True}.items() <= next(
        e for e in json.loads(listed.stdout) if e["name"] == "ticker").items()
    exported = ad(ticking, "schemas", "export", str(tmp_path), "--json")
    assert json.loads(exported.stdout)["schemas"] == len(list(tmp_path.glob("*.json")))


def first_line_of(system: System, *args: str) -> dict[str, Any]:
    """The first line a long-running command prints, as JSON; the command is stopped after it."""
    with subprocess.Popen(ad_command(*args), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                          env={**os.environ, **system.env}, start_new_session=True) as process:
        assert process.stdout is not None and process.stderr is not None
        try:
            line = process.stdout.readline()
        finally:
            os.killpg(process.pid, signal.SIGTERM)
            process.wait(timeout=20)
        assert line, process.stderr.read()
        return dict(json.loads(line))


def test_the_servers_launcher_and_certs_print_json_too(ticking, tmp_path):
    from ad_arch.testing import free_port

    endpoint = f"tcp/127.0.0.1:{free_port()}"
    assert first_line_of(ticking, "router", "--listen", endpoint, "--json")["listen"] == [endpoint]
    port = free_port()
    assert first_line_of(ticking, "foxglove", "--listen", f"127.0.0.1:{port}", "--json") == {
        "robot": ticking.robot, "foxglove": f"ws://127.0.0.1:{port}"}
    memory = first_line_of(ticking, "memory", "--dir", str(tmp_path / "memory"), "--json")
    assert memory == {"memory": ticking.keys.memory(), "dir": str(tmp_path / "memory"), "records": 0}
    (tmp_path / "compose.yaml").write_text("services:\n  hello:\n    command: python3 -c \"print('hi')\"\n")
    env = {"AD_STATE_DIR": str(tmp_path / "state")}
    project = ("--file", str(tmp_path / "compose.yaml"), "-p", "hello")

    def launcher(*args: str) -> Any:
        result = subprocess.run(ad_command(*args, *project, "--json"), capture_output=True, text=True, timeout=60,
                                env={**os.environ, **env})
        assert result.returncode == 0 and "Traceback" not in result.stderr, result.stderr
        return [json.loads(line) for line in result.stdout.splitlines()]

    assert launcher("up") == [{"service": "hello", "line": "hi"}]
    assert launcher("logs") == [{"service": "hello", "line": "hi"}]
    assert launcher("down") == [{"project": "hello", "down": True, "was_running": False, "volumes_removed": False}]
    certs = ad(ticking, "certs", str(tmp_path / "certs"), "--json")
    assert certs.returncode == 0, certs.stderr
    written = json.loads(certs.stdout)
    assert written["robot"] == ticking.robot and all(os.path.exists(path) for path in written["configs"].values())


def test_record_and_replay_print_json_too(ticking, tmp_path):
    recording = tmp_path / "count.mcap"
    recorded = ad(ticking, "record", "ticker/count", "-o", str(recording), "--duration", "1", "--json")
    assert recorded.returncode == 0, recorded.stderr
    summary = json.loads(recorded.stdout)
    count = next(c for c in summary["channels"] if c["topic"] == ticking.keys.data("ticker", "count"))
    assert count["count"] > 0 and summary["file"] == str(recording)
    replayed = ad(ticking, "replay", str(recording), "--robot", "elsewhere", "--rate", "10", "--json")
    assert replayed.returncode == 0, replayed.stderr
    stats = json.loads(replayed.stdout)
    assert stats["robot"] == "elsewhere" and stats["per_key"]["ad/elsewhere/skills/ticker/data/count"] == count["count"]


def test_every_commands_parser_builds_with_the_short_zenoh_options():
    from ad_arch.cli import build_parser
    from ad_arch.cli.program import all_commands

    for command in all_commands():  # an option clash would raise here
        parser = build_parser(command.name)
        assert parser is not None
    web = build_parser("web").parse_args(["web", "--listen", "127.0.0.1:0"])
    assert web.listen == "127.0.0.1:0"  # ad web's --listen stays the page's address


def test_short_refs_resolve_wildcards_and_still_refuse_bad_names():
    from ad_arch.errors import KeyLayoutError
    from ad_arch.keys import KeyLayout, is_wildcard

    keys = KeyLayout("r")
    assert keys.resolve("watch/*") == "ad/r/skills/watch/data/*"
    assert keys.resolve("sensors/*") == "ad/r/sensors/*"
    assert keys.resolve("*/status") == "ad/r/skills/*/data/status"
    assert keys.resolve("watch/**") == "ad/r/skills/watch/data/**"
    assert is_wildcard(keys.resolve("*/status")) and not is_wildcard(keys.resolve("watch/turret"))
    for bad in ("sensors/a*b", "a b/x", "**/x"):
        with pytest.raises(KeyLayoutError):
            keys.resolve(bad)
