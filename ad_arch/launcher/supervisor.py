"""The supervisor: starts services in dependency order and keeps restart policies.

One supervisor owns one project run. It is a single polling loop (no threads):
each tick it reaps exited processes, advances healthchecks, starts services
whose dependencies are satisfied, restarts crashed ones after their backoff,
and rewrites the state file when anything changed. It runs inside ``ad up``
when attached, or as a detached daemon after ``ad up --detach``.

Restart policy, as the launcher applies it (see ``RestartPolicy``):
``on-failure`` restarts after a non-zero exit, ``always`` and
``unless-stopped`` after any exit (the two are the same locally: there is no
daemon restart to survive), each at most ``max_restarts`` times (restarts
are counted per ``ad up`` and never reset). The delay before restart ``n``
(from 0) is ``initial_delay * 2**n``, capped at 30 s, and starts again from
the initial delay once a process has run for 10 s, as Docker does.
"""

from __future__ import annotations

import os
import signal
import sys
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path

from ad_arch.errors import ProcessStartError
from ad_arch.launcher.healthcheck import Health, HealthMonitor
from ad_arch.launcher.model import DependencyCondition, DependencyConfig, LaunchPlan, ServiceConfig
from ad_arch.launcher.state import (
    ALIVE_STATUSES,
    FINAL_STATUSES,
    ProjectState,
    ProjectStateDir,
    ProjectStatus,
    ServiceState,
    ServiceStatus,
)
from ad_arch.processes import ManagedProcess, process_start_ticks

TICK_S = 0.05
MAX_RESTART_DELAY_S = 30.0
BACKOFF_RESET_UPTIME_S = 10.0
# Kill what a crashed service left in its group before starting it again.
_LEFTOVER_STOP_TIMEOUT_S = 2.0

EventSink = Callable[[str], None]


def describe_exit(code: int | None) -> str:
    if code is None:
        return "an unknown status"
    if code < 0:
        try:
            return f"signal {signal.Signals(-code).name}"
        except ValueError:
            return f"signal {-code}"
    return f"status {code}"


def service_environment(config: ServiceConfig, base: Mapping[str, str] | None = None) -> dict[str, str]:
    """What a service's process gets on top of the supervisor's environment.

    The running Python environment's bin directory goes first on PATH, so
    ``ad ...`` and ``python`` in a command resolve to this installation, and
    Python services write unbuffered, so their logs appear as they happen.
    """
    base = os.environ if base is None else base
    environment: dict[str, str] = {}
    if "PYTHONUNBUFFERED" not in base:
        environment["PYTHONUNBUFFERED"] = "1"
    environment.update(config.environment)
    path = environment.get("PATH", base.get("PATH", os.defpath))
    bin_dir = str(Path(sys.executable).parent)
    if bin_dir not in path.split(os.pathsep):
        path = os.pathsep.join([bin_dir, path]) if path else bin_dir
    environment["PATH"] = path
    return environment


@dataclass(frozen=True)
class DependencyVerdict:
    """Whether a dependency's condition holds: met, not yet, or never (with why)."""

    met: bool
    broken_reason: str | None = None

    @property
    def broken(self) -> bool:
        return self.broken_reason is not None


MET = DependencyVerdict(met=True)
NOT_YET = DependencyVerdict(met=False)


def _broken(reason: str) -> DependencyVerdict:
    return DependencyVerdict(met=False, broken_reason=reason)


