"""The README and docs/ hold together: their snippets run, their links resolve, the CLI reference is current."""

import ast
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
README = (ROOT / "README.md").read_text()
DOCS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]


def blocks(language: str) -> list[tuple[Path, str]]:
    return [(doc, block) for doc in DOCS
            for block in re.findall(rf"```{language}\n(.*?)```", doc.read_text(), flags=re.S)]


def test_readme_starts_with_the_two_commands():
    first_block = re.search(r"```sh\n(.*?)```", README, flags=re.S).group(1).strip().splitlines()
    assert len(first_block) == 2
    assert first_block[0] == "python3 -m venv .venv && .venv/bin/pip install -e '.[all]' && .venv/bin/ad demo approach"
    assert first_block[1] == ("python3 -m venv .venv && .venv/bin/pip install -e '.[all,test]' "
                              "&& .venv/bin/python -m pytest")
    ci = (ROOT / ".ci" / "run").read_text()
    assert "pip install -q -e '.[all,test]'" in ci and "python -m pytest" in ci


def test_plain_zenoh_and_msgpack_client_snippet_decodes_status(system):
    snippet = next(b for _, b in blocks("python") if "import msgpack, zenoh" in b)
    snippet = snippet.replace("tcp/127.0.0.1:7447", system.endpoint).replace("ad/b21/", f"ad/{system.robot}/")
    system.start_skill("ticker")
    result = subprocess.run([sys.executable, "-c", snippet], capture_output=True, text=True, timeout=60)
    assert result.returncode == 0, result.stderr
    assert "application/msgpack;ad.SkillStatus ticker idle" in result.stdout


def test_every_python_snippet_parses():
    """Fragments that need a running system or a test's names still have to be Python."""
    problems = []
    for doc, block in blocks("python"):
        try:
            ast.parse(block)
        except SyntaxError as exc:
            problems.append(f"{doc.relative_to(ROOT)}: a python snippet does not parse: {exc}\n{block}")
    assert not problems, "\n".join(problems)


# --- links ---------------------------------------------------------------------------------------

LINK = re.compile(r"!?\[[^\]]*\]\(([^)\s]+)(?:\s+\"[^\"]*\")?\)")
HTML_LINK = re.compile(r"<(?:img|a)\b[^>]*?\b(?:src|href)=\"([^\"]+)\"")


def without_code(text: str) -> str:
    """The text outside fenced blocks and inline code spans, where a link is a link."""
    text = re.sub(r"^```.*?^```", "", text, flags=re.S | re.M)
    text = re.sub(r"^(?: {4}|\t).*$", "", text, flags=re.M)  # indented code blocks
    return re.sub(r"`[^`\n]*`", "", text)


def slug(heading: str) -> str:
    """A heading's anchor as GitHub makes it: lower case, punctuation dropped, spaces as hyphens."""
    text = re.sub(r"<[^>]+>", "", heading).strip().lower()
    text = re.sub(r"[^\w\- ]", "", text)
    return text.replace(" ", "-")


def anchors(doc: Path) -> set[str]:
    found: set[str] = set()
    text = re.sub(r"^```.*?^```", "", doc.read_text(), flags=re.S | re.M)
    for heading in re.findall(r"^#{1,6} (.+?)#*$", text, flags=re.M):
        base = slug(heading)
        name, n = base, 0
        while name in found:  # a repeated heading gets -1, -2, ...
            n += 1
            name = f"{base}-{n}"
        found.add(name)
    return found


def broken_links(doc: Path, root: Path = ROOT) -> list[str]:
    problems = []
    text = without_code(doc.read_text())
    for target in LINK.findall(text) + HTML_LINK.findall(text):
        if re.match(r"[a-z][a-z0-9+.-]*:", target):  # https:, mailto:, ws: ...: not a file of the repository
            continue
        path, _, anchor = target.partition("#")
        file = (doc.parent / path).resolve() if path else doc
        if not file.exists():
            problems.append(f"{target}: no file {file.relative_to(root) if file.is_relative_to(root) else file}")
        elif anchor and file.suffix == ".md" and anchor not in anchors(file):
            problems.append(f"{target}: no heading in {file.name} has the anchor #{anchor}")
    return problems


def test_every_relative_link_and_image_resolves():
    problems = [f"{doc.relative_to(ROOT)}: {p}" for doc in DOCS for p in broken_links(doc)]
    assert not problems, "broken links (fix the target, or the heading it points to):\n" + "\n".join(problems)


def test_a_broken_link_is_found(tmp_path):
    (tmp_path / "a.md").write_text("# A title\n\n[ok](#a-title) ![pic](img/none.png) [b](b.md#nope) "
                                   "<img src=\"gone.png\"> `[in code](missing.md)` [web](https://x.org/y)\n")
    (tmp_path / "b.md").write_text("# B\n")
    problems = broken_links(tmp_path / "a.md", root=tmp_path)
    assert [p.split(":")[0] for p in problems] == ["img/none.png", "b.md#nope", "gone.png"]


def test_slugs_follow_github():
    assert slug("Installing: the core and its extras") == "installing-the-core-and-its-extras"
    assert slug("The `ad` commands") == "the-ad-commands"
    assert slug("`ad record [REF|KEYEXPR ...] -o FILE.mcap`") == "ad-record-refkeyexpr---o-filemcap"


# --- the CLI reference ---------------------------------------------------------------------------

def test_cli_reference_is_generated_from_the_parser():
    from ad_arch.cli.reference import REGENERATE, python_version, reference

    committed = (ROOT / "docs" / "cli.md").read_text()
    made_with = re.search(r"Generated with Python (\d+\.\d+)'s argparse", committed)
    assert made_with, f"docs/cli.md is not the generated reference; regenerate it: {REGENERATE}"
    if made_with.group(1) != python_version():
        pytest.skip(f"docs/cli.md was laid out by Python {made_with.group(1)}'s argparse, this is {python_version()}")
    assert committed == reference(), f"docs/cli.md is out of date with the command line; regenerate it: {REGENERATE}"
