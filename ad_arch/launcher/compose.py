"""Loading compose files into the ``ComposeProject`` the launcher runs.

Steps, in Compose's order: read each file's YAML and interpolate ``${VAR}``
from the environment and the project's ``.env``, merge the files in order
(``-f compose.yaml -f override.yaml``, rules in ``merge.py``), validate against
the Compose specification schema, then resolve what the local launcher
honours. As in Compose, the first file sets the project directory (relative
paths, ``.env``), the default project name and the state directory. Every key
it cannot honour is reported once in ``LoadedCompose.warnings``; keys whose
absence would make the stack wrong rather than merely different (``include``,
``extends``) are errors.
"""

from __future__ import annotations

import os
import re
import shlex
import signal
from collections import defaultdict
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ad_arch.errors import (
    ComposeFileInvalid,
    ComposeFileNotFound,
    ComposeInterpolationError,
    ServiceSelectionError,
    UnsupportedComposeFeature,
)
from ad_arch.launcher.interpolation import Interpolator, parse_env_file
from ad_arch.launcher.merge import merge_compose_documents, volume_target
from ad_arch.launcher.model import (
    DEFAULT_MAX_RESTARTS,
    DEFAULT_RESTART_DELAY_S,
    DEFAULT_STOP_GRACE_PERIOD_S,
    ComposeProject,
    DependencyCondition,
    DependencyConfig,
    HealthcheckConfig,
    RestartMode,
    RestartPolicy,
    ServiceConfig,
    describe_compose_files,
)
from ad_arch.launcher.state import ProjectStateDir
from ad_arch.launcher.volumes import VolumeMount, named_volume_mount, translated, volume_directory
from ad_arch.launcher.yaml_loading import read_compose_yaml

COMPOSE_FILE_NAMES = ("compose.yaml", "compose.yml", "docker-compose.yaml", "docker-compose.yml")

# Service keys the launcher acts on (deploy only partly, see _restart_policy).
_HONOURED_SERVICE_KEYS = frozenset(
    {
        "command",
        "entrypoint",
        "environment",
        "env_file",
        "depends_on",
        "healthcheck",
        "restart",
        "deploy",
        "profiles",
        "stop_signal",
        "stop_grace_period",
    }
)
# Container-image settings with no local meaning: accepted without a warning.
_IGNORED_SERVICE_KEYS = frozenset({"image", "build", "pull_policy", "platform"})
_WHY_NOT_HONOURED = {
    "ports": "services share the host network, so each listens on its own port directly",
    "expose": "services share the host network",
    "networks": "services share the host network",
    "network_mode": "services share the host network",
    "volumes": "services see the host filesystem directly",
    "working_dir": "commands run in the compose file's directory",
    "user": "commands run as the user running `ad up`",
    "container_name": "there are no containers",
    "hostname": "services share the host's name",
}
_HONOURED_DEPLOY_KEYS = frozenset({"restart_policy"})
_UNSUPPORTED_TOP_LEVEL = {
    "include": "merge the included files into this one",
}
_IGNORED_TOP_LEVEL = frozenset({"version", "name", "services", "volumes"})
# Settings of a named volume that a directory of the project's honours (the rest are Docker's drivers).
_HONOURED_VOLUME_KEYS = frozenset({"name", "labels"})

_PROJECT_NAME = re.compile(r"^[a-z0-9][a-z0-9_-]*$")
_DURATION_PART = re.compile(r"(\d+(?:\.\d*)?|\.\d+)(ns|us|µs|ms|s|m|h)")
_DURATION_UNITS_S = {"ns": 1e-9, "us": 1e-6, "µs": 1e-6, "ms": 1e-3, "s": 1.0, "m": 60.0, "h": 3600.0}
_RESTART = re.compile(r"^(no|always|unless-stopped|on-failure(?::(\d+))?)$")


@dataclass(frozen=True)
class LoadedCompose:
    project: ComposeProject
    warnings: list[str] = field(default_factory=list)


