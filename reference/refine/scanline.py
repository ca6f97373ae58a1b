"""Scanline background fill: the simplest hole filler for stereo disparity.

Each run of missing values on an image row takes the *smaller* (farther, background) of
the two valid disparities that bound it on that row. Occlusion holes in a left-based
disparity map lie on the background side of a depth edge, so the background neighbour
is usually the right value; this is the classic occlusion fill of Scharstein & Szeliski
(2002, §5 "occlusion filling") and of Hirschmüller's SGM (2008, §3.5, "the lower
disparity of the two neighbours"), without their later median smoothing.
"""

from __future__ import annotations

import numpy as np

from ..validation import as_disparity

__all__ = ["scanline_fill", "refine_scanline"]


def scanline_fill(disparity, image=None) -> np.ndarray:
    """Fill every invalid run on each row with the farther of its two valid neighbours.

    Parameters
    ----------
    disparity : array_like, shape (M, N)
        Disparity in pixels; NaN (or ±inf) marks missing values.
    image : array_like, optional
        Ignored; accepted so the function fits the refinement signature.

    Returns
    -------
    ndarray, float32, shape (M, N)
        Dense disparity, no NaN. A run touching the left or right border takes its one
        valid neighbour; a row with no valid pixel takes the median of all valid pixels
        of the map, or 0 (infinitely far) if the whole map is invalid.

    Examples
    --------
    >>> import numpy as np
    >>> scanline_fill(np.array([[np.nan, 5, np.nan, np.nan, 2, np.nan]], np.float32))
    array([[5., 5., 2., 2., 2., 2.]], dtype=float32)
    """
    d = as_disparity(disparity)
    m, n = d.shape
    if d.size == 0:
        return d
    valid = np.isfinite(d)
    if valid.all():
        return d
    if not valid.any():
        return np.zeros_like(d)
    cols = np.arange(n)
    # Index of the nearest valid pixel at or left of x (-1: none), and at or right of x (n: none).
    left_idx = np.maximum.accumulate(np.where(valid, cols, -1), axis=1)
    right_idx = np.minimum.accumulate(np.where(valid, cols, n)[:, ::-1], axis=1)[:, ::-1]
    rows = np.arange(m)[:, None]
    left_val = np.where(left_idx >= 0, d[rows, np.clip(left_idx, 0, n - 1)], np.nan)
    right_val = np.where(right_idx < n, d[rows, np.clip(right_idx, 0, n - 1)], np.nan)
    both = np.isfinite(left_val) & np.isfinite(right_val)
    fill = np.where(both, np.minimum(left_val, right_val), np.where(np.isfinite(left_val), left_val, right_val))
    out = np.where(valid, d, fill)
    empty_rows = ~valid.any(axis=1)
    if empty_rows.any():
        out[empty_rows] = np.float32(np.median(d[valid]))
    return out.astype(np.float32, copy=False)


def refine_scanline(disparity, image=None) -> np.ndarray:
    """Refinement-registry entry ``"scanline"``: :func:`scanline_fill` (valid pixels kept)."""
    return scanline_fill(disparity, image)
