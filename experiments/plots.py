"""The frame every figure of the papers shares: a matplotlib figure of a given size in pixels,
drawn on the Agg backend (no display), written as PNG.

    figure = new_figure(1000, 620)
    axes = figure.add_subplot()
    axes.plot(steps, angles, label="cycle 1")
    save(figure, Path("docs/img/fig13_orientation.png"))

matplotlib is the ``figures`` extra; without it :func:`new_figure` raises MissingExtra naming it.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import TYPE_CHECKING

from ad_arch.errors import ConfigError
from ad_arch.extras import require

if TYPE_CHECKING:
    from matplotlib.figure import Figure

DPI = 100
"""Pixels per inch: a figure's size in pixels is its size in inches times this."""

GREY = "0.5"
"""Reference marks (the image centre, the zero line, the goal circle)."""


def new_figure(width: int, height: int) -> Figure:
    """A blank figure of ``width`` x ``height`` pixels on its own Agg canvas, laid out so that
    titles, labels and legends do not overlap."""
    if width < 100 or height < 100:
        raise ValueError(f"size: {width}x{height} is too small for a plot; use at least 100x100 pixels")
    require("matplotlib", "ad figures")
    # Figure and canvas are used directly rather than through pyplot: no global state, no display.
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    figure = Figure(figsize=(width / DPI, height / DPI), dpi=DPI, layout="constrained")
    FigureCanvasAgg(figure)
    return figure


def save(figure: Figure, path: str | Path) -> Path:
    """Write the figure as a PNG of its pixel size (creating the folder) and return the path."""
    target = Path(path)
    if target.suffix.lower() != ".png":
        raise ValueError(f"path: {target} must end in .png")
    target.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(target, dpi=DPI, format="png")
    return target


def writable_folder(folder: Path, option: str = "--out") -> Path:
    """``folder``, made if need be, checked before the work whose figures go there."""
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ConfigError(f"{option} {folder}: cannot make that folder ({exc.strerror}); "
                          "give one you can write to") from None
    if not os.access(folder, os.W_OK):
        raise ConfigError(f"{option} {folder}: that folder is not writable; give one you can write to")
    return folder


def writable_png(path: Path, option: str = "--out") -> Path:
    """``path`` for a figure, checked before the work that draws it: a PNG in a writable folder."""
    if path.suffix.lower() != ".png":
        raise ConfigError(f"{option} {path}: figures are written as PNG; give a path ending in .png")
    writable_folder(path.parent, option)
    return path
