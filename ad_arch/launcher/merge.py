"""Layering compose files, as ``docker compose -f compose.yaml -f override.yaml`` does.

Each file is read and interpolated on its own; ``merge_compose_documents``
then folds them in order, a later file's value over the earlier ones', by the
Compose specification's merge rules (its "Merge" section, as compose-go, the
engine of ``docker compose``, applies them):

- Mappings merge by key, recursively: the top level (``services`` by service
  name, ``x-*`` extensions, ``name``), and within a service ``healthcheck``,
  ``deploy``, ``depends_on`` in mapping form, ... A key in one file only is
  kept as written.
- Scalars are replaced by the later file; a later ``null`` leaves the earlier
  value in place.
- ``command``, ``entrypoint`` and ``healthcheck.test`` are replaced whole.
- ``environment`` (and ``labels``, ``annotations``, ``sysctls``) merges by
  variable name, whether either file writes it as a ``KEY=value`` list or as a
  mapping; the later value wins, and the result is a mapping.
- ``depends_on`` merges by service name; a list entry counts as
  ``condition: service_started``.
- ``volumes`` merge by mount target (the short syntax's second field, the long
  syntax's ``target``): a later mount on the same target replaces the earlier
  one in place, others are added.
- ``env_file`` merges by path (a later entry for the same file replaces it).
- Any other sequence (``profiles``, ``dns``, ...) is appended to, leaving out
  entries already present.
- The same key written as a mapping in one file and a sequence or scalar in the
  other, outside the forms above, is an error naming both files.

The result is validated and resolved as a single file would be. The
specification's ``!reset`` and ``!override`` YAML tags are not supported: the
YAML reader rejects them, naming the file and line.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from typing import Any

from ad_arch.errors import ComposeFileInvalid

# (where, earlier value, later value, earlier files, later file) -> merged value
_Merger = Callable[[str, Any, Any, str, str], Any]


def merge_compose_documents(documents: Sequence[tuple[str, Mapping[str, Any]]]) -> dict[str, Any]:
    """Fold ``(file name, document)`` pairs in order into one document; the inputs are not changed."""
    if not documents:
        raise ValueError("merge_compose_documents needs at least one document")
    first_name, merged_document = documents[0]
    merged = dict(merged_document)
    names = first_name
    for name, document in documents[1:]:
        merged = _merge_top_level(merged, document, names, name)
        names = f"{names} + {name}"
    return merged


def _merge_top_level(
    earlier: Mapping[str, Any], later: Mapping[str, Any], earlier_files: str, later_file: str
) -> dict[str, Any]:
    merged = dict(earlier)
    for key, value in later.items():
        if key not in merged:
            merged[key] = value
        elif key == "services":
            merged[key] = _merge_services(merged[key], value, earlier_files, later_file)
        else:
            merged[key] = merge_values(key, merged[key], value, earlier_files, later_file)
    return merged


def _merge_services(earlier: Any, later: Any, earlier_files: str, later_file: str) -> Any:
    if not (isinstance(earlier, Mapping) and isinstance(later, Mapping)):
        return merge_values("services", earlier, later, earlier_files, later_file)
    merged = dict(earlier)
    for name, service in later.items():
        if isinstance(merged.get(name), Mapping) and isinstance(service, Mapping):
            merged[name] = merge_service(f"services.{name}", merged[name], service, earlier_files, later_file)
        else:
            merged[name] = merge_values(f"services.{name}", merged.get(name), service, earlier_files, later_file)
    return merged


def merge_service(
    where: str, earlier: Mapping[str, Any], later: Mapping[str, Any], earlier_files: str = "", later_file: str = ""
) -> dict[str, Any]:
    """One service's definition in a later file laid over an earlier one."""
    merged = dict(earlier)
    for key, value in later.items():
        if merged.get(key) is None or value is None:
            merged[key] = merge_values(f"{where}.{key}", merged.get(key), value, earlier_files, later_file)
            continue
        merger = _SERVICE_KEY_MERGERS.get(key, merge_values)
        merged[key] = merger(f"{where}.{key}", merged[key], value, earlier_files, later_file)
    return merged


def merge_values(where: str, earlier: Any, later: Any, earlier_files: str = "", later_file: str = "") -> Any:
    """The generic rule: mappings merge by key, sequences are appended to, scalars are replaced."""
    if later is None:
        return earlier
    if earlier is None:
        return later
    _require_same_form(where, earlier, later, earlier_files, later_file)
    if isinstance(later, Mapping):
        merged = dict(earlier)
        for key, value in later.items():
            merged[key] = (
                merge_values(f"{where}.{key}", merged[key], value, earlier_files, later_file)
                if key in merged
                else value
            )
        return merged
    if isinstance(later, list):
        return [*earlier, *(item for item in later if item not in earlier)]
    return later


