"""Local child processes that can be stopped completely.

Every ``ManagedProcess`` runs in a new session, so it leads its own process
group: ``signal()`` and ``stop()`` reach the process and everything it forked
(a shell's children, a launcher's workers), not just the direct child.

Output (stdout and stderr together) goes to a log file, never to a pipe: a
pipe nobody drains blocks the child once it fills, and a file survives the
parent, so logs can be read after a crash or by another process.
"""

from __future__ import annotations

import atexit
import os
import signal as signal_module
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator, Mapping, Sequence
from contextlib import suppress
from pathlib import Path
from types import TracebackType

from ad_arch.errors import ProcessStartError

__all__ = [
    "ManagedProcess",
    "ProcessGroup",
    "process_alive",
    "process_group_alive",
    "process_start_ticks",
    "read_log_tail",
]

_POLL_INTERVAL_S = 0.02
# After SIGKILL the kernel tears the group down promptly; this only bounds the wait.
_KILL_SETTLE_TIMEOUT_S = 5.0
_PROC = Path("/proc")
# Log files ManagedProcess created itself (no log_path given): removed when this interpreter exits.
_temporary_logs: set[Path] = set()


@atexit.register
def _remove_temporary_logs() -> None:
    for path in _temporary_logs:
        with suppress(OSError):
            path.unlink()


def _read_proc_stat(pid: int) -> list[str] | None:
    """Fields of /proc/<pid>/stat after the command name, or None if gone."""
    try:
        raw = (_PROC / str(pid) / "stat").read_text()
    except (FileNotFoundError, ProcessLookupError, PermissionError, NotADirectoryError):
        return None
    # The command name is in parentheses and may itself contain spaces or ')'.
    closing = raw.rfind(")")
    return raw[closing + 2 :].split() if closing >= 0 else None


def process_start_ticks(pid: int) -> int | None:
    """The process's start time in clock ticks since boot (Linux), or None.

    Together with the PID it identifies one process: a PID recorded in a state
    file may have been reused by an unrelated process since.
    """
    fields = _read_proc_stat(pid)
    if fields is None or len(fields) < 20:
        return None
    return int(fields[19])


def process_alive(pid: int, start_ticks: int | None = None) -> bool:
    """True if ``pid`` runs and is not a zombie (and started at ``start_ticks``, if given)."""
    fields = _read_proc_stat(pid)
    if fields is None:
        if _PROC.is_dir():
            return False
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            return False
        except PermissionError:
            return True
        return True
    if fields[0] in ("Z", "X"):
        return False
    return start_ticks is None or int(fields[19]) == start_ticks


def process_group_alive(pgid: int) -> bool:
    """True if any non-zombie process is in process group ``pgid``.

    Zombies are ignored: orphans are re-parented to PID 1, and where PID 1 does
    not reap (some container and VM init processes), dead members would
    otherwise keep a group "alive" forever.
    """
    if pgid <= 0:
        raise ValueError(f"process group id must be positive, got {pgid}")
    if not _PROC.is_dir():
        try:
            os.killpg(pgid, 0)
        except ProcessLookupError:
            return False
        except PermissionError:
            return True
        return True
    for entry in _PROC.iterdir():
        if not entry.name.isdigit():
            continue
        fields = _read_proc_stat(int(entry.name))
        if fields is None or fields[0] in ("Z", "X"):
            continue
        if int(fields[2]) == pgid:
            return True
    return False


# A shell that starts a program in the background (`ad up &`, a script without job control) makes
# it ignore SIGINT and SIGQUIT, and children inherit that; a service must still stop on them.
_RESETTABLE_SIGNALS = (signal_module.SIGINT, signal_module.SIGQUIT)


def _default_signal_dispositions() -> None:
    for sig in _RESETTABLE_SIGNALS:
        signal_module.signal(sig, signal_module.SIG_DFL)


def _inherited_ignored_signals() -> bool:
    return any(signal_module.getsignal(sig) is signal_module.SIG_IGN for sig in _RESETTABLE_SIGNALS)


def _signal_group(pgid: int, sig: int) -> None:
    with suppress(ProcessLookupError, PermissionError):
        os.killpg(pgid, sig)


