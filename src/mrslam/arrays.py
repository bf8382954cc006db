"""The array types every module names (NumPy's ``NDArray`` of one dtype)."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

#: float64 arrays: positions [m], angles [rad], covariances
FloatArray = NDArray[np.float64]
#: int64 arrays: ids, indices, counts
IntArray = NDArray[np.int64]
#: boolean masks
BoolArray = NDArray[np.bool_]

__all__ = ["BoolArray", "FloatArray", "IntArray"]