class ServiceRunner:
    """One service's process, healthcheck and restart bookkeeping."""

    def __init__(self, config: ServiceConfig, log_path: Path, report: EventSink) -> None:
        self.config = config
        self.log_path = log_path
        self.report = report
        self.environment = service_environment(config)
        self.status = ServiceStatus.WAITING
        self.process: ManagedProcess | None = None
        self.monitor = (
            HealthMonitor(config.healthcheck, env=self.environment, cwd=config.working_dir)
            if config.healthcheck is not None
            else None
        )
        self.starts = 0
        self.restarts = 0
        self.quick_crashes = 0
        self.exit_code: int | None = None
        self.detail: str | None = None
        self.restart_at = 0.0
        self.changed = True
        self._reported_optional: set[str] = set()

    @property
    def name(self) -> str:
        return self.config.name

    def _set(self, status: ServiceStatus, detail: str | None = None) -> None:
        if status is not self.status or detail != self.detail:
            self.status = status
            self.detail = detail
            self.changed = True

    def snapshot(self) -> ServiceState:
        pid = self.process.pid if self.process is not None else None
        return ServiceState(
            name=self.name,
            status=self.status,
            pid=pid,
            pid_start_ticks=process_start_ticks(pid) if pid is not None and self.status in ALIVE_STATUSES else None,
            starts=self.starts,
            restarts=self.restarts,
            max_restarts=self.config.restart.max_restarts,
            exit_code=self.exit_code,
            has_healthcheck=self.config.healthcheck is not None,
            detail=self.detail,
            log_file=self.log_path,
        )

    # Dependencies

    def satisfies(self, condition: DependencyCondition) -> DependencyVerdict:
        status = self.status
        exit_text = describe_exit(self.exit_code)
        if condition is DependencyCondition.SERVICE_STARTED:
            if status in ALIVE_STATUSES or status is ServiceStatus.EXITED:
                return MET
            if status in FINAL_STATUSES:
                return _broken(f"{status.value} ({exit_text})")
            return NOT_YET
        if condition is DependencyCondition.SERVICE_HEALTHY:
            if status is ServiceStatus.HEALTHY:
                return MET
            if status is ServiceStatus.UNHEALTHY:
                return _broken(f"is unhealthy: {self.detail}")
            if status in FINAL_STATUSES:
                return _broken(f"{status.value} ({exit_text}) before becoming healthy")
            return NOT_YET
        if status is ServiceStatus.EXITED:
            return MET
        if status in FINAL_STATUSES:
            return _broken(f"did not complete successfully ({exit_text})")
        return NOT_YET

    def dependencies_verdict(
        self, runners: Mapping[str, ServiceRunner]
    ) -> tuple[DependencyVerdict, DependencyConfig | None]:
        """The first dependency that is not met (and its verdict), or MET."""
        for dependency in self.config.depends_on:
            runner = runners.get(dependency.service)
            if runner is None:
                continue
            verdict = runner.satisfies(dependency.condition)
            if verdict.met:
                continue
            if verdict.broken and not dependency.required:
                if dependency.service not in self._reported_optional:
                    self._reported_optional.add(dependency.service)
                    self.report(
                        f"{self.name}: optional dependency '{dependency.service}' "
                        f"{verdict.broken_reason}; starting anyway"
                    )
                continue
            return verdict, dependency
        return MET, None

    # Process lifecycle

    def spawn(self, now: float) -> None:
        for directory in self.config.volume_dirs:
            directory.mkdir(parents=True, exist_ok=True)
        self.process = ManagedProcess(
            self.name,
            self.config.argv,
            env=self.environment,
            log_path=self.log_path,
            cwd=self.config.working_dir,
        )
        self.starts += 1
        self.exit_code = None
        try:
            self.process.start()
        except ProcessStartError as error:
            self.process = None
            self.exit_code = 127
            self._set(ServiceStatus.FAILED, str(error))
            self.report(f"{self.name}: could not start: {error}")
            return
        if self.monitor is not None:
            self.monitor.reset(now)
            self._set(ServiceStatus.STARTING)
        else:
            self._set(ServiceStatus.RUNNING)
        attempt = f" (restart {self.restarts} of {self.config.restart.max_restarts})" if self.restarts else ""
        self.report(f"{self.name}: started, pid {self.process.pid}{attempt}")

    def tick(self, now: float, runners: Mapping[str, ServiceRunner]) -> None:
        if self.status is ServiceStatus.WAITING:
            verdict, _ = self.dependencies_verdict(runners)
            if verdict.met:
                self.spawn(now)
        elif self.status in ALIVE_STATUSES:
            assert self.process is not None
            returncode = self.process.poll()
            if returncode is not None:
                self._on_exit(now, returncode)
            elif self.monitor is not None:
                self._follow_health(self.monitor.tick(now))
        elif self.status is ServiceStatus.RESTARTING and now >= self.restart_at:
            self.restarts += 1
            self.spawn(now)

    def _follow_health(self, health: Health) -> None:
        assert self.monitor is not None
        if health is Health.HEALTHY and self.status is not ServiceStatus.HEALTHY:
            self._set(ServiceStatus.HEALTHY)
            self.report(f"{self.name}: healthy")
        elif health is Health.UNHEALTHY and self.status is not ServiceStatus.UNHEALTHY:
            detail = (
                f"healthcheck failed {self.monitor.consecutive_failures} times in a row; "
                f"last output: {self.monitor.last_output or '(none)'}"
            )
            self._set(ServiceStatus.UNHEALTHY, detail)
            self.report(f"{self.name}: unhealthy: {detail}")

    def _on_exit(self, now: float, returncode: int) -> None:
        assert self.process is not None
        if self.monitor is not None:
            self.monitor.close()
        self.process.stop(_LEFTOVER_STOP_TIMEOUT_S)
        self.exit_code = returncode
        uptime = now - (self.process.started_at or now)
        policy = self.config.restart
        if policy.should_restart(returncode, self.restarts):
            self.quick_crashes = 0 if uptime >= BACKOFF_RESET_UPTIME_S else self.quick_crashes + 1
            delay = min(policy.initial_delay_s * 2 ** max(0, self.quick_crashes - 1), MAX_RESTART_DELAY_S)
            self.restart_at = now + delay
            self._set(ServiceStatus.RESTARTING, f"exited with {describe_exit(returncode)}")
            self.report(
                f"{self.name}: exited with {describe_exit(returncode)}; restart "
                f"{self.restarts + 1} of {policy.max_restarts} in {delay:.2g}s"
            )
            return
        if returncode == 0:
            self._set(ServiceStatus.EXITED, "exited with status 0")
            self.report(f"{self.name}: exited with status 0")
            return
        gave_up = f" after {self.restarts} restart{'s' if self.restarts != 1 else ''}" if self.restarts else ""
        detail = f"exited with {describe_exit(returncode)}{gave_up} (restart policy: {policy.describe()})"
        self._set(ServiceStatus.FAILED, detail)
        self.report(f"{self.name}: failed: {detail}")

    def stop_signal(self) -> None:
        if self.monitor is not None:
            self.monitor.close()
        if self.process is not None and self.process.group_alive():
            self.process.signal(signal.Signals[self.config.stop_signal])

    def finish_stop(self, keep_status: bool) -> None:
        """Kill what ignored the stop signal and record how the service ended."""
        was_alive = self.status in ALIVE_STATUSES
        if self.process is not None:
            returncode = self.process.stop(timeout=0)
            if was_alive:
                self.exit_code = returncode
                self.report(f"{self.name}: stopped ({describe_exit(returncode)})")
        if not keep_status and self.status not in (ServiceStatus.EXITED, ServiceStatus.FAILED):
            self._set(ServiceStatus.STOPPED, self.detail)