def read_log_tail(path: Path, lines: int = 60, *, max_bytes: int = 256 * 1024) -> str:
    """The last ``lines`` lines of a log file ('' if it does not exist)."""
    if lines <= 0:
        return ""
    try:
        with path.open("rb") as log:
            log.seek(0, os.SEEK_END)
            size = log.tell()
            log.seek(max(0, size - max_bytes))
            data = log.read()
    except FileNotFoundError:
        return ""
    text = data.decode("utf-8", errors="replace")
    kept = text.splitlines()[-lines:]
    return "\n".join(kept) + ("\n" if kept else "")


class ManagedProcess:
    """One child process in its own process group, with its output in a log file."""

    def __init__(
        self,
        name: str,
        argv: Sequence[str],
        *,
        env: Mapping[str, str] | None = None,
        log_path: Path | None = None,
        cwd: Path | None = None,
    ) -> None:
        if not argv:
            raise ProcessStartError(f"process {name!r} has an empty command; give it a program to run")
        self.name = name
        self.argv: tuple[str, ...] = tuple(argv)
        self.env: dict[str, str] = dict(env or {})
        self.cwd = cwd
        self._log_path = log_path
        self._popen: subprocess.Popen[bytes] | None = None
        self.started_at: float | None = None

    def __repr__(self) -> str:
        return f"ManagedProcess({self.name!r}, pid={self.pid}, returncode={self.returncode})"

    @property
    def log_path(self) -> Path | None:
        """Where the output goes; chosen at start() when none was given."""
        return self._log_path

    @property
    def pid(self) -> int | None:
        return None if self._popen is None else self._popen.pid

    @property
    def returncode(self) -> int | None:
        """Exit status once reaped (negative: killed by that signal), else None."""
        return None if self._popen is None else self._popen.returncode

    @property
    def started(self) -> bool:
        return self._popen is not None

    def start(self) -> None:
        """Start the process in a new session, output appended to the log file."""
        if self._popen is not None:
            raise ProcessStartError(
                f"process {self.name!r} was already started (pid {self._popen.pid}); "
                "create a new ManagedProcess to run it again"
            )
        if self._log_path is None:
            handle, temp_name = tempfile.mkstemp(prefix=f"ad-{self.name}-", suffix=".log")
            os.close(handle)
            self._log_path = Path(temp_name)
            _temporary_logs.add(self._log_path)
        self._log_path.parent.mkdir(parents=True, exist_ok=True)
        env = {**os.environ, **self.env}
        # Appending keeps the output of earlier runs when a supervisor restarts a service.
        with self._log_path.open("ab") as log:
            try:
                self._popen = subprocess.Popen(
                    self.argv,
                    stdin=subprocess.DEVNULL,
                    stdout=log,
                    stderr=subprocess.STDOUT,
                    env=env,
                    cwd=self.cwd,
                    start_new_session=True,
                    close_fds=True,
                    # Only when this process was started with them ignored (the rare case: a
                    # pre-exec function runs Python in the forked child).
                    preexec_fn=_default_signal_dispositions if _inherited_ignored_signals() else None,
                )
            except FileNotFoundError as error:
                raise ProcessStartError(
                    f"process {self.name!r}: program {self.argv[0]!r} not found "
                    f"(searched PATH={env.get('PATH', '')!r}); install it or fix the command"
                ) from error
            except PermissionError as error:
                raise ProcessStartError(
                    f"process {self.name!r}: program {self.argv[0]!r} is not executable; "
                    "check its permissions or run it through an interpreter"
                ) from error
            except NotADirectoryError as error:
                raise ProcessStartError(
                    f"process {self.name!r}: working directory {str(self.cwd)!r} does not exist; "
                    "create it or change cwd"
                ) from error
        self.started_at = time.monotonic()

    def poll(self) -> int | None:
        return None if self._popen is None else self._popen.poll()

    def wait(self, timeout: float) -> int | None:
        """Wait up to ``timeout`` seconds for the process to exit; its status, or None."""
        if self._popen is None:
            return None
        try:
            return self._popen.wait(timeout=max(0.0, timeout))
        except subprocess.TimeoutExpired:
            return None

    def signal(self, sig: int) -> None:
        """Send ``sig`` to the whole process group (a no-op once it is gone)."""
        if self._popen is None:
            return
        self._popen.poll()
        _signal_group(self._popen.pid, sig)

    def group_alive(self) -> bool:
        """True while the process or anything left in its group still runs."""
        if self._popen is None:
            return False
        self._popen.poll()
        return process_group_alive(self._popen.pid)

    def stop(self, timeout: float = 5.0) -> int | None:
        """SIGTERM the group, wait up to ``timeout``, then SIGKILL what is left.

        Returns the exit status of the process. Safe to call again, and on a
        process that already exited: stragglers left in its group are still
        killed, so nothing of it keeps running.
        """
        if self._popen is None:
            return None
        pgid = self._popen.pid
        deadline = time.monotonic() + max(0.0, timeout)
        if self.group_alive():
            _signal_group(pgid, signal_module.SIGTERM)
            self._wait_group_gone(deadline)
        if self.group_alive():
            _signal_group(pgid, signal_module.SIGKILL)
            self._wait_group_gone(time.monotonic() + _KILL_SETTLE_TIMEOUT_S)
        if self._popen.returncode is None:
            self.wait(_KILL_SETTLE_TIMEOUT_S)
        return self._popen.returncode

    def _wait_group_gone(self, deadline: float) -> None:
        assert self._popen is not None
        while True:
            remaining = deadline - time.monotonic()
            if self._popen.returncode is None:
                self.wait(min(max(remaining, 0.0), _POLL_INTERVAL_S))
            if not self.group_alive() or remaining <= 0:
                return
            if self._popen.returncode is not None:
                time.sleep(min(remaining, _POLL_INTERVAL_S))

    def log_tail(self, lines: int = 60) -> str:
        """The last ``lines`` lines of this process's output."""
        if self._log_path is None:
            return ""
        return read_log_tail(self._log_path, lines)


