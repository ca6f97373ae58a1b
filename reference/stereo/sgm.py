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

Aggregation is compiled with numba in 16-bit integers (census costs are integers; other
costs are quantised, see :func:`quantize_costs`). The 8 paths are grouped into two sweeps
over the rows, as OpenCV's SGBM does: a top-down sweep carries the left-to-right,
downward and both downward-diagonal paths, a bottom-up sweep the other four; each needs
only the previous row's path costs, and the two sweeps run on two threads. A fused pass
then sums them, picks the winner, applies the uniqueness and left–right checks (the
right image's winners come from the same aggregated volume, Hirschmüller 2008 §3.4) and
fits the sub-pixel offset. Memory: the cost volume plus two ``M·N·D`` uint16 volumes — so
large pairs go coarse to fine with per-pixel ranges instead (:mod:`reference.stereo.ranged`).
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from ..errors import StereofxError
from .subpixel import fit_offset

__all__ = ["sgm", "aggregate", "finish", "quantize_costs", "quantized_cost", "default_penalties", "DIRECTIONS",
           "winner_take_all", "right_disparity"]

#: (dy, dx) scanline directions: the first 4 for ``paths=4``, all 8 for ``paths=8``.
DIRECTIONS = np.array([(0, 1), (0, -1), (1, 0), (-1, 0), (1, 1), (1, -1), (-1, 1), (-1, -1)], np.int64)

_BIG = 16000  # sentinel "cost" outside the label range; L_r never exceeds Cmax + P2 < _BIG


# The kernels below index whole buffers instead of taking row views: a numba view costs
# two atomic reference-count updates, which at ~10 views per pixel dominated the run time.


@njit(cache=True, fastmath=True, inline="always")
def _start(cost, y, x, dst, pd, kd, xd, s, w):
    nd = cost.shape[2]
    mn = np.int16(_BIG)
    for d in range(nd):
        v = np.int16(cost[y, x, d])
        dst[pd, kd, xd, d + 1] = v
        mn = min(mn, v)
        s[d] = np.uint16(s[d] + np.uint16(w) * np.uint16(v))
    return mn


@njit(cache=True, fastmath=True, inline="always")
def _step(cost, y, x, src, ps, ks, xs, lmin, c1, pen2, dst, pd, kd, xd, s, w):
    """One SGM recursion step (Hirschmüller 2008 eq. 13) from ``src[ps, ks, xs]`` into
    ``dst[pd, kd, xd]`` (label axis with sentinels at 0 and D+1).

    All in int16 so the loop over ``d`` vectorises at full SIMD width."""
    nd = cost.shape[2]
    c1_ = np.int16(c1)
    base = np.int16(lmin)
    jump = np.int16(lmin + pen2)
    mn = np.int16(_BIG)
    for d in range(nd):
        a = min(min(src[ps, ks, xs, d + 1], np.int16(min(src[ps, ks, xs, d], src[ps, ks, xs, d + 2]) + c1_)), jump)
        v = np.int16(np.int16(cost[y, x, d]) + np.int16(a - base))
        dst[pd, kd, xd, d + 1] = v
        mn = min(mn, v)
        s[d] = np.uint16(s[d] + np.uint16(w) * np.uint16(v))
    return mn


@njit(cache=True, fastmath=True, inline="always")
def _penalty(g0, g1, c1, p2, edge):
    """(3.24) jump penalty: ``p2·edge / max(|ΔI|·255, edge)``, never below ``c1``."""
    diff = abs(g0 - g1) * np.float32(255.0)
    p = np.int32(p2 * edge / max(diff, edge) + np.float32(0.5))
    return max(p, c1)


@njit(cache=True, fastmath=True)
def _sweep(cost, gray, sign, diag, c1, p2, edge, wh, wv, wd, out):
    """One pass over the rows (top-down for ``sign=1``, bottom-up for ``-1``) aggregating the
    horizontal path along ``sign``, the vertical path and (``diag``) both diagonals that
    arrive from the previous row; writes their weighted sum to ``out``."""
    m, n, nd = cost.shape
    L = np.full((2, 3, n, nd + 2), _BIG, np.int16)  # [row parity, direction, x, label]
    Lmin = np.zeros((2, 3, n), np.int16)
    H = np.full((2, 1, 1, nd + 2), _BIG, np.int16)  # horizontal path: [column parity, -, -, label]
    s = np.zeros(nd, np.uint16)
    hmin = np.int16(0)
    for yi in range(m):
        y = yi if sign > 0 else m - 1 - yi
        py = y - sign
        pc, pp = yi & 1, 1 - (yi & 1)
        for xi in range(n):
            x = xi if sign > 0 else n - 1 - xi
            g = gray[y, x]
            for d in range(nd):
                s[d] = 0
            hc = xi & 1
            if xi == 0:
                hmin = _start(cost, y, x, H, hc, 0, 0, s, wh)
            else:
                hmin = _step(cost, y, x, H, 1 - hc, 0, 0, hmin, c1, _penalty(g, gray[y, x - sign], c1, p2, edge),
                             H, hc, 0, 0, s, wh)
            if yi == 0:
                Lmin[pc, 0, x] = _start(cost, y, x, L, pc, 0, x, s, wv)
            else:
                Lmin[pc, 0, x] = _step(cost, y, x, L, pp, 0, x, Lmin[pp, 0, x], c1,
                                       _penalty(g, gray[py, x], c1, p2, edge), L, pc, 0, x, s, wv)
            if diag:
                for k in range(1, 3):
                    qx = x - sign if k == 1 else x + sign
                    if yi == 0 or qx < 0 or qx >= n:
                        Lmin[pc, k, x] = _start(cost, y, x, L, pc, k, x, s, wd)
                    else:
                        Lmin[pc, k, x] = _step(cost, y, x, L, pp, k, qx, Lmin[pp, k, qx], c1,
                                               _penalty(g, gray[py, qx], c1, p2, edge), L, pc, k, x, s, wd)
            for d in range(nd):
                out[y, x, d] = s[d]
    return out


@njit(cache=True, parallel=True)
def _aggregate2(cost, gray, diag, c1, p2, edge, wh, wv, wd):
    m, n, nd = cost.shape
    out = np.empty((2, m, n, nd), np.uint16)
    for t in prange(2):
        _sweep(cost, gray, 1 if t == 0 else -1, diag, c1, p2, edge, wh, wv, wd, out[t])
    return out


def quantize_costs(cost, *, levels: int = 1023):
    """Integer costs for the compiled aggregation: ``(uint16 volume, scale)``.

    Integer-valued costs (census) keep their values (``scale = 1``); others are scaled so
    the 99.5th percentile maps to ``levels`` and clipped. NaN (no match point) becomes the
    largest cost.
    """
    c = np.asarray(cost, dtype=np.float32)
    finite = np.isfinite(c)
    sample = c[::3, ::3][finite[::3, ::3]]
    if sample.size == 0:
        return np.zeros(c.shape, np.uint16), 1.0
    top = float(np.max(sample))
    if np.array_equal(sample, np.round(sample)) and top <= levels:
        scale = 1.0
        worst = float(np.nanmax(c))
    else:
        ref = float(np.percentile(sample, 99.5)) or top or 1.0
        scale = levels / ref
        worst = float(levels)
    q = np.where(finite, np.minimum(np.round(c * scale), levels), worst)
    return q.astype(np.uint16), scale


def _check_penalties(paths, c1, p2, edge_threshold, path_weights, cmax):
    if paths not in (4, 8):
        raise StereofxError(f"paths must be 4 or 8, got {paths!r}")
    if not (np.isfinite(c1) and np.isfinite(p2) and 0 <= c1 <= p2):
        raise StereofxError(f"penalties need 0 ≤ c1 ≤ p2, got c1={c1!r}, p2={p2!r}")
    if not (np.isfinite(edge_threshold) and edge_threshold > 0):
        raise StereofxError(f"edge_threshold must be > 0, got {edge_threshold!r}")
    w = (1, 1, 1) if path_weights is None else tuple(path_weights)
    if len(w) != 3 or any((not float(v).is_integer()) or v < 0 for v in w):
        raise StereofxError(f"path_weights must be three non-negative integers (horizontal, vertical, diagonal), "
                            f"got {path_weights!r}")
    w = tuple(int(v) for v in w)
    per_sweep = (w[0] + w[1] + (2 * w[2] if paths == 8 else 0)) * (cmax + p2)
    if per_sweep >= 65535:
        raise StereofxError(f"penalties/weights too large for 16-bit aggregation (c1={c1}, p2={p2}, weights={w})")
    return w


def _sweeps(qcost, gray, *, paths, c1, p2, edge_threshold, path_weights):
    cmax = int(qcost.max()) if qcost.size else 0
    w = _check_penalties(paths, c1, p2, edge_threshold, path_weights, cmax)
    g = np.ascontiguousarray(gray, dtype=np.float32)
    return _aggregate2(np.ascontiguousarray(qcost), g, paths == 8, np.int32(round(c1)), np.float32(p2),
                       np.float32(edge_threshold), np.int32(w[0]), np.int32(w[1]), np.int32(w[2]))


def aggregate(cost, gray, *, paths: int = 8, c1: float = 7.0, p2: float = 86.0, edge_threshold: float = 8.0,
              path_weights=None) -> np.ndarray:
    """SGM cost aggregation ``S(p, d) = Σ_r w_r L_r(p, d)`` (Hirschmüller 2008, eq. 13–14; penalty (3.24)).

    Parameters
    ----------
    cost : (M, N, D) float
        Data cost (see :func:`reference.stereo.cost_volume`); quantised to integers first
        (:func:`quantize_costs`; census is exact), NaN becomes the largest cost.
    gray : (M, N) float32 in [0, 1]
        Base image the jump penalty adapts to.
    paths : {4, 8}
        4: horizontal and vertical; 8: also both diagonals.
    c1, p2 : float
        Penalties in the cost's units: ``c1`` for a 1-pixel step, ``p2`` for a larger jump
        in a flat region (reduced as ``p2 · edge_threshold / |ΔI|`` across edges, never
        below ``c1``). Rounded to integers after quantisation.
    edge_threshold : float
        Grey-level difference (0–255 scale) below which the full ``p2`` applies; > 0.
    path_weights : (int, int, int), optional
        Weights of the horizontal, vertical and diagonal paths (default 1, 1, 1).

    Returns
    -------
    (M, N, D) float32
        Aggregated cost in the quantised units (multiply by ``1/scale`` of
        :func:`quantize_costs` for the input's units).
    """
    q, scale = quantize_costs(cost)
    two = _sweeps(q, gray, paths=paths, c1=c1 * scale, p2=p2 * scale, edge_threshold=edge_threshold,
                  path_weights=path_weights)
    return (two[0].astype(np.float32) + two[1]) / np.float32(scale)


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

    Census: ``c1 = 8·n/25``, ``p2 = 32·n/25`` for an ``n``-pixel window, i.e. 8 and 32 for
    the default 5×5 window: the census-SGM values CNES Pandora documents (Cournet et al.
    2020). ZNCC (range ``[0, 2]``): the same fractions of its range. SSD/ZSSD have no
    natural unit; their penalties are set per pair from the median cost (see :func:`sgm`).
    """
    from .costs import window_radius

    ry, rx = window_radius(radius, cost)
    npx = (2 * ry + 1) * (2 * rx + 1)
    if cost == "census":
        return 8.0 * npx / 25.0, 32.0 * npx / 25.0
    if cost == "zncc":
        return 2.0 * 8.0 / 25.0, 2.0 * 32.0 / 25.0
    return float("nan"), float("nan")


@njit(cache=True, parallel=True)
def _finish_kernel(two, ratio, mode, lr_tol, dmax):
    """Sum the two sweeps, winner-take-all, uniqueness, sub-pixel fit and left–right check in one pass."""
    _, m, n, nd = two.shape
    out = np.full((m, n), np.nan, np.float32)
    for y in prange(m):
        rbest = np.full(n, 2**31 - 1, np.int64)
        rdisp = np.full(n, -1, np.int64)
        best = np.zeros(n, np.int64)
        ok = np.zeros(n, np.bool_)
        s = np.empty(nd, np.int64)
        for x in range(n):
            bv = np.int64(2**62)
            b = 0
            for d in range(nd):
                v = np.int64(two[0, y, x, d]) + np.int64(two[1, y, x, d])
                s[d] = v
                if v < bv:
                    bv = v
                    b = d
                xr = x - d
                if xr >= 0 and v < rbest[xr]:
                    rbest[xr] = v
                    rdisp[xr] = d
            second = np.int64(2**62)
            for d in range(nd):
                if (d < b - 1 or d > b + 1) and s[d] < second:
                    second = s[d]
            best[x] = b
            ok[x] = not (ratio > 0 and second < 2**62 and bv >= (1.0 - ratio) * second)
            if ok[x] and b <= dmax:
                off = 0.0
                if 0 < b < nd - 1:
                    off = fit_offset(np.float64(s[b - 1]), np.float64(bv), np.float64(s[b + 1]), mode)
                out[y, x] = b + off
        if lr_tol >= 0:
            for x in range(n):
                xr = x - best[x]
                if xr < 0 or rdisp[xr] < 0 or abs(rdisp[xr] - best[x]) > lr_tol:
                    out[y, x] = np.nan
        for x in range(n):
            if not ok[x]:
                out[y, x] = np.nan
    return out


def finish(sweeps, *, max_disparity: int, subpixel: str = "parabola", lr_tolerance: float | None = 1.0,
           uniqueness: float = 0.05, speckle_size: int | None = None, speckle_diff: float = 1.0,
           median: bool = False) -> np.ndarray:
    """Winner-take-all, checks and sub-pixel fit on the two aggregated sweeps → disparity with NaN.

    ``sweeps`` is the ``(2, M, N, D)`` uint16 output of the aggregation (their sum is ``S``).
    """
    from .checks import median3, remove_speckles
    from .subpixel import SUBPIXEL

    if subpixel not in SUBPIXEL:
        raise StereofxError(f"unknown subpixel method {subpixel!r}; choose from {', '.join(SUBPIXEL)}")
    if not (0 <= uniqueness < 1):
        raise StereofxError(f"uniqueness ratio must be in [0, 1), got {uniqueness!r}")
    if lr_tolerance is not None and not lr_tolerance >= 0:
        raise StereofxError(f"lr_tolerance must be ≥ 0 or None, got {lr_tolerance!r}")
    disp = _finish_kernel(sweeps, float(uniqueness), SUBPIXEL.index(subpixel),
                          -1.0 if lr_tolerance is None else float(lr_tolerance), int(max_disparity))
    if median:
        disp = median3(disp)
    m, n = disp.shape
    if speckle_size is None:
        speckle_size = max(4, int(round(m * n / 2000)))
    if speckle_size:
        disp = remove_speckles(disp, max_size=int(speckle_size), max_diff=speckle_diff)
    return disp


def sgm(left, right, *, cost: str = "census", max_disparity: int = 64, radius=None, paths: int = 8,
        c1: float | None = None, p2: float | None = None, edge_threshold: float = 8.0, path_weights=None,
        subpixel: str = "parabola", lr_tolerance: float | None = 1.0, uniqueness: float = 0.05,
        speckle_size: int | None = None, speckle_diff: float = 1.0, median: bool = True, band: int = 3,
        full_range_labels: int | None = None) -> np.ndarray:
    """Semi-global matching: data cost → SGM aggregation (3.24) → winner → checks → sub-pixel.

    Pairs whose full volume ``M·N·(D+1)`` exceeds ``full_range_labels`` (default
    :data:`reference.stereo.ranged.FULL_RANGE_LABELS`) are matched coarse to fine with a
    per-pixel search range (:func:`reference.stereo.ranged.coarse_to_fine`, census only), so
    memory grows with the pixel count, not with pixels × range. Either way the expected
    peak is checked first (:func:`reference.memory.require`).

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
    median : bool
        3×3 median of the valid disparities (Hirschmüller 2008 §3.5), before speckle removal.
    band : int
        Coarse-to-fine only: labels added on each side of a pixel's range from the coarser level.
    full_range_labels : int, optional
        Largest ``M·N·(D+1)`` matched in one full-range volume.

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
    from ..progress import progress
    from .costs import to_gray

    from .. import memory
    from .ranged import FULL_RANGE_LABELS, coarse_to_fine, coarsest_level, full_range_bytes

    gl, gr = to_gray(left, "left image"), to_gray(right, "right image")
    m, n = gl.shape
    limit = FULL_RANGE_LABELS if full_range_labels is None else int(full_range_labels)
    if cost == "census" and coarsest_level(m, n, int(max_disparity), full_range_labels=limit) > 0:
        from .costs import window_radius

        dc1, dp2 = default_penalties(cost, window_radius(radius, cost))
        c1 = dc1 if c1 is None else float(c1)
        p2 = dp2 if p2 is None else float(p2)
        k0 = coarsest_level(m, n, int(max_disparity), full_range_labels=limit)
        with progress(k0 + 1, "sgm (coarse to fine)") as bar:
            return coarse_to_fine(gl, gr, max_disparity=int(max_disparity), radius=radius, c1=c1, p2=p2,
                                  edge_threshold=edge_threshold, paths=paths, path_weights=path_weights,
                                  subpixel=subpixel, lr_tolerance=lr_tolerance, uniqueness=uniqueness,
                                  speckle_size=speckle_size, speckle_diff=speckle_diff, median=median, band=band,
                                  full_range_labels=limit, bar=bar)
    per_label = 5 if cost == "census" else 13  # other costs build a float32 volume first
    memory.require(full_range_bytes(m, n, int(max_disparity) + 1) + (per_label - 5) * m * n * (int(max_disparity) + 1),
                   f"matching {n}×{m} with disparities 0…{int(max_disparity)}")
    with progress(3, "sgm") as bar:
        q, scale, dc1, dp2 = quantized_cost(gl, gr, cost=cost, max_disparity=max_disparity, radius=radius)
        bar.update(note="cost")
        c1 = dc1 if c1 is None else float(c1)
        p2 = dp2 if p2 is None else float(p2)
        two = _sweeps(q, gl, paths=paths, c1=c1 * scale, p2=max(p2, c1) * scale, edge_threshold=edge_threshold,
                      path_weights=path_weights)
        del q
        bar.update(note="aggregation")
        d = finish(two, max_disparity=int(max_disparity), subpixel=subpixel, lr_tolerance=lr_tolerance,
                   uniqueness=uniqueness, speckle_size=speckle_size, speckle_diff=speckle_diff, median=median)
        bar.update(note="checks")
    return d


def quantized_cost(gl, gr, *, cost: str, max_disparity: int, radius=None):
    """Integer cost volume for the compiled aggregation and the default penalties in its units.

    Returns ``(q, scale, c1, p2)``: ``q`` uint8/uint16 ``(M, N, D)``, ``scale`` the factor from
    the cost's units to ``q``'s, and ``(c1, p2)`` in the cost's units.
    """
    from .costs import COSTS, census_int, window_radius

    if cost not in COSTS:
        raise StereofxError(f"unknown cost {cost!r}; choose from {', '.join(sorted(COSTS))}")
    r = window_radius(radius, cost)
    dc1, dp2 = default_penalties(cost, r)
    if cost == "census":
        return census_int(gl, gr, max_disparity=max_disparity, radius=r), 1.0, dc1, dp2
    vol = COSTS[cost](gl, gr, max_disparity=max_disparity, radius=r)
    if not np.isfinite(dc1):
        med = float(np.nanmedian(vol[::4, ::4])) or 1.0
        dc1, dp2 = 0.1 * med, 1.2 * med
    q, scale = quantize_costs(vol)
    return q, scale, dc1, dp2
