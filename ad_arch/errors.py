"""Every error ad_arch raises, in one place.

Each message says what was wrong and what to do about it.

    ADError
    ├── ConfigError            bad zenoh options or environment variables
    ├── SchemaError            a payload that does not decode or validate
    ├── FrameOverrun           a frame whose shared-memory slot was reused before it was read
    ├── KeyLayoutError         a name that cannot be part of a key expression
    ├── SkillNotFound          no live skill with that name (with suggestions)
    ├── ActivationRefused      the skill answered no, with its reason
    │   └── InvalidParameters  parameters the skill's model refuses, found before sending them
    ├── SkillContractError     a skill's declarations or returned values are wrong
    ├── SkillAlreadyRunning    a second process with the same skill name
    ├── RequestTimeout         no answer within the timeout
    ├── RemoteError            the remote side replied with an error
    ├── RegistryError          a skill name that is not registered, or registered twice
    ├── ActuatorUnavailable    an actuator held by someone else, or no actuator server
    ├── CompositionError       invalid weights, priorities, children or sequences
    ├── MemoryError_           long-term memory unreachable, or a value of another type
    ├── ProcessStartError      a local process could not be started
    ├── MissingExtra           an optional dependency is not installed (names the extra)
    ├── HarnessError           the in-process harness asked for what it cannot do
    ├── RecordingError         `ad record` / `replay` / `info` / `foxglove`: a bad option or selection
    │   └── RecordingOutputError, RecordingFileError, RecordingSchemaMismatch
    └── LauncherError          the local compose launcher (`ad up`, `ad down`, ...)
        ├── ComposeFileNotFound, ComposeFileInvalid, ComposeInterpolationError
        ├── UnsupportedComposeFeature, ServiceSelectionError
        ├── ProjectAlreadyRunning, ProjectNotRunning, ProjectStartFailed, ProjectStopFailed
        └── ProjectFilesExist  `ad init` would overwrite compose files (--force)
"""

from __future__ import annotations

from schemas.codec import DecodeError


class ADError(Exception):
    """Base of every ad_arch error."""


class ConfigError(ADError):
    """Bad zenoh options, flags or environment variables."""


class SchemaError(ADError):
    """A payload that does not decode or does not validate against its schema."""


class FrameOverrun(ADError, DecodeError):
    """A frame read too late: its publisher had reused the shared-memory slot (the reader is slow)."""


class KeyLayoutError(ADError, ValueError):
    """A name that cannot be part of a key expression."""


class SkillNotFound(ADError):
    """No live skill answers under that name."""

    def __init__(self, skill: str, robot: str, live: list[str]) -> None:
        import difflib

        self.skill = skill
        self.live = live
        close = difflib.get_close_matches(skill, live, n=3, cutoff=0.5)
        hint = f" Did you mean {', '.join(repr(c) for c in close)}?" if close else ""
        running = ", ".join(sorted(live)) if live else "none"
        super().__init__(
            f"no skill {skill!r} is running on robot {robot!r}.{hint} Running skills: {running}. "
            f"{'Or start' if close else 'Start'} it with `ad run {close[0] if close else skill}` "
            "(or check AD_ROBOT and the zenoh endpoints; if access "
            "control is on, access may also have been denied)."
        )


class ActivationRefused(ADError):
    """The skill answered the activation with a refusal and its reason."""

    def __init__(self, skill: str, reason: str) -> None:
        self.skill = skill
        self.reason = reason
        super().__init__(f"skill {skill!r} refused activation: {reason}")


class InvalidParameters(ActivationRefused, ValueError):
    """Activation parameters that the skill's parameter model refuses, found by the activator
    before sending them (the skill's class is loaded in its process); names the skill and fields."""

    def __init__(self, skill: str, reason: str) -> None:
        self.skill = skill
        self.reason = reason
        ADError.__init__(self, f"not activating skill {skill!r}: {reason}")


class SkillContractError(ADError):
    """A skill's declarations, or a value its hooks returned, break the skill contract."""


class SkillAlreadyRunning(ADError):
    """A second process tried to serve a skill name that is already live."""


class RequestTimeout(ADError, TimeoutError):
    """No answer arrived within the timeout."""


class RemoteError(ADError):
    """The remote side replied with an error."""

    def __init__(self, key: str, code: str, message: str) -> None:
        self.key = key
        self.code = code
        self.remote_message = message
        super().__init__(f"{key}: {message}")


class RegistryError(ADError):
    """A skill name that is not registered, or registered twice."""


class ProcessStartError(ADError):
    """A local process could not be started (missing program, bad cwd, started twice)."""