def find_compose_file(path: Path | None, directory: Path | None = None) -> Path:
    """The compose file to use: ``path`` if given, else a default name in ``directory``."""
    if path is not None:
        if path.is_dir():
            directory = path
        elif path.is_file():
            return path.resolve()
        else:
            raise ComposeFileNotFound(f"compose file {path} does not exist; check the -f/--file path")
    directory = (directory or Path.cwd()).resolve()
    for name in COMPOSE_FILE_NAMES:
        candidate = directory / name
        if candidate.is_file():
            return candidate
    raise ComposeFileNotFound(
        f"no compose file ({', '.join(COMPOSE_FILE_NAMES)}) in {directory}; "
        "run from the project directory, pass -f/--file PATH, or write the system's files here with `ad init`"
    )


ComposePaths = Path | str | Sequence[Path | str] | None


def find_compose_files(paths: ComposePaths) -> tuple[Path, ...]:
    """The compose files to merge, in order: each given path, or the default file when none is given."""
    if paths is None or isinstance(paths, (str, os.PathLike)):
        return (find_compose_file(None if paths is None else Path(paths)),)
    if not paths:
        return (find_compose_file(None),)
    return tuple(find_compose_file(Path(path)) for path in paths)


def interpolation_variables(project_dir: Path, environ: Mapping[str, str]) -> dict[str, str]:
    """Variables for ``${VAR}``: the project's ``.env`` file, overridden by the environment."""
    dotenv = project_dir / ".env"
    values = parse_env_file(dotenv, environ) if dotenv.is_file() else {}
    return {**values, **environ}


def normalize_project_name(raw: str, *, strict: bool, source: str) -> str:
    """A Compose project name: lowercase letters, digits, '_' and '-', starting alphanumeric."""
    if strict:
        if not _PROJECT_NAME.match(raw):
            raise ComposeFileInvalid(
                f"project name {raw!r} from {source} is invalid; use lowercase letters, digits, "
                "'_' and '-', starting with a letter or digit"
            )
        return raw
    name = re.sub(r"[^a-z0-9_-]", "", raw.lower()).lstrip("_-")
    if not name:
        raise ComposeFileInvalid(f"cannot derive a project name from {source} ({raw!r}); pass --project-name NAME")
    return name


def _project_name(
    compose_file: Path, override: str | None, environ: Mapping[str, str], name_in_file: Any, source: str
) -> str:
    if override:
        return normalize_project_name(override, strict=True, source="--project-name")
    if environ.get("COMPOSE_PROJECT_NAME"):
        return normalize_project_name(environ["COMPOSE_PROJECT_NAME"], strict=True, source="COMPOSE_PROJECT_NAME")
    if isinstance(name_in_file, str) and name_in_file:
        return normalize_project_name(name_in_file, strict=True, source=f"'name:' in {source}")
    return normalize_project_name(compose_file.parent.name, strict=False, source="the directory name")


def resolve_project_name(
    compose_files: Path | Sequence[Path], override: str | None, environ: Mapping[str, str] | None = None
) -> str:
    """Project name by Compose precedence: --project-name, COMPOSE_PROJECT_NAME, ``name:``, directory.

    ``name:`` is the last file's that sets one; the directory is the first
    file's. Reads only the ``name`` key, so commands like ``ad down`` still
    work on files that no longer validate.
    """
    environ = os.environ if environ is None else environ
    files = (compose_files,) if isinstance(compose_files, Path) else tuple(compose_files)
    name_in_file: Any = None
    source = describe_compose_files(files)
    if not override and not environ.get("COMPOSE_PROJECT_NAME"):
        for path in files:
            name = read_compose_yaml(path).get("name")
            if name is not None:
                name_in_file, source = name, str(path)
        if isinstance(name_in_file, str):
            variables = interpolation_variables(files[0].parent, environ)
            name_in_file = Interpolator(variables).interpolate(name_in_file, "name")
    return _project_name(files[0], override, environ, name_in_file, source)


def parse_duration(value: Any, where: str) -> float:
    """Seconds in a Compose duration such as '1m30s', '500ms' or '2.5s'."""
    text = str(value).strip()
    if text in ("0", "0s"):
        return 0.0
    position = 0
    total = 0.0
    for match in _DURATION_PART.finditer(text):
        if match.start() != position:
            break
        total += float(match.group(1)) * _DURATION_UNITS_S[match.group(2)]
        position = match.end()
    if position != len(text) or not text:
        raise ComposeFileInvalid(
            f"{where}: {value!r} is not a duration; write a number with a unit, e.g. '500ms', '10s', '1m30s'"
        )
    return total


