"""A package of its own adds `ad` commands and skills through the two entry-point groups.

The package here is installed the way pip lays one out (its modules and a ``.dist-info`` with
``entry_points.txt``) in a folder put on PYTHONPATH of the processes that use it.
"""

import os
import subprocess
from importlib.metadata import entry_points
from pathlib import Path

import pytest

from ad_arch.registry import SKILLS_GROUP, registered, skill_entry_points
from ad_arch.testing import ad_command

ENTRY_POINTS = """\
[ad_arch.commands]
hello = greeter.commands:HELLO
broken = greeter.missing:NOTHING
list = greeter.commands:HELLO
wrong-name = greeter.commands:HELLO

[ad_arch.skills]
greeter = greeter.skill:Greeter
"""

COMMANDS = '''
"""The greeter's commands: light, its handler imported on use."""
import argparse

from ad_arch.cli import Command


def _hello_arguments(parser: argparse.ArgumentParser) -> None:
    from greeter.hello import run_hello

    parser.add_argument("--name", default="robot")
    parser.set_defaults(handler=run_hello)


HELLO = Command("hello", "greet someone (a third-party command)", _hello_arguments)
'''

HELLO = '''
def run_hello(args):
    print(f"hello, {args.name}")
    return 3
'''

SKILL = '''
"""greeter: a third-party skill that counts greetings."""
from pydantic import Field

from ad_arch import Level, Params, Skill, SkillKind
from schemas.demo import Count


class GreeterParams(Params):
    start: int = Field(default=0, ge=0)


class Greeter(Skill):
    name = "greeter"
    level = Level.AUTOMATIC
    kind = SkillKind.PERCEPTIVE
    params = GreeterParams
    outputs = {"greetings": Count}
    rate_hz = 20.0

    def on_activate(self, params: GreeterParams) -> None:
        self.value = params.start

    def step(self) -> Count:
        self.value += 1
        return Count(value=self.value, stamp=self.now())
'''


@pytest.fixture(scope="module")
def plugin(tmp_path_factory) -> Path:
    site = tmp_path_factory.mktemp("site")
    package = site / "greeter"
    package.mkdir()
    (package / "__init__.py").write_text("")
    (package / "commands.py").write_text(COMMANDS)
    (package / "hello.py").write_text(HELLO)
    (package / "skill.py").write_text(SKILL)
    info = site / "greeter-1.0.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: greeter\nVersion: 1.0\n")
    (info / "entry_points.txt").write_text(ENTRY_POINTS)
    return site


def plugin_env(site: Path) -> dict[str, str]:
    return {"PYTHONPATH": os.pathsep.join(p for p in (str(site), os.environ.get("PYTHONPATH", "")) if p)}


def run_ad(site: Path, *args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(ad_command(*args), capture_output=True, text=True, timeout=60,
                          env={**os.environ, **plugin_env(site)})


def test_a_plugin_command_is_listed_and_runs(plugin):
    result = run_ad(plugin, "--help")
    assert result.returncode == 0, result.stderr
    lines = {line.split(maxsplit=1)[0]: line.split(maxsplit=1)[1] for line in result.stdout.splitlines()
             if line.startswith("    ")}
    assert lines["hello"] == "greet someone (a third-party command)"
    assert "sim" in lines and "list" in lines
    result = run_ad(plugin, "hello", "--name", "b21")
    assert (result.returncode, result.stdout) == (3, "hello, b21\n"), result.stderr


def test_a_plugin_that_cannot_be_used_is_said_so_and_the_rest_works(plugin):
    result = run_ad(plugin, "--help")
    lines = {line.split(maxsplit=1)[0]: line for line in result.stdout.splitlines() if line.startswith("    ")}
    assert "cannot be used" in lines["broken"] and "greeter.missing" in lines["broken"]
    assert "cannot be used" in lines["wrong-name"] and "names its command 'hello'" in lines["wrong-name"]
    # A plugin may not take a core command's name: `ad list` stays ad_arch's, and that is said.
    assert "list live skills" in lines["list"]
    assert "left out command list = 'greeter.commands:HELLO' of package greeter" in result.stderr
    result = run_ad(plugin, "broken")
    assert result.returncode == 2
    assert result.stderr.strip().splitlines()[-1].startswith("error: entry point broken = 'greeter.missing:NOTHING'")
    assert "Traceback" not in result.stderr


def test_a_plugin_skill_is_listed_and_served(plugin, system):
    result = run_ad(plugin, "run", "--list")
    assert result.returncode == 0, result.stderr
    rows = {line.split()[0]: line for line in result.stdout.splitlines()}
    assert "greeter: a third-party skill that counts greetings." in rows["greeter"]
    assert "ticker" in rows
    system.start_skill("greeter", env=plugin_env(plugin))
    assert "greeter" in {s.skill for s in system.client.list_skills()}
    handle = system.client.activate("greeter", {"start": 5})
    first = system.client.get("greeter/greetings", timeout=5)
    assert first.value > 5
    handle.close()


def test_this_distribution_declares_every_skill_it_ships():
    # A skill module of skills/ whose class has no entry point could not be run by `ad run`.
    import importlib
    import pkgutil

    import skills

    for module in pkgutil.walk_packages(skills.__path__, prefix="skills."):
        importlib.import_module(module.name)
    declared = {name: entry.value for name, entry in skill_entry_points().items()}
    for name, cls in registered().items():
        if cls.__module__.startswith("skills."):
            assert declared.get(name) == f"{cls.__module__}:{cls.__qualname__}", name
    assert {e.name for e in entry_points(group=SKILLS_GROUP)} == set(declared)
