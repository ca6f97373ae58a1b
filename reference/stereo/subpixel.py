"""Sub-pixel disparity from the costs around the winner.

- ``"parabola"``: vertex of the parabola through ``S(d−1), S(d), S(d+1)``
  (Hirschmüller 2008 §3.1; right for SSD-like, quadratic costs).
- ``"equiangular"``: vertex of the symmetric V through the three costs
  (Shimizu & Okutomi 2005; suits linear costs such as census/SAD).
- ``"none"``: integer disparities.

Winners at the ends of the range keep their integer value.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from ..errors import StereofxError

__all__ = ["SUBPIXEL", "refine_subpixel", "fit_offset"]

SUBPIXEL = ("parabola", "equiangular", "none")


@njit(cache=True, inline="always")
def fit_offset(c0, c1, c2, mode):
    """Sub-pixel offset in ``[-0.5, 0.5]`` from costs at ``d−1, d, d+1`` (mode 0 parabola, 1 equiangular, 2 none)."""
    if mode == 0:
        den = c0 - 2.0 * c1 + c2
        if den > 0:
            return min(max(0.5 * (c0 - c2) / den, -0.5), 0.5)
    elif mode == 1:
        den = max(c0, c2) - c1
        if den > 0:
            return min(max(0.5 * (c0 - c2) / den, -0.5), 0.5)
    return 0.0


@njit(cache=True, parallel=True)
def _fit(s, best, mode):
    m, n, nd = s.shape
    out = np.empty((m, n), np.float32)
    for y in prange(m):
        for x in range(n):
            b = best[y, x]
            out[y, x] = b
            if 0 < b < nd - 1:
                out[y, x] = b + fit_offset(np.float64(s[y, x, b - 1]), np.float64(s[y, x, b]),
                                           np.float64(s[y, x, b + 1]), mode)
    return out


def refine_subpixel(volume, best, *, method: str = "parabola") -> np.ndarray:
    """Float32 ``(M, N)`` sub-pixel disparity from a cost volume and its integer winners."""
    if method not in SUBPIXEL:
        raise StereofxError(f"unknown subpixel method {method!r}; choose from {', '.join(SUBPIXEL)}")
    best = np.ascontiguousarray(best, dtype=np.int64)
    if method == "none":
        return best.astype(np.float32)
    return _fit(np.ascontiguousarray(volume, dtype=np.float32), best, SUBPIXEL.index(method))
