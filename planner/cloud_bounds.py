"""The extent of a point cloud, in one compiled pass (a separate room so that planning never loads numba)."""

from __future__ import annotations

import numba
import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]


@numba.njit(cache=True, nogil=True)
def point_bounds(points: FloatArray) -> FloatArray:
    """``[x_min, y_min, z_min, x_max, y_max, z_max]`` of ``points`` ``(N, 3)``, in one pass and no copy."""
    out = np.empty(6)
    for a in range(3):
        out[a], out[a + 3] = points[0, a], points[0, a]
    for k in range(points.shape[0]):
        for a in range(3):
            v = points[k, a]
            if v < out[a]:
                out[a] = v
            elif v > out[a + 3]:
                out[a + 3] = v
    return out
