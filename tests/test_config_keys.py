import argparse
import re
from pathlib import Path

import pytest

from ad_arch.errors import ConfigError, KeyLayoutError
from ad_arch.keys import KeyLayout
from ad_arch.zenoh_config import DEFAULT_ROBOT, ZenohOptions, add_zenoh_arguments


def test_key_layout():
    keys = KeyLayout("r2")
    assert keys.data("watch", "turret") == "ad/r2/skills/watch/data/turret"
    assert keys.event("watch", "lost") == "ad/r2/skills/watch/events/lost"
    assert keys.ctl("watch", "activate", "approach") == "ad/r2/skills/watch/ctl/activate/approach"
    assert keys.ctl_served("watch", "activate") == "ad/r2/skills/watch/ctl/activate/*"
    assert keys.ctl("watch", "status") == keys.ctl_served("watch", "status") == "ad/r2/skills/watch/ctl/status"
    assert keys.caller_of(keys.ctl("watch", "listeners", "user-1")) == "user-1"
    assert keys.alive_skill("watch") == "ad/r2/alive/skills/watch"
    assert keys.sensor("camera") == "ad/r2/sensors/camera"
    assert keys.actuator("base", "cmd") == "ad/r2/actuators/base/cmd"
    assert keys.resolve("watch/turret") == keys.data("watch", "turret")
    assert keys.resolve("sensors/camera") == keys.sensor("camera")
    assert keys.resolve("memory/places/kitchen") == keys.memory("places", "kitchen")
    assert keys.skill_of(keys.report("watch")) == "watch"


def test_a_request_for_a_requester_names_its_caller_and_status_names_none():
    keys = KeyLayout("r2")
    with pytest.raises(KeyLayoutError, match="names its caller"):
        keys.ctl("watch", "deactivate")
    with pytest.raises(KeyLayoutError, match="names no caller"):
        keys.ctl("watch", "status", "approach")
    with pytest.raises(KeyLayoutError, match="cannot be part of a key expression"):
        keys.ctl("watch", "activate", "*")


@pytest.mark.parametrize("bad", ["a/b", "*", "", "x$", "has space"])
def test_bad_names_are_refused(bad):
    with pytest.raises(KeyLayoutError, match="cannot be part of a key expression"):
        KeyLayout("r").data(bad, "x")


def test_options_from_env_and_flags():
    env = {"AD_ZENOH_MODE": "peer", "AD_ZENOH_CONNECT": "tcp/10.0.0.1:7447, tcp/10.0.0.2:7447",
           "AD_ZENOH_LISTEN": "tcp/0.0.0.0:0", "AD_ROBOT": "b21"}
    opts = ZenohOptions.from_env(env)
    assert opts.mode == "peer" and opts.robot == "b21"
    assert opts.connect == ("tcp/10.0.0.1:7447", "tcp/10.0.0.2:7447")
    parser = argparse.ArgumentParser()
    add_zenoh_arguments(parser)
    args = parser.parse_args(["--connect", "tcp/127.0.0.1:9000", "--robot", "other"])
    flagged = ZenohOptions.from_args(args, env)
    assert flagged.connect == ("tcp/127.0.0.1:9000",) and flagged.robot == "other" and flagged.mode == "peer"


def test_defaults_connect_to_the_local_router():
    opts = ZenohOptions.from_env({})
    assert opts.mode == "client"
    assert opts.effective_connect() == ("tcp/127.0.0.1:7447",)
    router = ZenohOptions.from_env({}, mode="router")
    assert router.effective_listen() == ("tcp/127.0.0.1:7447",) and router.effective_connect() == ()


def test_bad_options_say_what_to_do():
    with pytest.raises(ConfigError, match="AD_ZENOH_MODE"):
        ZenohOptions.from_env({"AD_ZENOH_MODE": "mesh"})
    with pytest.raises(ConfigError, match="no protocol"):
        ZenohOptions(connect=("127.0.0.1:7447",))
    with pytest.raises(ConfigError, match="AD_ROBOT"):
        ZenohOptions.from_env({"AD_ROBOT": "a/b"})


def test_the_default_robot_is_compose_yamls():
    """`ad up -d` then `ad list` (the README's first lines on a running system) must meet."""
    compose = (Path(__file__).resolve().parent.parent / "compose.yaml").read_text()
    assert set(re.findall(r"\$\{AD_ROBOT:-([^}]+)\}", compose)) == {DEFAULT_ROBOT}
