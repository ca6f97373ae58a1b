"""numba kernels of the physical fog (reference.fog.physical): the per-pixel and per-ray work.

Everything here is the scalar form of a closed form in :mod:`reference.fog.physical`
(column depth, exact segment optical depth, box exit, screen-space occlusion), so one
pixel's or one ray's work is a loop without temporaries; ``parallel=True`` spreads the
rows (or rays) over the cores. Float64 inside, whatever the arrays are.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

_INV4PI = 1.0 / (4.0 * math.pi)

#: the per-pixel kernels' modes (gather_inscatter, surface_ratio_mask): compute what depends on the layer
#: (and sun) and use it; also keep it in the caller's tables; or read it from them (kept for this layer
#: and sun: a colour change, or for the gather a sun change too)
GATHER_FIND, GATHER_KEEP, GATHER_READ = 0, 1, 2


@njit(cache=True, inline="always")
def column_depth(h, sigma0, top, k):
    hc = min(h, top)
    if k <= 0.0:
        return sigma0 * (top - hc)
    hc = max(hc, -50.0 / k)
    return sigma0 / k * (math.exp(-k * hc) - math.exp(-k * top))


@njit(cache=True, inline="always")
def density(h, sigma0, top, k):
    if h > top:
        return 0.0
    if k > 0.0:
        return sigma0 * math.exp(-k * max(h, -50.0 / k))
    return sigma0


@njit(cache=True, inline="always")
def segment_od(h0, u, t, sigma0, top, k):
    """Optical depth from height ``h0`` along direction cosine ``u`` over length ``t`` (exact)."""
    if abs(u) < 1e-6:
        tt = t if math.isfinite(t) else 1e9
        return density(h0, sigma0, top, k) * tt
    h1 = h0 + u * t
    od = abs(column_depth(h0, sigma0, top, k) - column_depth(h1, sigma0, top, k)) / abs(u)
    if math.isnan(od):
        return 0.0
    if not math.isfinite(od):
        return 1e9
    return od


@njit(cache=True, inline="always")
def box_exit(px, py, pz, wx, wy, wz, lo, hi):
    t = np.inf
    for a in range(3):
        p = px if a == 0 else (py if a == 1 else pz)
        w = wx if a == 0 else (wy if a == 1 else wz)
        if w > 1e-12:
            ta = (hi[a] - p) / w
        elif w < -1e-12:
            ta = (lo[a] - p) / w
        else:
            ta = np.inf
        if math.isnan(ta):
            ta = np.inf
        t = min(t, ta)
    return max(t, 0.0)


@njit(cache=True, inline="always")
def sun_transmittance(px, py, pz, s, lo, hi, sigma0, top, k):
    t = box_exit(px, py, pz, s[0], s[1], s[2], lo, hi)
    return math.exp(-segment_od(pz, s[2], t, sigma0, top, k))


@njit(cache=True, inline="always")
def occluded(X0, X1, X2, seg_len, R, cam, f, cx, cy, zmap):
    """Screen-space occlusion of a world point (reference.fog.physical._depth_occluder)."""
    d0, d1, d2 = X0 - cam[0], X1 - cam[1], X2 - cam[2]
    P0 = d0 * R[0, 0] + d1 * R[1, 0] + d2 * R[2, 0]
    P1 = d0 * R[0, 1] + d1 * R[1, 1] + d2 * R[2, 1]
    pz = d0 * R[0, 2] + d1 * R[1, 2] + d2 * R[2, 2]
    if not pz > 0.05:
        return False
    x = np.rint(f * P0 / pz + cx)
    y = np.rint(f * P1 / pz + cy)
    h, w = zmap.shape
    # beyond the frame the surfaces at its border are taken to go on (clamp to edge), up to half
    # the image's size: a wall filling the frame still shadows the fog in front of it
    m = 0.5 * max(h, w)
    if not (x >= -m and x < w + m and y >= -m and y < h + m):
        return False
    zo = zmap[min(max(int(y), 0), h - 1), min(max(int(x), 0), w - 1)]
    if not math.isfinite(zo):
        return False
    gap = pz - zo
    return gap > 0.02 * zo + 0.05 and gap < 1.5 + 0.1 * zo + seg_len


#: the screen-space sun test's steps towards the sun: 12 log-spaced from 0.15 m to 60 m
SUN_STEPS = 0.15 * (60.0 / 0.15) ** (np.arange(12) / 11.0)


@njit(cache=True, inline="always")
def sun_visible(q0, q1, q2, s, R, cam, f, cx, cy, zmap, steps):
    """1 where the sun is not blocked from a world point (``steps``: distances towards the sun)."""
    prev = 0.0
    for i in range(steps.shape[0]):
        d = steps[i]
        if occluded(q0 + d * s[0], q1 + d * s[1], q2 + d * s[2], d - prev, R, cam, f, cx, cy, zmap):
            return 0.0
        prev = d
    return 1.0


@njit(cache=True, inline="always")
def _axis(x, ax):
    """Lower index and fraction of ``x`` on the sorted node axis ``ax`` (clamped: "nearest")."""
    n = ax.shape[0]
    if n == 1 or x <= ax[0]:
        return 0, 0.0
    if x >= ax[n - 1]:
        return n - 2, 1.0
    lo, hi = 0, n - 1
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if ax[mid] <= x:
            lo = mid
        else:
            hi = mid
    return lo, (x - ax[lo]) / (ax[lo + 1] - ax[lo])


@njit(cache=True, inline="always")
def trilinear(field, ax0, ax1, ax2, p0, p1, p2, out, ci, cw):
    """``out[:] = field`` (nx, ny, nz, C) trilinear at a point (as map_coordinates order 1, "nearest");
    ``ci``/``cw`` are scratch for :func:`_corners` (8 each)."""
    m = _corners(ax0, ax1, ax2, p0, p1, p2, ci, cw)
    n1, n2 = ax1.shape[0], ax2.shape[0]
    C = field.shape[3]
    for c in range(C):
        out[c] = 0.0
    for j in range(m):
        q = ci[j]
        i2 = q % n2
        i1 = (q // n2) % n1
        i0 = q // (n1 * n2)
        for c in range(C):
            out[c] += cw[j] * field[i0, i1, i2, c]


@njit(cache=True)
def ray_nodes(Dmax, n_geo, n_uni, out):
    """Quadrature nodes along a ray of length ``Dmax``: 0, ``n_geo`` log-spaced from 0.25 m (dense
    near the camera, where the nearest surfaces are) and ``n_uni`` even ones, merged in order
    (len = 1 + n_geo + n_uni)."""
    out[0] = 0.0
    t0 = min(0.25, Dmax / max(n_geo, 1))
    ratio = (Dmax / t0) ** (1.0 / max(n_geo - 1, 1)) if Dmax > 0 else 1.0
    ig, iu = 0, 0
    g = t0 if Dmax > 0 else 0.0
    for o in range(1, 1 + n_geo + n_uni):
        uval = Dmax * (iu + 1) / n_uni
        if iu >= n_uni or (ig < n_geo and g <= uval):
            out[o] = g if ig < n_geo - 1 else Dmax
            ig += 1
            g *= ratio
        else:
            out[o] = uval
            iu += 1


@njit(parallel=True, cache=True)
def ray_node_table(dirs, Dmax, n_geo, n_uni):
    """(Nr, K + 1) nodes of every coarse ray."""
    nr = dirs.shape[0]
    t = np.empty((nr, 1 + n_geo + n_uni))
    for r in prange(nr):
        ray_nodes(Dmax[r], n_geo, n_uni, t[r])
    return t


@njit(parallel=True, cache=True)
def shaft_table(dirs, tnodes, cam, s, R, f, cx, cy, zmap, steps):
    """Sun visibility (light shafts) at the midpoints of every coarse ray's segments (Nr, K)."""
    nr, kk = tnodes.shape[0], tnodes.shape[1] - 1
    out = np.empty((nr, kk))
    for r in prange(nr):
        for j in range(kk):
            tm = 0.5 * (tnodes[r, j] + tnodes[r, j + 1])
            out[r, j] = sun_visible(cam[0] + dirs[r, 0] * tm, cam[1] + dirs[r, 1] * tm, cam[2] + dirs[r, 2] * tm,
                                    s, R, cam, f, cx, cy, zmap, steps)
    return out


