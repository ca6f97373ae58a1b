"""Joint weighted median refinement (Ma, Shen & Jia 2013, "Constant time weighted median
filtering for stereo matching and beyond", ICCV; Zhang, Xu & Jia 2014, "100+ times
faster weighted median filter", CVPR).

``d'(p) = argmin_v Σ_{q ∈ W_p} w(p, q) |v − d(q)|``: the weighted median of the valid
disparities in the ``(2r+1)²`` window, with weights
``w(p, q) = exp(−‖I(p) − I(q)‖² / (2σ²))`` from the guide. This is the post-processing of
Ma et al. for stereo (their weights are the guided-filter kernel; the Gaussian colour
weight is the common variant and the one OpenCV's ``weightedMedianFilter`` calls
``WMF_EXP``). Exact per pixel (weighted quickselect over the window, numba); the constant-time
histogram schemes of the papers are faster for large windows.

Speed at full size: the default radius grows with the width (42 px at 12 MP: 7225 taps a
pixel, about an hour on two cores), so, as in the joint bilateral filter, windows wider
than ``r = 14`` are sampled on a regular sub-grid, every ``s = round(r/10)``-th offset in x
and y (≤ 21×21 taps; the centre and the window's reach are kept). ``s = 1`` — every
window up to ``r = 14``, i.e. the default up to 1450 px wide — is the exact filter; the
sub-sampled median's distance to the exact one is measured in
``tests/test_refine_filters.py``.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from ..validation import positive
from ._common import finish, guide_of, inputs, int_option

__all__ = ["weighted_median_filter", "refine_weighted_median"]


@njit(cache=True)
def _weighted_select(vals, wts, n, half):
    """Smallest value v with Σ_{vals ≤ v} w ≥ half (weighted quickselect, expected O(n))."""
    lo = 0
    hi = n - 1
    below = 0.0  # weight of elements known to lie below vals[lo:hi+1]
    while lo < hi:
        pivot = vals[(lo + hi) // 2]
        # three-way partition of [lo, hi] into < pivot, == pivot, > pivot
        i = lo
        lt = lo
        gt = hi
        while i <= gt:
            if vals[i] < pivot:
                vals[i], vals[lt] = vals[lt], vals[i]
                wts[i], wts[lt] = wts[lt], wts[i]
                lt += 1
                i += 1
            elif vals[i] > pivot:
                vals[i], vals[gt] = vals[gt], vals[i]
                wts[i], wts[gt] = wts[gt], wts[i]
                gt -= 1
            else:
                i += 1
        w_lt = 0.0
        for j in range(lo, lt):
            w_lt += wts[j]
        w_eq = 0.0
        for j in range(lt, gt + 1):
            w_eq += wts[j]
        if below + w_lt >= half:
            hi = lt - 1
        elif below + w_lt + w_eq >= half:
            return pivot
        else:
            below += w_lt + w_eq
            lo = gt + 1
    return vals[lo]


@njit(parallel=True, cache=True)
def _wmf(d, guide, nr, stride, inv2s2, target, out):
    m, n = d.shape
    w = 2 * nr + 1
    for y in prange(m):
        vals = np.empty(w * w, np.float32)
        wts = np.empty(w * w, np.float64)
        for x in range(n):
            if not target[y, x]:
                out[y, x] = d[y, x]
                continue
            cnt = 0
            total = 0.0
            for iy in range(-nr, nr + 1):
                yy = y + iy * stride
                if yy < 0 or yy >= m:
                    continue
                for ix in range(-nr, nr + 1):
                    xx = x + ix * stride
                    if xx < 0 or xx >= n:
                        continue
                    v = d[yy, xx]
                    if v != v:
                        continue
                    dr = guide[yy, xx, 0] - guide[y, x, 0]
                    dg = guide[yy, xx, 1] - guide[y, x, 1]
                    db = guide[yy, xx, 2] - guide[y, x, 2]
                    wt = np.exp(-(dr * dr + dg * dg + db * db) * inv2s2)
                    vals[cnt] = v
                    wts[cnt] = wt
                    total += wt
                    cnt += 1
            if cnt == 0:
                out[y, x] = np.nan
                continue
            out[y, x] = _weighted_select(vals, wts, cnt, 0.5 * total)


#: Largest radius filtered with every tap (see the module notes).
EXACT_RADIUS = 14


def default_stride(radius: int) -> int:
    """Tap spacing for a window of half-width ``radius``: 1 (exact) up to :data:`EXACT_RADIUS`."""
    return 1 if radius <= EXACT_RADIUS else max(1, int(round(radius / 10)))


def weighted_median_filter(disparity, guide, *, radius: int, sigma: float, target=None,
                           stride: int = 1) -> np.ndarray:
    """One pass (only over ``target`` pixels when given); NaN where the window holds no valid value.

    ``stride`` > 1 takes every ``stride``-th offset of the window in x and y (the centre
    included), for wide windows.
    """
    d = np.ascontiguousarray(disparity, dtype=np.float32)
    out = np.empty_like(d)
    t = np.ones(d.shape, np.uint8) if target is None else np.ascontiguousarray(target, dtype=np.uint8)
    s = int_option(stride, "stride", low=1)
    _wmf(d, np.ascontiguousarray(guide, dtype=np.float32), int(radius) // s, s, 1.0 / (2 * sigma * sigma), t, out)
    return out


def refine_weighted_median(disparity, image, *, radius: int | None = None, sigma: float = 0.1,
                           max_passes: int = 64) -> np.ndarray:
    """Joint weighted median refinement.

    Parameters
    ----------
    disparity : array_like, (M, N)
        Disparity in pixels, NaN missing.
    image : array_like, (M, N, 3)
        Base image (guide: sRGB encoding in ``[0, 1]``).
    radius : int, optional
        Window half-width; default ``max(2, Ncols/100)``. Above 14 the window is sampled
        every ``round(radius/10)`` px (module notes).
    sigma : float
        Colour weight width on the guide's ``[0, 1]`` scale.
    max_passes : int
        Holes wider than the window are closed by further passes over the still-missing
        pixels (then the scanline fill).

    Returns
    -------
    ndarray, float32 (M, N), dense.
    """
    d, img = inputs(disparity, image)
    r = max(2, int(round(d.shape[1] / 100))) if radius is None else int_option(radius, "radius", low=1)
    sigma = positive(sigma, "sigma")
    if not np.isfinite(d).any():
        return np.zeros_like(d)
    g = guide_of(img)
    s = default_stride(r)
    cur = weighted_median_filter(d, g, radius=r, sigma=sigma, stride=s)
    for _ in range(int(max_passes)):
        hole = ~np.isfinite(cur)
        if not hole.any():
            break
        nxt = weighted_median_filter(cur, g, radius=r, sigma=sigma, target=hole, stride=s)
        got = hole & np.isfinite(nxt)
        if not got.any():
            break
        cur[got] = nxt[got]
    return finish(cur)
