"""The README's snippets run: the plain-zenoh client and the protocol walk-through."""

import re
import subprocess
import sys
from pathlib import Path

README = (Path(__file__).resolve().parent.parent / "README.md").read_text()


def python_blocks() -> list[str]:
    return re.findall(r"```python\n(.*?)```", README, flags=re.S)


def test_readme_starts_with_the_two_commands():
    first_block = re.search(r"```sh\n(.*?)```", README, flags=re.S).group(1).strip().splitlines()
    assert len(first_block) == 2
    assert first_block[0] == "python3 -m venv .venv && .venv/bin/pip install -e '.[all]' && .venv/bin/ad demo approach"
    assert first_block[1] == ("python3 -m venv .venv && .venv/bin/pip install -e '.[all,test]' "
                              "&& .venv/bin/python -m pytest")
    ci = (Path(__file__).resolve().parent.parent / ".ci" / "run").read_text()
    assert "pip install -q -e '.[all,test]'" in ci and "python -m pytest" in ci


def test_plain_zenoh_and_msgpack_client_snippet_decodes_status(system):
    snippet = next(b for b in python_blocks() if "import msgpack, zenoh" in b)
    snippet = snippet.replace("tcp/127.0.0.1:7447", system.endpoint).replace("ad/b21/", f"ad/{system.robot}/")
    system.start_skill("ticker")
    result = subprocess.run([sys.executable, "-c", snippet], capture_output=True, text=True, timeout=60)
    assert result.returncode == 0, result.stderr
    assert "application/msgpack;ad.SkillStatus ticker idle" in result.stdout
