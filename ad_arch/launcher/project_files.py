"""The compose files that ship with the package, and ``ad init``, which writes them out.

A checkout has ``compose.yaml`` and ``compose.secure.yaml`` at its top; an installed package has
the same files as package data (``ad_arch/launcher/project/``, links to the checkout's in the
source tree), so ``ad init [DIR]`` gives any directory the whole system to ``ad up``.
"""

from __future__ import annotations

import argparse
import json
from importlib.resources import files
from pathlib import Path

from ad_arch.errors import ProjectFilesExist

PROJECT_FILES = ("compose.yaml", "compose.secure.yaml")


def packaged_file(name: str) -> str:
    """The text of one of the package's project files."""
    return files("ad_arch.launcher").joinpath("project", name).read_text(encoding="utf-8")


def write_project_files(directory: Path, *, force: bool = False) -> list[Path]:
    """Write the package's compose files into ``directory`` (made if missing); the paths written.

    Refuses, writing nothing, when one of them exists, unless ``force``."""
    targets = [directory / name for name in PROJECT_FILES]
    existing = [path for path in targets if path.exists()]
    if existing and not force:
        raise ProjectFilesExist(
            f"{', '.join(str(p) for p in existing)} already exist{'s' if len(existing) == 1 else ''}; "
            "`ad init --force` overwrites them with the installed package's, or choose another directory"
        )
    directory.mkdir(parents=True, exist_ok=True)
    for path in targets:
        path.write_text(packaged_file(path.name), encoding="utf-8")
    return targets


def add_init_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("directory", nargs="?", type=Path, default=Path("."),
                        help="where to write them (default: this directory)")
    parser.add_argument("--force", action="store_true", help="overwrite files of the same names")
    parser.add_argument("--json", action="store_true", help="machine-readable output: the files written")
    parser.set_defaults(handler=init_command)


def init_command(args: argparse.Namespace) -> int:
    written = write_project_files(args.directory, force=args.force)
    if args.json:
        print(json.dumps({"written": [str(path) for path in written]}))
        return 0
    for path in written:
        print(f"wrote {path}")
    where = "" if args.directory == Path(".") else f"cd {args.directory} && "
    print(f"next: {where}ad up -d   (or docker compose up, once the image is built from a checkout)")
    return 0