@njit(parallel=True, cache=True)
def inscatter_segments(dirs, texit, tnodes, shafts, use_shafts, cam, s, lo, hi, sigma0, top, k, albedo):
    """What the coarse rays' quadrature needs that no light colour changes: per ray and segment the
    transmittance ``E_j = T(0, t_j)`` (Nr, K + 1), the exact segment weight ``w = E_j − E_{j+1}``, the
    sun's factor ``ϖ T_sun V`` at the midpoint (shafts ``V``) and the midpoint itself (Nr, K, 3)."""
    nr, kk = tnodes.shape[0], tnodes.shape[1] - 1
    E = np.ones((nr, kk + 1))
    wseg = np.zeros((nr, kk))
    sunf = np.zeros((nr, kk))
    q = np.zeros((nr, kk, 3))
    for r in prange(nr):
        u = dirs[r, 2]
        for j in range(kk):
            t1 = tnodes[r, j + 1]
            E[r, j + 1] = math.exp(-segment_od(cam[2], u, min(t1, texit[r]), sigma0, top, k))
            wseg[r, j] = E[r, j] - E[r, j + 1]
            if wseg[r, j] <= 0.0:
                continue
            tm = 0.5 * (tnodes[r, j] + t1)
            q0, q1, q2 = cam[0] + dirs[r, 0] * tm, cam[1] + dirs[r, 1] * tm, cam[2] + u * tm
            Tq = sun_transmittance(q0, q1, q2, s, lo, hi, sigma0, top, k)
            if use_shafts:
                Tq *= shafts[r, j]
            sunf[r, j] = albedo * Tq
            q[r, j, 0], q[r, j, 1], q[r, j, 2] = q0, q1, q2
    return E, wseg, sunf, q


@njit(parallel=True, cache=True)
def inscatter_table(wseg, sunf, q, Es, J, ax0, ax1, ax2):
    """Cumulative in-scattered light ``C_j = ∫_0^{t_j} σ T(0,t) S(t) dt`` along every coarse ray from
    :func:`inscatter_segments`: segment weight times the source at the midpoint,
    ``S = ϖ E_sun T_sun V/4π + J`` (J trilinear from the solver's grid)."""
    nr, kk = wseg.shape[0], wseg.shape[1]
    C = np.zeros((nr, kk + 1, 3))
    for r in prange(nr):
        jv = np.zeros(3)
        ci = np.empty(8, np.int64)
        cw = np.empty(8)
        for j in range(kk):
            w = wseg[r, j]
            if w <= 0.0:
                for c in range(3):
                    C[r, j + 1, c] = C[r, j, c]
                continue
            trilinear(J, ax0, ax1, ax2, q[r, j, 0], q[r, j, 1], q[r, j, 2], jv, ci, cw)
            for c in range(3):
                C[r, j + 1, c] = C[r, j, c] + w * (sunf[r, j] * Es[c] * _INV4PI + jv[c])
    return C


@njit(cache=True, inline="always")
def _coarse_cell(i, v, vs):
    """The coarse rays' cell holding pixel coordinate ``v`` (rays at ``vs``), searched on from ``i``
    (the coordinate only grows along a row), and ``v``'s fraction of the way to the next ray."""
    n = vs.shape[0]
    while i < n - 2 and vs[i + 1] <= v:
        i += 1
    return i, 0.0 if n == 1 else (v - vs[i]) / max(vs[i + 1] - vs[i], 1)


