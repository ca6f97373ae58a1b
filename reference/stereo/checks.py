"""Confidence checks that turn unreliable disparities into missing values (NaN, never 0).

- Left–right consistency (Hirschmüller 2008 §3.4): a left pixel keeps its disparity
  ``d`` only if the right image's winner at ``x − d`` points back within ``tolerance``.
  Fails in occlusions and on mismatches.
- Uniqueness (as OpenCV's ``uniquenessRatio``): the winner's cost must beat the best
  cost outside ``d ± 1`` by a margin ``ratio``: ``S_best < (1 − ratio) · S_second``.
- Speckle removal: 4-connected regions of similar disparity (steps ≤ ``max_diff``)
  smaller than ``max_size`` pixels are removed (OpenCV ``filterSpeckles``, Hirschmüller
  2008 §3.5 "peak filtering").
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from ..errors import StereofxError

__all__ = ["left_right_check", "uniqueness_mask", "remove_speckles"]


@njit(cache=True, parallel=True)
def _lr(dl, dr, tol):
    m, n = dl.shape
    ok = np.zeros((m, n), np.bool_)
    for y in prange(m):
        for x in range(n):
            d = dl[y, x]
            if not np.isfinite(d):
                continue
            xr = int(np.floor(x - d + 0.5))
            if xr < 0 or xr >= n:
                continue
            e = dr[y, xr]
            if np.isfinite(e) and abs(d - e) <= tol:
                ok[y, x] = True
    return ok


def left_right_check(disparity_left, disparity_right, *, tolerance: float = 1.0) -> np.ndarray:
    """Boolean ``(M, N)`` mask of left pixels that pass the left–right check.

    Parameters
    ----------
    disparity_left, disparity_right : (M, N) float
        Left-based and right-based disparities (``x_right = x_left − d``), NaN invalid.
    tolerance : float
        Largest accepted ``|d_L(x) − d_R(x − d_L(x))|`` in pixels.
    """
    if not tolerance >= 0:
        raise StereofxError(f"tolerance must be ≥ 0, got {tolerance!r}")
    dl = np.ascontiguousarray(disparity_left, dtype=np.float32)
    dr = np.ascontiguousarray(disparity_right, dtype=np.float32)
    if dl.shape != dr.shape:
        raise StereofxError(f"right disparity is {dr.shape} but left is {dl.shape}")
    return _lr(dl, dr, np.float32(tolerance))


@njit(cache=True, parallel=True)
def _unique(s, best, ratio):
    m, n, nd = s.shape
    ok = np.ones((m, n), np.bool_)
    for y in prange(m):
        for x in range(n):
            b = best[y, x]
            bv = s[y, x, b]
            second = np.float32(3e38)
            for d in range(nd):
                if abs(d - b) > 1 and s[y, x, d] < second:
                    second = s[y, x, d]
            if second < np.float32(3e38) and bv >= (1.0 - ratio) * second:
                ok[y, x] = False
    return ok


def uniqueness_mask(volume, best, *, ratio: float = 0.05) -> np.ndarray:
    """Boolean ``(M, N)``: True where the winner ``best`` beats every label outside ``best ± 1``
    by the relative margin ``ratio`` (0 disables the test)."""
    if not (0 <= ratio < 1):
        raise StereofxError(f"uniqueness ratio must be in [0, 1), got {ratio!r}")
    if ratio == 0:
        return np.ones(np.shape(best), bool)
    return _unique(np.ascontiguousarray(volume, dtype=np.float32), np.ascontiguousarray(best, dtype=np.int64),
                   np.float32(ratio))


def remove_speckles(disparity, *, max_size: int, max_diff: float = 1.0) -> np.ndarray:
    """Set to NaN the 4-connected regions (steps ≤ ``max_diff`` px) smaller than ``max_size`` pixels.

    Returns a new float32 array. ``max_size = 0`` returns a copy.
    """
    import cv2

    d = np.array(disparity, dtype=np.float32, copy=True)
    if max_size <= 0:
        return d
    valid = np.isfinite(d)
    if not valid.any():
        return d
    scale = 16.0
    top = float(np.nanmax(np.abs(d))) * scale
    if top > 32000:  # keep the int16 encoding in range
        scale = 32000.0 / float(np.nanmax(np.abs(d)))
    q = np.where(valid, np.round(d * scale), -32768).astype(np.int16)
    cv2.filterSpeckles(q, -32768, int(max_size), int(round(max_diff * scale)))
    d[q == -32768] = np.nan
    return d


@njit(cache=True, parallel=True)
def _nan_median3(d, todo):
    """Median of the valid values in each 3×3 window, at the pixels marked in ``todo``."""
    m, n = d.shape
    out = d.copy()
    for y in prange(m):
        buf = np.empty(9, np.float32)
        for x in range(n):
            if not todo[y, x]:
                continue
            k = 0
            for yy in range(max(0, y - 1), min(m, y + 2)):
                for xx in range(max(0, x - 1), min(n, x + 2)):
                    v = d[yy, xx]
                    if np.isfinite(v):  # insertion sort into buf[:k]
                        i = k
                        while i > 0 and buf[i - 1] > v:
                            buf[i] = buf[i - 1]
                            i -= 1
                        buf[i] = v
                        k += 1
            out[y, x] = buf[k // 2] if k % 2 == 1 else np.float32(0.5) * (buf[k // 2 - 1] + buf[k // 2])
    return out


def median3(disparity) -> np.ndarray:
    """3×3 median of the valid values around each valid pixel (Hirschmüller 2008 §3.5); NaN stays NaN.

    One compiled pass (an insertion sort of each window's valid values): at 12 MP about twice
    as fast as the vectorised median-of-9 exchange network it replaced, with no nine
    full-size copies, and the same result.
    """
    d = np.ascontiguousarray(disparity, dtype=np.float32)
    return _nan_median3(d, np.isfinite(d))
