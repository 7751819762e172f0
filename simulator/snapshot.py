"""Pictures of the simulator for the documentation: a camera frame and top-down views, as PNG.

Runs SimWorld in this process (no zenoh). File names:

    camera_<start>.png           the robot's camera at that start of visual_target
    camera_<world>_<start>.png   the same in another world
    topdown_<world>.png          the world from above, the robot at that start
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ad_arch.errors import ConfigError
from ad_arch.extras import require
from simulator.world import SimConfig, SimWorld
from simulator.worlds import WORLDS

if TYPE_CHECKING:
    import cv2
else:  # OpenCV (the vision extra) writes the PNG files
    cv2 = require("cv2", "the simulator's snapshots (`ad sim-snapshot`)")

DEFAULT_WORLD = "visual_target"


def camera_file_name(world: str, start: str) -> str:
    return f"camera_{start}.png" if world == DEFAULT_WORLD else f"camera_{world}_{start}.png"


def write_png(path: Path, rgb: np.ndarray) -> Path:
    # OpenCV writes BGR.
    if not cv2.imwrite(str(path), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR)):
        raise ConfigError(f"could not write {path}; check that the directory is writable")
    return path


def save_snapshots(
    world: str,
    start: str | None,
    seed: int,
    out_dir: Path,
    *,
    camera_size: tuple[int, int] = (320, 240),
    topdown_size: int = 480,
    all_worlds: bool = False,
) -> list[Path]:
    """Camera frame and top-down view of ``world`` at ``start``; with ``all_worlds``, a top-down
    view of every other world too (at its default start). Returns the files written."""
    out_dir.mkdir(parents=True, exist_ok=True)
    written: list[Path] = []
    try:
        config = SimConfig(world=world, start=start, seed=seed,
                           camera_width=camera_size[0], camera_height=camera_size[1])
    except ValueError as exc:
        raise ConfigError(str(exc)) from None
    with SimWorld(config) as sim:
        written.append(write_png(out_dir / camera_file_name(world, sim.start), sim.render_camera()))
        written.append(write_png(out_dir / f"topdown_{world}.png", sim.render_topdown(topdown_size)))
    if all_worlds:
        for other in WORLDS:
            if other == world:
                continue
            with SimWorld(SimConfig(world=other, seed=seed)) as sim:
                written.append(write_png(out_dir / f"topdown_{other}.png", sim.render_topdown(topdown_size)))
    return written
