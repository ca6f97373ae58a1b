"""Coarse-to-fine census SGM with a per-pixel disparity range (memory ∝ pixels, not pixels × range).

A full-range SGM at 12 MP with 400 disparities needs ``M·N·D`` ≈ 4.8·10⁹ costs — and two
aggregated volumes as large again. Following tSGM (Rothermel et al. 2012, the hierarchical
SGM of the SURE photogrammetry suite), the matcher here

1. runs the ordinary full-range SGM (:mod:`reference.stereo.sgm`) at the finest pyramid
   level whose ``M·N·D`` fits :data:`FULL_RANGE_LABELS` (a factor 2 per level, area
   averaging);
2. at each finer level gives every pixel its own search range ``[lo, hi]``: the min and max
   of the doubled coarser disparity in its 5×5 neighbourhood, widened by ``band``
   (so both sides of a depth edge stay in reach); where the coarser disparity is invalid
   (occlusions, failed checks), the range spans the nearest valid values to the left and
   right in the row (an occlusion lies between its two neighbours' disparities);
3. stores costs and aggregated costs for those labels only, in a ragged array (one
   offset per pixel), and runs the same 8-path aggregation, penalties (3.24), winner,
   uniqueness, left–right check, sub-pixel fit, median and speckle filter on it. A label
   missing from the neighbour's range is reached only by a jump (``P2``), exactly as in
   the full-range recursion with that label's cost unknown.

Memory per fine level: ``5 bytes × Σ range widths`` (one uint8 cost, two uint16 sweeps)
plus a few bytes per pixel — typically 8–12 labels per pixel instead of ``D``. Unlike the
older :mod:`reference.stereo.isgm` (which masks a full-range volume) nothing of size
``M·N·D`` is ever allocated.

Reference: M. Rothermel, K. Wenzel, D. Fritsch, N. Haala, "SURE: Photogrammetric surface
reconstruction from imagery", LC3D Workshop, 2012 (tSGM).
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from ..errors import StereofxError
from .costs import _ctpop
from .sgm import _penalty  # the one (3.24) jump penalty of both aggregations
from .subpixel import fit_offset

__all__ = ["FULL_RANGE_LABELS", "coarse_to_fine", "range_limits", "full_range_bytes", "ranged_bytes"]

#: Largest ``M·N·(D+1)`` matched with one full-range volume (~5 bytes a label: 320 MB).
#: Middlebury-size pairs (741×500×64 = 24 M) stay on the full-range path, bigger ones go
#: coarse-to-fine from the finest level that fits.
FULL_RANGE_LABELS = 64 * 2**20

_BIG = 16000


def full_range_bytes(m: int, n: int, labels: int) -> int:
    """Peak extra bytes of a full-range SGM at ``m×n`` with ``labels`` disparities: uint8 costs,
    two uint16 sweeps, census words and the float32 outputs."""
    return m * n * (5 * labels + 40)


def ranged_bytes(m: int, n: int, total_labels: int) -> int:
    """Peak extra bytes of one ranged level: ragged costs and sweeps, offsets, ranges, census words."""
    return 5 * total_labels + m * n * 48


# ----------------------------------------------------------------------------- ranges
@njit(cache=True, parallel=True)
def _row_fill(d):
    """Per pixel, the nearest valid value to the left and to the right in its row (NaN if none)."""
    m, n = d.shape
    left = np.empty((m, n), np.float32)
    right = np.empty((m, n), np.float32)
    for y in prange(m):
        last = np.float32(np.nan)
        for x in range(n):
            if np.isfinite(d[y, x]):
                last = d[y, x]
            left[y, x] = last
        last = np.float32(np.nan)
        for x in range(n - 1, -1, -1):
            if np.isfinite(d[y, x]):
                last = d[y, x]
            right[y, x] = last
    return left, right


def range_limits(prior, shape, *, max_disparity: int, band: int = 3, size: int = 5):
    """Per-pixel search range for the finer level: ``(lo, count)`` int32 ``shape``.

    ``prior`` is the coarser level's disparity (coarse pixels, NaN invalid); ``shape`` the
    finer level's ``(M, N)`` (about twice the prior's). Labels ``lo … lo + count − 1``.
    """
    import cv2

    p = np.ascontiguousarray(prior, dtype=np.float32)
    fl, fr = _row_fill(p)
    lo_c = np.fmin(fl, fr)  # NaN only where the whole row is invalid
    hi_c = np.fmax(fl, fr)
    ok = np.isfinite(p)
    lo_c = np.where(ok, p, lo_c)
    hi_c = np.where(ok, p, hi_c)
    empty = ~np.isfinite(lo_c)
    lo_c = np.where(empty, 0.0, lo_c).astype(np.float32)
    hi_c = np.where(empty, max_disparity / 2.0, hi_c).astype(np.float32)
    m, n = shape
    lo_f = cv2.resize(lo_c, (n, m), interpolation=cv2.INTER_NEAREST) * 2.0
    hi_f = cv2.resize(hi_c, (n, m), interpolation=cv2.INTER_NEAREST) * 2.0
    kernel = np.ones((size, size), np.uint8)
    lo_f = cv2.erode(lo_f, kernel, borderType=cv2.BORDER_REPLICATE)
    hi_f = cv2.dilate(hi_f, kernel, borderType=cv2.BORDER_REPLICATE)
    lo = np.clip(np.floor(lo_f) - band, 0, max_disparity).astype(np.int32)
    hi = np.clip(np.ceil(hi_f) + band, 0, max_disparity).astype(np.int32)
    return lo, (hi - lo + 1).astype(np.int32)


# ----------------------------------------------------------------------------- ragged costs
@njit(cache=True, parallel=True)
def _ragged_census(cl, cr, lo, cnt, off, worst):
    m, n = lo.shape
    out = np.empty(off[-1], np.uint8)
    for y in prange(m):
        for x in range(n):
            o = off[y * n + x]
            a = cl[y, x, 0]
            for k in range(cnt[y, x]):
                xr = x - (lo[y, x] + k)
                out[o + k] = _ctpop(a ^ cr[y, xr, 0]) if xr >= 0 else worst
    return out


# ----------------------------------------------------------------------------- aggregation
@njit(cache=True, fastmath=True, inline="always")
def _rstart(cost, o, c, dst, pd, kd, xd, s, w):
    mn = np.int16(_BIG)
    for k in range(c):
        v = np.int16(cost[o + k])
        dst[pd, kd, xd, k + 1] = v
        mn = min(mn, v)
        s[k] = np.uint16(s[k] + np.uint16(w) * np.uint16(v))
    dst[pd, kd, xd, c + 1] = _BIG
    return mn


@njit(cache=True, fastmath=True, inline="always")
def _rstep(cost, o, c, l, src, ps, ks, xs, lq, cq, mq, c1, pen2, dst, pd, kd, xd, s, w):
    """SGM recursion from the neighbour's range ``lq … lq+cq−1`` (buffer ``src[ps, ks, xs]``,
    sentinels at 0 and cq+1) into this pixel's ``l … l+c−1``; labels the neighbour lacks
    are reached by a jump only. In int16 with a branch-free middle part so it vectorises."""
    c1_ = np.int16(c1)
    base = np.int16(mq)
    jump = np.int16(mq + pen2)
    mn = np.int16(_BIG)
    shift = l - lq
    kbeg = min(max(0, -shift), c)  # labels k in [kbeg, kend) exist in the neighbour's range
    kend = max(min(c, cq - shift), kbeg)
    for k in range(kbeg):  # below the neighbour's range: only its lowest label is one step away
        a = min(np.int16(src[ps, ks, xs, 1] + c1_), jump) if k + shift == -1 else jump
        v = np.int16(np.int16(cost[o + k]) + np.int16(a - base))
        dst[pd, kd, xd, k + 1] = v
        mn = min(mn, v)
        s[k] = np.uint16(s[k] + np.uint16(w) * np.uint16(v))
    for k in range(kbeg, kend):
        j = k + shift
        a = min(min(src[ps, ks, xs, j + 1], np.int16(min(src[ps, ks, xs, j], src[ps, ks, xs, j + 2]) + c1_)), jump)
        v = np.int16(np.int16(cost[o + k]) + np.int16(a - base))
        dst[pd, kd, xd, k + 1] = v
        mn = min(mn, v)
        s[k] = np.uint16(s[k] + np.uint16(w) * np.uint16(v))
    for k in range(kend, c):  # above it: only its highest label is one step away
        a = min(np.int16(src[ps, ks, xs, cq] + c1_), jump) if k + shift == cq else jump
        v = np.int16(np.int16(cost[o + k]) + np.int16(a - base))
        dst[pd, kd, xd, k + 1] = v
        mn = min(mn, v)
        s[k] = np.uint16(s[k] + np.uint16(w) * np.uint16(v))
    dst[pd, kd, xd, c + 1] = _BIG
    return mn


@njit(cache=True, fastmath=True)
def _rsweep(cost, off, lo, cnt, gray, sign, diag, c1, p2, edge, wh, wv, wd, wmax, out):
    m, n = lo.shape
    L = np.full((2, 3, n, wmax + 2), _BIG, np.int16)
    Lmin = np.zeros((2, 3, n), np.int16)
    H = np.full((2, 1, 1, wmax + 2), _BIG, np.int16)
    s = np.zeros(wmax, np.uint16)
    hmin = np.int16(0)
    for yi in range(m):
        y = yi if sign > 0 else m - 1 - yi
        py = y - sign
        pc, pp = yi & 1, 1 - (yi & 1)
        for xi in range(n):
            x = xi if sign > 0 else n - 1 - xi
            o = off[y * n + x]
            c = cnt[y, x]
            l = lo[y, x]
            g = gray[y, x]
            for k in range(c):
                s[k] = 0
            hc = xi & 1
            if xi == 0:
                hmin = _rstart(cost, o, c, H, hc, 0, 0, s, wh)
            else:
                qx = x - sign
                hmin = _rstep(cost, o, c, l, H, 1 - hc, 0, 0, lo[y, qx], cnt[y, qx], hmin, c1,
                              _penalty(g, gray[y, qx], c1, p2, edge), H, hc, 0, 0, s, wh)
            if yi == 0:
                Lmin[pc, 0, x] = _rstart(cost, o, c, L, pc, 0, x, s, wv)
            else:
                Lmin[pc, 0, x] = _rstep(cost, o, c, l, L, pp, 0, x, lo[py, x], cnt[py, x], Lmin[pp, 0, x], c1,
                                        _penalty(g, gray[py, x], c1, p2, edge), L, pc, 0, x, s, wv)
            if diag:
                for k in range(1, 3):
                    qx = x - sign if k == 1 else x + sign
                    if yi == 0 or qx < 0 or qx >= n:
                        Lmin[pc, k, x] = _rstart(cost, o, c, L, pc, k, x, s, wd)
                    else:
                        Lmin[pc, k, x] = _rstep(cost, o, c, l, L, pp, k, qx, lo[py, qx], cnt[py, qx],
                                                Lmin[pp, k, qx], c1, _penalty(g, gray[py, qx], c1, p2, edge),
                                                L, pc, k, x, s, wd)
            for k in range(c):
                out[o + k] = s[k]
    return out


@njit(cache=True, parallel=True)
def _raggregate2(cost, off, lo, cnt, gray, diag, c1, p2, edge, wh, wv, wd, wmax):
    out = np.empty((2, cost.size), np.uint16)
    for t in prange(2):
        _rsweep(cost, off, lo, cnt, gray, 1 if t == 0 else -1, diag, c1, p2, edge, wh, wv, wd, wmax, out[t])
    return out


@njit(cache=True, parallel=True)
def _rfinish(two, off, lo, cnt, ratio, mode, lr_tol, dmax):
    """Winner, uniqueness, sub-pixel fit and left–right check on the ragged sweeps."""
    m, n = lo.shape
    out = np.full((m, n), np.nan, np.float32)
    for y in prange(m):
        rbest = np.full(n, 2**31 - 1, np.int64)
        rdisp = np.full(n, -1, np.int64)
        best = np.zeros(n, np.int64)
        ok = np.zeros(n, np.bool_)
        for x in range(n):
            o = off[y * n + x]
            c = cnt[y, x]
            l = lo[y, x]
            bv = np.int64(2**62)
            b = 0
            for k in range(c):
                v = np.int64(two[0, o + k]) + np.int64(two[1, o + k])
                if v < bv:
                    bv = v
                    b = k
                xr = x - (l + k)
                if xr >= 0 and v < rbest[xr]:
                    rbest[xr] = v
                    rdisp[xr] = l + k
            second = np.int64(2**62)
            for k in range(c):
                if k < b - 1 or k > b + 1:
                    v = np.int64(two[0, o + k]) + np.int64(two[1, o + k])
                    if v < second:
                        second = v
            best[x] = l + b
            ok[x] = not (ratio > 0 and second < 2**62 and bv >= (1.0 - ratio) * second)
            if ok[x] and l + b <= dmax:
                fo = 0.0
                if 0 < b < c - 1:
                    fo = fit_offset(np.float64(np.int64(two[0, o + b - 1]) + two[1, o + b - 1]), np.float64(bv),
                                    np.float64(np.int64(two[0, o + b + 1]) + two[1, o + b + 1]), mode)
                out[y, x] = l + b + fo
        if lr_tol >= 0:
            for x in range(n):
                xr = x - best[x]
                if xr < 0 or rdisp[xr] < 0 or abs(rdisp[xr] - best[x]) > lr_tol:
                    out[y, x] = np.nan
        for x in range(n):
            if not ok[x]:
                out[y, x] = np.nan
    return out


# ----------------------------------------------------------------------------- driver
def _pyramid(gl, gr, levels):
    import cv2

    out = [(gl, gr)]
    for _ in range(levels):
        a, b = out[-1]
        size = ((a.shape[1] + 1) // 2, (a.shape[0] + 1) // 2)
        out.append((cv2.resize(a, size, interpolation=cv2.INTER_AREA), cv2.resize(b, size, interpolation=cv2.INTER_AREA)))
    return out


def coarsest_level(m: int, n: int, max_disparity: int, *, full_range_labels: int = FULL_RANGE_LABELS) -> int:
    """Finest pyramid level ``k`` (factor ``2^k``) whose full-range volume fits ``full_range_labels``."""
    k = 0
    while True:
        mk, nk = -(-m // 2**k), -(-n // 2**k)
        dk = min(-(-max_disparity // 2**k), nk - 1)
        if mk * nk * (dk + 1) <= full_range_labels or min(mk, nk) < 32 or dk < 8:
            return k
        k += 1


def coarse_to_fine(gl, gr, *, max_disparity: int, radius, c1: float, p2: float, edge_threshold: float,
                   paths: int, path_weights, subpixel: str, lr_tolerance, uniqueness: float, speckle_size,
                   speckle_diff: float, median: bool, band: int = 3, full_range_labels: int = FULL_RANGE_LABELS,
                   bar=None) -> np.ndarray:
    """Census SGM of a large pair: full range at the coarsest level that fits, ranged above it.

    ``gl``, ``gr`` are the grey images (:func:`reference.stereo.costs.to_gray`); other
    parameters as :func:`reference.stereo.sgm.sgm`. Returns ``(M, N)`` float32, NaN invalid.
    """
    from .. import memory
    from .checks import median3, remove_speckles
    from .costs import census_transform, window_radius
    from .sgm import _check_penalties, _sweeps, finish, quantized_cost
    from .subpixel import SUBPIXEL

    ry, rx = window_radius(radius, "census")
    npx = (2 * ry + 1) * (2 * rx + 1)
    if npx > 64:
        raise StereofxError(f"coarse-to-fine census SGM takes windows up to 64 pixels, got {2 * ry + 1}×{2 * rx + 1}")
    if int(band) != band or band < 1:
        raise StereofxError(f"band must be an integer ≥ 1, got {band!r}")
    if subpixel not in SUBPIXEL:
        raise StereofxError(f"unknown subpixel method {subpixel!r}; choose from {', '.join(SUBPIXEL)}")
    m, n = gl.shape
    k0 = coarsest_level(m, n, int(max_disparity), full_range_labels=int(full_range_labels))
    grays = _pyramid(gl, gr, k0)
    w = _check_penalties(paths, c1, p2, edge_threshold, path_weights, npx)
    ic1 = int(round(c1))
    # coarsest level: the ordinary full-range SGM
    cgl, cgr = grays[k0]
    dk = min(-(-int(max_disparity) // 2**k0), cgl.shape[1] - 1)
    memory.require(full_range_bytes(cgl.shape[0], cgl.shape[1], dk + 1),
                   f"matching {n}×{m} with disparities 0…{int(max_disparity)} (coarsest level {cgl.shape[1]}×"
                   f"{cgl.shape[0]})")
    q, _, _, _ = quantized_cost(cgl, cgr, cost="census", max_disparity=dk, radius=(ry, rx))
    two = _sweeps(q, cgl, paths=paths, c1=c1, p2=max(p2, c1), edge_threshold=edge_threshold, path_weights=w)
    del q

    def speckles(level_shape):
        if speckle_size is None:
            return max(4, int(round(level_shape[0] * level_shape[1] / 2000)))
        return int(speckle_size)

    prior = finish(two, max_disparity=dk, subpixel=subpixel, lr_tolerance=lr_tolerance, uniqueness=uniqueness,
                   speckle_size=speckles(cgl.shape), speckle_diff=speckle_diff, median=median)
    del two
    if bar is not None:
        bar.update(note=f"level {k0} (full range)")
    for k in range(k0 - 1, -1, -1):
        fgl, fgr = grays[k]
        mk, nk = fgl.shape
        dk = min(-(-int(max_disparity) // 2**k), nk - 1)
        lo, cnt = range_limits(prior, (mk, nk), max_disparity=dk, band=int(band))
        off = np.zeros(mk * nk + 1, np.int64)
        np.cumsum(cnt.ravel(), out=off[1:])
        total = int(off[-1])
        memory.require(ranged_bytes(mk, nk, total), f"matching {n}×{m} with disparities 0…{int(max_disparity)} "
                       f"(level {nk}×{mk}, {total / (mk * nk):.1f} disparities a pixel)")
        cl = census_transform(fgl, radius=(ry, rx))
        cr = census_transform(fgr, radius=(ry, rx))
        cost = _ragged_census(cl, cr, lo, cnt, off, np.uint8(npx))
        del cl, cr
        g = np.ascontiguousarray(fgl, dtype=np.float32)
        two = _raggregate2(cost, off, lo, cnt, g, paths == 8, np.int32(ic1), np.float32(max(p2, c1)),
                           np.float32(edge_threshold), np.int32(w[0]), np.int32(w[1]), np.int32(w[2]),
                           int(cnt.max()))
        del cost
        d = _rfinish(two, off, lo, cnt, float(uniqueness), SUBPIXEL.index(subpixel),
                     -1.0 if lr_tolerance is None else float(lr_tolerance), int(dk))
        del two, off, lo, cnt
        if median:
            d = median3(d)
        ss = speckles((mk, nk))
        if ss:
            d = remove_speckles(d, max_size=ss, max_diff=speckle_diff)
        prior = d
        if bar is not None:
            bar.update(note=f"level {k}")
    return prior
