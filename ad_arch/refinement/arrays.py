"""The refinement's arrays: ``FloatArray`` (situations, actions, network weights) and the input checks
that make one.

Every check raises ValueError naming the field and what to do about it; nothing is clipped.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]


def as_vector(value: npt.ArrayLike, field: str, size: int | None = None) -> FloatArray:
    """A finite 1-D float array, optionally of a given size."""
    array = np.asarray(value, dtype=np.float64)
    if array.ndim != 1:
        raise ValueError(f"{field}: expected a 1-D vector, got shape {array.shape}; pass a flat sequence of numbers")
    if size is not None and array.shape[0] != size:
        raise ValueError(f"{field}: expected {size} components, got {array.shape[0]}")
    if not np.all(np.isfinite(array)):
        raise ValueError(f"{field}: contains NaN or infinity; pass finite numbers only")
    return array


def as_matrix(value: npt.ArrayLike, field: str, columns: int | None = None) -> FloatArray:
    """A finite 2-D float array (rows are samples), optionally with a given number of columns."""
    array = np.asarray(value, dtype=np.float64)
    if array.ndim != 2:
        raise ValueError(f"{field}: expected a 2-D array (samples x components), got shape {array.shape}")
    if columns is not None and array.shape[1] != columns:
        raise ValueError(f"{field}: expected {columns} columns, got {array.shape[1]}")
    if array.shape[0] == 0:
        raise ValueError(f"{field}: is empty; pass at least one sample")
    if not np.all(np.isfinite(array)):
        raise ValueError(f"{field}: contains NaN or infinity; pass finite numbers only")
    return array


def broadcast_positive(
    value: float | Sequence[float] | FloatArray, field: str, size: int, allow_zero: bool
) -> FloatArray:
    """A per-component vector from a scalar or a vector, every entry positive (or >= 0)."""
    array = np.asarray(value, dtype=np.float64)
    if array.ndim == 0:
        array = np.full(size, float(array))
    array = as_vector(array, field, size)
    if allow_zero and np.any(array < 0.0):
        raise ValueError(f"{field}: must be >= 0 in every component, got {array.tolist()}")
    if not allow_zero and np.any(array <= 0.0):
        raise ValueError(f"{field}: must be > 0 in every component, got {array.tolist()}")
    return array


def open_unit_interval(value: float, field: str) -> float:
    """A number strictly between 0 and 1 (thresholds on gaussian activations)."""
    if not (0.0 < value < 1.0):
        raise ValueError(f"{field}: must lie strictly between 0 and 1, got {value}")
    return float(value)