@njit(parallel=True, cache=True)
def gather_inscatter(D, Dc_own, ys, xs, dirs_c, texit_c, tnodes, C, E, cam, sigma0, top, k, out, jt, ft, mode):
    """Each pixel's in-scattered light from the coarse rays around it: bilinear in the image, each
    coarse ray's cumulative integral read at the pixel's own distance ``D`` (exact transmittance of
    that ray inside the segment), coarse rays that stop short of ``D`` (they hit a nearer surface)
    left out where another one reaches it (depth guidance).

    Where on ray ``r`` the distance falls (segment ``j``, fraction ``fr`` of its transmittance drop,
    float32) depends on the density and the layer only, not on the light: ``mode`` GATHER_KEEP also
    writes it to ``jt``/``ft`` (h, w, 4), GATHER_READ takes it from there (the same numbers either way)."""
    h, w = D.shape
    ny, nx = ys.shape[0], xs.shape[0]
    kk = tnodes.shape[1] - 1
    for y in prange(h):
        iy, fy = _coarse_cell(0, y, ys)
        acc = np.zeros(3)
        accf = np.zeros(3)
        ix = 0
        for x in range(w):
            ix, fx = _coarse_cell(ix, x, xs)
            d = D[y, x]
            wsum, wsumf = 0.0, 0.0
            for c in range(3):
                acc[c] = 0.0
                accf[c] = 0.0
            for by in range(2):
                wy = fy if by else 1.0 - fy
                if wy <= 0.0 or (by and ny == 1):
                    continue
                for bx in range(2):
                    wx = fx if bx else 1.0 - fx
                    if wx <= 0.0 or (bx and nx == 1):
                        continue
                    r = (iy + by) * nx + (ix + bx)
                    wt = wy * wx
                    b = 2 * by + bx
                    if mode == GATHER_READ:
                        j, fr = int(jt[y, x, b]), np.float64(ft[y, x, b])
                    else:
                        # the cumulative integral of ray r at distance d
                        tn = tnodes[r]
                        if d >= tn[kk]:
                            j, frx = kk - 1, 1.0
                        else:
                            lo_, hi_ = 0, kk
                            while hi_ - lo_ > 1:
                                mid = (lo_ + hi_) // 2
                                if tn[mid] <= d:
                                    lo_ = mid
                                else:
                                    hi_ = mid
                            j = lo_
                            dE = E[r, j] - E[r, j + 1]
                            if dE > 1e-12:
                                Ed = math.exp(-segment_od(cam[2], dirs_c[r, 2], min(d, texit_c[r]), sigma0, top, k))
                                frx = min(max((E[r, j] - Ed) / dE, 0.0), 1.0)
                            else:
                                span = tn[j + 1] - tn[j]
                                frx = (d - tn[j]) / span if span > 0 else 1.0
                        fr = np.float64(np.float32(frx))  # as the tables keep it
                        if mode == GATHER_KEEP:
                            jt[y, x, b] = j
                            ft[y, x, b] = fr
                    good = Dc_own[r] >= 0.9 * d - 0.05
                    for c in range(3):
                        v = C[r, j, c] + fr * (C[r, j + 1, c] - C[r, j, c])
                        accf[c] += wt * v
                        if good:
                            acc[c] += wt * v
                    wsumf += wt
                    if good:
                        wsum += wt
            if wsum > 1e-6:
                for c in range(3):
                    out[y, x, c] = acc[c] / wsum
            else:
                for c in range(3):
                    out[y, x, c] = accf[c] / max(wsumf, 1e-12)


@njit(parallel=True, cache=True)
def gather_read(D, Dc_own, ys, xs, C, out, jt, ft):
    """:func:`gather_inscatter` in mode GATHER_READ (the same arithmetic, the same numbers), without the
    search and the mode's branches: a colour or sun change."""
    h, w = D.shape
    ny, nx = ys.shape[0], xs.shape[0]
    for y in prange(h):
        iy, fy = _coarse_cell(0, y, ys)
        ix = 0
        for x in range(w):
            ix, fx = _coarse_cell(ix, x, xs)
            d = D[y, x]
            wsum, wsumf = 0.0, 0.0
            a0 = a1 = a2 = f0 = f1 = f2 = 0.0
            for b in range(4):
                by, bx = b >> 1, b & 1
                wy = fy if by else 1.0 - fy
                if wy <= 0.0 or (by and ny == 1):
                    continue
                wx = fx if bx else 1.0 - fx
                if wx <= 0.0 or (bx and nx == 1):
                    continue
                r = (iy + by) * nx + (ix + bx)
                wt = wy * wx
                j = jt[y, x, b]
                fr = np.float64(ft[y, x, b])
                v0 = C[r, j, 0] + fr * (C[r, j + 1, 0] - C[r, j, 0])
                v1 = C[r, j, 1] + fr * (C[r, j + 1, 1] - C[r, j, 1])
                v2 = C[r, j, 2] + fr * (C[r, j + 1, 2] - C[r, j, 2])
                f0 += wt * v0
                f1 += wt * v1
                f2 += wt * v2
                wsumf += wt
                if Dc_own[r] >= 0.9 * d - 0.05:
                    a0 += wt * v0
                    a1 += wt * v1
                    a2 += wt * v2
                    wsum += wt
            if wsum > 1e-6:
                out[y, x, 0] = a0 / wsum
                out[y, x, 1] = a1 / wsum
                out[y, x, 2] = a2 / wsum
            else:
                s = max(wsumf, 1e-12)
                out[y, x, 0] = f0 / s
                out[y, x, 1] = f1 / s
                out[y, x, 2] = f2 / s