class ProcessGroup:
    """Several ManagedProcess, stopped together (last started first) on exit.

    If the ``with`` block raised, each process's log tail is written to stderr
    after stopping, so a failing test or demo shows what its children said.
    """

    def __init__(self, *, stop_timeout: float = 5.0, tail_lines: int = 60) -> None:
        self._processes: list[ManagedProcess] = []
        self.stop_timeout = stop_timeout
        self.tail_lines = tail_lines

    def __enter__(self) -> ProcessGroup:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        traceback: TracebackType | None,
    ) -> None:
        try:
            self.stop_all()
        finally:
            if exc_type is not None:
                self.dump_log_tails()

    def __iter__(self) -> Iterator[ManagedProcess]:
        return iter(list(self._processes))

    def __len__(self) -> int:
        return len(self._processes)

    def __getitem__(self, name: str) -> ManagedProcess:
        for process in self._processes:
            if process.name == name:
                return process
        raise KeyError(f"no process named {name!r} in this group; known: {[p.name for p in self._processes]}")

    def add(self, process: ManagedProcess) -> ManagedProcess:
        """Own ``process`` (started or not): it is stopped when the group exits."""
        self._processes.append(process)
        return process

    def start(
        self,
        name: str,
        argv: Sequence[str],
        *,
        env: Mapping[str, str] | None = None,
        log_path: Path | None = None,
        cwd: Path | None = None,
    ) -> ManagedProcess:
        """Create, own and start a ManagedProcess."""
        process = self.add(ManagedProcess(name, argv, env=env, log_path=log_path, cwd=cwd))
        process.start()
        return process

    def stop_all(self, timeout: float | None = None) -> None:
        for process in reversed(self._processes):
            process.stop(self.stop_timeout if timeout is None else timeout)

    def dump_log_tails(self) -> None:
        for process in self._processes:
            tail = process.log_tail(self.tail_lines)
            sys.stderr.write(
                f"----- {process.name} (pid {process.pid}, exit {process.returncode}) "
                f"log tail, {process.log_path} -----\n{tail}"
            )
        sys.stderr.flush()
