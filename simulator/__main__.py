"""``python -m simulator [sim flags] [zenoh flags]`` runs the simulator as ``ad sim`` does;
``python -m simulator snapshot [flags]`` is ``ad sim-snapshot``."""

from __future__ import annotations

import argparse
import logging
import sys
from collections.abc import Sequence

from ad_arch.errors import ADError
from ad_arch.zenoh_config import add_zenoh_arguments
from simulator.cli import add_sim_arguments, add_snapshot_arguments, run_sim, run_snapshot


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv[:1] == ["snapshot"]:
        parser = argparse.ArgumentParser(prog="python -m simulator snapshot",
                                         description="save a camera frame and top-down views as PNG")
        add_snapshot_arguments(parser)
        handler, argv = run_snapshot, argv[1:]
    else:
        parser = argparse.ArgumentParser(prog="python -m simulator",
                                         description="the MuJoCo simulator as the robot's sensor and actuator servers")
        add_sim_arguments(parser)
        add_zenoh_arguments(parser)
        handler = run_sim
    parser.add_argument("-v", "--verbose", action="store_true", help="debug logging")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.DEBUG if args.verbose else logging.INFO,
                        format="%(asctime)s %(name)s %(levelname)s %(message)s")
    try:
        return handler(args)
    except ADError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