@njit(cache=True)
def ray_bounds(rw, dc):
    """Per axis the least and greatest ``rw[i, a] · dc[i]`` (float32 products, as numpy forms them): the
    view rays' ends, one pass without temporaries."""
    lo = np.full(3, np.inf)
    hi = np.full(3, -np.inf)
    for i in range(rw.shape[0]):
        for a in range(3):
            v = rw[i, a] * dc[i]
            if v < lo[a]:
                lo[a] = v
            if v > hi[a]:
                hi[a] = v
    return lo, hi


@njit(parallel=True, cache=True)
def window_max_at(D, ys, xs, r):
    """``max`` of ``D`` over the ``(2r+1)²`` window around each (ys[a], xs[b]), clipped to the image: what
    two ``maximum_filter1d`` passes give there (their reflected border repeats values of the window)."""
    h, w = D.shape
    out = np.empty((ys.shape[0], xs.shape[0]), D.dtype)
    for a in prange(ys.shape[0]):
        y0, y1 = max(0, ys[a] - r), min(h, ys[a] + r + 1)
        for b in range(xs.shape[0]):
            x0, x1 = max(0, xs[b] - r), min(w, xs[b] + r + 1)
            m = D[y0, x0]
            for y in range(y0, y1):
                for x in range(x0, x1):
                    if D[y, x] > m:
                        m = D[y, x]
            out[a, b] = m
    return out


@njit(parallel=True, cache=True)
def view_extent(rw, dist, sky, cam, lo, hi, sigma0, top, k, od_max):
    """Per pixel: the view ray's length inside the fog ``D`` (to the surface or out of the box), its
    optical depth, and ``Dcap`` — where the optical depth reaches ``od_max`` (bisection), else ``D``
    (1e6 for rays that never leave the fog)."""
    h, w = dist.shape
    D = np.empty((h, w), np.float32)
    od = np.empty((h, w), np.float32)
    Dcap = np.empty((h, w), np.float32)
    for y in prange(h):
        for x in range(w):
            i = y * w + x
            te = box_exit(cam[0], cam[1], cam[2], rw[i, 0], rw[i, 1], rw[i, 2], lo, hi)
            d = te if sky[y, x] else min(dist[y, x], te)
            D[y, x] = d
            u = rw[i, 2]
            o = segment_od(cam[2], u, d, sigma0, top, k)
            od[y, x] = o
            dc = d if math.isfinite(d) else 1e6
            if o > od_max:
                a, b = 0.0, dc
                for _ in range(40):
                    m = 0.5 * (a + b)
                    if segment_od(cam[2], u, m, sigma0, top, k) > od_max:
                        b = m
                    else:
                        a = m
                dc = b
            Dcap[y, x] = dc
    return D, od, Dcap


_SH_C = (0.282095, 0.488603, 1.092548, 0.315392, 0.546274)


@njit(cache=True, inline="always")
def _corners(ax0, ax1, ax2, p0, p1, p2, ci, cw):
    """:func:`trilinear`'s corners of a point, in its order: flat node indices ``ci`` and weights ``cw``
    (8 at most; returns how many), so several fields share one search of the node axes."""
    i0, f0 = _axis(p0, ax0)
    i1, f1 = _axis(p1, ax1)
    i2, f2 = _axis(p2, ax2)
    n0, n1, n2 = ax0.shape[0], ax1.shape[0], ax2.shape[0]
    m = 0
    for b0 in range(2):
        w0 = f0 if b0 else 1.0 - f0
        if w0 == 0.0 or (b0 and n0 == 1):
            continue
        for b1 in range(2):
            w1 = f1 if b1 else 1.0 - f1
            if w1 == 0.0 or (b1 and n1 == 1):
                continue
            for b2 in range(2):
                w2 = f2 if b2 else 1.0 - f2
                if w2 == 0.0 or (b2 and n2 == 1):
                    continue
                ci[m] = ((i0 + b0) * n1 + (i1 + b1)) * n2 + (i2 + b2)
                cw[m] = w0 * w1 * w2
                m += 1
    return m


@njit(cache=True, inline="always")
def clamped_cosine_one(c, g1):
    """``E[max(n·s, 0)]`` for a normal of mean resultant length ``g1`` whose mean direction makes
    ``cos = c`` with ``s``: ``n·s`` as Gaussian, mean ``g₁c``, variance ``(1 − g₂)/3 + (g₂ − g₁²)c²``
    (the vMF's second moment ``E[nnᵀ] = (1 − g₂)/3·I + g₂·mmᵀ``, ``g₂ = 2g₁²/(3 − g₁²)``;
    :mod:`reference.fog.physical.normals`); ``max(c, 0)`` for ``g₁ = 1``."""
    if g1 >= 1.0:
        return max(c, 0.0)
    g2 = 2.0 * g1 * g1 / (3.0 - g1 * g1)
    mu = g1 * c
    sd = math.sqrt(max((1.0 - g2) / 3.0 + (g2 - g1 * g1) * c * c, 1e-12))
    t = mu / sd
    return mu * 0.5 * (1.0 + math.erf(t / math.sqrt(2.0))) + sd * math.exp(-0.5 * t * t) / math.sqrt(2.0 * math.pi)


@njit(parallel=True, cache=True)
def clamped_cosine(c, g1, out):
    """:func:`clamped_cosine_one` over flat float64 arrays ``c`` and ``g1`` into ``out``."""
    for i in prange(c.shape[0]):
        out[i] = clamped_cosine_one(c[i], g1[i])