def _as_int(value: Any, where: str) -> int:
    try:
        number = float(value)
    except (TypeError, ValueError):
        number = float("nan")
    if number != number or number != int(number) or number < 0:
        raise ComposeFileInvalid(f"{where}: {value!r} is not a whole number >= 0; write e.g. 3")
    return int(number)


def _as_bool(value: Any, where: str) -> bool:
    if isinstance(value, bool):
        return value
    if isinstance(value, str) and value.lower() in ("true", "false"):
        return value.lower() == "true"
    raise ComposeFileInvalid(f"{where}: {value!r} is not a boolean; write true or false")


def _env_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    return str(value)


def _argv(value: Any) -> list[str]:
    if value is None:
        return []
    if isinstance(value, str):
        return shlex.split(value)
    return [str(part) for part in value]


class _Reporter:
    """Collects what the launcher does not honour, to warn once per key."""

    def __init__(self) -> None:
        self.ignored_keys: dict[str, list[str]] = defaultdict(list)
        self.notes: list[str] = []

    def ignored(self, key: str, service: str) -> None:
        if service not in self.ignored_keys[key]:
            self.ignored_keys[key].append(service)

    def note(self, message: str) -> None:
        if message not in self.notes:
            self.notes.append(message)

    def warnings(self) -> list[str]:
        messages = []
        for key, services in self.ignored_keys.items():
            why = _WHY_NOT_HONOURED.get(key)
            label = "service" if len(services) == 1 else "services"
            messages.append(
                f"'{key}' ({label} {', '.join(services)}) is not honoured by the local launcher "
                f"and is ignored" + (f": {why}" if why else "")
            )
        return messages + self.notes


def _environment(
    service: str,
    raw: Mapping[str, Any],
    project_dir: Path,
    variables: Mapping[str, str],
    reporter: _Reporter,
) -> dict[str, str]:
    environment: dict[str, str] = {}
    env_files = raw.get("env_file")
    if env_files is not None:
        entries = [env_files] if isinstance(env_files, str) else list(env_files)
        for index, entry in enumerate(entries):
            where = f"services.{service}.env_file[{index}]"
            path_text = entry if isinstance(entry, str) else entry["path"]
            required = True if isinstance(entry, str) else _as_bool(entry.get("required", True), where)
            if not isinstance(entry, str) and entry.get("format") not in (None, "compose"):
                reporter.note(
                    f"{where}.format {entry['format']!r} is not supported by the local launcher; "
                    f"{path_text} is read as a Compose .env file"
                )
            path = project_dir / path_text
            if not path.is_file():
                if required:
                    raise ComposeFileInvalid(
                        f"{where}: env file {path} not found; create it or mark it 'required: false'"
                    )
                continue
            environment.update(parse_env_file(path, variables))
    declared = raw.get("environment")
    if isinstance(declared, Mapping):
        for key, value in declared.items():
            if value is None:
                if key in variables:
                    environment[key] = variables[key]
            else:
                environment[key] = _env_value(value)
    elif declared is not None:
        for item in declared:
            key, separator, value = str(item).partition("=")
            if separator:
                environment[key] = value
            elif key in variables:
                environment[key] = variables[key]
    return environment


