"""The former name of :mod:`ad_arch.refinement.arrays`, kept until every importer uses that name."""

from ad_arch.refinement.arrays import (
    FloatArray,
    as_matrix,
    as_vector,
    broadcast_positive,
    open_unit_interval,
)

__all__ = ["FloatArray", "as_matrix", "as_vector", "broadcast_positive", "open_unit_interval"]
