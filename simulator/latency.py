"""Camera-to-actuator latency as the simulator sees it: ``sim/latency`` (docs/latency.md).

Each command that takes effect and carries a provenance (:mod:`ad_arch.provenance`) adds one
sample to its path: the actuator and the nodes its frame passed (``sim``, ``object_center``,
``watch``, ``approach``, ``sim``). A path keeps its latest ``window`` samples: the render's
duration, each hop between consecutive stamps, and the total from the render's end to the
command taking effect. :meth:`LatencyMeter.report` gives their medians and 99th percentiles.
"""

from __future__ import annotations

import threading
import time
from collections import deque
from itertools import pairwise

import numpy as np

from schemas.provenance import Hop, Provenance
from schemas.sim import HopLatency, LatencyReport, PathLatency

DEFAULT_WINDOW = 300  # 10 s of commands at the camera's 30 Hz


def _hop_name(a: Hop | None, b: Hop) -> str:
    start = "render end" if a is None else f"{a.node} {a.event.value}"
    return f"{start} -> {b.node} {b.event.value}"


def _figures(name: str, values: np.ndarray) -> HopLatency:
    median, p99 = np.percentile(values, [50.0, 99.0])
    return HopLatency(hop=name, median=max(0.0, float(median)), p99=max(0.0, float(p99)))


class _Path:
    def __init__(self, actuator: str, nodes: list[str], hops: list[str], window: int) -> None:
        self.actuator = actuator
        self.nodes = nodes
        self.hops = hops
        # one row per command: render, each hop, total (s)
        self.rows: deque[list[float]] = deque(maxlen=window)


class LatencyMeter:
    """The latest ``window`` commands of each path (called from the simulation loop; read from any thread)."""

    def __init__(self, window: int = DEFAULT_WINDOW) -> None:
        self.window = window
        self._paths: dict[tuple[str, tuple[str, ...]], _Path] = {}
        self._lock = threading.Lock()

    def record(self, actuator: str, provenance: Provenance) -> None:
        """A command on ``actuator`` took effect; ``provenance`` ends with its ``applied`` hop."""
        hops = provenance.hops
        if not hops:
            return
        nodes = [hops[0].node]
        for hop in hops[1:]:
            if hop.node != nodes[-1]:
                nodes.append(hop.node)
        stamps = [provenance.rendered, *(h.stamp for h in hops)]
        row = [provenance.rendered - provenance.render_started,
               *(b - a for a, b in pairwise(stamps)), stamps[-1] - stamps[0]]
        key = (actuator, tuple(f"{h.node}:{h.event.value}" for h in hops))
        with self._lock:
            path = self._paths.get(key)
            if path is None:
                names = [_hop_name(a, b) for a, b in zip([None, *hops[:-1]], hops, strict=True)]
                path = self._paths[key] = _Path(actuator, nodes, names, self.window)
            path.rows.append(row)

    def report(self) -> LatencyReport:
        with self._lock:
            paths = [(p.actuator, p.nodes, p.hops, np.asarray(p.rows)) for p in self._paths.values() if p.rows]
        out = []
        for actuator, nodes, hops, rows in paths:
            out.append(PathLatency(
                actuator=actuator, path=nodes, count=len(rows), render=_figures("render", rows[:, 0]),
                hops=[_figures(name, rows[:, i + 1]) for i, name in enumerate(hops)],
                total=_figures("render end -> applied", rows[:, -1])))
        return LatencyReport(stamp=time.time(), window=self.window, paths=out)