def _healthcheck(service: str, raw: Mapping[str, Any] | None, reporter: _Reporter) -> HealthcheckConfig | None:
    if raw is None:
        return None
    where = f"services.{service}.healthcheck"
    if "disable" in raw and _as_bool(raw["disable"], f"{where}.disable"):
        return None
    test = raw.get("test")
    if test is None:
        reporter.note(
            f"{where} has no 'test': the image's own HEALTHCHECK does not exist locally, "
            f"so '{service}' runs without a healthcheck"
        )
        return None
    if isinstance(test, str):
        argv = ["/bin/sh", "-c", test]
    elif not test:
        raise ComposeFileInvalid(f"{where}.test is empty; use ['CMD', ...], ['CMD-SHELL', '...'] or a string")
    elif test[0] == "NONE":
        return None
    elif test[0] == "CMD" and len(test) > 1:
        argv = [str(part) for part in test[1:]]
    elif test[0] == "CMD-SHELL" and len(test) > 1:
        argv = ["/bin/sh", "-c", " ".join(str(part) for part in test[1:])]
    else:
        raise ComposeFileInvalid(
            f"{where}.test must start with 'CMD', 'CMD-SHELL' or 'NONE' followed by the command, got {test!r}"
        )
    options: dict[str, Any] = {"argv": argv}
    for key, target in (
        ("interval", "interval_s"),
        ("timeout", "timeout_s"),
        ("start_period", "start_period_s"),
        ("start_interval", "start_interval_s"),
    ):
        if key in raw:
            seconds = parse_duration(raw[key], f"{where}.{key}")
            if key == "start_period" or seconds > 0:
                options[target] = seconds
    if "retries" in raw:
        options["retries"] = max(1, _as_int(raw["retries"], f"{where}.retries"))
    return HealthcheckConfig(**options)


def _restart_policy(service: str, raw: Mapping[str, Any], reporter: _Reporter) -> RestartPolicy:
    where = f"services.{service}"
    mode: RestartMode | None = None
    bound: int | None = None
    delay = DEFAULT_RESTART_DELAY_S
    if "restart" in raw:
        match = _RESTART.match(str(raw["restart"]))
        if match is None:
            raise ComposeFileInvalid(
                f"{where}.restart: {raw['restart']!r} is not a restart policy; "
                "use 'no', 'always', 'on-failure', 'on-failure:N' or 'unless-stopped'"
            )
        mode = RestartMode(match.group(1).split(":")[0])
        if match.group(2) is not None:
            bound = int(match.group(2))
    deploy = raw.get("deploy") or {}
    for key in deploy:
        if key not in _HONOURED_DEPLOY_KEYS and not key.startswith("x-"):
            if key == "replicas" and _as_int(deploy[key], f"{where}.deploy.replicas") == 1:
                continue
            reporter.ignored(f"deploy.{key}", service)
    policy = deploy.get("restart_policy")
    if policy:
        condition = policy.get("condition")
        condition_modes = {"none": RestartMode.NO, "on-failure": RestartMode.ON_FAILURE, "any": RestartMode.ALWAYS}
        if condition is not None and condition not in condition_modes:
            raise ComposeFileInvalid(
                f"{where}.deploy.restart_policy.condition: {condition!r} is not one of none, on-failure, any"
            )
        if mode is None:
            # Compose's default condition for a restart_policy without one is 'any'.
            mode = condition_modes[condition or "any"]
        elif condition is not None and condition_modes[condition] is not mode:
            reporter.note(
                f"{where}: 'restart: {raw['restart']}' and deploy.restart_policy.condition "
                f"'{condition}' disagree; the launcher follows 'restart'"
            )
        if "max_attempts" in policy:
            attempts = _as_int(policy["max_attempts"], f"{where}.deploy.restart_policy.max_attempts")
            if bound is not None and bound != attempts:
                reporter.note(
                    f"{where}: on-failure:{bound} and deploy.restart_policy.max_attempts {attempts} "
                    f"disagree; the launcher uses {bound}"
                )
            else:
                bound = attempts
        if "delay" in policy:
            delay = parse_duration(policy["delay"], f"{where}.deploy.restart_policy.delay")
        if "window" in policy:
            reporter.ignored("deploy.restart_policy.window", service)
    mode = mode or RestartMode.NO
    if mode is RestartMode.NO:
        return RestartPolicy(mode=mode, max_restarts=0, initial_delay_s=delay)
    bound_is_default = bound is None
    if bound_is_default:
        reporter.note(
            f"service '{service}': restart '{mode.value}' has no limit; the local launcher gives up "
            f"after {DEFAULT_MAX_RESTARTS} restarts (set on-failure:N or deploy.restart_policy.max_attempts)"
        )
    return RestartPolicy(
        mode=mode,
        max_restarts=DEFAULT_MAX_RESTARTS if bound is None else bound,
        bound_is_default=bound_is_default,
        initial_delay_s=delay,
    )


