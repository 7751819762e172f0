"""``python -m ad_arch.recording record|replay|info|foxglove ...``: the commands without the ``ad`` program."""

from __future__ import annotations

import argparse
import sys

from ..errors import ADError
from .cli import FOXGLOVE, INFO, RECORD, REPLAY


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m ad_arch.recording")
    sub = parser.add_subparsers(dest="command", required=True)
    for command in (RECORD, REPLAY, INFO, FOXGLOVE):
        command.add_arguments(sub.add_parser(command.name, help=command.help))
    args = parser.parse_args(argv)
    try:
        return int(args.handler(args))
    except ADError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
