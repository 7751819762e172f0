"""Region lists: the representation of the termination criterion t_s and the error criterion e_s.

Kaiser & Dillmann 1997, section 2.3.3 and Fig. 5: a region list is an ordered list of labelled
hyperintervals; a state gets the label of the first region that contains it (the "brighter",
front regions win), and the list's default label if none does. Two lists come from a
demonstration:

* e_s: one *unlabelled* region spanning the state space the demonstration visited, with the
  default label ``outside_demonstrated_space``, so leaving the known space is an error;
* t_s: one region labelled ``goal`` spanning the demonstration's final states, default
  unlabelled.

An unlabelled region (label ``None``) is how the paper excludes part of the space from a
criterion (section 3.1): "a new unlabeled region covering the current state is inserted,
thereby excluding the region from the error or the termination criterion".

Feedback edits the list in place so that one final state is classified as the teacher said:

* :meth:`RegionList.include` makes a state carry a label: it grows the nearest region with that
  label if the state lies within ``max_growth`` of it and no region shadows it, otherwise it
  inserts a new region of ``new_region_half_width`` around the state, directly in front of the
  region that shadowed it (or at the end if none did, so no existing region loses priority).
* :meth:`RegionList.exclude` makes a labelled state unlabelled: by default it inserts an
  unlabelled region in front of the region that matched (the paper's rule); with
  :attr:`ExclusionStrategy.SPLIT` it instead cuts the matching region into the parts on either
  side of the state, when that alone leaves the state unlabelled.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from enum import Enum

import numpy as np
import numpy.typing as npt

from ad_arch.refinement.arrays import FloatArray, as_matrix, as_vector, broadcast_positive

DEFAULT_GOAL_LABEL = "goal"
DEFAULT_OUTSIDE_LABEL = "outside_demonstrated_space"


def _frozen(array: FloatArray) -> FloatArray:
    array = np.array(array, dtype=np.float64)
    array.setflags(write=False)
    return array


@dataclass(frozen=True, eq=False)
class Hyperinterval:
    """The closed axis-aligned box ``lower <= x <= upper``."""

    lower: FloatArray
    upper: FloatArray

    def __post_init__(self) -> None:
        lower = as_vector(self.lower, "Hyperinterval.lower")
        upper = as_vector(self.upper, "Hyperinterval.upper", lower.shape[0])
        if np.any(lower > upper):
            raise ValueError(
                f"Hyperinterval: lower must not exceed upper in any component, got lower={lower.tolist()} "
                f"upper={upper.tolist()}; swap the bounds"
            )
        object.__setattr__(self, "lower", _frozen(lower))
        object.__setattr__(self, "upper", _frozen(upper))

    @classmethod
    def around(cls, centre: npt.ArrayLike, half_width: FloatArray) -> Hyperinterval:
        point = as_vector(centre, "centre")
        return cls(point - half_width, point + half_width)

    @classmethod
    def bounding(cls, points: npt.ArrayLike, margin: FloatArray) -> Hyperinterval:
        """The smallest box holding every point, widened by ``margin`` on each side."""
        samples = as_matrix(points, "points")
        return cls(samples.min(axis=0) - margin, samples.max(axis=0) + margin)

    @property
    def dimension(self) -> int:
        return int(self.lower.shape[0])

    def contains(self, state: FloatArray) -> bool:
        return bool(np.all(state >= self.lower) and np.all(state <= self.upper))

    def excess(self, state: FloatArray) -> FloatArray:
        """How far the state lies outside the box in each component (0 where inside)."""
        return np.maximum(np.maximum(self.lower - state, state - self.upper), 0.0)

    def grown_to_include(self, state: FloatArray) -> Hyperinterval:
        return Hyperinterval(np.minimum(self.lower, state), np.maximum(self.upper, state))

    def split_around(self, state: FloatArray, gap: FloatArray) -> tuple[Hyperinterval, ...]:
        """The parts of the box below and above a slab of half-width ``gap`` through the state.

        The slab is cut across the component where it removes the smallest fraction of the box,
        so the split keeps as much of the criterion as possible. Empty parts are dropped.
        """
        extent = self.upper - self.lower
        with np.errstate(divide="ignore", invalid="ignore"):
            removed_fraction = np.where(extent > 0.0, np.minimum(2.0 * gap, extent) / extent, np.inf)
        axis = int(np.argmin(removed_fraction))
        parts: list[Hyperinterval] = []
        below_upper = self.upper.copy()
        below_upper[axis] = state[axis] - gap[axis]
        if below_upper[axis] >= self.lower[axis]:
            parts.append(Hyperinterval(self.lower, below_upper))
        above_lower = self.lower.copy()
        above_lower[axis] = state[axis] + gap[axis]
        if above_lower[axis] <= self.upper[axis]:
            parts.append(Hyperinterval(above_lower, self.upper))
        return tuple(parts)

    def __repr__(self) -> str:
        return f"Hyperinterval(lower={self.lower.tolist()}, upper={self.upper.tolist()})"


@dataclass(frozen=True, eq=False)
class Region:
    """A labelled hyperinterval; ``label=None`` marks an unlabelled (excluding) region."""

    box: Hyperinterval
    label: str | None


class ExclusionStrategy(Enum):
    """How :meth:`RegionList.exclude` removes a state from the criterion that fired."""

    INSERT_UNLABELLED = "insert_unlabelled"
    SPLIT = "split"


class RegionEditKind(Enum):
    UNCHANGED = "unchanged"
    GREW = "grew"
    INSERTED = "inserted"
    SPLIT = "split"


@dataclass(frozen=True)
class RegionEdit:
    """What one include/exclude did: the kind of edit and the index of the region it touched."""

    kind: RegionEditKind
    index: int | None
    label: str | None


class RegionList:
    """An ordered list of labelled hyperintervals, classified by first match.

    Args:
        regions: front to back; the first region containing a state decides its label.
        default_label: the label of a state no region contains (``None``: unlabelled).
        new_region_half_width: half-width, per component, of a region inserted by feedback.
        max_growth: how far, per component, a region may be stretched to include a state
            instead of inserting a new one; 0 disables growth.
    """

    def __init__(
        self,
        regions: Sequence[Region],
        default_label: str | None,
        new_region_half_width: float | Sequence[float] | FloatArray,
        max_growth: float | Sequence[float] | FloatArray,
    ) -> None:
        if not regions:
            raise ValueError("regions: a region list needs at least one region; build it from a demonstration")
        dimension = regions[0].box.dimension
        for index, region in enumerate(regions):
            if region.box.dimension != dimension:
                raise ValueError(
                    f"regions[{index}]: has dimension {region.box.dimension}, the first region has {dimension}; "
                    "all regions must span the same state space"
                )
        self._regions: list[Region] = list(regions)
        self.default_label = default_label
        self.new_region_half_width = _frozen(
            broadcast_positive(new_region_half_width, "new_region_half_width", dimension, allow_zero=False)
        )
        self.max_growth = _frozen(broadcast_positive(max_growth, "max_growth", dimension, allow_zero=True))

    @property
    def dimension(self) -> int:
        return self._regions[0].box.dimension

    @property
    def regions(self) -> tuple[Region, ...]:
        return tuple(self._regions)

    def _state(self, state: npt.ArrayLike) -> FloatArray:
        return as_vector(state, "state", self.dimension)

    def first_match(self, state: npt.ArrayLike) -> int | None:
        """Index of the first region containing the state, or None."""
        point = self._state(state)
        for index, region in enumerate(self._regions):
            if region.box.contains(point):
                return index
        return None

    def classify(self, state: npt.ArrayLike) -> str | None:
        index = self.first_match(state)
        return self.default_label if index is None else self._regions[index].label

    def __call__(self, state: npt.ArrayLike) -> str | None:
        return self.classify(state)

    def include(self, state: npt.ArrayLike, label: str) -> RegionEdit:
        """Make the state classify as ``label`` (a new goal or error state was taught)."""
        return self._classify_as(self._state(state), label)

    def exclude(
        self, state: npt.ArrayLike, strategy: ExclusionStrategy = ExclusionStrategy.INSERT_UNLABELLED
    ) -> RegionEdit:
        """Make a state that carries a label unlabelled (the criterion fired wrongly there)."""
        point = self._state(state)
        index = self.first_match(point)
        if index is None or self._regions[index].label is None:
            return self._classify_as(point, None)
        if strategy is ExclusionStrategy.SPLIT and self._label_behind(point, index) is None:
            matched = self._regions[index]
            parts = matched.box.split_around(point, self.new_region_half_width)
            self._regions[index : index + 1] = [Region(part, matched.label) for part in parts]
            return RegionEdit(RegionEditKind.SPLIT, index, matched.label)
        self._regions.insert(index, Region(Hyperinterval.around(point, self.new_region_half_width), None))
        return RegionEdit(RegionEditKind.INSERTED, index, None)

    def _label_behind(self, point: FloatArray, index: int) -> str | None:
        """The label the state would get if region ``index`` were removed."""
        for region in self._regions[index + 1 :]:
            if region.box.contains(point):
                return region.label
        return self.default_label

    def _classify_as(self, point: FloatArray, label: str | None) -> RegionEdit:
        index = self.first_match(point)
        current = self.default_label if index is None else self._regions[index].label
        if current == label:
            return RegionEdit(RegionEditKind.UNCHANGED, index, label)
        if index is not None:
            # Another region shadows the state: only a region in front of it can change the label.
            self._regions.insert(index, Region(Hyperinterval.around(point, self.new_region_half_width), label))
            return RegionEdit(RegionEditKind.INSERTED, index, label)
        growable = self._nearest_growable(point, label)
        if growable is not None:
            region = self._regions[growable]
            self._regions[growable] = Region(region.box.grown_to_include(point), label)
            return RegionEdit(RegionEditKind.GREW, growable, label)
        self._regions.append(Region(Hyperinterval.around(point, self.new_region_half_width), label))
        return RegionEdit(RegionEditKind.INSERTED, len(self._regions) - 1, label)

    def _nearest_growable(self, point: FloatArray, label: str | None) -> int | None:
        best: int | None = None
        best_distance = np.inf
        for index, region in enumerate(self._regions):
            if region.label != label:
                continue
            excess = region.box.excess(point)
            if np.all(excess <= self.max_growth):
                distance = float(np.linalg.norm(excess))
                if distance < best_distance:
                    best, best_distance = index, distance
        return best

    def __repr__(self) -> str:
        return f"RegionList(regions={self._regions!r}, default_label={self.default_label!r})"


def termination_regions_from_demonstrations(
    final_states: npt.ArrayLike,
    margin: float | Sequence[float] | FloatArray,
    new_region_half_width: float | Sequence[float] | FloatArray,
    max_growth: float | Sequence[float] | FloatArray,
    goal_label: str = DEFAULT_GOAL_LABEL,
) -> RegionList:
    """t_s: one ``goal`` region spanning the demonstrations' final states, default unlabelled.

    ``margin`` widens the box on each side; with a single demonstration the box would otherwise
    be a point.
    """
    finals = as_matrix(final_states, "final_states")
    pad = broadcast_positive(margin, "margin", finals.shape[1], allow_zero=True)
    goal = Region(Hyperinterval.bounding(finals, pad), goal_label)
    return RegionList([goal], None, new_region_half_width, max_growth)


def error_regions_from_demonstrations(
    visited_states: npt.ArrayLike,
    margin: float | Sequence[float] | FloatArray,
    new_region_half_width: float | Sequence[float] | FloatArray,
    max_growth: float | Sequence[float] | FloatArray,
    outside_label: str = DEFAULT_OUTSIDE_LABEL,
) -> RegionList:
    """e_s: one unlabelled region spanning the visited state space; any state outside is an error."""
    visited = as_matrix(visited_states, "visited_states")
    pad = broadcast_positive(margin, "margin", visited.shape[1], allow_zero=True)
    known = Region(Hyperinterval.bounding(visited, pad), None)
    return RegionList([known], outside_label, new_region_half_width, max_growth)