def _depends_on(service: str, raw: Any, reporter: _Reporter) -> list[DependencyConfig]:
    if raw is None:
        return []
    if isinstance(raw, list):
        return [DependencyConfig(service=str(name)) for name in raw]
    dependencies = []
    for name, options in raw.items():
        where = f"services.{service}.depends_on.{name}"
        if "restart" in options and _as_bool(options["restart"], f"{where}.restart"):
            reporter.note(f"{where}.restart: true is not honoured: '{service}' is not restarted when '{name}' restarts")
        dependencies.append(
            DependencyConfig(
                service=str(name),
                condition=DependencyCondition(options["condition"]),
                required=_as_bool(options.get("required", True), f"{where}.required"),
            )
        )
    return dependencies


def _stop_signal(service: str, raw: Any) -> str:
    name = str(raw).upper()
    if not name.startswith("SIG"):
        name = f"SIG{name}"
    try:
        signal.Signals[name]
    except KeyError:
        raise ComposeFileInvalid(
            f"services.{service}.stop_signal: {raw!r} is not a signal name; use e.g. SIGTERM or SIGINT"
        ) from None
    return name


def _service(
    name: str,
    raw: Mapping[str, Any],
    project_dir: Path,
    variables: Mapping[str, str],
    reporter: _Reporter,
    volumes: Mapping[str, Path],
) -> ServiceConfig:
    if "extends" in raw:
        raise UnsupportedComposeFeature(
            f"services.{name}.extends is not supported by the local launcher; "
            "copy the extended service's settings into this one"
        )
    mounts: list[VolumeMount | None] = [
        named_volume_mount(entry, volumes, f"services.{name}.volumes[{index}]")
        for index, entry in enumerate(raw.get("volumes") or [])
    ]
    for key in raw:
        if key not in _HONOURED_SERVICE_KEYS and key not in _IGNORED_SERVICE_KEYS and not key.startswith("x-"):
            if key == "scale" and _as_int(raw[key], f"services.{name}.scale") == 1:
                continue
            if key == "network_mode" and raw[key] == "host":
                continue  # local processes are on the host network: exactly what was asked
            if key == "volumes" and all(_same_path_bind(entry) or mount is not None
                                        for entry, mount in zip(raw[key] or [], mounts, strict=True)):
                continue  # the host's files at their own paths, and named volumes as directories
            reporter.ignored(key, name)
    # A named volume's mount path, wherever the service names it, becomes the volume's directory.
    paths = [(mount.target, volumes[mount.volume]) for mount in mounts if mount is not None]
    argv = [translated(arg, paths) for arg in _argv(raw.get("entrypoint")) + _argv(raw.get("command"))]
    environment = {key: translated(value, paths)
                   for key, value in _environment(name, raw, project_dir, variables, reporter).items()}
    healthcheck = _healthcheck(name, raw.get("healthcheck"), reporter)
    if healthcheck is not None:
        healthcheck = healthcheck.model_copy(update={"argv": [translated(arg, paths) for arg in healthcheck.argv]})
    options: dict[str, Any] = {
        "name": name,
        "argv": argv,
        "environment": environment,
        "working_dir": project_dir,
        "volume_dirs": sorted({directory for _, directory in paths}),
        "depends_on": _depends_on(name, raw.get("depends_on"), reporter),
        "healthcheck": healthcheck,
        "restart": _restart_policy(name, raw, reporter),
        "profiles": list(raw.get("profiles") or []),
        "stop_grace_period_s": DEFAULT_STOP_GRACE_PERIOD_S,
    }
    if "stop_signal" in raw:
        options["stop_signal"] = _stop_signal(name, raw["stop_signal"])
    if "stop_grace_period" in raw:
        options["stop_grace_period_s"] = parse_duration(raw["stop_grace_period"], f"services.{name}.stop_grace_period")
    return ServiceConfig(**options)


