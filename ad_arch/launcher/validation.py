"""Validation of compose files against the official Compose specification schema.

The schema is not written here: ``compose-spec.json`` beside this module is
``schema/compose-spec.json`` of the compose-spec/compose-spec repository,
shipped as package data with its license (``compose-spec.LICENSE``, Apache
2.0); ``compose-spec.md`` says which version it is and how to upgrade it.
"""

from __future__ import annotations

import functools
import json
import re
from collections import defaultdict
from collections.abc import Iterable, Mapping
from importlib.resources import files
from typing import Any

import jsonschema
from jsonschema.exceptions import ValidationError

from ad_arch.launcher.errors import ComposeFileInvalid

_SCHEMA_FILE = "compose-spec.json"
_MAX_REPORTED_ERRORS = 10


@functools.cache
def compose_schema() -> Mapping[str, Any]:
    text = files("ad_arch.launcher").joinpath(_SCHEMA_FILE).read_text(encoding="utf-8")
    schema: Mapping[str, Any] = json.loads(text)
    return schema


def compose_schema_source() -> str:
    """Where the schema in use comes from, for messages and ``--version`` output."""
    return f"the Compose specification's schema, {_SCHEMA_FILE} shipped with ad_arch.launcher (see compose-spec.md)"


@functools.cache
def _validator() -> jsonschema.protocols.Validator:
    schema = compose_schema()
    validator_class = jsonschema.validators.validator_for(schema)
    return validator_class(schema)


def _path_text(path: Iterable[Any]) -> str:
    text = ""
    for part in path:
        text += f"[{part}]" if isinstance(part, int) else (f".{part}" if text else str(part))
    return text or "(top level)"


def _resolve_local_ref(schema: Mapping[str, Any]) -> Mapping[str, Any]:
    reference = schema.get("$ref")
    if not isinstance(reference, str) or not reference.startswith("#/"):
        return schema
    target: Any = compose_schema()
    for part in reference[2:].split("/"):
        target = target[part]
    return _resolve_local_ref(target)


def _declared_keys(schema: Mapping[str, Any]) -> tuple[set[str], list[re.Pattern[str]]]:
    """Keys an object schema declares, including through allOf and local $ref."""
    schema = _resolve_local_ref(schema)
    names = set(schema.get("properties", {}))
    patterns = [re.compile(pattern) for pattern in schema.get("patternProperties", {})]
    for sub_schema in schema.get("allOf", []):
        sub_names, sub_patterns = _declared_keys(sub_schema)
        names |= sub_names
        patterns += sub_patterns
    return names, patterns


def _unexpected_keys(error: ValidationError) -> list[str]:
    if not isinstance(error.instance, dict) or not isinstance(error.schema, Mapping):
        return []
    names, patterns = _declared_keys(error.schema)
    return [
        str(key)
        for key in error.instance
        if key not in names and not any(pattern.search(str(key)) for pattern in patterns)
    ]


def _branch_errors(error: ValidationError) -> list[ValidationError]:
    """For a oneOf/anyOf failure, the errors of the alternative the author most likely meant."""
    branches: dict[Any, list[ValidationError]] = defaultdict(list)
    for sub_error in error.context or []:
        branches[sub_error.relative_schema_path[0]].append(sub_error)

    def wrong_type(errors: list[ValidationError]) -> bool:
        return any(e.validator == "type" and not e.relative_path for e in errors)

    plausible = [errors for errors in branches.values() if not wrong_type(errors)]
    if not plausible:
        return []
    return min(plausible, key=len)


def _messages(error: ValidationError) -> list[tuple[tuple[Any, ...], str]]:
    path = tuple(error.absolute_path)
    if error.validator in ("oneOf", "anyOf"):
        branch = _branch_errors(error)
        if branch:
            return [message for sub_error in branch for message in _messages(sub_error)]
        expected = sorted(
            {str(sub_error.validator_value) for sub_error in error.context or [] if sub_error.validator == "type"}
        )
        return [(path, f"{error.instance!r} is not of type {' or '.join(expected)}")]
    if error.validator in ("additionalProperties", "unevaluatedProperties"):
        keys = _unexpected_keys(error)
        if not keys:
            # Declared keys count as "unevaluated" when a sibling's value is
            # invalid; that sibling's own error is the one to report.
            return []
        listed = ", ".join(repr(key) for key in keys)
        plural = "s" if len(keys) > 1 else ""
        return [(path, f"unknown key{plural} {listed} (not in the Compose specification)")]
    return [(path, error.message)]


def schema_errors(document: Any) -> list[str]:
    """Each violation of the Compose specification, as 'path: message'."""
    errors = list(_validator().iter_errors(document))
    found: dict[tuple[Any, ...], list[str]] = defaultdict(list)
    for error in errors:
        for path, message in _messages(error):
            if message not in found[path]:
                found[path].append(message)
    if errors and not found:
        for error in errors:
            found[tuple(error.absolute_path)].append(error.message)
    return [
        f"{_path_text(path)}: {message}"
        for path in sorted(found, key=lambda p: [str(part) for part in p])
        for message in found[path]
    ]


def validate_compose_document(document: Any, source: str) -> None:
    """Raise ComposeFileInvalid naming each offending path if ``document`` breaks the spec."""
    messages = schema_errors(document)
    if not messages:
        return
    shown = messages[:_MAX_REPORTED_ERRORS]
    more = len(messages) - len(shown)
    listing = "\n".join(f"  - {message}" for message in shown)
    if more:
        listing += f"\n  ... and {more} more"
    raise ComposeFileInvalid(
        f"{source} does not follow the Compose specification:\n{listing}\n"
        "Fix these entries (see https://github.com/compose-spec/compose-spec/blob/main/spec.md)."
    )