class Supervisor:
    """Runs a LaunchPlan and records its progress in the project's state directory."""

    def __init__(
        self,
        plan: LaunchPlan,
        state_dir: ProjectStateDir,
        *,
        detached: bool,
        report: EventSink,
    ) -> None:
        self.plan = plan
        self.state_dir = state_dir
        self.detached = detached
        self.report = report
        self.runners: dict[str, ServiceRunner] = {
            name: ServiceRunner(plan.service(name), state_dir.service_log(name), report) for name in plan.services
        }
        self.status = ProjectStatus.STARTING
        self.failed_service: str | None = None
        self.failure: str | None = None
        self._stop_requested = False
        self._force_stop = False
        self._state_changed = True

    # Control (safe to call from a signal handler)

    def request_stop(self) -> None:
        """First call: stop gracefully. Second call: stop now (SIGKILL)."""
        if self._stop_requested:
            self._force_stop = True
        self._stop_requested = True

    @property
    def stop_requested(self) -> bool:
        return self._stop_requested

    # State

    def snapshot(self) -> ProjectState:
        pid = os.getpid()
        return ProjectState(
            project=self.plan.project.name,
            compose_file=self.plan.project.compose_file,
            status=self.status,
            detached=self.detached,
            supervisor_pid=pid,
            supervisor_start_ticks=process_start_ticks(pid),
            failed_service=self.failed_service,
            failure=self.failure,
            services=[runner.snapshot() for runner in self.runners.values()],
        )

    def write_state(self, force: bool = False) -> None:
        changed = self._state_changed or any(runner.changed for runner in self.runners.values())
        if changed or force:
            self.state_dir.write_state(self.snapshot())
            self._state_changed = False
            for runner in self.runners.values():
                runner.changed = False

    def _set_status(self, status: ProjectStatus) -> None:
        if status is not self.status:
            self.status = status
            self._state_changed = True

    # The loop

    def step(self, now: float | None = None) -> None:
        now = time.monotonic() if now is None else now
        for runner in self.runners.values():
            runner.tick(now, self.runners)
        if self.status is ProjectStatus.STARTING:
            self._check_startup()
        self.write_state()

    def _check_startup(self) -> None:
        for runner in self.runners.values():
            if runner.status is ServiceStatus.FAILED:
                self._fail(runner.name, f"failed: {runner.detail}")
                return
            if runner.status is ServiceStatus.UNHEALTHY:
                self._fail(runner.name, f"is unhealthy: {runner.detail}")
                return
            if runner.status is ServiceStatus.STOPPED:
                self._fail(runner.name, "was stopped before the project was up")
                return
            if runner.status is ServiceStatus.WAITING:
                verdict, dependency = runner.dependencies_verdict(self.runners)
                if verdict.broken and dependency is not None:
                    culprit = self.runners[dependency.service]
                    reason = (
                        f"{verdict.broken_reason}, so '{runner.name}' (depends_on condition "
                        f"{dependency.condition.value}) cannot start"
                    )
                    self._fail(culprit.name, reason)
                    return
        if all(self._ready(runner) for runner in self.runners.values()):
            self._set_status(ProjectStatus.UP)
            count = len(self.runners)
            self.report(f"project {self.plan.project.name}: up ({count} service{'s' if count != 1 else ''})")

    @staticmethod
    def _ready(runner: ServiceRunner) -> bool:
        return runner.status in (ServiceStatus.RUNNING, ServiceStatus.HEALTHY, ServiceStatus.EXITED)

    def _fail(self, service: str, reason: str) -> None:
        self.failed_service = service
        self.failure = reason
        self._set_status(ProjectStatus.FAILED)
        self.report(f"project {self.plan.project.name}: failed: service '{service}' {reason}")

    def all_finished(self) -> bool:
        return all(runner.status in FINAL_STATUSES for runner in self.runners.values())

    def run(self, *, until_all_finished: bool, on_tick: Callable[[], None] | None = None) -> ProjectStatus:
        """Supervise until a stop is requested, start-up fails, or (if asked) every service ended."""
        try:
            self.write_state(force=True)
            while not self._stop_requested:
                self.step()
                if on_tick is not None:
                    on_tick()
                if self.status is ProjectStatus.FAILED:
                    break
                if until_all_finished and self.status is ProjectStatus.UP and self.all_finished():
                    break
                time.sleep(TICK_S)
        finally:
            self.stop_all(on_tick=on_tick)
        return self.status

    def stop_all(self, on_tick: Callable[[], None] | None = None) -> None:
        """Stop every service, dependents before their dependencies."""
        failed = self.status is ProjectStatus.FAILED
        if not failed:
            self._set_status(ProjectStatus.STOPPING)
        self.write_state()
        for level in self._stop_levels():
            for runner in level:
                runner.stop_signal()
            deadline = time.monotonic() + max(r.config.stop_grace_period_s for r in level)
            while not self._force_stop and time.monotonic() < deadline:
                if not any(r.process is not None and r.process.group_alive() for r in level):
                    break
                self._tick_while_stopping(on_tick)
                time.sleep(TICK_S / 2)
            for runner in level:
                runner.finish_stop(keep_status=failed and runner.name == self.failed_service)
            self.write_state()
        if not failed:
            self._set_status(ProjectStatus.STOPPED)
        self.write_state(force=True)
        self._tick_while_stopping(on_tick)

    def _tick_while_stopping(self, on_tick: Callable[[], None] | None) -> None:
        if on_tick is None:
            return
        try:
            on_tick()
        except Exception as error:  # stopping the services must finish regardless
            self.report(f"log output failed while stopping: {error!r}")

    def _stop_levels(self) -> list[list[ServiceRunner]]:
        depth: dict[str, int] = {}
        for name in self.plan.services:  # dependencies come first in plan order
            needed = [d.service for d in self.runners[name].config.depends_on if d.service in self.runners]
            depth[name] = 1 + max((depth[d] for d in needed), default=-1)
        levels: dict[int, list[ServiceRunner]] = {}
        for name, level in depth.items():
            levels.setdefault(level, []).append(self.runners[name])
        return [levels[level] for level in sorted(levels, reverse=True)]
