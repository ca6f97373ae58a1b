"""Disparity of a downscaled pair back at full resolution, guided by the full-resolution image.

``stereofx depth --scale S`` matches at ``S`` times the size (a quick preview of a 12-MP
pair) and brings the disparity back with a *joint bilateral* upsampling (Kopf et al. 2007):
each full-resolution pixel looks at the 3×3 low-resolution disparities around it, weighted
by distance (in low-resolution pixels) and by how close the low-resolution guide's grey
value is to its own. Averaging across a depth edge would invent disparities that belong to
neither side, so the weights vote instead: the candidate with the most weight within
``tolerance`` low-resolution pixels wins and the output is the weighted mean of its
supporters; invalid (NaN) candidates vote too, so holes stay holes rather than being
smeared over. Disparities are multiplied by the size ratio (``1/S``).

Reference: J. Kopf, M. F. Cohen, D. Lischinski, M. Uyttendaele, "Joint bilateral
upsampling", ACM TOG 26(3), 2007.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from ..errors import StereofxError

__all__ = ["upsample_disparity"]


@njit(cache=True, parallel=True, fastmath=True)
def _jbu(dlow, glow, gfull, fy, fx, sig_s, sig_r, tol, gain):
    ml, nl = dlow.shape
    m, n = gfull.shape
    out = np.empty((m, n), np.float32)
    inv_s = -0.5 / (sig_s * sig_s)
    inv_r = -0.5 / (sig_r * sig_r)
    for y in prange(m):
        cand = np.empty(9, np.float32)
        wts = np.empty(9, np.float32)
        v = (y + 0.5) * fy - 0.5
        iv = min(max(int(np.floor(v + 0.5)), 0), ml - 1)
        for x in range(n):
            u = (x + 0.5) * fx - 0.5
            iu = min(max(int(np.floor(u + 0.5)), 0), nl - 1)
            g = gfull[y, x]
            k = 0
            w_nan = np.float32(0.0)
            for qy in range(max(iv - 1, 0), min(iv + 2, ml)):
                for qx in range(max(iu - 1, 0), min(iu + 2, nl)):
                    dy = qy - v
                    dx = qx - u
                    dg = glow[qy, qx] - g
                    w = np.float32(np.exp(inv_s * (dx * dx + dy * dy) + inv_r * dg * dg)) + np.float32(1e-12)
                    d = dlow[qy, qx]
                    if np.isfinite(d):
                        cand[k] = d
                        wts[k] = w
                        k += 1
                    else:
                        w_nan += w
            best_s = np.float32(-1.0)
            best = 0
            for i in range(k):
                sup = np.float32(0.0)
                for j in range(k):
                    if abs(cand[j] - cand[i]) <= tol:
                        sup += wts[j]
                if sup > best_s:
                    best_s = sup
                    best = i
            if k == 0 or best_s < w_nan:
                out[y, x] = np.nan
                continue
            acc = np.float32(0.0)
            for j in range(k):
                if abs(cand[j] - cand[best]) <= tol:
                    acc += wts[j] * cand[j]
            out[y, x] = gain * acc / best_s
    return out


def upsample_disparity(disparity, guide, *, guide_low=None, sigma_spatial: float = 0.7, sigma_range: float = 0.08,
                       tolerance: float = 1.0) -> np.ndarray:
    """Joint bilateral upsampling of a low-resolution disparity to ``guide``'s size.

    Parameters
    ----------
    disparity : (m, n) float32
        Disparity of the downscaled pair, low-resolution pixels, NaN invalid.
    guide : (M, N) float32 in [0, 1]
        Full-resolution grey image (:func:`reference.stereo.costs.to_gray` of the left image).
    guide_low : (m, n) float32, optional
        The guide at the disparity's size (default: area-downscaled ``guide``).
    sigma_spatial : float
        Spatial weight's standard deviation, low-resolution pixels.
    sigma_range : float
        Grey-value weight's standard deviation (grey in [0, 1]).
    tolerance : float
        Candidates within this many low-resolution pixels support each other.

    Returns
    -------
    (M, N) float32
        Disparity in full-resolution pixels (values × ``N / n``), NaN invalid.
    """
    import cv2

    d = np.ascontiguousarray(disparity, dtype=np.float32)
    g = np.ascontiguousarray(guide, dtype=np.float32)
    if d.ndim != 2 or g.ndim != 2:
        raise StereofxError(f"upsampling needs a 2-D disparity and a 2-D guide, got {d.shape} and {g.shape}")
    if not (sigma_spatial > 0 and sigma_range > 0 and tolerance >= 0):
        raise StereofxError(f"sigma_spatial and sigma_range must be > 0 and tolerance ≥ 0, got "
                            f"{sigma_spatial!r}, {sigma_range!r}, {tolerance!r}")
    (ml, nl), (m, n) = d.shape, g.shape
    if ml > m or nl > n:
        raise StereofxError(f"disparity ({nl}×{ml}) is larger than the guide ({n}×{m})")
    gl = cv2.resize(g, (nl, ml), interpolation=cv2.INTER_AREA) if guide_low is None else \
        np.ascontiguousarray(guide_low, dtype=np.float32)
    return _jbu(d, gl, g, np.float32(ml / m), np.float32(nl / n), np.float32(sigma_spatial), np.float32(sigma_range),
                np.float32(tolerance), np.float32(n / nl))
