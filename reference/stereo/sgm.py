"""Semi-global matching (Hirschmüller 2008) with the thesis' smoothness term (3.24).

Energy (3.14) ``E(d) = Σ_p [C(p, d_p) + Σ_{q∈A(p)} Esmooth(d_p, d_q)]`` is approximated by
aggregating the data cost along 4 or 8 straight scanlines ending at each pixel,

``L_r(p, d) = C(p, d) + min(L_r(p−r, d), L_r(p−r, d±1) + c1, min_k L_r(p−r, k) + P2(p)) − min_k L_r(p−r, k)``

summing ``S(p, d) = Σ_r L_r(p, d)`` and taking the winner. The jump penalty follows (3.24),
``c2 / |Ib(p) − Ib(p−r)|``, reduced across intensity edges. The denominator is clamped to
``edge_threshold`` grey levels (0–255 scale) and written here with ``p2`` the penalty of
a jump inside a flat region::

    P2(p) = max(c1, p2 · edge_threshold / max(|ΔI|·255, edge_threshold))

which is (3.24) with ``c2 = p2 · edge_threshold`` (and ``P2 ≥ c1`` always).

Aggregation is compiled with numba; the paths are split between two threads (each
sums into its own buffer), so memory is ``3 · M · N · D`` float32 at most.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from ..errors import StereofxError

__all__ = ["aggregate", "DIRECTIONS", "winner_take_all", "right_disparity"]

#: (dy, dx) scanline directions: the first 4 for ``paths=4``, all 8 for ``paths=8``.
DIRECTIONS = np.array([(0, 1), (0, -1), (1, 0), (-1, 0), (1, 1), (1, -1), (-1, 1), (-1, -1)], np.int64)

_BIG = np.float32(1e30)


@njit(cache=True, fastmath=True)
def _path(cost, gray, dy, dx, c1, p2, edge, weight, out):
    """Aggregate one direction and add ``weight · L_r`` to ``out``. NaN costs must be replaced beforehand."""
    m, n, nd = cost.shape
    prev = np.empty((n, nd), np.float32)
    cur = np.empty((n, nd), np.float32)
    prev_min = np.empty(n, np.float32)
    cur_min = np.empty(n, np.float32)
    ys0, ys1, ysd = (0, m, 1) if dy >= 0 else (m - 1, -1, -1)
    xs0, xs1, xsd = (0, n, 1) if dx >= 0 else (n - 1, -1, -1)
    for y in range(ys0, ys1, ysd):
        for x in range(xs0, xs1, xsd):
            py, px = y - dy, x - dx
            inside = 0 <= py < m and 0 <= px < n
            if not inside:
                mn = _BIG
                for d in range(nd):
                    v = cost[y, x, d]
                    cur[x, d] = v
                    if v < mn:
                        mn = v
                cur_min[x] = mn
                for d in range(nd):
                    out[y, x, d] += weight * cur[x, d]
                continue
            if dy == 0:
                lp = cur[px]
                lmin = cur_min[px]
            else:
                lp = prev[px]
                lmin = prev_min[px]
            diff = abs(gray[y, x] - gray[py, px]) * 255.0
            pen2 = p2 * edge / max(diff, edge)
            if pen2 < c1:
                pen2 = c1
            jump = lmin + pen2
            mn = _BIG
            for d in range(nd):
                best = lp[d]
                if d > 0:
                    v = lp[d - 1] + c1
                    if v < best:
                        best = v
                if d < nd - 1:
                    v = lp[d + 1] + c1
                    if v < best:
                        best = v
                if jump < best:
                    best = jump
                v = cost[y, x, d] + best - lmin
                cur[x, d] = v
                if v < mn:
                    mn = v
            cur_min[x] = mn
            for d in range(nd):
                out[y, x, d] += weight * cur[x, d]
        if dy != 0:
            prev, cur = cur, prev
            prev_min, cur_min = cur_min, prev_min
    return out


@njit(cache=True, parallel=True)
def _aggregate(cost, gray, dirs, weights, c1, p2, edge, nthreads):
    m, n, nd = cost.shape
    bufs = np.zeros((nthreads, m, n, nd), np.float32)
    for t in prange(nthreads):
        for k in range(t, dirs.shape[0], nthreads):
            _path(cost, gray, dirs[k, 0], dirs[k, 1], c1, p2, edge, weights[k], bufs[t])
    total = bufs[0]
    for t in range(1, nthreads):
        total += bufs[t]
    return total


def aggregate(cost, gray, *, paths: int = 8, c1: float = 8.0, p2: float = 96.0, edge_threshold: float = 8.0,
              path_weights=None) -> np.ndarray:
    """SGM cost aggregation ``S(p, d) = Σ_r w_r L_r(p, d)`` (Hirschmüller 2008, eq. 13–14; penalty (3.24)).

    Parameters
    ----------
    cost : (M, N, D) float32
        Data cost (see :func:`reference.stereo.cost_volume`); NaN (no match point) is
        replaced by the pixel's largest valid cost.
    gray : (M, N) float32 in [0, 1]
        Base image the jump penalty adapts to.
    paths : {4, 8}
    c1, p2 : float
        Penalties in cost units: ``c1`` for a 1-pixel step, ``p2`` for a larger jump in a
        flat region (reduced as ``p2 · edge_threshold / |ΔI|`` across edges, never below ``c1``).
    edge_threshold : float
        Grey-level difference (0–255 scale) below which the full ``p2`` applies; > 0.
    path_weights : sequence of float, optional
        One weight per direction (``DIRECTIONS[:paths]``); default all 1.

    Returns
    -------
    (M, N, D) float32
    """
    if paths not in (4, 8):
        raise StereofxError(f"paths must be 4 or 8, got {paths!r}")
    if not (c1 >= 0 and p2 >= c1):
        raise StereofxError(f"penalties need 0 ≤ c1 ≤ p2, got c1={c1!r}, p2={p2!r}")
    if not edge_threshold > 0:
        raise StereofxError(f"edge_threshold must be > 0, got {edge_threshold!r}")
    c = np.array(cost, dtype=np.float32, copy=True)
    bad = ~np.isfinite(c)
    if bad.any():
        with np.errstate(all="ignore"):
            worst = np.nanmax(np.where(bad, -np.inf, c), axis=2, keepdims=True)
        worst = np.where(np.isfinite(worst), worst, 0.0).astype(np.float32)
        c = np.where(bad, worst, c)
    c = np.ascontiguousarray(c)
    w = np.ones(paths, np.float32) if path_weights is None else np.asarray(path_weights, np.float32)
    if w.shape != (paths,) or not np.isfinite(w).all() or (w < 0).any():
        raise StereofxError(f"path_weights must be {paths} non-negative numbers, got {path_weights!r}")
    g = np.ascontiguousarray(gray, dtype=np.float32)
    return _aggregate(c, g, DIRECTIONS[:paths].copy(), w, np.float32(c1), np.float32(p2), np.float32(edge_threshold),
                      2 if paths > 1 else 1)


@njit(cache=True, parallel=True)
def _wta(s):
    m, n, nd = s.shape
    best = np.empty((m, n), np.int64)
    for y in prange(m):
        for x in range(n):
            b = 0
            bv = s[y, x, 0]
            for d in range(1, nd):
                if s[y, x, d] < bv:
                    bv = s[y, x, d]
                    b = d
            best[y, x] = b
    return best


def winner_take_all(volume) -> np.ndarray:
    """Index of the smallest value along the last axis, int64 ``(M, N)``."""
    return _wta(np.ascontiguousarray(volume, dtype=np.float32))


@njit(cache=True, parallel=True)
def _right_wta(s):
    m, n, nd = s.shape
    best = np.full((m, n), -1, np.int64)
    for y in prange(m):
        for xr in range(n):
            bv = np.float32(3e38)
            for d in range(nd):
                xl = xr + d
                if xl >= n:
                    break
                if s[y, xl, d] < bv:
                    bv = s[y, xl, d]
                    best[y, xr] = d
    return best


def right_disparity(volume) -> np.ndarray:
    """Winner-take-all disparity of the right image from a left-based volume: ``argmin_d S(y, xr + d, d)``."""
    return _right_wta(np.ascontiguousarray(volume, dtype=np.float32))


# ----------------------------------------------------------------------------- the matcher
def default_penalties(cost: str, radius) -> tuple[float, float]:
    """``(c1, p2)`` in the cost's units.

    Census: ``c1 ≈ n/9``, ``p2 ≈ 1.37 n`` for an ``n``-pixel window, i.e. 7 and 86 for the
    63-bit 9×7 window (the values of Hernández-Juárez et al. 2016, GPU SGM). ZNCC (range
    ``[0, 2]``): the same fractions of its range. SSD/ZSSD have no natural unit; their
    penalties are set per pair from the median cost (see :func:`sgm`).
    """
    from .costs import window_radius

    ry, rx = window_radius(radius, cost)
    npx = (2 * ry + 1) * (2 * rx + 1)
    if cost == "census":
        return npx / 9.0, npx * 1.37
    if cost == "zncc":
        return 0.22, 2.7
    return float("nan"), float("nan")


def finish(volume, gray_left, *, max_disparity: int, subpixel: str = "parabola", lr_tolerance: float | None = 1.0,
           uniqueness: float = 0.05, speckle_size: int | None = None, speckle_diff: float = 1.0,
           offset=None) -> np.ndarray:
    """Winner-take-all, checks and sub-pixel fit on an aggregated volume → disparity with NaN.

    ``offset`` (int ``(M, N)``, optional) is added to the label index: for banded volumes
    whose label ``k`` at pixel ``p`` means disparity ``offset[p] + k`` (iSGM).
    """
    from .checks import left_right_check, remove_speckles, uniqueness_mask
    from .subpixel import refine_subpixel

    best = winner_take_all(volume)
    disp = refine_subpixel(volume, best, method=subpixel)
    ok = uniqueness_mask(volume, best, ratio=uniqueness)
    if offset is not None:
        disp = disp + offset.astype(np.float32)
    if lr_tolerance is not None:
        if offset is None:
            dr = right_disparity(volume).astype(np.float32)
            dr[dr < 0] = np.nan
        else:
            dr = _banded_right(volume, offset)
        dl_int = (best + (0 if offset is None else offset)).astype(np.float32)
        ok &= left_right_check(dl_int, dr, tolerance=lr_tolerance)
    disp[~ok] = np.nan
    disp[(disp < 0) | (disp > max_disparity)] = np.nan
    m, n = disp.shape
    if speckle_size is None:
        speckle_size = max(4, int(round(m * n / 2000)))
    if speckle_size:
        disp = remove_speckles(disp, max_size=speckle_size, max_diff=speckle_diff)
    return disp.astype(np.float32)


@njit(cache=True, parallel=True)
def _banded_right_impl(s, off, dmax):
    m, n, nb = s.shape
    out = np.full((m, n), np.nan, np.float32)
    for y in prange(m):
        bestv = np.full(n, np.float32(3e38))
        for xl in range(n):
            for k in range(nb):
                d = off[y, xl] + k
                xr = xl - d
                if d < 0 or d > dmax or xr < 0:
                    continue
                v = s[y, xl, k]
                if v < bestv[xr]:
                    bestv[xr] = v
                    out[y, xr] = d
    return out


def _banded_right(volume, offset):
    return _banded_right_impl(np.ascontiguousarray(volume, np.float32), np.ascontiguousarray(offset, np.int64),
                              int(offset.max() + volume.shape[2]))


def sgm(left, right, *, cost: str = "census", max_disparity: int = 64, radius=None, paths: int = 8,
        c1: float | None = None, p2: float | None = None, edge_threshold: float = 8.0, path_weights=None,
        subpixel: str = "parabola", lr_tolerance: float | None = 1.0, uniqueness: float = 0.05,
        speckle_size: int | None = None, speckle_diff: float = 1.0) -> np.ndarray:
    """Semi-global matching: data cost → SGM aggregation (3.24) → winner → checks → sub-pixel.

    Parameters
    ----------
    left, right : (M, N, 3) float32
        Rectified pair, linear RGB ≥ 0 (left is the base image).
    cost : {"census", "zncc", "zssd", "ssd"}
        Data cost (SPEC §1); census (ZCEN) is the default.
    max_disparity : int
        Labels ``0 … max_disparity``.
    radius : int or (ry, rx), optional
        Cost window; default per cost (:data:`reference.stereo.costs.DEFAULT_RADIUS`).
    paths : {4, 8}
        Scanline directions.
    c1, p2 : float, optional
        Smoothness penalties (see :func:`aggregate`); default :func:`default_penalties`.
    edge_threshold : float
        Clamp of the (3.24) denominator, in grey levels (0–255).
    path_weights : sequence, optional
        Per-direction weights.
    subpixel : {"parabola", "equiangular", "none"}
    lr_tolerance : float or None
        Left–right check tolerance in pixels; None disables it.
    uniqueness : float
        Uniqueness ratio (0 disables).
    speckle_size : int, optional
        Remove similar-disparity blobs smaller than this (default ``M·N/2000``); 0 disables.
    speckle_diff : float
        Largest step inside a blob, pixels.

    Returns
    -------
    (M, N) float32
        Disparity in pixels, ``x_right = x_left − d``; NaN where a check failed or no
        match exists (left band ``x < d``).

    References
    ----------
    H. Hirschmüller, "Stereo processing by semiglobal matching and mutual information",
    IEEE TPAMI 30(2), 2008.
    """
    from .costs import COSTS, to_gray, window_radius

    if cost not in COSTS:
        raise StereofxError(f"unknown cost {cost!r}; choose from {', '.join(sorted(COSTS))}")
    gl, gr = to_gray(left, "left image"), to_gray(right, "right image")
    r = window_radius(radius, cost)
    vol = COSTS[cost](gl, gr, max_disparity=max_disparity, radius=r)
    dc1, dp2 = default_penalties(cost, r)
    if not np.isfinite(dc1):
        scale = float(np.nanmedian(vol[::4, ::4])) or 1.0
        dc1, dp2 = 0.1 * scale, 1.2 * scale
    c1 = dc1 if c1 is None else float(c1)
    p2 = dp2 if p2 is None else float(p2)
    s = aggregate(vol, gl, paths=paths, c1=c1, p2=max(p2, c1), edge_threshold=edge_threshold, path_weights=path_weights)
    del vol
    return finish(s, gl, max_disparity=int(max_disparity), subpixel=subpixel, lr_tolerance=lr_tolerance,
                  uniqueness=uniqueness, speckle_size=speckle_size, speckle_diff=speckle_diff)
