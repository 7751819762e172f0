"""``ad up``, ``ad down``, ``ad ps`` and ``ad logs``.

Each command is a function of parsed ``argparse`` arguments returning an exit
status, and raises an ``ADError`` subclass (its message says what to do) for
the CLI to print. ``add_arguments(subparsers)`` registers all four with
``handler`` set to the function::

    parser = argparse.ArgumentParser(prog="ad")
    subparsers = parser.add_subparsers(dest="command", required=True)
    add_arguments(subparsers)
    args = parser.parse_args()
    sys.exit(args.handler(args))
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager, suppress
from pathlib import Path
from types import FrameType
from typing import TextIO

from ad_arch.errors import (
    LauncherError,
    ProjectAlreadyRunning,
    ProjectNotRunning,
    ProjectStartFailed,
    ProjectStopFailed,
    ServiceSelectionError,
)
from ad_arch.launcher.compose import (
    LoadedCompose,
    active_profiles,
    find_compose_files,
    load_compose,
    resolve_project_name,
    select_services,
)
from ad_arch.launcher.daemon import reap_if_exited, spawn_supervisor_daemon
from ad_arch.launcher.logs import LogFollower, format_log_tail
from ad_arch.launcher.model import LaunchPlan
from ad_arch.launcher.state import (
    ALIVE_STATUSES,
    ProjectLock,
    ProjectState,
    ProjectStateDir,
    ProjectStatus,
    ServiceState,
    ServiceStatus,
    state_as_json,
)
from ad_arch.launcher.supervisor import Supervisor, describe_exit
from ad_arch.launcher.volumes import VOLUMES_DIR_NAME
from ad_arch.processes import process_alive, process_group_alive

POLL_S = 0.05
LOG_TAIL_LINES = 60
# Beyond the services' own grace periods, time for the supervisor to notice and exit.
_DOWN_MARGIN_S = 10.0
_KILL_SETTLE_S = 5.0


def _stderr(message: str) -> None:
    _stream_writer(sys.stderr)(message if message.endswith("\n") else message + "\n")


def _stream_writer(stream: TextIO) -> Callable[[str], None]:
    """A writer that goes quiet once the terminal or pipe is gone.

    A supervisor must still stop its services after its terminal closed
    (SIGHUP) or its reader quit; a failed write must not interrupt that.
    """

    def write(text: str) -> None:
        with suppress(OSError, ValueError):
            stream.write(text)
            stream.flush()

    return write


# Arguments


def _add_project_arguments(parser: argparse.ArgumentParser, *, short_file_flag: bool = True) -> None:
    file_flags = ["-f", "--file"] if short_file_flag else ["--file"]
    parser.add_argument(
        *file_flags,
        dest="file",
        type=Path,
        action="append",
        default=None,
        metavar="FILE",
        help="compose file; repeat to layer override files over the first, as in "
        "`docker compose -f compose.yaml -f compose.secure.yaml` "
        "(default: compose.yaml, compose.yml, docker-compose.yaml or docker-compose.yml here)",
    )
    parser.add_argument(
        "-p",
        "--project-name",
        default=None,
        help="project name (default: COMPOSE_PROJECT_NAME, the last 'name:' in the files, "
        "or the first file's directory name)",
    )


def add_up_arguments(parser: argparse.ArgumentParser) -> None:
    _add_project_arguments(parser)
    parser.add_argument(
        "-d",
        "--detach",
        action="store_true",
        help="return once every service is up, leaving a supervisor running (stop it with `ad down`)",
    )
    parser.add_argument(
        "--profile",
        action="append",
        default=[],
        help="enable services of this profile (repeatable; also COMPOSE_PROFILES)",
    )
    parser.add_argument(
        "--wait-timeout",
        type=float,
        default=None,
        metavar="SECONDS",
        help="fail if the services are not all up within this time (default: no limit)",
    )
    parser.add_argument("services", nargs="*", metavar="SERVICE", help="start only these (and their dependencies)")
    parser.add_argument("--json", action="store_true",
                        help="the services' output as JSON lines; with -d, the started project as one object")


def add_down_arguments(parser: argparse.ArgumentParser) -> None:
    _add_project_arguments(parser)
    parser.add_argument(
        "-t",
        "--timeout",
        type=float,
        default=None,
        metavar="SECONDS",
        help="time to wait for the project to stop before killing it (default: from stop_grace_period)",
    )
    parser.add_argument(
        "-v",
        "--volumes",
        action="store_true",
        help="also remove the project's named volumes (what the memory learned), as `docker compose down -v`",
    )
    parser.add_argument("--json", action="store_true", help="the outcome as one JSON object")


def add_ps_arguments(parser: argparse.ArgumentParser) -> None:
    _add_project_arguments(parser)
    parser.add_argument("--json", action="store_true", help="print the state as JSON")


def add_logs_arguments(parser: argparse.ArgumentParser) -> None:
    # -f means --follow here, as in `docker compose logs -f`; the file is --file.
    _add_project_arguments(parser, short_file_flag=False)
    parser.add_argument("-f", "--follow", action="store_true", help="keep printing new output until Ctrl-C")
    parser.add_argument("-n", "--tail", type=int, default=None, metavar="LINES", help="start with the last LINES lines")
    parser.add_argument("--no-log-prefix", action="store_true", help="do not prefix lines with the service name")
    parser.add_argument("--json", action="store_true", help='one JSON object per line: {"service", "line"}')
    parser.add_argument("services", nargs="*", metavar="SERVICE", help="services to show (default: all)")


def add_arguments(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Register up, down, ps and logs; each parser's ``handler`` default is its command."""
    commands: list[tuple[str, str, Callable[[argparse.ArgumentParser], None], Callable[[argparse.Namespace], int]]] = [
        ("up", "start the compose project's services as local processes", add_up_arguments, up_command),
        ("down", "stop every process of the compose project", add_down_arguments, down_command),
        ("ps", "show the state of the compose project's services", add_ps_arguments, ps_command),
        ("logs", "show the output of the compose project's services", add_logs_arguments, logs_command),
    ]
    for name, help_text, add, handler in commands:
        parser = subparsers.add_parser(name, help=help_text, description=help_text)
        add(parser)
        parser.set_defaults(handler=handler)