@njit(cache=True, inline="always")
def _surface_ratio_one(i, rw, dist, nw, vis, cam, s, lo, hi, sigma0, top, k, Es, shf, sh0f, ax0, ax1, ax2, A, lampE,
                       lamp_fog, lamp_clear, ratio, ci, cw, AY, sun, mode, spread):
    """``ratio[i] = E_fog/E_clear`` at surface pixel ``i`` (flat): the diffuse part of both from the
    order-2 SH of the grid's radiance (``shf``, ``sh0f``: (nodes, 27)), each corner's SH projected on the
    normal's clamped-cosine lobe and weighted trilinearly (one dot product per corner, not an
    interpolated 27-vector: 2/3 of the work); the sun's part through ``T_sun`` (ci, cw, AY: scratch).
    ``sun`` (M, 2): the sun's ``max(n·s, 0)·V`` and ``T_sun`` per pixel, written (``mode`` GATHER_KEEP) or
    read (GATHER_READ: a colour change, same density and sun) — half the cost of a pixel."""
    d = dist.flat[i]
    p0, p1, p2 = cam[0] + rw[i, 0] * d, cam[1] + rw[i, 1] * d, cam[2] + rw[i, 2] * d
    m = _corners(ax0, ax1, ax2, p0, p1, p2, ci, cw)
    nx, ny, nz = nw[i, 0], nw[i, 1], nw[i, 2]
    g1 = spread[i] if spread.shape[0] > 1 else 1.0
    g2 = 2.0 * g1 * g1 / (3.0 - g1 * g1)
    AY[0] = A[0] * 0.282095
    AY[1] = A[1] * (0.488603 * ny) * g1
    AY[2] = A[2] * (0.488603 * nz) * g1
    AY[3] = A[3] * (0.488603 * nx) * g1
    AY[4] = A[4] * (1.092548 * nx * ny) * g2
    AY[5] = A[5] * (1.092548 * ny * nz) * g2
    AY[6] = A[6] * (0.315392 * (3 * nz * nz - 1)) * g2
    AY[7] = A[7] * (1.092548 * nx * nz) * g2
    AY[8] = A[8] * (0.546274 * (nx * nx - ny * ny)) * g2
    f0_, f1_, f2_, c0_, c1_, c2_ = 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
    for q in range(m):
        o = ci[q]
        for t in range(9):
            a = cw[q] * AY[t]
            f0_ += a * shf[o, 3 * t]
            f1_ += a * shf[o, 3 * t + 1]
            f2_ += a * shf[o, 3 * t + 2]
            c0_ += a * sh0f[o, 3 * t]
            c1_ += a * sh0f[o, 3 * t + 1]
            c2_ += a * sh0f[o, 3 * t + 2]
    if mode == GATHER_READ:
        direct, Ts = sun[i, 0], sun[i, 1]
    else:
        Ts = sun_transmittance(p0, p1, p2, s, lo, hi, sigma0, top, k)
        cs = nx * s[0] + ny * s[1] + nz * s[2]
        direct = clamped_cosine_one(cs, g1) * vis.flat[i]  # E[max(n·s, 0)] over the normal's spread
        if mode == GATHER_KEEP:
            sun[i, 0], sun[i, 1] = direct, Ts
    for c in range(3):
        ef = f0_ if c == 0 else (f1_ if c == 1 else f2_)
        ec = c0_ if c == 0 else (c1_ if c == 1 else c2_)
        Ef = direct * Es[c] * Ts + max(ef, 0.0)
        Ec = direct * Es[c] + max(ec, 0.0)
        if lampE:
            Ef += lamp_fog[i, c]
            Ec += lamp_clear[i, c]
        ratio[i, c] = Ef / max(Ec, 1e-9) if Ec > 1e-9 else 1.0


@njit(parallel=True, cache=True)
def normals(rw, dist, sky):
    """Unit normals (float32 (M, 3), the rays' frame) of the point map ``rw·dist`` facing the camera
    (central differences, one-sided next to the sky or the border, 0 without a valid neighbour;
    the sky's stay 0)."""
    h, w = dist.shape
    n = np.zeros((h * w, 3), np.float32)
    for y in prange(h):
        dx = np.zeros(3)
        dy = np.zeros(3)
        for x in range(w):
            if sky[y, x]:
                continue
            i = y * w + x
            for axis in range(2):
                d = dx if axis == 0 else dy
                if axis == 0:
                    okf = x + 1 < w and not sky[y, x + 1]
                    okb = x > 0 and not sky[y, x - 1]
                    jf, jb = i + 1, i - 1
                else:
                    okf = y + 1 < h and not sky[y + 1, x]
                    okb = y > 0 and not sky[y - 1, x]
                    jf, jb = i + w, i - w
                for c in range(3):
                    p = rw[i, c] * dist.flat[i]
                    pf = rw[jf, c] * dist.flat[jf] if okf else 0.0
                    pb = rw[jb, c] * dist.flat[jb] if okb else 0.0
                    if okf and okb:
                        d[c] = 0.5 * (pf - pb)
                    elif okf:
                        d[c] = pf - p
                    elif okb:
                        d[c] = p - pb
                    else:
                        d[c] = 0.0
            cx = dx[1] * dy[2] - dx[2] * dy[1]
            cy = dx[2] * dy[0] - dx[0] * dy[2]
            cz = dx[0] * dy[1] - dx[1] * dy[0]
            nn = math.sqrt(cx * cx + cy * cy + cz * cz)
            if nn > 0:
                cx, cy, cz = cx / nn, cy / nn, cz / nn
                if (rw[i, 0] * cx + rw[i, 1] * cy + rw[i, 2] * cz) * dist.flat[i] > 0:
                    cx, cy, cz = -cx, -cy, -cz
                n[i, 0], n[i, 1], n[i, 2] = cx, cy, cz
    return n


