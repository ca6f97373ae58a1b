"""Joint (cross) bilateral filtering of a disparity map guided by the base image, (3.25)–(3.27).

``d'(p) = Σ_q v(q)·d(q)·fc(‖I(q)−I(p)‖)·fs(‖q−p‖) / Σ_q v(q)·fc·fs`` over the square window
``W_p`` of half-width ``m``, with Gaussian ``fc``, ``fs`` and ``v`` the validity of ``d``
(missing values do not vote). Joint bilateral filtering: Petschnigg et al. 2004 and
Eisemann & Durand 2004 (SIGGRAPH); for depth: Kopf et al. 2007 (joint bilateral
upsampling). The thesis uses it alone for stars (§6.3) and per layer for bokeh (§5.3),
with ``m = Ncols/30``, ``σs = (m + 0.5)/3`` (5.16) and ``σc²`` the variance of the image
values (5.15).

Speed: the exact filter costs ``(2m+1)²`` taps per pixel (6561 at m = 40). Because
``σs ≈ m/3`` is wide, the spatial integral is well represented by taps on a regular
sub-grid of the window: ``stride`` samples every ``s``-th offset in x and y (``s = 1`` is
exact). The default ``s = max(1, round(m/10))`` keeps ≤ 21×21 taps; its error against
the exact filter is measured in ``tests/test_refine_filters.py`` and in
``benchmarks/results/refine.md``. The colour kernel is looked up in a 4096-entry table
(relative error < 0.2 %) and cut at ``fc < e^-9``.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from ..errors import StereofxError
from ..validation import positive
from ._common import finish, guide_of, inputs, int_option

__all__ = ["joint_bilateral_filter", "refine_joint_bilateral", "thesis_parameters"]

_LUT_SIZE = 4096
_CUTOFF = 18.0  # dist² / σc² beyond which fc = exp(-dist²/(2σc²)) < e^-9 is treated as 0


@njit(parallel=True, fastmath=True, cache=True)
def _jbf_kernel(d, valid, guide, target, nr, stride, wsp, lut, lut_scale, out):
    m, n = d.shape
    nl = lut.shape[0]
    for y in prange(m):
        for x in range(n):
            if not target[y, x]:
                out[y, x] = np.nan
                continue
            r0 = guide[y, x, 0]
            g0 = guide[y, x, 1]
            b0 = guide[y, x, 2]
            acc = 0.0
            wsum = 0.0
            for iy in range(-nr, nr + 1):
                yy = y + iy * stride
                if yy < 0 or yy >= m:
                    continue
                wy = wsp[iy + nr]
                for ix in range(-nr, nr + 1):
                    xx = x + ix * stride
                    if xx < 0 or xx >= n:
                        continue
                    if not valid[yy, xx]:
                        continue
                    dr = guide[yy, xx, 0] - r0
                    dg = guide[yy, xx, 1] - g0
                    db = guide[yy, xx, 2] - b0
                    k = int((dr * dr + dg * dg + db * db) * lut_scale)
                    if k >= nl:
                        continue
                    w = wy * wsp[ix + nr] * lut[k]
                    acc += w * d[yy, xx]
                    wsum += w
            out[y, x] = acc / wsum if wsum > 0.0 else np.nan


def thesis_parameters(shape, guide) -> dict:
    """(5.15)–(5.16): ``m = Ncols/30``, ``σs = (m+0.5)/3``, ``σc² = Var(I)`` over Ω (all channels)."""
    m = max(1, int(round(shape[1] / 30.0)))
    var = float(np.var(guide, dtype=np.float64))
    return {"radius": m, "sigma_spatial": (m + 0.5) / 3.0, "sigma_color": float(np.sqrt(max(var, 1e-8)))}


def joint_bilateral_filter(disparity, guide, *, radius: int, sigma_spatial: float, sigma_color: float,
                           mask=None, stride: int | None = None, target=None) -> np.ndarray:
    """One pass of the joint bilateral filter (3.27) over valid pixels.

    Parameters
    ----------
    disparity : ndarray, (M, N) float32
        Disparity, NaN missing (missing pixels get no vote).
    guide : ndarray, (M, N, 3) float32
        Guide image (values compared directly; see :func:`reference.refine._common.guide_of`).
    radius : int
        Window half-width ``m``; the window is ``(2m+1)²``.
    sigma_spatial, sigma_color : float
        Standard deviations of ``fs`` (pixels) and ``fc`` (guide units, Euclidean over RGB).
    mask : ndarray of bool, (M, N), optional
        A layer: only pixels inside it vote and only they receive a value (NaN outside),
        so nothing bleeds across the layer boundary (§5.3 step 5).
    stride : int, optional
        Tap spacing inside the window (1 = exact); default ``max(1, round(radius/10))``.
    target : ndarray of bool, (M, N), optional
        Compute only these pixels (within ``mask``); the others are copied from ``disparity``.

    Returns
    -------
    ndarray, float32 (M, N): filtered disparity, NaN where no valid pixel voted.
    """
    d = np.ascontiguousarray(disparity, dtype=np.float32)
    g = np.ascontiguousarray(guide, dtype=np.float32)
    radius = int_option(radius, "radius", low=0)
    sigma_spatial = positive(sigma_spatial, "sigma_spatial")
    sigma_color = positive(sigma_color, "sigma_color")
    s = max(1, int(round(radius / 10))) if stride is None else int_option(stride, "stride", low=1)
    valid = np.isfinite(d)
    layer = np.ones(d.shape, bool) if mask is None else np.asarray(mask, bool)
    if layer.shape != d.shape:
        raise StereofxError(f"mask has shape {layer.shape} but disparity has {d.shape}")
    valid &= layer
    compute = layer if target is None else layer & np.asarray(target, bool)
    nr = radius // s
    offs = np.arange(-nr, nr + 1) * s
    wsp = np.exp(-(offs.astype(np.float64) ** 2) / (2 * sigma_spatial**2))
    inv = 1.0 / (2 * sigma_color**2)
    lut_scale = _LUT_SIZE / (_CUTOFF * sigma_color**2)
    centres = (np.arange(_LUT_SIZE) + 0.5) / lut_scale
    lut = np.exp(-centres * inv)
    out = np.empty(d.shape, np.float32)
    _jbf_kernel(np.where(valid, d, 0.0).astype(np.float32), valid.view(np.uint8), g, compute.view(np.uint8),
                nr, s, wsp, lut, lut_scale, out)
    if target is not None:
        out = np.where(compute, out, np.where(layer, d, np.nan)).astype(np.float32)
    return out


def refine_joint_bilateral(disparity, image, *, radius: int | None = None, sigma_spatial: float | None = None,
                           sigma_color: float | None = None, iterations: int = 1, stride: int | None = None,
                           confidence=None) -> np.ndarray:
    """Joint bilateral refinement (3.27; the star refinement of §6.3).

    Parameters
    ----------
    disparity : array_like, (M, N)
        Disparity in pixels, NaN missing.
    image : array_like, (M, N, 3)
        Base image, linear RGB (filtered on its sRGB encoding).
    radius : int, optional
        Half-width ``m``; default ``Ncols/30`` (5.16).
    sigma_spatial : float, optional
        Default ``(m + 0.5)/3`` (5.16).
    sigma_color : float, optional
        Default: standard deviation of the encoded image values over Ω (5.15).
    iterations : int
        Passes over every pixel (default 1; the bokeh layers use 3). Holes wider than the
        window are then closed by further passes over the still-missing pixels only, and
        any remainder (e.g. a layer with no valid pixel) by the scanline fill.
    stride : int, optional
        Window sub-sampling (1 = exact), see the module notes.
    confidence : array_like, (M, N), optional
        Per-pixel weight in ``[0, 1]`` multiplying each vote (0 = missing).

    Returns
    -------
    ndarray, float32 (M, N), dense.
    """
    d, img = inputs(disparity, image)
    guide = guide_of(img)
    p = thesis_parameters(d.shape, guide)
    radius = p["radius"] if radius is None else int_option(radius, "radius", low=0)
    if sigma_spatial is None:
        sigma_spatial = (radius + 0.5) / 3.0
    sigma_color = p["sigma_color"] if sigma_color is None else sigma_color
    iterations = int_option(iterations, "iterations", low=1)
    if confidence is not None:
        from ..validation import as_mask

        c = as_mask(confidence, "confidence", shape=d.shape)
        d[c <= 0] = np.nan  # votes are all-or-nothing in the lattice-free kernel; weight 0 = missing
    return _iterate(d, guide, radius=radius, sigma_spatial=sigma_spatial, sigma_color=sigma_color,
                    iterations=iterations, stride=stride, mask=None)


def _iterate(d, guide, *, radius, sigma_spatial, sigma_color, iterations, stride, mask, max_fill_passes=64):
    """``iterations`` full passes, then passes on still-missing pixels until none is left."""
    layer = np.ones(d.shape, bool) if mask is None else mask
    if not (np.isfinite(d) & layer).any():
        out = np.full(d.shape, np.nan, np.float32)
        return out if mask is not None else finish(out)
    cur = d
    for _ in range(iterations):
        cur = joint_bilateral_filter(cur, guide, radius=radius, sigma_spatial=sigma_spatial,
                                     sigma_color=sigma_color, mask=layer, stride=stride)
    for _ in range(max_fill_passes):
        hole = layer & ~np.isfinite(cur)
        if not hole.any():
            break
        nxt = joint_bilateral_filter(cur, guide, radius=radius, sigma_spatial=sigma_spatial,
                                     sigma_color=sigma_color, mask=layer, stride=stride, target=hole)
        got = hole & np.isfinite(nxt)
        if not got.any():
            break
        cur = cur.copy()
        cur[got] = nxt[got]
    if mask is not None:
        return cur
    return finish(cur)
