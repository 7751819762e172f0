"""python -m ad_arch.launcher up|down|ps|logs: the compose launcher without the ad CLI."""

from __future__ import annotations

import argparse
import os
import sys

from ad_arch.errors import ADError
from ad_arch.launcher.commands import add_arguments


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m ad_arch.launcher", description=__doc__)
    subparsers = parser.add_subparsers(dest="command", required=True)
    add_arguments(subparsers)
    args = parser.parse_args(argv)
    try:
        return int(args.handler(args))
    except ADError as error:
        print(f"error: {error}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        return 130
    except BrokenPipeError:
        # The reader went away (`ad ps | head`); nothing left to say to it.
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 1


if __name__ == "__main__":
    sys.exit(main())
