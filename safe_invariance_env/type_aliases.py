"""Array type aliases shared by the package (no runtime behaviour; imports only numpy)."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

#: float64 array: states, Jacobians, torques (units as documented where it is used).
FloatArray = NDArray[np.float64]
#: int64 array: row, joint or degree-of-freedom indices, relative degrees.
IntArray = NDArray[np.int64]
#: bool array: per-row masks such as the active set K (34).
BoolArray = NDArray[np.bool_]
