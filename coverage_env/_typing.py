"""Array type aliases shared by the package's modules (annotations only)."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

__all__ = ["F64", "I64", "Bool"]

F64 = NDArray[np.float64]
"""A float64 array."""
I64 = NDArray[np.int64]
"""An int64 array."""
Bool = NDArray[np.bool_]
"""A boolean array."""