def _replace(where: str, earlier: Any, later: Any, earlier_files: str, later_file: str) -> Any:
    return later


def _key_values(value: Any) -> dict[str, Any] | None:
    """``environment``-like values as a mapping: ``KEY=value`` -> value, a bare ``KEY`` -> None."""
    if isinstance(value, Mapping):
        return dict(value)
    if isinstance(value, list):
        pairs: dict[str, Any] = {}
        for item in value:
            key, separator, text = str(item).partition("=")
            pairs[key] = text if separator else None
        return pairs
    return None


def _merge_by_name(where: str, earlier: Any, later: Any, earlier_files: str, later_file: str) -> Any:
    earlier_pairs, later_pairs = _key_values(earlier), _key_values(later)
    if earlier_pairs is None or later_pairs is None:
        return merge_values(where, earlier, later, earlier_files, later_file)
    return {**earlier_pairs, **later_pairs}


def _dependencies(value: Any) -> Any:
    if isinstance(value, list):
        return {str(name): {"condition": "service_started"} for name in value}
    return value


def _merge_depends_on(where: str, earlier: Any, later: Any, earlier_files: str, later_file: str) -> Any:
    return merge_values(where, _dependencies(earlier), _dependencies(later), earlier_files, later_file)


def volume_target(entry: Any) -> str:
    """Where a service volume is mounted: ``SOURCE:TARGET[:MODE]``, a bare ``TARGET``, or ``target:``."""
    if isinstance(entry, Mapping):
        return str(entry.get("target", ""))
    parts = str(entry).split(":")
    return parts[1] if len(parts) > 1 else parts[0]


def _env_file_path(entry: Any) -> str:
    return str(entry.get("path", "")) if isinstance(entry, Mapping) else str(entry)


def _merge_unique(key_of: Callable[[Any], str]) -> _Merger:
    """A sequence merge where entries with the same key are one entry: the later replaces it in place."""

    def merge(where: str, earlier: Any, later: Any, earlier_files: str, later_file: str) -> Any:
        earlier_items = [earlier] if isinstance(earlier, str) else earlier
        later_items = [later] if isinstance(later, str) else later
        if not (isinstance(earlier_items, list) and isinstance(later_items, list)):
            return merge_values(where, earlier, later, earlier_files, later_file)
        merged: list[Any] = []
        index_of: dict[str, int] = {}
        for entry in [*earlier_items, *later_items]:
            key = key_of(entry)
            if key in index_of:
                merged[index_of[key]] = entry
            else:
                index_of[key] = len(merged)
                merged.append(entry)
        return merged

    return merge


def _merge_healthcheck(where: str, earlier: Any, later: Any, earlier_files: str, later_file: str) -> Any:
    """Merged by key like any mapping, except that a later ``test`` replaces the earlier one."""
    if not (isinstance(earlier, Mapping) and isinstance(later, Mapping)):
        return merge_values(where, earlier, later, earlier_files, later_file)
    merged = dict(earlier)
    for key, value in later.items():
        if key == "test" and value is not None:
            merged[key] = value
        else:
            merged[key] = merge_values(f"{where}.{key}", merged.get(key), value, earlier_files, later_file)
    return merged


def _merge_build(where: str, earlier: Any, later: Any, earlier_files: str, later_file: str) -> Any:
    def as_mapping(value: Any) -> Any:
        return {"context": value} if isinstance(value, str) else value

    return merge_values(where, as_mapping(earlier), as_mapping(later), earlier_files, later_file)


_SERVICE_KEY_MERGERS: dict[str, _Merger] = {
    "command": _replace,
    "entrypoint": _replace,
    "healthcheck": _merge_healthcheck,
    "environment": _merge_by_name,
    "labels": _merge_by_name,
    "annotations": _merge_by_name,
    "sysctls": _merge_by_name,
    "depends_on": _merge_depends_on,
    "volumes": _merge_unique(volume_target),
    "env_file": _merge_unique(_env_file_path),
    "build": _merge_build,
}


def _form(value: Any) -> str:
    if isinstance(value, Mapping):
        return "mapping"
    if isinstance(value, list):
        return "list"
    return f"single value ({value!r})"


def _require_same_form(where: str, earlier: Any, later: Any, earlier_files: str, later_file: str) -> None:
    earlier_form, later_form = _form(earlier), _form(later)
    containers = ("mapping", "list")
    if earlier_form != later_form and (earlier_form in containers or later_form in containers):
        raise ComposeFileInvalid(
            f"{where} is a {earlier_form} in {earlier_files or 'the earlier file'} but a {later_form} in "
            f"{later_file or 'the later file'}, so the files cannot be merged; write it in the same form in both"
        )
