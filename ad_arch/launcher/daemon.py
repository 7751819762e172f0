"""The detached supervisor that ``ad up --detach`` leaves running.

``ad up`` takes the project lock, writes the launch plan, and spawns this
daemon in a new session with the lock's descriptor inherited: the flock
passes to the daemon without ever being free in between, so a concurrent
``ad up`` cannot slip in. The daemon then owns the services until ``ad down``
sends it SIGTERM.
"""

from __future__ import annotations

import argparse
import os
import signal
import sys
from contextlib import suppress
from datetime import datetime
from pathlib import Path
from types import FrameType

import ad_arch
from ad_arch.launcher.state import ProjectLock, ProjectStateDir, ProjectStatus
from ad_arch.launcher.supervisor import Supervisor

# Started with -c rather than -m so the daemon imports the same ad_arch as
# ``ad up`` (also from a source tree that is not installed) without putting
# that directory on the services' PYTHONPATH.
_BOOTSTRAP = (
    "import sys; sys.path.insert(0, sys.argv.pop(1)); "
    "from ad_arch.launcher.daemon import main; sys.exit(main(sys.argv[1:]))"
)
_RESET_SIGNALS = (signal.SIGPIPE, signal.SIGXFSZ, signal.SIGINT, signal.SIGTERM, signal.SIGHUP)


def spawn_supervisor_daemon(state_dir: ProjectStateDir, lock: ProjectLock, cwd: Path) -> int:
    """Start the daemon holding ``lock``; returns its PID (it is not waited for)."""
    package_parent = str(Path(ad_arch.__file__).resolve().parent.parent)
    argv = [
        sys.executable,
        "-c",
        _BOOTSTRAP,
        package_parent,
        "--state-dir",
        str(state_dir.root),
        "--lock-fd",
        str(lock.fd),
        "--cwd",
        str(cwd),
    ]
    os.set_inheritable(lock.fd, True)
    try:
        # posix_spawn, not Popen: the daemon outlives this process, and a Popen
        # left unwaited warns when collected.
        return os.posix_spawn(
            sys.executable,
            argv,
            dict(os.environ),
            file_actions=[
                (os.POSIX_SPAWN_OPEN, 0, os.devnull, os.O_RDONLY, 0),
                (
                    os.POSIX_SPAWN_OPEN,
                    1,
                    str(state_dir.supervisor_log),
                    os.O_WRONLY | os.O_CREAT | os.O_APPEND,
                    0o644,
                ),
                (os.POSIX_SPAWN_DUP2, 1, 2),
            ],
            setsid=True,
            setsigdef=_RESET_SIGNALS,
        )
    finally:
        os.set_inheritable(lock.fd, False)


def reap_if_exited(pid: int) -> int | None:
    """The daemon's exit status if it has ended (only while it is our child), else None."""
    try:
        waited_pid, status = os.waitpid(pid, os.WNOHANG)
    except ChildProcessError:
        return None
    if waited_pid == 0:
        return None
    return os.waitstatus_to_exitcode(status)


def _log_event(message: str) -> None:
    # A full disk must not keep the supervisor from stopping its services.
    with suppress(OSError):
        print(f"{datetime.now().isoformat(timespec='milliseconds')} {message}", flush=True)


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="ad-supervisor", description="detached project supervisor")
    parser.add_argument("--state-dir", type=Path, required=True)
    parser.add_argument("--lock-fd", type=int, required=True)
    parser.add_argument("--cwd", type=Path, required=True)
    args = parser.parse_args(argv)

    lock = ProjectLock(args.lock_fd)
    os.set_inheritable(lock.fd, False)
    os.chdir(args.cwd)
    state_dir = ProjectStateDir(args.state_dir)
    plan = state_dir.read_plan()
    supervisor = Supervisor(plan, state_dir, detached=True, report=_log_event)

    def on_stop_signal(signum: int, frame: FrameType | None) -> None:
        _log_event(f"received {signal.Signals(signum).name}; stopping")
        supervisor.request_stop()

    signal.signal(signal.SIGTERM, on_stop_signal)
    signal.signal(signal.SIGINT, on_stop_signal)
    signal.signal(signal.SIGHUP, signal.SIG_IGN)
    _log_event(f"supervisor pid {os.getpid()} for project {plan.project.name}: {', '.join(plan.services)}")
    try:
        status = supervisor.run(until_all_finished=False)
    finally:
        _log_event("supervisor exiting")
        lock.close()
    return 1 if status is ProjectStatus.FAILED else 0