def _named_volumes(declared: Mapping[str, Any], state_root: Path, reporter: _Reporter) -> dict[str, Path]:
    """The directory of each named volume (see ``volumes.py``); Docker's driver settings are reported."""
    for volume, settings in declared.items():
        for key in settings or {}:
            if key not in _HONOURED_VOLUME_KEYS and not key.startswith("x-"):
                reporter.note(f"volumes.{volume}.{key} is not honoured by the local launcher and is ignored: "
                              f"the volume is the directory {volume_directory(state_root, volume)}")
    return {volume: volume_directory(state_root, volume) for volume in declared}


def _same_path_bind(entry: Any) -> bool:
    """A bind mount of an absolute host path at the same path (its read-only flag cannot apply locally)."""
    if isinstance(entry, Mapping):
        source = entry.get("source")
        return (
            entry.get("type") == "bind"
            and isinstance(source, str)
            and source.startswith("/")
            and source == entry.get("target")
        )
    parts = str(entry).split(":")
    return len(parts) > 1 and parts[0].startswith("/") and parts[0] == volume_target(entry)


def _check_dependencies(services: Mapping[str, ServiceConfig], source: str) -> None:
    for service in services.values():
        for dependency in service.depends_on:
            target = services.get(dependency.service)
            if target is None:
                if dependency.required:
                    raise ComposeFileInvalid(
                        f"services.{service.name}.depends_on names {dependency.service!r}, which is not "
                        f"a service in {source}; known services: {', '.join(services)}"
                    )
                continue
            if dependency.condition is DependencyCondition.SERVICE_HEALTHY and target.healthcheck is None:
                raise ComposeFileInvalid(
                    f"service '{service.name}' waits for '{target.name}' to be healthy, but "
                    f"'{target.name}' has no healthcheck; add one or use condition: service_started"
                )
    visiting: set[str] = set()
    done: set[str] = set()

    def visit(name: str, trail: list[str]) -> None:
        if name in done or name not in services:
            return
        if name in visiting:
            cycle = [*trail[trail.index(name) :], name]
            raise ComposeFileInvalid(
                f"depends_on forms a cycle: {' -> '.join(cycle)}; remove one of these dependencies"
            )
        visiting.add(name)
        for dependency in services[name].depends_on:
            visit(dependency.service, [*trail, name])
        visiting.discard(name)
        done.add(name)

    for name in services:
        visit(name, [])


def _read_interpolated(compose_file: Path, interpolator: Interpolator) -> dict[str, Any]:
    try:
        document: dict[str, Any] = interpolator.interpolate_tree(read_compose_yaml(compose_file))
    except ComposeInterpolationError as error:
        raise ComposeInterpolationError(f"{compose_file}: {error}") from error
    return document


def _merged_document(compose_files: Sequence[Path], interpolator: Interpolator) -> dict[str, Any]:
    """The files read, interpolated and merged in order; each merge step validated, naming its files."""
    from ad_arch.launcher.validation import validate_compose_document

    documents = [(str(path), _read_interpolated(path, interpolator)) for path in compose_files]
    for count in range(1, len(documents) + 1):
        # Validating each step blames the first file that breaks the merged result.
        document = merge_compose_documents(documents[:count])
        validate_compose_document(document, describe_compose_files(compose_files[:count]))
    return document


def load_compose(
    paths: ComposePaths = None,
    *,
    project_name: str | None = None,
    environ: Mapping[str, str] | None = None,
) -> LoadedCompose:
    """Read, interpolate, merge, validate and resolve compose files (one path, or several in order)."""
    environ = dict(os.environ if environ is None else environ)
    compose_files = find_compose_files(paths)
    source = describe_compose_files(compose_files)
    project_dir = compose_files[0].parent
    variables = interpolation_variables(project_dir, environ)
    interpolator = Interpolator(variables)
    document = _merged_document(compose_files, interpolator)

    reporter = _Reporter()
    for key, hint in _UNSUPPORTED_TOP_LEVEL.items():
        if key in document:
            raise UnsupportedComposeFeature(
                f"top-level '{key}' in {source} is not supported by the local launcher; {hint}"
            )
    for key in document:
        if key not in _IGNORED_TOP_LEVEL and not key.startswith("x-"):
            reporter.note(
                f"top-level '{key}' is not honoured by the local launcher and is ignored: "
                "services run as local processes on the host"
            )
    raw_services = document.get("services") or {}
    if not raw_services:
        raise ComposeFileInvalid(f"{source} defines no services; add some under 'services:'")
    name = _project_name(compose_files[0], project_name, environ, document.get("name"), source)
    state_root = ProjectStateDir.for_project(project_dir, name, environ).root
    volumes = _named_volumes(document.get("volumes") or {}, state_root, reporter)
    services = {service: _service(service, raw or {}, project_dir, variables, reporter, volumes)
                for service, raw in raw_services.items()}
    _check_dependencies(services, source)
    warnings = [
        f'the "{variable}" variable is not set; defaulting to a blank string'
        for variable in sorted(interpolator.unset_names)
    ] + reporter.warnings()
    project = ComposeProject(
        name=name,
        compose_file=compose_files[0],
        compose_files=compose_files,
        project_dir=project_dir,
        services=services,
    )
    return LoadedCompose(project=project, warnings=warnings)


