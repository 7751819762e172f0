"""ManagedProcess and ProcessGroup with real processes."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import pytest

from ad_arch.launcher.errors import ProcessStartError
from ad_arch.processes import ManagedProcess, ProcessGroup, process_alive

PYTHON = sys.executable


def wait_until(condition: Callable[[], bool], timeout: float = 10.0, what: str = "condition") -> None:
    deadline = time.monotonic() + timeout
    while not condition():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout}s waiting for {what}")
        time.sleep(0.01)  # readiness-ok: polls a condition with a deadline


def read_pid(path: Path) -> int:
    wait_until(lambda: path.exists() and path.read_text().strip() != "", what=f"{path.name} to be written")
    return int(path.read_text())


def spawn_grandchild_script(pid_file: Path, *, ignore_sigterm: bool = False) -> list[str]:
    """A Python process that starts a long `sleep` grandchild, records its PID, then waits."""
    ignore = "signal.signal(signal.SIGTERM, signal.SIG_IGN); " if ignore_sigterm else ""
    code = (
        "import pathlib, signal, subprocess, sys, time; "
        f"{ignore}"
        "child = subprocess.Popen(['sleep', '300']); "
        f"pathlib.Path({str(pid_file)!r}).write_text(str(child.pid)); "
        "signal.pause()"
    )
    return [PYTHON, "-c", code]


def test_starts_in_its_own_process_group_and_session(tmp_path: Path) -> None:
    process = ManagedProcess("sleeper", ["sleep", "300"], log_path=tmp_path / "sleeper.log")
    process.start()
    try:
        assert process.pid is not None
        assert os.getpgid(process.pid) == process.pid
        assert os.getsid(process.pid) == process.pid
        assert os.getpgid(process.pid) != os.getpgid(0)
        assert process.poll() is None
        assert process.returncode is None
    finally:
        process.stop(timeout=2)
    assert process.returncode == -signal.SIGTERM
    assert not process_alive(process.pid)


def test_stop_kills_grandchildren(tmp_path: Path) -> None:
    pid_file = tmp_path / "grandchild.pid"
    process = ManagedProcess("parent", spawn_grandchild_script(pid_file), log_path=tmp_path / "parent.log")
    process.start()
    grandchild = read_pid(pid_file)
    assert process_alive(grandchild)
    assert os.getpgid(grandchild) == process.pid

    process.stop(timeout=2)

    assert not process_alive(grandchild)
    assert not process.group_alive()


def test_stop_kills_what_ignores_sigterm_after_the_timeout(tmp_path: Path) -> None:
    pid_file = tmp_path / "grandchild.pid"
    argv = spawn_grandchild_script(pid_file, ignore_sigterm=True)
    process = ManagedProcess("stubborn", argv, log_path=tmp_path / "stubborn.log")
    process.start()
    read_pid(pid_file)  # SIGTERM is ignored from here on
    started = time.monotonic()

    returncode = process.stop(timeout=0.3)

    assert returncode == -signal.SIGKILL
    assert time.monotonic() - started >= 0.3
    assert not process.group_alive()


def test_stop_after_exit_kills_leftovers_and_is_idempotent(tmp_path: Path) -> None:
    pid_file = tmp_path / "orphan.pid"
    script = f"sleep 300 & echo $! > {pid_file}; exit 7"
    process = ManagedProcess("quitter", ["sh", "-c", script], log_path=tmp_path / "quitter.log")
    process.start()
    assert process.wait(timeout=10) == 7
    orphan = read_pid(pid_file)
    assert process_alive(orphan)

    assert process.stop(timeout=2) == 7
    assert not process_alive(orphan)
    assert process.stop(timeout=2) == 7


def test_log_tail_has_the_last_lines_of_stdout_and_stderr(tmp_path: Path) -> None:
    code = "import sys\nfor i in range(100): print(f'line {i}')\nprint('to stderr', file=sys.stderr)"
    process = ManagedProcess("talker", [PYTHON, "-c", code], log_path=tmp_path / "talker.log")
    process.start()
    assert process.wait(timeout=10) == 0
    tail = process.log_tail(3).splitlines()
    assert tail == ["line 98", "line 99", "to stderr"]
    assert process.log_tail(0) == ""
    assert len(process.log_tail().splitlines()) == 60


def test_default_log_is_a_temporary_file() -> None:
    process = ManagedProcess("echo", ["sh", "-c", "echo hello"])
    process.start()
    try:
        assert process.wait(timeout=10) == 0
        assert process.log_path is not None and process.log_path.is_file()
        assert process.log_tail() == "hello\n"
    finally:
        process.stop()


def test_environment_is_merged_over_the_parent_environment(tmp_path: Path) -> None:
    code = "import os; print(os.environ['AD_TEST_VALUE'], 'PATH' in os.environ)"
    process = ManagedProcess(
        "env", [PYTHON, "-c", code], env={"AD_TEST_VALUE": "merged"}, log_path=tmp_path / "env.log", cwd=tmp_path
    )
    process.start()
    assert process.wait(timeout=10) == 0
    assert process.log_tail() == "merged True\n"


def test_wait_returns_none_while_running_and_signal_reaches_the_group(tmp_path: Path) -> None:
    process = ManagedProcess("sleeper", ["sleep", "300"], log_path=tmp_path / "sleeper.log")
    process.start()
    try:
        assert process.wait(timeout=0.05) is None
        process.signal(signal.SIGINT)
        assert process.wait(timeout=10) == -signal.SIGINT
    finally:
        process.stop()


def test_sigint_stops_a_child_even_when_the_launching_process_ignores_it(tmp_path: Path) -> None:
    # As after `ad up &` from a shell without job control: SIGINT ignored, and inherited.
    code = (
        "import signal, sys\n"
        "signal.signal(signal.SIGINT, signal.SIG_IGN)\n"
        "from pathlib import Path\n"
        "from ad_arch.processes import ManagedProcess\n"
        "p = ManagedProcess('sleeper', ['sleep', '300'], log_path=Path(sys.argv[1]))\n"
        "p.start(); p.signal(signal.SIGINT); print(p.wait(timeout=10)); p.stop()\n"
    )
    result = subprocess.run([PYTHON, "-c", code, str(tmp_path / "sleeper.log")], capture_output=True, text=True,
                            timeout=60)
    assert result.stdout.strip() == str(-signal.SIGINT), result.stderr


def test_a_missing_program_is_a_clear_error(tmp_path: Path) -> None:
    process = ManagedProcess("ghost", ["no-such-program-anywhere"], log_path=tmp_path / "ghost.log")
    with pytest.raises(ProcessStartError, match=r"no-such-program-anywhere.*not found"):
        process.start()
    assert process.stop() is None


def test_process_group_stops_everything_and_dumps_tails_when_the_block_raises(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    pid_file = tmp_path / "grandchild.pid"
    with pytest.raises(RuntimeError, match="boom"), ProcessGroup(stop_timeout=2) as group:
        first = group.start(
            "first",
            [PYTHON, "-c", "import signal; print('first says hi', flush=True); signal.pause()"],
            log_path=tmp_path / "first.log",
        )
        second = group.add(
            ManagedProcess("second", spawn_grandchild_script(pid_file), log_path=tmp_path / "second.log")
        )
        second.start()
        grandchild = read_pid(pid_file)
        wait_until(lambda: "first says hi" in first.log_tail(), what="first's output")
        assert group["second"] is second
        raise RuntimeError("boom")

    assert first.returncode is not None and second.returncode is not None
    assert not process_alive(grandchild)
    stderr = capsys.readouterr().err
    assert "first says hi" in stderr
    assert "second" in stderr


def test_process_group_exits_quietly_without_an_error(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    with ProcessGroup() as group:
        process = group.start("sleeper", ["sleep", "300"], log_path=tmp_path / "sleeper.log")
    assert process.returncode == -signal.SIGTERM
    assert capsys.readouterr().err == ""