# Shared helpers


def _state_dir_for(args: argparse.Namespace) -> tuple[str, ProjectStateDir]:
    # As in Compose, the first file's directory holds the project (and its state).
    compose_files = find_compose_files(args.file)
    project = resolve_project_name(compose_files, args.project_name)
    return project, ProjectStateDir.for_project(compose_files[0].parent, project)


def _down_hint(project: str) -> str:
    return f"`ad down -p {project}` (or `ad down` in the project directory)"


def _live_processes(state: ProjectState) -> list[ServiceState]:
    """Services whose recorded process, or what it left in its process group, still runs.

    Only processes recorded as alive (with their start time) count, and a PID
    now used by a different process is skipped: a stale state file must never
    lead to signalling an unrelated process.
    """
    live = []
    for service in state.services:
        if service.pid is None or service.pid_start_ticks is None:
            continue
        leader_runs = process_alive(service.pid, service.pid_start_ticks)
        # The leader gone but its group alive: what the service forked is left over.
        leftovers_run = not process_alive(service.pid) and process_group_alive(service.pid)
        if leader_runs or leftovers_run:
            live.append(service)
    return live


@contextmanager
def _stop_signals(on_signal: Callable[[], None], *, hangup: bool = False) -> Iterator[None]:
    """Route SIGINT/SIGTERM (and SIGHUP if ``hangup``) to ``on_signal`` for the block (main thread only)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum: int, frame: FrameType | None) -> None:
        on_signal()

    signals = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP) if hangup else (signal.SIGINT, signal.SIGTERM)
    previous = {sig: signal.signal(sig, handler) for sig in signals}
    try:
        yield
    finally:
        for sig, old in previous.items():
            signal.signal(sig, old)


# up


def _prepare_up(args: argparse.Namespace) -> tuple[LoadedCompose, LaunchPlan, ProjectStateDir, ProjectLock]:
    loaded = load_compose(args.file, project_name=args.project_name)
    for warning in loaded.warnings:
        _stderr(f"warning: {warning}")
    project = loaded.project
    services = select_services(project, args.services, active_profiles(args.profile))
    plan = LaunchPlan(project=project, services=services)
    state_dir = ProjectStateDir.for_project(project.project_dir, project.name)
    lock = state_dir.try_lock()
    if lock is None:
        state = _read_state_quietly(state_dir)
        holder = f" (supervisor pid {state.supervisor_pid})" if state and state.supervisor_pid else ""
        raise ProjectAlreadyRunning(
            f"project '{project.name}' is already running{holder}, state in {state_dir.root}; "
            f"stop it first with {_down_hint(project.name)}, or use another --project-name"
        )
    try:
        previous = _read_state_quietly(state_dir)
        leftovers = _live_processes(previous) if previous is not None else []
        if leftovers:
            listed = ", ".join(f"{s.name} (pid {s.pid})" for s in leftovers)
            raise ProjectAlreadyRunning(
                f"project '{project.name}' still has processes from an earlier run: {listed}; "
                f"clean them up with {_down_hint(project.name)}"
            )
        state_dir.clear_run_files()
        state_dir.write_plan(plan)
    except BaseException:
        lock.close()
        raise
    return loaded, plan, state_dir, lock


def _read_state_quietly(state_dir: ProjectStateDir) -> ProjectState | None:
    try:
        return state_dir.read_state()
    except LauncherError:
        return None


def _raise_start_failure(state_dir: ProjectStateDir, state: ProjectState | None, fallback: str) -> None:
    if state is not None and state.failed_service is not None:
        service = state.failed_service
        _stderr(format_log_tail(service, state_dir.service_log(service), LOG_TAIL_LINES))
        raise ProjectStartFailed(
            f"service '{service}' {state.failure}; project '{state.project}' was stopped. "
            f"Its log tail is above (full log: {state_dir.service_log(service)}); "
            "fix the service and run `ad up` again"
        )
    _stderr(format_log_tail("supervisor", state_dir.supervisor_log, LOG_TAIL_LINES))
    raise ProjectStartFailed(f"{fallback}; see the supervisor log above ({state_dir.supervisor_log})")


def _not_ready_summary(state: ProjectState | None) -> str:
    if state is None:
        return "no state written yet"
    return ", ".join(
        f"{s.name} ({s.status.value})"
        for s in state.services
        if s.status not in (ServiceStatus.RUNNING, ServiceStatus.HEALTHY, ServiceStatus.EXITED)
    )


def _stop_grace_total(plan: LaunchPlan) -> float:
    return sum(plan.service(name).stop_grace_period_s for name in plan.services)


def _wait_for_exit(pid: int, timeout: float) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if reap_if_exited(pid) is not None or not process_alive(pid):
            return True
        time.sleep(POLL_S)
    return False


def _up_detached(args: argparse.Namespace) -> int:
    _, plan, state_dir, lock = _prepare_up(args)
    initial = Supervisor(plan, state_dir, detached=True, report=lambda _: None).snapshot()
    initial.supervisor_pid = None
    initial.supervisor_start_ticks = None
    state_dir.write_state(initial)
    try:
        daemon_pid = spawn_supervisor_daemon(state_dir, lock, plan.project.project_dir)
    finally:
        lock.close()
    events = LogFollower({"ad": state_dir.supervisor_log}, _stream_writer(sys.stderr), prefix=False)
    deadline = None if args.wait_timeout is None else time.monotonic() + args.wait_timeout
    interrupted = False

    def interrupt() -> None:
        nonlocal interrupted
        interrupted = True

    with _stop_signals(interrupt):
        while True:
            events.pump()
            state = _read_state_quietly(state_dir)
            daemon_status = reap_if_exited(daemon_pid)
            if state is not None and state.supervisor_pid == daemon_pid and state.status is ProjectStatus.UP:
                events.flush()
                _stderr(
                    f"project '{plan.project.name}' is up: {', '.join(plan.services)}; "
                    f"`ad ps -p {plan.project.name}` shows them, `ad down -p {plan.project.name}` stops them"
                )
                if args.json:
                    print(json.dumps({"project": plan.project.name, "status": state.status.value,
                                      "supervisor_pid": daemon_pid, "services": list(plan.services)}), flush=True)
                return 0
            if state is not None and state.status is ProjectStatus.FAILED:
                _wait_for_exit(daemon_pid, _stop_grace_total(plan) + _DOWN_MARGIN_S)
                events.flush()
                _raise_start_failure(state_dir, _read_state_quietly(state_dir), "start-up failed")
            if daemon_status is not None:
                events.flush()
                _raise_start_failure(
                    state_dir,
                    _read_state_quietly(state_dir),
                    f"the supervisor exited with status {daemon_status} before the project was up",
                )
            timed_out = deadline is not None and time.monotonic() >= deadline
            if interrupted or timed_out:
                os.kill(daemon_pid, signal.SIGTERM)
                _wait_for_exit(daemon_pid, _stop_grace_total(plan) + _DOWN_MARGIN_S)
                events.flush()
                if interrupted:
                    _stderr(f"interrupted; project '{plan.project.name}' was stopped")
                    return 130
                raise ProjectStartFailed(
                    f"project '{plan.project.name}' was not up within {args.wait_timeout:g}s "
                    f"(not ready: {_not_ready_summary(state)}); it was stopped. Check `ad logs` output "
                    "or raise --wait-timeout"
                )
            time.sleep(POLL_S)


def _up_attached(args: argparse.Namespace) -> int:
    _, plan, state_dir, lock = _prepare_up(args)
    supervisor = Supervisor(plan, state_dir, detached=False, report=lambda m: _stderr(f"[ad] {m}"))
    follower = LogFollower({name: state_dir.service_log(name) for name in plan.services}, _stream_writer(sys.stdout),
                           as_json=args.json)
    deadline = None if args.wait_timeout is None else time.monotonic() + args.wait_timeout
    timed_out = False

    def on_tick() -> None:
        nonlocal timed_out
        follower.pump()
        if deadline is not None and supervisor.status is ProjectStatus.STARTING and time.monotonic() >= deadline:
            timed_out = True
            supervisor.request_stop()

    try:
        # A closed terminal (SIGHUP) stops the services too rather than orphaning them.
        with _stop_signals(supervisor.request_stop, hangup=True):
            status = supervisor.run(until_all_finished=True, on_tick=on_tick)
        follower.flush()
        state = supervisor.snapshot()
        if status is ProjectStatus.FAILED:
            _raise_start_failure(state_dir, state, "start-up failed")
        if timed_out:
            raise ProjectStartFailed(
                f"project '{plan.project.name}' was not up within {args.wait_timeout:g}s "
                f"(not ready: {_not_ready_summary(state)}); it was stopped. Raise --wait-timeout if "
                "start-up is just slow"
            )
        if supervisor.stop_requested:
            state_dir.remove_state()
            return 0
        failed = [s for s in state.services if s.status is ServiceStatus.FAILED]
        state_dir.remove_state()
        return 1 if failed else 0
    finally:
        lock.close()


def up_command(args: argparse.Namespace) -> int:
    """``ad up``: start the services (attached, or ``--detach`` with a supervisor daemon)."""
    return _up_detached(args) if args.detach else _up_attached(args)


# down


def _signal_process(pid: int, start_ticks: int | None, sig: int) -> None:
    if process_alive(pid, start_ticks):
        with suppress(ProcessLookupError):
            os.kill(pid, sig)


def _group_alive(service: ServiceState) -> bool:
    return service.pid is not None and process_group_alive(service.pid)


def _kill_leftovers(services: list[ServiceState], timeout: float) -> None:
    for sig, wait_s in ((signal.SIGTERM, timeout), (signal.SIGKILL, _KILL_SETTLE_S)):
        for service in services:
            assert service.pid is not None
            with suppress(ProcessLookupError, PermissionError):
                os.killpg(service.pid, sig)
        deadline = time.monotonic() + wait_s
        while time.monotonic() < deadline and any(_group_alive(s) for s in services):
            time.sleep(POLL_S)
        services = [s for s in services if _group_alive(s)]
        if not services:
            return


def _wait_for_lock(state_dir: ProjectStateDir, timeout: float) -> ProjectLock | None:
    deadline = time.monotonic() + timeout
    while True:
        lock = state_dir.try_lock()
        if lock is not None or time.monotonic() >= deadline:
            return lock
        time.sleep(POLL_S)


def down_command(args: argparse.Namespace) -> int:
    """``ad down``: stop the supervisor and every service process group; leave nothing running.

    The named volumes stay unless ``--volumes`` (they are what a project keeps between runs)."""
    project, state_dir = _state_dir_for(args)
    was_running = _stop_project(project, state_dir, args.timeout)
    if args.volumes:
        _remove_volumes(state_dir)
    if args.json:
        print(json.dumps({"project": project, "down": True, "was_running": was_running,
                          "volumes_removed": bool(args.volumes)}))
    return 0


def _remove_volumes(state_dir: ProjectStateDir) -> None:
    volumes = state_dir.root / VOLUMES_DIR_NAME
    for volume in sorted(volumes.iterdir()) if volumes.is_dir() else []:
        shutil.rmtree(volume)
        _stderr(f"removed volume '{volume.name}' ({volume})")


def _stop_project(project: str, state_dir: ProjectStateDir, timeout: float | None) -> bool:
    """Stop the project; whether it was running."""
    if not state_dir.root.exists():
        _stderr(f"project '{project}' is not running (no state in {state_dir.root})")
        return False
    lock = state_dir.try_lock()
    before = _read_state_quietly(state_dir)
    if lock is None:
        lock = _stop_supervisor(project, state_dir, timeout)
    try:
        # An attached `ad up` removes its state file as it stops; `before` still names its services.
        state = _read_state_quietly(state_dir) or before
        if state is None:
            _stderr(f"project '{project}' is not running")
            return False
        grace = timeout if timeout is not None else _DOWN_MARGIN_S
        # Normally the supervisor stopped everything; this catches the processes of a
        # supervisor that was killed, and what services forked and left behind.
        leftovers = {s.name: s for s in [*_live_processes(state), *(_live_processes(before) if before else [])]}
        _kill_leftovers(list(leftovers.values()), grace)
        survivors = [s for s in leftovers.values() if _group_alive(s)]
        if survivors:
            listed = ", ".join(f"{s.name} (process group {s.pid})" for s in survivors)
            raise ProjectStopFailed(
                f"could not stop {listed} of project '{project}'; they may run as another user: "
                "kill them by hand (kill -9 -PGID) and run `ad down` again"
            )
        state_dir.remove_state()
    finally:
        lock.close()
    _stderr(f"project '{project}' is down")
    return True


def _stop_supervisor(project: str, state_dir: ProjectStateDir, timeout: float | None) -> ProjectLock:
    # `ad up --detach` writes the supervisor's PID right after spawning it.
    state = None
    deadline = time.monotonic() + _DOWN_MARGIN_S
    while time.monotonic() < deadline:
        state = _read_state_quietly(state_dir)
        if state is not None and state.supervisor_pid is not None:
            break
        lock = state_dir.try_lock()
        if lock is not None:
            return lock
        time.sleep(POLL_S)
    if state is None or state.supervisor_pid is None:
        raise ProjectStopFailed(
            f"project '{project}' is locked by a supervisor that never recorded its PID; "
            f"find it with `fuser {state_dir.lock_file}` and stop it"
        )
    pid, ticks = state.supervisor_pid, state.supervisor_start_ticks
    if timeout is None:
        plan_grace = 0.0
        try:
            plan_grace = _stop_grace_total(state_dir.read_plan())
        except LauncherError:
            plan_grace = 10.0 * len(state.services)
        timeout = plan_grace + _DOWN_MARGIN_S
    _signal_process(pid, ticks, signal.SIGTERM)
    lock = _wait_for_lock(state_dir, timeout)
    if lock is None:
        _stderr(f"supervisor pid {pid} did not stop within {timeout:g}s; killing it")
        _signal_process(pid, ticks, signal.SIGKILL)
        lock = _wait_for_lock(state_dir, _KILL_SETTLE_S)
    if lock is None:
        raise ProjectStopFailed(
            f"the supervisor of project '{project}' (pid {pid}) still holds {state_dir.lock_file}; "
            f"kill it by hand (kill -9 {pid}) and run `ad down` again"
        )
    # It lets go of the lock as its last act; `ad down` returns once it is gone, not just before.
    if not _wait_for_exit(pid, _KILL_SETTLE_S):
        _signal_process(pid, ticks, signal.SIGKILL)
    return lock


# ps


def _format_table(rows: list[list[str]]) -> str:
    widths = [max(len(row[column]) for row in rows) for column in range(len(rows[0]))]
    return "\n".join(
        "  ".join(cell.ljust(width) for cell, width in zip(row, widths, strict=True)).rstrip() for row in rows
    )


def ps_command(args: argparse.Namespace) -> int:
    """``ad ps``: each service's state, restarts and PID (``--json`` for the state file's content)."""
    project, state_dir = _state_dir_for(args)
    state = _read_state_quietly(state_dir) if state_dir.root.exists() else None
    running = state_dir.supervisor_running() if state_dir.root.exists() else False
    if args.json:
        if state is None:
            print(json.dumps({"project": project, "supervisor_running": False, "services": []}, indent=2))
        else:
            print(state_as_json(state, supervisor_running=running))
        return 0
    if state is None:
        print(f"project '{project}' is not running")
        return 0
    if running:
        header = f"project {project}: {state.status.value} (supervisor pid {state.supervisor_pid})"
    else:
        header = f"project {project}: not running (last run: {state.status.value})"
        if state.failed_service:
            header += f" - service '{state.failed_service}' {state.failure}"
    rows = [["SERVICE", "STATE", "RESTARTS", "PID", "EXIT", "DETAIL"]]
    for service in state.services:
        alive = running and service.status in ALIVE_STATUSES
        rows.append(
            [
                service.name,
                service.status.value,
                f"{service.restarts}/{service.max_restarts}" if service.max_restarts else str(service.restarts),
                str(service.pid) if alive and service.pid is not None else "-",
                describe_exit(service.exit_code) if service.exit_code is not None else "-",
                service.detail or "",
            ]
        )
    print(header)
    print(_format_table(rows))
    return 0


# logs


def logs_command(args: argparse.Namespace) -> int:
    """``ad logs [-f] [SERVICE...]``: print (and follow) the services' output."""
    project, state_dir = _state_dir_for(args)
    known = state_dir.known_services() if state_dir.root.exists() else []
    if not known:
        raise ProjectNotRunning(f"project '{project}' has no logs in {state_dir.root}; start it with `ad up`")
    unknown = [name for name in args.services if name not in known]
    if unknown:
        raise ServiceSelectionError(
            f"no logs for {', '.join(map(repr, unknown))} in project '{project}'; "
            f"services with logs: {', '.join(known)}"
        )
    names = args.services or known
    follower = LogFollower(
        {name: state_dir.service_log(name) for name in names},
        _stream_writer(sys.stdout),
        prefix=not args.no_log_prefix,
        tail=args.tail,
        as_json=args.json,
    )
    follower.pump()
    if not args.follow:
        follower.flush()
        return 0
    stop = False

    def on_signal() -> None:
        nonlocal stop
        stop = True

    with _stop_signals(on_signal):
        while not stop and state_dir.supervisor_running():
            follower.pump()
            time.sleep(POLL_S * 2)
    follower.flush()
    return 0