def active_profiles(requested: Iterable[str], environ: Mapping[str, str] | None = None) -> set[str]:
    """Profiles from --profile flags plus COMPOSE_PROFILES (comma-separated)."""
    environ = os.environ if environ is None else environ
    profiles = {profile for profile in requested if profile}
    profiles |= {part.strip() for part in environ.get("COMPOSE_PROFILES", "").split(",") if part.strip()}
    return profiles


def _profile_enabled(service: ServiceConfig, profiles: set[str]) -> bool:
    return not service.profiles or "*" in profiles or bool(profiles & set(service.profiles))


def select_services(
    project: ComposeProject,
    requested: Sequence[str] = (),
    profiles: set[str] | None = None,
) -> list[str]:
    """The services to run, dependencies first, in a stable (file) order.

    Without ``requested``: every service enabled by the active profiles.
    Named services run whatever their profiles; their dependencies must be
    enabled (as in Compose) unless the dependency is ``required: false``.
    """
    profiles = profiles or set()
    services = project.services
    unknown = [name for name in requested if name not in services]
    if unknown:
        raise ServiceSelectionError(
            f"no service named {', '.join(map(repr, unknown))} in project '{project.name}'; "
            f"known services: {', '.join(services)}"
        )
    explicit = set(requested)
    roots = list(dict.fromkeys(requested)) or [
        name for name, service in services.items() if _profile_enabled(service, profiles)
    ]
    if not roots:
        raise ServiceSelectionError(
            f"no service of project '{project.name}' is enabled: every one has profiles "
            f"({', '.join(sorted({p for s in services.values() for p in s.profiles}))}); "
            "pass --profile NAME or name the services to start"
        )
    selected: set[str] = set()

    def include(name: str) -> None:
        if name in selected:
            return
        selected.add(name)
        for dependency in services[name].depends_on:
            target = services.get(dependency.service)
            enabled = target is not None and (dependency.service in explicit or _profile_enabled(target, profiles))
            if enabled:
                include(dependency.service)
            elif dependency.required:
                assert target is not None
                raise ServiceSelectionError(
                    f"service '{name}' depends on '{target.name}', which is only enabled with profile "
                    f"{' or '.join(target.profiles)}; pass --profile {target.profiles[0]} "
                    f"(or set COMPOSE_PROFILES) or start '{target.name}' by name too"
                )

    for root in roots:
        include(root)

    without_command = [name for name in services if name in selected and not services[name].argv]
    if without_command:
        layered = len(project.compose_files) > 1
        where = f" (merged from {project.source}: a service an override file adds must be complete there)"
        raise UnsupportedComposeFeature(
            f"no command for {', '.join(without_command)}: the local launcher runs commands, "
            "not container images; add 'command:' (and 'entrypoint:' if the image had one)" + (where if layered else "")
        )

    ordered: list[str] = []
    placed: set[str] = set()
    remaining = [name for name in services if name in selected]
    while remaining:
        for name in remaining:
            needed = [d.service for d in services[name].depends_on if d.service in selected]
            if all(dependency in placed for dependency in needed):
                ordered.append(name)
                placed.add(name)
                remaining.remove(name)
                break
        else:
            raise ComposeFileInvalid(f"depends_on forms a cycle among {', '.join(remaining)}; break it")
    return ordered