class MissingExtra(ADError, ImportError):
    """A command or skill needs an optional dependency that is not installed."""

    def __init__(self, extra: str, module: str, what: str) -> None:
        self.extra = extra
        self.module = module
        super().__init__(f"{what} needs {module!r}, from the {extra!r} extra, which is not installed; "
                         f"install it with `pip install 'ad_arch[{extra}]'` (or 'ad_arch[all]')")


class LauncherError(ADError):
    """Base of the compose launcher's errors."""


class ComposeFileNotFound(LauncherError):
    """No compose file at the given path, or none of the default names in the directory."""


class ProjectFilesExist(LauncherError):
    """``ad init`` was asked to write compose files over ones that exist."""


class ComposeFileInvalid(LauncherError):
    """The compose file is not valid YAML, not valid per the Compose specification, or inconsistent."""


class ComposeInterpolationError(ComposeFileInvalid):
    """A ``${VAR:?message}`` variable is unset or empty, or a ``$`` expression is malformed."""


class UnsupportedComposeFeature(LauncherError):
    """The file relies on a Compose feature that the local launcher cannot provide."""


class ServiceSelectionError(LauncherError):
    """A requested service does not exist, or a needed dependency is disabled by its profiles."""


class ProjectAlreadyRunning(LauncherError):
    """``ad up`` on a project whose supervisor (or leftover processes) still runs."""


class ProjectNotRunning(LauncherError):
    """The project has no state to show (never started, or already brought down)."""


class ProjectStartFailed(LauncherError):
    """A service failed, exited or went unhealthy before the project was up."""


class ProjectStopFailed(LauncherError):
    """Some processes of the project survived ``ad down``."""


class ActuatorUnavailable(ADError):
    """An actuator is held by someone else, or no actuator server answers for it."""


class CompositionError(ADError):
    """A complex skill's combination (weights, priorities, children, sequence) is invalid."""


class SimulatorAlreadyRunning(ADError):
    """A second simulator tried to serve a robot whose sensors and actuators are already served."""


class SimRequestRefused(ADError):
    """A simulator service request that cannot be carried out; ``code`` goes into the ErrorReply."""

    def __init__(self, code: str, message: str) -> None:
        self.code = code
        super().__init__(message)


class MemoryError_(ADError):
    """The long-term memory is unreachable, or holds another kind of value at that key."""


class SkillNotApplicable(ADError):
    """A_s does not hold in the context a refined skill was activated in (the reason says why)."""


class SkillModelMissing(ADError):
    """A refined skill has no skill model in long-term memory yet (demonstrate it first)."""


class TeachingError(ADError):
    """A teaching session could not demonstrate, apply or refine a skill (the message says why)."""


class DemoFailed(ADError):
    """A demonstration (``ad demo fusion|sequence|reflex``) did not see what it shows; the message says what."""


class UnknownSensor(SkillContractError):
    """A sensor name the robot does not have (the message names the ones it has)."""


class HarnessError(ADError):
    """The in-process harness was asked for something it cannot do: step an inactive skill, feed an
    input the skill does not have, or a service that needs the skills as processes."""


class CommandPluginError(ADError):
    """An ``ad_arch.commands`` entry point that cannot be used: it does not load, is no command, or
    names a command that another one already has."""


class RecordingError(ADError):
    """Recording, replay or viewing (``ad record``, ``ad replay``, ``ad info``, ``ad foxglove``) cannot go on:
    a bad option or selection; the message says which and what to give instead."""


class RecordingOutputError(RecordingError):
    """The recording's output file cannot be written (the message names the path)."""


class RecordingFileError(RecordingError):
    """A file that is not an MCAP recording, or one cut short; the message names the path."""


class RecordingSchemaMismatch(RecordingError):
    """A recorded channel whose messages no longer validate against today's schema (an old recording
    after a schema change); the message names the channel and the fields."""


class WebRequestError(ADError):
    """A request from the web view's page that is not a valid action (not JSON, unknown op, wrong
    fields); the message says what was wrong and what to send."""


class BrowserUnavailable(ADError):
    """No headless Chromium could be started for the web view's tests (not installed, or it failed)."""


class SkillNotResponding(SkillNotFound):
    """The skill's process holds its liveliness token but answers nothing: it is hung (stopped,
    deadlocked) or overloaded."""

    def __init__(self, skill: str, robot: str, live: list[str]) -> None:
        super().__init__(skill, robot, live)
        self.args = (
            f"skill {skill!r} on robot {robot!r} is not responding: its process is alive (liveliness "
            f"token present) but answered nothing in time. It may be stopped (SIGSTOP), deadlocked or "
            f"overloaded; see its log, or `ad ps`, and restart it if it stays so (its session is closed "
            f"when zenoh's lease of about a second runs out). If access control is on, access may also "
            f"have been denied: check that this client's credentials may call it as the requester it names",)