@njit(parallel=True, cache=True)
def robust_normals(n, rw, dist, sky, radius, blend):
    """Normals of a noisy depth map (an estimated one): the raw normals ``n`` (:func:`normals`)
    averaged in 3-D over a ``(2·radius+1)²`` window, Gaussian in pixels, over the neighbours at a
    similar distance (within 25 %: the same surface, not the one behind an occlusion edge). With
    ``blend`` the mean vector's length ``c`` (1 where they agree, ~0 for noise) also blends the result
    towards the view-facing normal ``−ray`` (off by default: right for a wall, wrong for ground seen at
    a grazing angle; dev landscape total −0.3 dB). Exact, smooth depth keeps its normals."""
    h, w = dist.shape
    out = np.zeros_like(n)
    s2 = 2.0 * max(0.5 * radius, 0.5) ** 2
    gw = np.empty((2 * radius + 1, 2 * radius + 1))  # the Gaussian's weights, once
    for a in range(2 * radius + 1):
        for b in range(2 * radius + 1):
            gw[a, b] = math.exp(-((a - radius) ** 2 + (b - radius) ** 2) / s2)
    for y in prange(h):
        for x in range(w):
            if sky[y, x]:
                continue
            i = y * w + x
            di = dist.flat[i]
            mx = my = mz = 0.0
            ws = 0.0
            for yy in range(max(0, y - radius), min(h, y + radius + 1)):
                for xx in range(max(0, x - radius), min(w, x + radius + 1)):
                    if sky[yy, xx]:
                        continue
                    j = yy * w + xx
                    dj = dist.flat[j]
                    if dj > 1.25 * di or dj < 0.8 * di:
                        continue
                    if n[j, 0] == 0.0 and n[j, 1] == 0.0 and n[j, 2] == 0.0:
                        continue
                    wt = gw[yy - y + radius, xx - x + radius]
                    mx += wt * n[j, 0]
                    my += wt * n[j, 1]
                    mz += wt * n[j, 2]
                    ws += wt
            vx, vy, vz = -rw[i, 0], -rw[i, 1], -rw[i, 2]
            if ws > 0:
                mx, my, mz = mx / ws, my / ws, mz / ws
                c = math.sqrt(mx * mx + my * my + mz * mz)
                # c·n̄ + (1 − c)·v: the mean vector itself, topped up towards the viewer where it is short
                if blend:
                    mx, my, mz = mx + (1.0 - c) * vx, my + (1.0 - c) * vy, mz + (1.0 - c) * vz
            else:
                mx, my, mz = vx, vy, vz
            nn = math.sqrt(mx * mx + my * my + mz * mz)
            if nn > 0:
                out[i, 0], out[i, 1], out[i, 2] = mx / nn, my / nn, mz / nn
    return out


@njit(parallel=True, cache=True)
def composite(img, T, ratio, L_in, out):
    """``out = T·I·ratio + L_in``."""
    h, w = T.shape
    for y in prange(h):
        for x in range(w):
            t = T[y, x]
            for c in range(3):
                out[y, x, c] = t * img[y, x, c] * ratio[y, x, c] + L_in[y, x, c]


@njit(parallel=True, cache=True)
def unmix_sky_edges(img, sky, band_y, band_x, pure_sky, T, ratio, L_in, out, res, r):
    """Port of reference.fog.physical._unmix_sky_edges' per-pixel loop (``res`` starts as ``out``)."""
    h, w = sky.shape
    for bi in prange(band_y.shape[0]):
        y, x = band_y[bi], band_x[bi]
        y0, y1, x0, x1 = max(0, y - r), min(h, y + r + 1), max(0, x - r), min(w, x + r + 1)
        dmin = 1e18
        anysu = False
        for yy in range(y0, y1):
            for xx in range(x0, x1):
                if pure_sky[yy, xx]:
                    d2 = (yy - y) ** 2 + (xx - x) ** 2
                    dmin = min(dmin, d2)
                if not sky[yy, xx]:
                    anysu = True
        if dmin > 1e17 or not anysu:
            continue
        lim = (math.sqrt(dmin) + 1.5) ** 2
        B = np.zeros(3)
        fogB = np.zeros(3)
        cnt = 0
        for yy in range(y0, y1):
            for xx in range(x0, x1):
                if pure_sky[yy, xx] and (yy - y) ** 2 + (xx - x) ** 2 <= lim:
                    for c in range(3):
                        B[c] += img[yy, xx, c]
                        fogB[c] += out[yy, xx, c]
                    cnt += 1
        B /= cnt
        fogB /= cnt
        best, qy, qx = -1.0, 0, 0
        for yy in range(y0, y1):  # row-major, first maximum: as np.argmax over the window's surfaces
            for xx in range(x0, x1):
                if not sky[yy, xx]:
                    dd = 0.0
                    for c in range(3):
                        dd += (img[yy, xx, c] - B[c]) ** 2
                    if dd > best:
                        best, qy, qx = dd, yy, xx
        F = np.empty(3)
        dv = np.empty(3)
        for c in range(3):
            F[c] = img[qy, qx, c]
            dv[c] = B[c] - F[c]
        dd = dv[0] * dv[0] + dv[1] * dv[1] + dv[2] * dv[2]
        if dd < 1e-6 * max(B[0] * B[0] + B[1] * B[1] + B[2] * B[2], 1e-12):
            continue
        a = 0.0
        for c in range(3):
            a += (B[c] - img[y, x, c]) * dv[c]
        a = min(max(a / dd, 0.0), 1.0)
        if sky[y, x]:
            for c in range(3):
                res[y, x, c] = a * (T[qy, qx] * ratio[qy, qx, c] * F[c] + L_in[qy, qx, c]) + (1 - a) * out[y, x, c]
        else:
            for c in range(3):
                Fp = (img[y, x, c] - (1 - a) * B[c]) / max(a, 1e-3) if a > 1e-3 else F[c]
                res[y, x, c] = a * (T[y, x] * ratio[y, x, c] * max(Fp, 0.0) + L_in[y, x, c]) + (1 - a) * fogB[c]


