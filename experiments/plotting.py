"""Line, scatter and bar plots written as PNG with OpenCV, for the project's figures.

    fig = Figure("Trials to convergence", "learning rate", "trials")
    fig.line(rates, trials, label="5 skills", marker="circle")
    fig.save("out/fig11.png")

A :class:`Figure` is one set of axes on its own canvas; a :class:`FigureGrid` lays several
:class:`Axes` out in rows and columns (``grid.axes(0, 1, ...)``). Each axis is linear or
logarithmic, gets ticks at round numbers with numeric labels, and a legend lists the labelled
series. Colours come from a palette of distinct hues in series order unless given as an
``(r, g, b)`` triple. Text uses OpenCV's Hershey fonts, which draw ASCII only.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from enum import Enum
from pathlib import Path
from typing import Literal

import cv2
import numpy as np
import numpy.typing as npt

Scale = Literal["linear", "log"]
MarkerName = Literal["circle", "square", "triangle", "diamond", "cross", "x", "star"]
RGB = tuple[int, int, int]

# Tableau-10 hues: distinct for up to ten series, readable on white.
PALETTE: tuple[RGB, ...] = (
    (31, 119, 180),
    (255, 127, 14),
    (44, 160, 44),
    (214, 39, 40),
    (148, 103, 189),
    (140, 86, 75),
    (227, 119, 194),
    (127, 127, 127),
    (188, 189, 34),
    (23, 190, 207),
)
_MARKERS: tuple[MarkerName, ...] = ("circle", "square", "triangle", "diamond", "cross", "x", "star")
_CV_MARKERS: dict[MarkerName, int] = {
    "square": cv2.MARKER_SQUARE,
    "triangle": cv2.MARKER_TRIANGLE_UP,
    "diamond": cv2.MARKER_DIAMOND,
    "cross": cv2.MARKER_CROSS,
    "x": cv2.MARKER_TILTED_CROSS,
    "star": cv2.MARKER_STAR,
}
_FONT = cv2.FONT_HERSHEY_SIMPLEX
_BLACK = (0, 0, 0)
_GRID = (225, 225, 225)
_WHITE = (255, 255, 255)


class _Kind(Enum):
    LINE = "line"
    SCATTER = "scatter"
    BAR = "bar"


@dataclass(frozen=True, eq=False)
class _Series:
    kind: _Kind
    xs: npt.NDArray[np.float64]
    ys: npt.NDArray[np.float64]
    label: str | None
    color_bgr: tuple[int, int, int]
    marker: MarkerName | None
    thickness: int
    marker_size: int
    bar_width: float


def _bgr(color: RGB) -> tuple[int, int, int]:
    if len(color) != 3 or any(not (0 <= int(c) <= 255) for c in color):
        raise ValueError(f"color: expected an (r, g, b) triple of 0-255 integers, got {color!r}")
    return int(color[2]), int(color[1]), int(color[0])


def _finite_pair(
    xs: npt.ArrayLike, ys: npt.ArrayLike, label: str | None
) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
    name = f"series {label!r}" if label else "series"
    x = np.asarray(xs, dtype=np.float64).ravel()
    y = np.asarray(ys, dtype=np.float64).ravel()
    if x.shape != y.shape:
        raise ValueError(f"{name}: xs has {x.size} values but ys has {y.size}; pass one y per x")
    if x.size == 0:
        raise ValueError(f"{name}: is empty; pass at least one point")
    if not (np.all(np.isfinite(x)) and np.all(np.isfinite(y))):
        raise ValueError(f"{name}: contains NaN or infinity; drop those points before plotting")
    return x, y


def _nice_step(span: float, target_ticks: int) -> float:
    raw = span / max(target_ticks, 1)
    magnitude = 10.0 ** math.floor(math.log10(raw))
    for factor in (1.0, 2.0, 2.5, 5.0, 10.0):
        if raw <= factor * magnitude:
            return factor * magnitude
    return 10.0 * magnitude


def _linear_ticks(low: float, high: float, target_ticks: int) -> list[float]:
    step = _nice_step(high - low, target_ticks)
    first = math.ceil(low / step - 1e-9) * step
    ticks: list[float] = []
    value = first
    while value <= high + step * 1e-9:
        ticks.append(0.0 if abs(value) < step * 1e-9 else value)
        value += step
    return ticks


def _log_ticks(low: float, high: float) -> list[float]:
    first, last = math.floor(math.log10(low)), math.ceil(math.log10(high))
    multiples = (1.0,) if last - first > 2 else (1.0, 2.0, 5.0)
    ticks = [m * 10.0**e for e in range(first, last + 1) for m in multiples]
    return [t for t in ticks if low * (1 - 1e-9) <= t <= high * (1 + 1e-9)]


def _format_tick(value: float, step: float | None) -> str:
    if value == 0.0:
        return "0"
    if abs(value) >= 1e5 or abs(value) < 1e-3:
        return f"{value:.0e}".replace("e+0", "e").replace("e-0", "e-")
    if step is None:
        return f"{value:g}"
    decimals = max(0, -math.floor(math.log10(step) + 1e-9))
    if step * 10**decimals % 1 > 1e-6:
        decimals += 1
    return f"{value:.{decimals}f}"


class Axes:
    """One plot: series, axis scales and limits, ticks, labels, title and legend.

    Args:
        title, xlabel, ylabel: texts around the plot.
        xscale, yscale: ``"linear"`` or ``"log"``.
        xlim, ylim: fixed (low, high) limits; by default the data range plus a margin.
        legend: draw a legend for the labelled series.
    """

    def __init__(
        self,
        title: str = "",
        xlabel: str = "",
        ylabel: str = "",
        xscale: Scale = "linear",
        yscale: Scale = "linear",
        xlim: tuple[float, float] | None = None,
        ylim: tuple[float, float] | None = None,
        legend: bool = True,
    ) -> None:
        for name, scale in (("xscale", xscale), ("yscale", yscale)):
            if scale not in ("linear", "log"):
                raise ValueError(f"{name}: must be 'linear' or 'log', got {scale!r}")
        for name, limits, scale in (("xlim", xlim, xscale), ("ylim", ylim, yscale)):
            if limits is not None:
                low, high = limits
                if not (math.isfinite(low) and math.isfinite(high) and low < high):
                    raise ValueError(f"{name}: needs finite low < high, got {limits}")
                if scale == "log" and low <= 0.0:
                    raise ValueError(f"{name}: a log axis needs positive limits, got {limits}")
        self.title, self.xlabel, self.ylabel = title, xlabel, ylabel
        self.xscale: Scale = xscale
        self.yscale: Scale = yscale
        self.xlim, self.ylim = xlim, ylim
        self.legend = legend
        self._series: list[_Series] = []
        self._xticks: tuple[tuple[float, str], ...] | None = None

    # ---- adding data ------------------------------------------------------------------------

    def _next_color(self, color: RGB | None) -> tuple[int, int, int]:
        return _bgr(color if color is not None else PALETTE[len(self._series) % len(PALETTE)])

    def _check_scale(self, x: npt.NDArray[np.float64], y: npt.NDArray[np.float64], label: str | None) -> None:
        name = f"series {label!r}" if label else "series"
        if self.xscale == "log" and np.any(x <= 0.0):
            raise ValueError(f"{name}: the x axis is logarithmic but some x values are <= 0")
        if self.yscale == "log" and np.any(y <= 0.0):
            raise ValueError(f"{name}: the y axis is logarithmic but some y values are <= 0")

    def line(
        self,
        xs: npt.ArrayLike,
        ys: npt.ArrayLike,
        label: str | None = None,
        color: RGB | None = None,
        marker: MarkerName | None = None,
        thickness: int = 2,
    ) -> Axes:
        """A polyline through the points in the given order, optionally with markers."""
        x, y = _finite_pair(xs, ys, label)
        self._check_scale(x, y, label)
        if marker is not None and marker not in _MARKERS:
            raise ValueError(f"marker: must be one of {', '.join(_MARKERS)}, got {marker!r}")
        self._series.append(_Series(_Kind.LINE, x, y, label, self._next_color(color), marker, thickness, 7, 0.0))
        return self

    def scatter(
        self,
        xs: npt.ArrayLike,
        ys: npt.ArrayLike,
        label: str | None = None,
        color: RGB | None = None,
        marker: MarkerName = "circle",
        size: int = 7,
    ) -> Axes:
        """Unconnected markers at the points."""
        x, y = _finite_pair(xs, ys, label)
        self._check_scale(x, y, label)
        if marker not in _MARKERS:
            raise ValueError(f"marker: must be one of {', '.join(_MARKERS)}, got {marker!r}")
        self._series.append(_Series(_Kind.SCATTER, x, y, label, self._next_color(color), marker, 1, size, 0.0))
        return self

    def bar(
        self,
        xs: npt.ArrayLike,
        heights: npt.ArrayLike,
        label: str | None = None,
        color: RGB | None = None,
        width: float = 0.8,
    ) -> Axes:
        """Bars from 0 to each height, centred on the x values (offset x for grouped bars)."""
        x, y = _finite_pair(xs, heights, label)
        if self.yscale == "log" or self.xscale == "log":
            raise ValueError("bar: bars start at 0 and need linear axes; use line or scatter on log axes")
        if not (math.isfinite(width) and width > 0.0):
            raise ValueError(f"width: must be a positive number, got {width}")
        self._series.append(_Series(_Kind.BAR, x, y, label, self._next_color(color), None, 1, 0, width))
        return self

    def set_xticks(self, positions: Sequence[float], labels: Sequence[str]) -> Axes:
        """Fixed x ticks with text labels (e.g. category names under bars)."""
        if len(positions) != len(labels):
            raise ValueError(f"labels: {len(labels)} labels for {len(positions)} positions; give one label per tick")
        self._xticks = tuple(zip((float(p) for p in positions), labels, strict=True))
        return self

    # ---- rendering --------------------------------------------------------------------------

    def _limits(self, axis: Literal["x", "y"]) -> tuple[float, float]:
        fixed = self.xlim if axis == "x" else self.ylim
        scale = self.xscale if axis == "x" else self.yscale
        if fixed is not None:
            return fixed
        values: list[npt.NDArray[np.float64]] = []
        for series in self._series:
            data = series.xs if axis == "x" else series.ys
            values.append(data)
            if series.kind is _Kind.BAR and axis == "x":
                values.append(np.array([data.min() - series.bar_width / 2, data.max() + series.bar_width / 2]))
            if series.kind is _Kind.BAR and axis == "y":
                values.append(np.zeros(1))
        if not values:
            return (1.0, 10.0) if scale == "log" else (0.0, 1.0)
        low, high = float(min(v.min() for v in values)), float(max(v.max() for v in values))
        if scale == "log":
            low_exp, high_exp = math.log10(low), math.log10(high)
            pad = 0.05 * (high_exp - low_exp) if high_exp > low_exp else 0.5
            return 10.0 ** (low_exp - pad), 10.0 ** (high_exp + pad)
        if high == low:
            pad = abs(low) * 0.1 if low != 0.0 else 1.0
            return low - pad, high + pad
        pad = 0.05 * (high - low)
        has_bars = any(s.kind is _Kind.BAR for s in self._series)
        bottom = low if (axis == "y" and has_bars and low == 0.0) else low - pad
        return bottom, high + pad

    def render(self, canvas: npt.NDArray[np.uint8], left: int, top: int, width: int, height: int) -> None:
        """Draw the axes into the rectangle (left, top, width, height) of a BGR canvas."""
        font = max(0.35, min(width, height) / 1100.0)
        text_h = cv2.getTextSize("0", _FONT, font, 1)[0][1]
        x_low, x_high = self._limits("x")
        y_low, y_high = self._limits("y")
        y_ticks, y_labels = _ticks(y_low, y_high, self.yscale, 6)
        if self._xticks is not None:
            x_ticks, x_labels = [p for p, _ in self._xticks], [s for _, s in self._xticks]
        else:
            x_ticks, x_labels = _ticks(x_low, x_high, self.xscale, 8)

        widest = max((cv2.getTextSize(s, _FONT, font, 1)[0][0] for s in y_labels), default=0)
        margin_left = widest + int(text_h * (3.5 if self.ylabel else 1.5))
        margin_top = int(text_h * 3.2) if self.title else int(text_h * 1.5)
        margin_bottom = int(text_h * (5.0 if self.xlabel else 3.0))
        frame = _Frame(
            left=left + margin_left,
            top=top + margin_top,
            width=width - margin_left - int(text_h * 2),
            height=height - margin_top - margin_bottom,
            x_limits=(x_low, x_high),
            y_limits=(y_low, y_high),
            xscale=self.xscale,
            yscale=self.yscale,
        )
        if frame.width < 20 or frame.height < 20:
            raise ValueError(f"size: {width}x{height} pixels leave no room for the plot; make the figure larger")

        # Series are drawn on a separate image the size of the plot area, which clips them to it.
        plot = np.full((frame.height, frame.width, 3), 255, dtype=np.uint8)
        x_tick_px = frame.x_px(np.asarray(x_ticks, dtype=np.float64))
        y_tick_px = frame.y_px(np.asarray(y_ticks, dtype=np.float64))
        for px in x_tick_px:
            cv2.line(plot, (int(round(px)), 0), (int(round(px)), frame.height - 1), _GRID, 1)
        for py in y_tick_px:
            cv2.line(plot, (0, int(round(py))), (frame.width - 1, int(round(py))), _GRID, 1)
        for series in self._series:
            _draw_series(plot, series, frame)
        canvas[frame.top : frame.top + frame.height, frame.left : frame.left + frame.width] = plot
        right, bottom = frame.left + frame.width - 1, frame.top + frame.height - 1
        cv2.rectangle(canvas, (frame.left, frame.top), (right, bottom), _BLACK, 1)

        tick_len = max(4, text_h // 2)
        for px, text in zip(x_tick_px, x_labels, strict=True):
            if -0.5 <= px <= frame.width - 0.5:
                x = frame.left + int(round(px))
                cv2.line(canvas, (x, bottom), (x, bottom + tick_len), _BLACK, 1)
                size = cv2.getTextSize(text, _FONT, font, 1)[0]
                _text(canvas, text, (x - size[0] // 2, bottom + tick_len + size[1] + 4), font)
        for py, text in zip(y_tick_px, y_labels, strict=True):
            if -0.5 <= py <= frame.height - 0.5:
                y = frame.top + int(round(py))
                cv2.line(canvas, (frame.left - tick_len, y), (frame.left, y), _BLACK, 1)
                size = cv2.getTextSize(text, _FONT, font, 1)[0]
                _text(canvas, text, (frame.left - tick_len - 3 - size[0], y + size[1] // 2), font)

        if self.title:
            size = cv2.getTextSize(self.title, _FONT, font * 1.25, 2)[0]
            _text(
                canvas, self.title, (frame.left + (frame.width - size[0]) // 2, top + int(text_h * 2.2)), font * 1.25, 2
            )
        if self.xlabel:
            size = cv2.getTextSize(self.xlabel, _FONT, font * 1.1, 1)[0]
            _text(
                canvas,
                self.xlabel,
                (frame.left + (frame.width - size[0]) // 2, top + height - int(text_h * 0.8)),
                font * 1.1,
            )
        if self.ylabel:
            self._draw_ylabel(canvas, font * 1.1, left + int(text_h * 0.6), frame.top, frame.height)
        if self.legend and any(s.label for s in self._series):
            self._draw_legend(canvas, font, frame)

    def _draw_ylabel(self, canvas: npt.NDArray[np.uint8], font: float, x: int, plot_top: int, plot_h: int) -> None:
        (text_w, text_h), base = cv2.getTextSize(self.ylabel, _FONT, font, 1)
        strip = np.full((text_h + base + 4, text_w + 4, 3), 255, dtype=np.uint8)
        cv2.putText(strip, self.ylabel, (2, text_h + 2), _FONT, font, _BLACK, 1, cv2.LINE_AA)
        rotated = cv2.rotate(strip, cv2.ROTATE_90_COUNTERCLOCKWISE)
        rows, cols = rotated.shape[:2]
        y0 = max(0, plot_top + (plot_h - rows) // 2)
        rows = min(rows, canvas.shape[0] - y0)
        cols = min(cols, canvas.shape[1] - x)
        canvas[y0 : y0 + rows, x : x + cols] = np.minimum(canvas[y0 : y0 + rows, x : x + cols], rotated[:rows, :cols])

    def _draw_legend(self, canvas: npt.NDArray[np.uint8], font: float, frame: _Frame) -> None:
        entries = [s for s in self._series if s.label]
        text_sizes = [cv2.getTextSize(s.label or "", _FONT, font, 1)[0] for s in entries]
        row_h = max(h for _, h in text_sizes) + 10
        sample_w = 30
        box_w = sample_w + 26 + max(w for w, _ in text_sizes)
        box_h = row_h * len(entries) + 8
        x0, y0 = _least_covered_corner(self._series, frame, box_w, box_h)
        cv2.rectangle(canvas, (x0, y0), (x0 + box_w, y0 + box_h), _WHITE, -1)
        cv2.rectangle(canvas, (x0, y0), (x0 + box_w, y0 + box_h), _BLACK, 1)
        for row, (series, (_, th)) in enumerate(zip(entries, text_sizes, strict=True)):
            cy = y0 + 4 + row * row_h + row_h // 2
            sx = x0 + 8
            if series.kind is _Kind.BAR:
                cv2.rectangle(canvas, (sx, cy - 6), (sx + sample_w, cy + 6), series.color_bgr, -1)
            elif series.kind is _Kind.LINE:
                cv2.line(canvas, (sx, cy), (sx + sample_w, cy), series.color_bgr, series.thickness, cv2.LINE_AA)
            if series.marker is not None:
                _draw_marker(canvas, (sx + sample_w // 2, cy), series.marker, series.color_bgr, series.marker_size)
            _text(canvas, series.label or "", (sx + sample_w + 10, cy + th // 2), font)


@dataclass(frozen=True)
class _Frame:
    """The plot area on the canvas and the mapping from data to its pixels."""

    left: int
    top: int
    width: int
    height: int
    x_limits: tuple[float, float]
    y_limits: tuple[float, float]
    xscale: Scale
    yscale: Scale

    @staticmethod
    def _fraction(
        values: npt.NDArray[np.float64], limits: tuple[float, float], scale: Scale
    ) -> npt.NDArray[np.float64]:
        low, high = limits
        if scale == "log":
            return (np.log10(values) - math.log10(low)) / (math.log10(high) - math.log10(low))
        return (values - low) / (high - low)

    def x_px(self, xs: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
        """Column within the plot area."""
        return self._fraction(xs, self.x_limits, self.xscale) * (self.width - 1)

    def y_px(self, ys: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
        """Row within the plot area (up is smaller)."""
        return (1.0 - self._fraction(ys, self.y_limits, self.yscale)) * (self.height - 1)


def _ticks(low: float, high: float, scale: Scale, target: int) -> tuple[list[float], list[str]]:
    if scale == "log":
        ticks = _log_ticks(low, high)
        return ticks, [_format_tick(t, None) for t in ticks]
    ticks = _linear_ticks(low, high, target)
    step = ticks[1] - ticks[0] if len(ticks) > 1 else None
    return ticks, [_format_tick(t, step) for t in ticks]


def _text(canvas: npt.NDArray[np.uint8], text: str, origin: tuple[int, int], font: float, thickness: int = 1) -> None:
    cv2.putText(canvas, text, origin, _FONT, font, _BLACK, thickness, cv2.LINE_AA)


def _draw_series(plot: npt.NDArray[np.uint8], series: _Series, frame: _Frame) -> None:
    xs, ys = frame.x_px(series.xs), frame.y_px(series.ys)
    if series.kind is _Kind.BAR:
        y_low, y_high = frame.y_limits
        zero = 0.0 if y_low <= 0.0 <= y_high else (y_low if y_low > 0.0 else y_high)
        baseline = float(frame.y_px(np.array([zero]))[0])
        half = float(frame.x_px(np.array([series.xs[0] + series.bar_width / 2]))[0] - xs[0])
        for px, py in zip(xs, ys, strict=True):
            top_left = (int(round(px - half)), int(round(min(py, baseline))))
            bottom_right = (int(round(px + half)), int(round(max(py, baseline))))
            cv2.rectangle(plot, top_left, bottom_right, series.color_bgr, -1)
            cv2.rectangle(plot, top_left, bottom_right, _BLACK, 1)
        return
    if series.kind is _Kind.LINE and xs.size > 1:
        shift = 4  # fixed-point bits: subpixel positions make antialiased lines smooth
        points = np.round(np.stack([xs, ys], axis=1) * (1 << shift)).astype(np.int32)
        cv2.polylines(plot, [points.reshape(-1, 1, 2)], False, series.color_bgr, series.thickness, cv2.LINE_AA, shift)
    if series.marker is not None:
        for px, py in zip(xs, ys, strict=True):
            _draw_marker(plot, (int(round(px)), int(round(py))), series.marker, series.color_bgr, series.marker_size)


def _least_covered_corner(series: Sequence[_Series], frame: _Frame, box_w: int, box_h: int) -> tuple[int, int]:
    """Canvas position of a legend box in the plot corner that hides the fewest data points."""
    pad = 10
    corners = [
        (frame.width - box_w - pad, pad),
        (pad, pad),
        (frame.width - box_w - pad, frame.height - box_h - pad),
        (pad, frame.height - box_h - pad),
    ]
    samples: list[npt.NDArray[np.float64]] = []
    for item in series:
        xs, ys = frame.x_px(item.xs), frame.y_px(item.ys)
        if item.kind is _Kind.LINE and xs.size > 1:
            # Points along the segments too, so a line crossing a corner counts.
            steps = np.linspace(0.0, 1.0, 12)[:, None]
            xs = (xs[:-1] + steps * (xs[1:] - xs[:-1])).ravel()
            ys = (ys[:-1] + steps * (ys[1:] - ys[:-1])).ravel()
        samples.append(np.stack([xs, ys], axis=1))
    points = np.concatenate(samples) if samples else np.zeros((0, 2))
    hidden = [
        int(
            np.sum(
                (points[:, 0] >= x) & (points[:, 0] <= x + box_w) & (points[:, 1] >= y) & (points[:, 1] <= y + box_h)
            )
        )
        for x, y in corners
    ]
    x, y = corners[int(np.argmin(hidden))]
    return frame.left + x, frame.top + y


def _draw_marker(
    image: npt.NDArray[np.uint8], centre: tuple[int, int], marker: MarkerName, color: tuple[int, int, int], size: int
) -> None:
    if marker == "circle":
        cv2.circle(image, centre, max(2, size // 2), color, -1, cv2.LINE_AA)
    else:
        cv2.drawMarker(image, centre, color, _CV_MARKERS[marker], size + 2, 2, cv2.LINE_AA)


def _check_size(width: int, height: int) -> None:
    if width < 100 or height < 100:
        raise ValueError(f"size: {width}x{height} is too small for a plot; use at least 100x100 pixels")


def _write_png(image: npt.NDArray[np.uint8], path: str | Path) -> Path:
    target = Path(path)
    if target.suffix.lower() != ".png":
        raise ValueError(f"path: {target} must end in .png")
    target.parent.mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(str(target), image):
        raise OSError(f"could not write {target}; check that the folder is writable")
    return target


class Figure(Axes):
    """A single plot on its own canvas of ``width`` x ``height`` pixels."""

    def __init__(
        self,
        title: str = "",
        xlabel: str = "",
        ylabel: str = "",
        width: int = 800,
        height: int = 600,
        xscale: Scale = "linear",
        yscale: Scale = "linear",
        xlim: tuple[float, float] | None = None,
        ylim: tuple[float, float] | None = None,
        legend: bool = True,
    ) -> None:
        _check_size(width, height)
        super().__init__(title, xlabel, ylabel, xscale, yscale, xlim, ylim, legend)
        self.width, self.height = width, height

    def to_image(self) -> npt.NDArray[np.uint8]:
        """The figure as a BGR uint8 image."""
        canvas = np.full((self.height, self.width, 3), 255, dtype=np.uint8)
        self.render(canvas, 0, 0, self.width, self.height)
        return canvas

    def save(self, path: str | Path) -> Path:
        return _write_png(self.to_image(), path)


class FigureGrid:
    """Several plots in a grid of ``rows`` x ``cols`` cells, with an optional overall title."""

    def __init__(self, rows: int, cols: int, width: int = 1200, height: int = 500, title: str = "") -> None:
        if rows < 1 or cols < 1:
            raise ValueError(f"rows, cols: need at least one cell, got {rows}x{cols}")
        _check_size(width // cols, height // rows)
        self.rows, self.cols, self.width, self.height, self.title = rows, cols, width, height, title
        self._cells: dict[tuple[int, int], Axes] = {}

    def axes(
        self,
        row: int,
        col: int,
        title: str = "",
        xlabel: str = "",
        ylabel: str = "",
        xscale: Scale = "linear",
        yscale: Scale = "linear",
        xlim: tuple[float, float] | None = None,
        ylim: tuple[float, float] | None = None,
        legend: bool = True,
    ) -> Axes:
        """Create the axes of a cell (each cell once)."""
        if not (0 <= row < self.rows and 0 <= col < self.cols):
            raise ValueError(f"row, col: ({row}, {col}) is outside the {self.rows}x{self.cols} grid")
        if (row, col) in self._cells:
            raise ValueError(f"row, col: cell ({row}, {col}) already has axes; keep the Axes the first call returned")
        cell = Axes(title, xlabel, ylabel, xscale, yscale, xlim, ylim, legend)
        self._cells[(row, col)] = cell
        return cell

    def to_image(self) -> npt.NDArray[np.uint8]:
        canvas = np.full((self.height, self.width, 3), 255, dtype=np.uint8)
        top = 0
        if self.title:
            font = max(0.5, self.width / 1400.0)
            (text_w, text_h), _ = cv2.getTextSize(self.title, _FONT, font, 2)
            cv2.putText(
                canvas, self.title, ((self.width - text_w) // 2, int(text_h * 1.8)), _FONT, font, _BLACK, 2, cv2.LINE_AA
            )
            top = int(text_h * 2.6)
        cell_w, cell_h = self.width // self.cols, (self.height - top) // self.rows
        for (row, col), cell in self._cells.items():
            cell.render(canvas, col * cell_w, top + row * cell_h, cell_w, cell_h)
        return canvas

    def save(self, path: str | Path) -> Path:
        return _write_png(self.to_image(), path)
