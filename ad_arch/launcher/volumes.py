"""Named volumes on the local launcher: a directory of the project's for each one.

Docker keeps a named volume (``memory:/var/lib/ad_arch/memory``, declared under the top-level
``volumes:``) apart from any container, so ``docker compose down`` keeps what it holds. The local
launcher keeps it as a directory, ``volumes/<name>`` in the project's state directory
(``.ad/<project>/`` beside the first compose file, or ``$AD_STATE_DIR/<project>/``), which
``ad down`` keeps too. A local process has no mount namespace in which the directory could appear
at the mount's target, so the launcher names the directory instead of the target wherever the
service's command, environment or healthcheck names the target path (or a path below it).
"""

from __future__ import annotations

import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ad_arch.errors import ComposeFileInvalid

VOLUMES_DIR_NAME = "volumes"


@dataclass(frozen=True)
class VolumeMount:
    """A named volume mounted in a service: which volume, at which path."""

    volume: str
    target: str


def volume_directory(state_root: Path, volume: str) -> Path:
    """Where the local launcher keeps named volume ``volume`` of the project whose state is ``state_root``."""
    return state_root / VOLUMES_DIR_NAME / volume


def named_volume_mount(entry: Any, declared: Mapping[str, Any], where: str) -> VolumeMount | None:
    """The named volume an entry of a service's ``volumes:`` mounts, or None for a bind or anonymous volume."""
    if isinstance(entry, Mapping):
        if entry.get("type") != "volume" or not entry.get("source"):
            return None
        source, target = str(entry["source"]), str(entry.get("target", ""))
    else:
        parts = str(entry).split(":")
        if len(parts) < 2 or parts[0].startswith(("/", ".", "~")):
            return None
        source, target = parts[0], parts[1]
    if source not in declared:
        raise ComposeFileInvalid(
            f"{where}: volume {source!r} is not declared; add it under the top-level 'volumes:' "
            f"(declared: {', '.join(declared) or 'none'}), or write a path ('./{source}') for a bind mount"
        )
    if not target.startswith("/"):
        raise ComposeFileInvalid(f"{where}: the mount path {target!r} of volume {source!r} must be absolute, "
                                 "e.g. /var/lib/ad_arch/memory")
    return VolumeMount(source, target.rstrip("/") or "/")


def translated(text: str, mounts: Sequence[tuple[str, Path]]) -> str:
    """``text`` with each mount target that it names as a path replaced by that volume's directory.

    A target counts where it is a whole path or the start of one (``/data``, ``/data/x``,
    ``--dir=/data``), not inside a longer name (``/database``)."""
    for target, directory in mounts:
        replacement = str(directory).replace("\\", "\\\\")  # taken literally by re.sub
        text = re.sub(rf"(?<![\w./-]){re.escape(target)}(?=/|$|[\s:,;=])", replacement, text)
    return text