@njit(parallel=True, cache=True)
def world_rays(z, f, cx, cy, R):
    """Per pixel: the unit view ray in the world frame (``R`` camera → world, rows) as float32 (M, 3),
    and the distance along it to the z-depth ``z`` (0 for the sky, ``z`` not finite), float32 (h, w)."""
    h, w = z.shape
    rw = np.empty((h * w, 3), np.float32)
    dist = np.empty((h, w), np.float32)
    for y in prange(h):
        for x in range(w):
            a, b = (x - cx) / f, (y - cy) / f
            nn = math.sqrt(a * a + b * b + 1.0)
            c0, c1, c2 = np.float32(a / nn), np.float32(b / nn), np.float32(1.0 / nn)  # camera.rays() (float32)
            i = y * w + x
            for k in range(3):
                rw[i, k] = R[k, 0] * c0 + R[k, 1] * c1 + R[k, 2] * c2
            zz = z[y, x]
            dist[y, x] = np.float32(zz * nn) if math.isfinite(zz) else np.float32(0.0)
    return rw, dist


@njit(parallel=True, cache=True)
def surface_ratio_mask(mask, rw, dist, nw, vis, cam, s, lo, hi, sigma0, top, k, Es, sh, sh0, ax0, ax1, ax2, A,
                       lampE, lamp_fog, lamp_clear, ratio, sun, mode, spread):
    """The surfaces' irradiance ratio (:func:`_surface_ratio_one`) at the pixels where ``mask`` is set
    (no index list: memory at 12 Mpx); ``sh``, ``sh0`` (nx, ny, nz, 27) on the node axes; ``sun`` and
    ``mode`` as :func:`_surface_ratio_one` takes them."""
    h, w = mask.shape
    shf = sh.reshape(-1, 27)
    sh0f = sh0.reshape(-1, 27)
    for y in prange(h):
        ci = np.empty(8, np.int64)  # scratch per row, not per pixel
        cw = np.empty(8)
        AY = np.empty(9)
        for x in range(w):
            if mask[y, x]:
                _surface_ratio_one(y * w + x, rw, dist, nw, vis, cam, s, lo, hi, sigma0, top, k, Es, shf, sh0f, ax0,
                                   ax1, ax2, A, lampE, lamp_fog, lamp_clear, ratio, ci, cw, AY, sun, mode, spread)


@njit(cache=True, fastmath=True, error_model="numpy")
def _ratio_wide(a0, b0, dp, sc, npx, npy, npz, Ds, skys, nws, rs, out3):
    """The ratio from the surface samples of the 4×4 window (equal weights times the range weight):
    a pixel whose 2×2 samples are all sky; 1 without any."""
    hs, ws = Ds.shape
    emin = 1e300
    for a in range(max(a0 - 1, 0), min(a0 + 3, hs)):
        for b in range(max(b0 - 1, 0), min(b0 + 3, ws)):
            if not skys[a, b]:
                g = (Ds[a, b] - dp) * sc
                cs = npx * nws[a, b, 0] + npy * nws[a, b, 1] + npz * nws[a, b, 2]
                emin = min(emin, g * g + max(0.0, 1.0 - cs) * 10.0)
    out3[0] = out3[1] = out3[2] = 1.0
    if emin >= 1e300:
        return
    s0 = s1 = s2 = wsum = 0.0
    for a in range(max(a0 - 1, 0), min(a0 + 3, hs)):
        for b in range(max(b0 - 1, 0), min(b0 + 3, ws)):
            if not skys[a, b]:
                g = (Ds[a, b] - dp) * sc
                cs = npx * nws[a, b, 0] + npy * nws[a, b, 1] + npz * nws[a, b, 2]
                wq = max(0.0, 1.0 - (g * g + max(0.0, 1.0 - cs) * 10.0 - emin))
                s0 += wq * rs[a, b, 0]
                s1 += wq * rs[a, b, 1]
                s2 += wq * rs[a, b, 2]
                wsum += wq
    out3[0], out3[1], out3[2] = s0 / wsum, s1 / wsum, s2 / wsum


