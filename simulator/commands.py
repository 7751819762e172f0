"""The simulator's ``ad`` commands, as ``ad_arch.commands`` entry points (see pyproject.toml).

``ad sim`` and ``ad sim-snapshot`` are light :class:`ad_arch.cli.Command` objects: ``ad --help``
imports this module only; MuJoCo (the ``sim`` extra) and, for snapshots, OpenCV (``vision``) are
checked and imported when one of them is the command run.
"""

from __future__ import annotations

import argparse

from ad_arch.cli import Command, add_standard_arguments
from ad_arch.extras import require


def _sim_arguments(parser: argparse.ArgumentParser) -> None:
    require("mujoco", "`ad sim`")
    from simulator.cli import add_sim_arguments, run_sim

    add_standard_arguments(parser, timeout=None, json_flag=False)
    add_sim_arguments(parser)
    parser.set_defaults(handler=run_sim)


def _snapshot_arguments(parser: argparse.ArgumentParser) -> None:
    require("mujoco", "`ad sim-snapshot`")
    require("cv2", "`ad sim-snapshot`")
    from simulator.cli import add_snapshot_arguments, run_snapshot

    add_snapshot_arguments(parser)
    parser.set_defaults(handler=run_snapshot)


SIM = Command("sim", "run the MuJoCo simulator: the robot's sensor and actuator servers", _sim_arguments)
SIM_SNAPSHOT = Command("sim-snapshot", "save a camera frame and a top-down view as PNG (no zenoh)", _snapshot_arguments)
