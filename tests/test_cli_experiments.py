"""The commands experiments/ adds to `ad`: `--json` output, JSON errors, exit codes, no tracebacks."""

import io
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from ad_arch.testing import System, ad_command


@pytest.fixture(scope="module")
def router_only(tmp_path_factory):
    """A router and no simulator: what a command that needs the robot finds when it is not up."""
    with System(log_dir=tmp_path_factory.mktemp("logs")) as system:
        yield system


def in_process(args: list[str], monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
               ) -> tuple[int, str, str]:
    """``ad ARGS`` in this process (no interpreter start per case): exit status, stdout, stderr.
    An exception other than argparse's exit would fail the test: that is the traceback."""
    from ad_arch.cli import main

    monkeypatch.setattr(sys, "argv", ["ad", *args])  # argparse's errors look there for --json
    try:
        status = main(args)
    except SystemExit as exited:
        status = int(exited.code or 0)
    out, err = capsys.readouterr()
    return status, out, err


def test_every_plugin_command_takes_bad_input_without_traceback(router_only, tmp_path, monkeypatch, capsys):
    from ad_arch.cli.core import CORE_NAMES
    from ad_arch.cli.program import all_commands

    plugins = [c.name for c in all_commands() if c.name not in CORE_NAMES]
    assert {"demo", "train", "figures", "teach", "approach-demo", "refinement-figures"} <= set(plugins)
    demos = ["protocol", "approach", "fusion", "sequence", "reflex"]
    for args in ([[name, "--bogus-option"] for name in plugins]
                 + [["demo", demo, "--bogus-option"] for demo in demos]):
        status, _, err = in_process([*args, "--json"], monkeypatch, capsys)
        assert status == 2, (args, err)
        assert json.loads(err.strip().splitlines()[-1])["exit"] == 2, (args, err)
    for name, value in router_only.env.items():
        monkeypatch.setenv(name, value)
    for args, code in ((["demo", "protocol", "--target", "0"], 2),
                       (["demo", "approach", "-f", str(tmp_path / "none.yaml")], 2),
                       (["demo", "approach", "--out", str(tmp_path / "approach.jpg")], 2),
                       (["train", "watch", "--start", "nowhere"], 2),
                       (["train", "orientation", "--cycles", "0"], 2),
                       (["figures", "--out", "/proc/nowhere"], 2),
                       (["refinement-figures", "fig11", "--runs", "0"], 2),
                       (["refinement-figures", "table1", "--out", str(tmp_path / "table1.svg")], 2),
                       (["teach", "docking", "--trials", "-1"], 2),
                       (["teach", "docking", "--trials", "1"], 3),  # no simulator answers
                       (["approach-demo", "--out", str(tmp_path / "approach.png")], 3)):
        status, out, err = in_process([*args, "--json"], monkeypatch, capsys)
        assert status == code, (args, err)
        error = json.loads(err.strip().splitlines()[-1])
        assert error["error"] and error["hint"] and error["exit"] == code, (args, err)
        assert out == "", (args, out)


def run_json(*args: str, env: dict[str, str] | None = None, timeout: float = 60) -> dict:
    """``ad ARGS --json`` as a process: its stdout is one JSON object, its stderr (not a terminal) empty."""
    result = subprocess.run(ad_command(*args, "--json"), capture_output=True, text=True, timeout=timeout,
                            env={**os.environ, **(env or {})})
    assert result.returncode == 0, result.stderr
    assert result.stderr == "", result.stderr  # no progress lines, no info logs off a terminal
    [line] = result.stdout.splitlines()
    return dict(json.loads(line))


def test_demo_protocol_prints_its_result_as_json():
    summary = run_json("demo", "protocol", "--target", "3")
    assert summary["demo"] == "protocol" and summary["ok"] is True and summary["result"] == "succeeded"
    assert summary["detail"] == "counted to 3" and summary["reports"] >= 2 and summary["seconds"] > 0


def test_train_on_its_cheapest_setting_prints_its_cycles_as_json(tmp_path):
    summary = run_json("train", "watch", "--cycles", "1", "--in-process", "--memory-dir", str(tmp_path))
    [cycle] = summary["cycles"]
    assert cycle["cycle"] == 1 and cycle["start"] == "paper" and cycle["outcome"] in ("done", "lost", "timeout")
    assert summary["nodes"] == cycle["nodes"] > 0 and summary["memory_key"] == "skills/watch/network"
    assert summary["shipped"] is None


def test_a_cheap_figure_prints_what_it_wrote_as_json(tmp_path, monkeypatch, capsys):
    figure = tmp_path / "fig11.png"
    status, out, err = in_process(["refinement-figures", "fig11", "--runs", "1", "--out", str(figure), "--json"],
                                  monkeypatch, capsys)
    assert status == 0, err
    summary = json.loads(out)
    assert summary["figure"] == "fig11" and summary["written"] == str(figure) and figure.stat().st_size > 10_000
    assert summary["result"]["runs"] == 1 and summary["result"]["learning_rate_sweep"]


def test_progress_lines_go_to_stderr_with_json_and_only_on_a_terminal(monkeypatch, capsys):
    from ad_arch.cli import progress

    class Terminal(io.StringIO):
        def isatty(self) -> bool:
            return True

    progress(False)("to stdout")
    progress(True)("nowhere: stderr is no terminal")
    assert capsys.readouterr() == ("to stdout\n", "")
    terminal = Terminal()
    monkeypatch.setattr(sys, "stderr", terminal)
    progress(True)("to the terminal")
    assert terminal.getvalue() == "to the terminal\n"


def test_json_lines_are_strict_json():
    import math

    from ad_arch.cli.output import json_line
    from schemas.control import SkillState

    assert json.loads(json_line({"a": math.inf, "b": math.nan, "s": SkillState.FAILED, "p": Path("x"),
                                 "raw": b"\x00"}), parse_constant=pytest.fail) == {
        "a": None, "b": None, "s": "failed", "p": "x", "raw": "AA=="}


def test_the_teachers_questions_keep_off_stdout_and_a_closed_stdin_is_a_usage_error(monkeypatch):
    from ad_arch.cli.failure import USAGE, exit_status
    from ad_arch.errors import ADError, TeachingError
    from experiments.teaching import _asker

    questions = io.StringIO()
    monkeypatch.setattr(sys, "stdin", io.StringIO("y\n"))
    assert _asker(questions)("Is that right? [y/n] ") == "y" and questions.getvalue() == "Is that right? [y/n] "
    with pytest.raises(ADError) as closed:
        _asker(questions)("Overall evaluation? ")  # stdin is at its end now
    assert exit_status(closed.value) == USAGE and "--teacher scripted" in str(closed.value)
    assert exit_status(TeachingError("docking stored no application record")) == 1  # the session failed
