"""Without an extra, the core works and whatever needs the extra says which one to install.

Each test runs Python in a subprocess where some optional modules cannot be imported, as on an
install without their extra: a ``sitecustomize`` on PYTHONPATH puts an import hook first on
``sys.meta_path`` that refuses them.
"""

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

from ad_arch.extras import EXTRAS
from ad_arch.testing import ad_command

EVERY_EXTRA = ",".join(EXTRAS)  # the top-level module of every extra
LOG_RECORD = re.compile(r"\d{4}-\d\d-\d\d \d\d:\d\d:\d\d,\d+ \S+ (DEBUG|INFO) ")

BLOCKER = '''
import os
import sys

UNINSTALLED = set(filter(None, os.environ.get("AD_TEST_UNINSTALLED", "").split(",")))


class Uninstalled:
    """Finds the modules of uninstalled extras first, and refuses them."""

    @staticmethod
    def find_spec(name, path=None, target=None):
        if name.split(".")[0] in UNINSTALLED:
            raise ModuleNotFoundError(f"No module named {name!r}", name=name)
        return None


sys.meta_path.insert(0, Uninstalled)
'''


@pytest.fixture(scope="module")
def blocker(tmp_path_factory) -> Path:
    folder = tmp_path_factory.mktemp("uninstalled")
    (folder / "sitecustomize.py").write_text(BLOCKER)
    return folder


def run(blocker: Path, argv: list[str], uninstalled: str = EVERY_EXTRA, cwd: Path | None = None,
        ) -> subprocess.CompletedProcess[str]:
    path = os.pathsep.join(p for p in (str(blocker), os.environ.get("PYTHONPATH", "")) if p)
    env = {**os.environ, "PYTHONPATH": path, "AD_TEST_UNINSTALLED": uninstalled}
    return subprocess.run(argv, capture_output=True, text=True, env=env, cwd=cwd, timeout=120)


def test_the_blocker_blocks(blocker):
    result = run(blocker, [sys.executable, "-c", "import cv2"], uninstalled="cv2")
    assert result.returncode == 1 and "No module named 'cv2'" in result.stderr
    assert run(blocker, [sys.executable, "-c", "import cv2"], uninstalled="mujoco").returncode == 0


def test_the_core_imports_without_any_extra(blocker):
    code = ("from ad_arch import Skill, Client, ZenohOptions; import ad_arch.cli, ad_arch.launcher.validation; "
            "print('ok')")
    result = run(blocker, [sys.executable, "-c", code])
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip() == "ok"


@pytest.mark.parametrize(("argv", "uninstalled", "extra"), [
    (["sim"], "mujoco", "sim"),
    (["sim", "--help"], "mujoco", "sim"),
    (["sim-snapshot"], "cv2", "vision"),
    (["run", "object_center"], "cv2", "vision"),
    (["certs", "{tmp}/certs"], "cryptography", "secure"),
    (["figures"], "matplotlib", "figures"),
    (["refinement-figures", "fig11"], "matplotlib", "figures"),
    (["train", "watch"], "mujoco", "sim"),
    (["demo", "fusion"], "mujoco", "sim"),
    (["demo", "approach"], "cv2", "vision"),
])
def test_a_command_that_needs_a_missing_extra_names_it_in_one_line(blocker, tmp_path, argv, uninstalled, extra):
    result = run(blocker, ad_command(*(a.format(tmp=tmp_path) for a in argv)), uninstalled=uninstalled, cwd=tmp_path)
    assert result.returncode == 2, result.stderr
    assert "Traceback" not in result.stderr
    # Log records of what did import (mujoco's OpenGL says which one it uses) may come first.
    lines = [line for line in result.stderr.strip().splitlines() if not LOG_RECORD.match(line)]
    assert len(lines) == 1, result.stderr
    assert lines[0].startswith("error: ") and f"'{extra}' extra" in lines[0]
    assert f"pip install 'ad_arch[{extra}]'" in lines[0]
    assert result.stdout == ""
    assert not (tmp_path / "certs").exists()


def test_help_and_the_skill_list_work_without_any_extra(blocker):
    result = run(blocker, ad_command("--help"))
    assert result.returncode == 0, result.stderr
    assert {"sim", "figures", "certs", "demo"} <= {line.split()[0] for line in result.stdout.splitlines()
                                                    if line.startswith("    ")}
    result = run(blocker, ad_command("run", "--list"), uninstalled="cv2")
    assert result.returncode == 0, result.stderr
    rows = {line.split()[0]: line for line in result.stdout.splitlines()}
    assert "needs the 'vision' extra (pip install 'ad_arch[vision]')" in rows["object_center"]
    assert "automatic" in rows["ticker"] and "extra" not in rows["ticker"]


def test_a_requester_named_for_a_skill_that_cannot_load_here_is_refused_not_a_crash(blocker):
    # The server checks a requester's level against its registered class: when that class
    # needs a missing extra, the level cannot be checked, and the request is refused with why.
    code = ("from ad_arch.registry import level_of_registered\n"
            "from ad_arch.errors import RegistryError\n"
            "print(level_of_registered('ticker').value, level_of_registered('someone'))\n"
            "for attempt in range(2):\n"
            "    try:\n"
            "        level_of_registered('object_center')\n"
            "    except RegistryError as exc:\n"
            "        print('refused:', exc)\n")
    result = run(blocker, [sys.executable, "-c", code], uninstalled="cv2")
    assert result.returncode == 0, result.stderr
    first, *refusals = result.stdout.strip().splitlines()
    assert first == "automatic None"
    assert len(refusals) == 2
    assert all("'object_center' names a registered skill" in r and "'vision' extra" in r for r in refusals)