#: fastmath: a preview, not the exact render (sums reordered); inputs are finite
@njit(parallel=True, cache=True, fastmath=True, error_model="numpy")
def upsample_preview(k, img, T, Dcap, sky, nw, Ds, skys, nws, Ts, Ls, rs, keep, L_out, r_out, out):
    """The preview's joint-bilateral upsampling (Kopf et al. 2007) of the in-scattered light ``Ls`` and
    the surfaces' irradiance ratio ``rs`` computed on every ``k``-th pixel (sample ``(a, b)`` is pixel
    ``(a·k, b·k)``; ``Ds``, ``skys``, ``nws``, ``Ts`` its view-ray length, sky, normal and transmittance)
    to every pixel, and the composite ``out = T·I·ratio + L`` in the same pass (``L_out``, ``r_out``
    written where ``keep`` is set only), cell by cell of the samples (their values read once per k×k
    pixels). Each pixel takes the 2×2 samples around it, bilinear, times a range weight
    ``max(0, 1 − (e − e_min))``, ``e = (ΔD / (0.1 D + 0.01))²`` on the view-ray lengths ``Dcap`` — the
    best-matching sample always counts, so a pixel across a depth edge takes the samples on its side
    (no transcendental function). The in-scattered light is carried as its mean source ``L/(1 − T)``
    and multiplied by the pixel's own exact ``1 − T`` (most of its change with distance); the ratio is
    1 on the sky, from the surface samples only, and from the 4×4 window's (distance and normal,
    :func:`_ratio_wide`) where the 2×2 are all sky. (Normals in the 2×2 weight as well: 0.5–1 dB closer
    to the exact render on the Motorcycle and a dev portrait, more work per pixel.)"""
    h, w = T.shape
    hs, ws = Ts.shape
    inv_k = 1.0 / k
    for a0 in prange(hs):
        wide = np.empty(3)
        a1 = min(a0 + 1, hs - 1)
        y_end = min(a0 * k + k, h) if a0 < hs - 1 else h
        for b0 in range(ws):
            b1 = min(b0 + 1, ws - 1)
            x_end = min(b0 * k + k, w) if b0 < ws - 1 else w
            d00, d01, d10, d11 = Ds[a0, b0], Ds[a0, b1], Ds[a1, b0], Ds[a1, b1]
            o00, o01, o10, o11 = 1.0 - Ts[a0, b0], 1.0 - Ts[a0, b1], 1.0 - Ts[a1, b0], 1.0 - Ts[a1, b1]
            k00, k01, k10, k11 = skys[a0, b0], skys[a0, b1], skys[a1, b0], skys[a1, b1]
            # the four samples' light and ratio in locals, once per cell (the pixels' loop then reads its own)
            Ls_00_0 = Ls[a0, b0, 0]
            Ls_00_1 = Ls[a0, b0, 1]
            Ls_00_2 = Ls[a0, b0, 2]
            Ls_01_0 = Ls[a0, b1, 0]
            Ls_01_1 = Ls[a0, b1, 1]
            Ls_01_2 = Ls[a0, b1, 2]
            Ls_10_0 = Ls[a1, b0, 0]
            Ls_10_1 = Ls[a1, b0, 1]
            Ls_10_2 = Ls[a1, b0, 2]
            Ls_11_0 = Ls[a1, b1, 0]
            Ls_11_1 = Ls[a1, b1, 1]
            Ls_11_2 = Ls[a1, b1, 2]
            rs_00_0 = rs[a0, b0, 0]
            rs_00_1 = rs[a0, b0, 1]
            rs_00_2 = rs[a0, b0, 2]
            rs_01_0 = rs[a0, b1, 0]
            rs_01_1 = rs[a0, b1, 1]
            rs_01_2 = rs[a0, b1, 2]
            rs_10_0 = rs[a1, b0, 0]
            rs_10_1 = rs[a1, b0, 1]
            rs_10_2 = rs[a1, b0, 2]
            rs_11_0 = rs[a1, b1, 0]
            rs_11_1 = rs[a1, b1, 1]
            rs_11_2 = rs[a1, b1, 2]
            for y in range(a0 * k, y_end):
                ty = 0.0 if a0 == hs - 1 else (y - a0 * k) * inv_k
                for x in range(b0 * k, x_end):
                    tx = 0.0 if b0 == ws - 1 else (x - b0 * k) * inv_k
                    w00, w01, w10, w11 = (1.0 - ty) * (1.0 - tx), (1.0 - ty) * tx, ty * (1.0 - tx), ty * tx
                    dp = Dcap[y, x]
                    sc = 1.0 / (0.1 * dp + 0.01)
                    e00 = ((d00 - dp) * sc) ** 2
                    e01 = ((d01 - dp) * sc) ** 2
                    e10 = ((d10 - dp) * sc) ** 2
                    e11 = ((d11 - dp) * sc) ** 2
                    emin = min(e00 if w00 > 0 else 1e300, e01 if w01 > 0 else 1e300, e10 if w10 > 0 else 1e300,
                               e11 if w11 > 0 else 1e300)
                    v00 = w00 * max(0.0, 1.0 - (e00 - emin))
                    v01 = w01 * max(0.0, 1.0 - (e01 - emin))
                    v10 = w10 * max(0.0, 1.0 - (e10 - emin))
                    v11 = w11 * max(0.0, 1.0 - (e11 - emin))
                    wsum = v00 + v01 + v10 + v11
                    st = v00 * o00 + v01 * o01 + v10 * o10 + v11 * o11
                    t = T[y, x]
                    f = (1.0 - t) / st if st > 1e-9 * wsum else 1.0 / wsum
                    l0 = f * (v00 * Ls_00_0 + v01 * Ls_01_0 + v10 * Ls_10_0 + v11 * Ls_11_0)
                    l1 = f * (v00 * Ls_00_1 + v01 * Ls_01_1 + v10 * Ls_10_1 + v11 * Ls_11_1)
                    l2 = f * (v00 * Ls_00_2 + v01 * Ls_01_2 + v10 * Ls_10_2 + v11 * Ls_11_2)
                    r0 = r1 = r2 = 1.0
                    if not sky[y, x]:
                        u00 = 0.0 if k00 else v00
                        u01 = 0.0 if k01 else v01
                        u10 = 0.0 if k10 else v10
                        u11 = 0.0 if k11 else v11
                        us = u00 + u01 + u10 + u11
                        if us > 0.0:
                            iw = 1.0 / us
                            r0 = iw * (u00 * rs_00_0 + u01 * rs_01_0 + u10 * rs_10_0 + u11 * rs_11_0)
                            r1 = iw * (u00 * rs_00_1 + u01 * rs_01_1 + u10 * rs_10_1 + u11 * rs_11_1)
                            r2 = iw * (u00 * rs_00_2 + u01 * rs_01_2 + u10 * rs_10_2 + u11 * rs_11_2)
                        else:
                            i = y * w + x
                            _ratio_wide(a0, b0, dp, sc, nw[i, 0], nw[i, 1], nw[i, 2], Ds, skys, nws, rs, wide)
                            r0, r1, r2 = wide[0], wide[1], wide[2]
                    if keep[y, x]:
                        L_out[y, x, 0], L_out[y, x, 1], L_out[y, x, 2] = l0, l1, l2
                        r_out[y, x, 0], r_out[y, x, 1], r_out[y, x, 2] = r0, r1, r2
                    out[y, x, 0] = t * img[y, x, 0] * r0 + l0
                    out[y, x, 1] = t * img[y, x, 1] * r1 + l1
                    out[y, x, 2] = t * img[y, x, 2] * r2 + l2
