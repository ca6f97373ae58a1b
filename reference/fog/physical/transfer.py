"""The multiple-scattering solvers on a coarse grid: discrete ordinates (transfer) with screen-space
occlusion from the depth map, spherical-harmonic sources, trilinear interpolation."""

from __future__ import annotations

from typing import TYPE_CHECKING

import math

import numpy as np

from ...errors import StereofxError

from .lamps import _cone_radiance, _lamp_source
from .medium import _OD_MAX, _box_exit, _depth_occluder, _segment_od, _shadow

if TYPE_CHECKING:  # only for the annotation
    from .scene import PhysicalFogScene


#: how far beyond the frame (fraction of its longer side) the light field's screen-space occluder
#: takes the surfaces at the border to go on (clamp to edge)
_EDGE_MARGIN = 0.5


def _fibonacci_sphere(k: int) -> np.ndarray:
    """``k`` nearly uniform unit directions (Fibonacci lattice; González 2010), world frame (x, y, z = up)."""
    i = np.arange(k) + 0.5
    z = 1.0 - 2.0 * i / k
    phi = i * math.pi * (3.0 - math.sqrt(5.0))
    r = np.sqrt(np.maximum(1.0 - z * z, 0.0))
    return np.stack([r * np.cos(phi), r * np.sin(phi), z], -1)


class _Medium:
    """The fog box in the world frame (x right, y forward — both horizontal, from the camera — and
    z up from the fog base), its ground and its light: what the transfer solver needs."""

    def __init__(self, *, sigma0, top, falloff, lo, hi, ground, ground_extent, Ls, Es, s_w):
        self.sigma0, self.top, self.k = sigma0, top, falloff
        self.lo, self.hi = lo, hi
        self.ground, self.extent = ground, ground_extent
        self.Ls, self.Es, self.s = Ls, Es, s_w

    def od(self, p, w, t):
        """Optical depth from ``p`` (N, 3) along ``w`` (K, 3) over lengths ``t`` (N, K), exact."""
        h0 = np.broadcast_to(p[:, 2, None], t.shape)
        u = np.broadcast_to(w[None, :, 2], t.shape)
        return _segment_od(h0, u, t, self.sigma0, self.top, self.k)

    def trace(self, p, w):
        """Per point and direction: transmittance to where the ray leaves the fog (box side or
        ground) and whether it ends on the ground (else: the environment). (N, K) each."""
        t = _box_exit(p, w, self.lo, self.hi)
        hit = np.zeros(t.shape, bool)
        if self.ground:
            down = w[None, :, 2] < -1e-9
            with np.errstate(divide="ignore", invalid="ignore"):
                tg = np.where(down, np.maximum(p[:, 2, None], 0.0) / np.where(down, -w[None, :, 2], 1.0), np.inf)
            hit = down & (tg <= t)
            if self.extent is not None:
                (x0, y0), (x1, y1) = self.extent
                gx = p[:, 0, None] + w[None, :, 0] * np.where(hit, tg, 0.0)
                gy = p[:, 1, None] + w[None, :, 1] * np.where(hit, tg, 0.0)
                hit &= (gx >= x0) & (gx <= x1) & (gy >= y0) & (gy <= y1)
            t = np.where(hit, tg, t)
        return np.exp(-self.od(p, w, t)), hit

    def sun_transmittance(self, p):
        t = _box_exit(p, self.s[None, :], self.lo, self.hi)
        return np.exp(-self.od(p, self.s[None, :], t))[:, 0]


def _sh9(w) -> np.ndarray:
    """Real spherical harmonics up to l = 2 at unit directions ``w`` (…, 3) → (…, 9)."""
    x, y, zz = w[..., 0], w[..., 1], w[..., 2]
    return np.stack([np.full_like(x, 0.282095), 0.488603 * y, 0.488603 * zz, 0.488603 * x, 1.092548 * x * y,
                     1.092548 * y * zz, 0.315392 * (3 * zz * zz - 1), 1.092548 * x * zz,
                     0.546274 * (x * x - y * y)], -1)


#: clamped-cosine convolution of the SH bands: irradiance ``E(n) = Σ Â_l L_lm Y_lm(n)``
#: (Ramamoorthi & Hanrahan 2001, "An efficient representation for irradiance environment maps")
_SH_A = np.array([math.pi] + [2 * math.pi / 3] * 3 + [math.pi / 4] * 5)

#: a scene whose normals are sharp (exact depth): one element, read as g₁ = 1 everywhere
_NO_SPREAD = np.ones(1, np.float32)


def _march(med: "_Medium", G, W, *, m: int, od_max: float = 8.0, occluder=None):
    """Short characteristics from nodes ``G`` (N, 3) along ``W`` (K, 3): ``m`` midpoints per ray
    (N, K, m, 3), their weights ``∫ σ e^{−τ} dt`` per segment (N, K, m), the transmittance to the
    ray's end (N, K) and whether it ends on the ground (N, K)."""
    t_end = _box_exit(G, W, med.lo, med.hi)
    Tend, hit = med.trace(G, W)
    if med.ground:
        down = W[None, :, 2] < -1e-9
        with np.errstate(divide="ignore", invalid="ignore"):
            tg = np.where(down, np.maximum(G[:, 2, None], 0.0) / np.where(down, -W[None, :, 2], 1.0), np.inf)
        t_end = np.where(hit, tg, t_end)
    tc = np.minimum(t_end, 1e6)
    big = med.od(G, W, tc) > od_max
    if big.any():  # stop where the ray is opaque (bisection on the exact optical depth)
        lo_t, hi_t = np.zeros(tc.shape), tc.copy()
        for _ in range(30):
            mid = 0.5 * (lo_t + hi_t)
            over = med.od(G, W, mid) > od_max
            hi_t, lo_t = np.where(over, mid, hi_t), np.where(over, lo_t, mid)
        tc = np.where(big, hi_t, tc)
    edges = tc[..., None] * (np.arange(m + 1) / m)
    tau = np.stack([med.od(G, W, edges[..., j]) for j in range(m + 1)], -1)
    wts = np.exp(-tau[..., :-1]) - np.exp(-tau[..., 1:])
    mids = 0.5 * (edges[..., :-1] + edges[..., 1:])
    X = G[:, None, None, :] + W[None, :, None, :] * mids[..., None]
    blocked = np.zeros(Tend.shape, bool)
    pix = np.zeros(Tend.shape, np.int64)
    if occluder is not None:  # the scene seen in the depth map stops the ray at its first crossing
        seg_len = np.diff(edges, axis=-1)
        inside, pix_s = occluder(X, seg_len)
        blocked = inside.any(-1)
        first = np.argmax(inside, axis=-1)
        after = np.arange(m)[None, None, :] >= first[..., None]
        wts = np.where(blocked[..., None] & after, 0.0, wts)
        Tend = np.where(blocked, np.exp(-np.take_along_axis(tau, first[..., None], -1)[..., 0]), Tend)
        pix = np.take_along_axis(pix_s, first[..., None], 2)[..., 0]
        hit = hit & ~blocked
    return X, wts, Tend, hit, blocked, pix


def _trilinear_matrix(c, wts, gshape):
    """Sparse matrix summing ``wts``-weighted trilinear samples of a grid field: rows are the
    (node, direction) pairs of ``wts`` (N, K, m), columns the grid's nodes; ``c`` the samples'
    fractional grid coordinates per axis (N, K, m) each (clamped at the ends, as "nearest")."""
    from scipy.sparse import csr_matrix

    n_rows = wts.shape[0] * wts.shape[1]
    rows = np.repeat(np.arange(n_rows), wts.shape[2])
    keep = wts.ravel() > 0
    rows, w0 = rows[keep], wts.ravel()[keep]
    idx, frac = [], []
    for a, n in enumerate(gshape):
        ca = c[a].ravel()[keep]
        if n == 1:
            idx.append((np.zeros(ca.shape, np.int64),) * 2)
            frac.append(np.zeros(ca.shape))
            continue
        ca = np.clip(ca, 0.0, n - 1.0)
        i0 = np.minimum(np.floor(ca).astype(np.int64), n - 2)
        idx.append((i0, i0 + 1))
        frac.append(ca - i0)
    R_, C_, V_ = [], [], []
    for bx in (0, 1):
        for by in (0, 1):
            for bz in (0, 1):
                wv = w0 * (frac[0] if bx else 1 - frac[0]) * (frac[1] if by else 1 - frac[1]) * \
                    (frac[2] if bz else 1 - frac[2])
                col = (idx[0][bx] * gshape[1] + idx[1][by]) * gshape[2] + idx[2][bz]
                nz = wv > 0
                R_.append(rows[nz])
                C_.append(col[nz])
                V_.append(wv[nz])
    ng = int(np.prod(gshape))
    return csr_matrix((np.concatenate(V_), (np.concatenate(R_), np.concatenate(C_))), shape=(n_rows, ng))


def _layer(prep: "PhysicalFogScene", *, sigma0, top, falloff, lo, hi, extent, ground, directions, steps, occlusion,
           lamp, med, clear):
    """What :func:`_transfer_solve` needs that no light (sun, colour) changes: the view rays' extent in the
    fog and their transmittance, the grid and its rays (march, occlusion, interpolation matrix) and the
    coarse view rays' nodes."""
    from .. import _physical_kernels as Kn

    img, z, camera, sky, hc = prep.img, prep.z, prep.camera, prep.sky, prep.hc
    R = prep.R
    cam = np.array([0.0, 0.0, hc])
    shape = z.shape
    rw = prep.rw
    # the view ray inside the fog: to the surface or out of the box (the sky); capped where opaque
    D, od_D, Dcap = Kn.view_extent(rw, prep.dist, sky, cam, lo, hi, sigma0, top, falloff, _OD_MAX)
    surf = ~sky.ravel()
    dist_f = prep.dist.ravel()
    # grid over the fog the view rays and surfaces see, a few mean free paths beyond (clipped to
    # the box); one node along a horizontal axis the problem does not depend on
    dc = Dcap.ravel()
    ends_lo, ends_hi = Kn.ray_bounds(rw, dc)
    bb_lo = np.array([min(float(ends_lo[a]), 0.0) for a in range(3)]) + cam
    bb_hi = np.array([max(float(ends_hi[a]), 0.0) for a in range(3)]) + cam
    if surf.any():
        key = ("surface_bounds", hc)  # the surfaces' extent and median position: geometry only
        if key not in prep.cache:
            lo_s, hi_s, med_s = [], [], []
            for a in range(3):
                pa = cam[a] + rw[surf, a].astype(np.float64) * dist_f[surf]
                lo_s.append(float(pa.min()))
                hi_s.append(float(pa.max()))
                med_s.append(float(np.median(pa)) if a < 2 else 0.0)
                del pa
            prep.cache[key] = (np.array(lo_s), np.array(hi_s), med_s)
        lo_s, hi_s, pw_axis = prep.cache[key]
        bb_lo, bb_hi = np.minimum(bb_lo, lo_s), np.maximum(bb_hi, hi_s)
    pad = 3.0 / max(sigma0, 1e-9)
    ceiling = np.minimum(hi, [np.inf, np.inf, top])
    # the core (denser nodes) over what most surfaces are: the 2nd–98th percentiles of the view rays'
    # ends on surfaces (all rays' without any), so a few far outliers of an estimated depth map or a
    # sliver of "sky" in it do not spread the core's nodes over the whole box (a near subject's fog
    # then falls between two coarse nodes, 11 m apart on the dev portraits)
    ends_m = surf & np.isfinite(dc) if surf.any() else np.isfinite(dc)
    idx = np.flatnonzero(ends_m)
    idx = idx[:: max(1, idx.size // 100_000)]
    ends = rw[idx].astype(np.float64) * dc[idx, None] + cam
    q_lo = np.minimum(np.percentile(ends, 2.0, axis=0), cam) if idx.size else bb_lo
    q_hi = np.maximum(np.percentile(ends, 98.0, axis=0), cam) if idx.size else bb_hi
    core_lo, core_hi = np.maximum(np.maximum(bb_lo, q_lo), lo), np.minimum(np.minimum(bb_hi, q_hi), ceiling)
    bb_lo = np.maximum(bb_lo - [pad, pad, 0.0], lo)
    bb_hi = np.minimum(bb_hi + [pad, pad, 0.0], ceiling)
    bb_lo[2] = max(bb_lo[2], min(0.0, float(bb_hi[2])) - 1.0)
    bb_hi[2] = max(bb_hi[2], min(float(ceiling[2]), float(bb_hi[2]) + pad))  # light comes down from the top
    one_d = extent is None and not (np.isfinite(lo[:2]).any() or np.isfinite(hi[:2]).any())
    mfp = 1.0 / max(sigma0, 1e-9)
    axes = []
    for a in range(3):
        if a < 2 and one_d:
            axes.append(np.array([0.0]))
            continue
        if not bb_hi[a] > bb_lo[a]:
            axes.append(np.array([float(bb_lo[a])]))
            continue
        # nodes: even over the span, denser within a few mean free paths of the box's walls
        # (where the light from outside changes fastest)
        nn = 64 if one_d else (10 if a == 2 else 5)
        xs = [np.linspace(bb_lo[a], bb_hi[a], nn)]
        if not one_d and core_hi[a] > core_lo[a]:  # denser over what the camera sees
            xs.append(np.linspace(core_lo[a], core_hi[a], 6))
        for wall, sgn in ((lo[a], 1.0), (hi[a], -1.0)):
            if np.isfinite(wall):
                xs.append(wall + sgn * mfp * np.array([0.0, 0.25, 1.0]))
        ax = np.unique(np.clip(np.concatenate(xs), bb_lo[a], bb_hi[a]))
        keep = np.concatenate([[True], np.diff(ax) > 1e-6 * max(1.0, float(bb_hi[a] - bb_lo[a]))])
        axes.append(ax[keep])
    G = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
    gshape = tuple(len(x) for x in axes)
    # ground probe: where the ground's reflected light is evaluated (below the surfaces seen)
    probe = np.array([pw_axis[0] if surf.any() else 0.0, pw_axis[1] if surf.any() else 0.0, 0.0])
    probe[:2] = np.clip(probe[:2], lo[:2] + 1e-6, hi[:2] - 1e-6)
    nodes = np.concatenate([G, probe[None, :]], 0)
    K = max(int(directions), 8)
    W = _fibonacci_sphere(K)
    dw = 4.0 * math.pi / K
    zmap = np.where(np.isfinite(z), z, np.float32(np.inf)).astype(np.float32)
    # the light field's rays: a wall that fills the frame goes on beyond it (its fog is not lit from
    # the far side) — in daylight, where the border's radiance stands for the surface beyond it;
    # under lamps it falls off as 1/d² from each lamp, and a lit border pixel spread beyond the
    # frame over-lights the fog (dev night streets: −0.5 to −1 dB), so there the frame is kept
    margin = _EDGE_MARGIN if lamp is None else 0.0
    occ = _depth_occluder(img, z, camera, R, cam, edge_margin=margin) if occlusion else None
    X, wts, Tend, hit, blk, blk_pix = _march(med, nodes, W, m=12 if not one_d else 32, occluder=occ)
    def coords(p):
        return [np.zeros(p.shape[:-1]) if len(ax) == 1
                else np.interp(p[..., a], ax, np.arange(len(ax), dtype=np.float64)) for a, ax in enumerate(axes)]

    B = _trilinear_matrix(coords(X), wts, gshape)  # (N+1)·K rows: Σ_m w_m S(X_m) = B @ S_grid
    _, hit0 = clear.trace(nodes, W)
    st = prep.stride
    h, w = shape
    ys = np.unique(np.append(np.arange(0, h, st), h - 1)).astype(np.int64)
    xs = np.unique(np.append(np.arange(0, w, st), w - 1)).astype(np.int64)
    # the longest view ray within a stride of each coarse ray (the nodes must reach every pixel that reads it)
    Dmax = Dcap[np.ix_(ys, xs)] if st == 1 else Kn.window_max_at(Dcap, ys, xs, st)
    Dmax = np.ascontiguousarray(Dmax.ravel())
    Dc_own = np.ascontiguousarray(Dcap[np.ix_(ys, xs)].ravel())
    cidx = (ys[:, None] * w + xs[None, :]).ravel()
    dirs_c = np.ascontiguousarray(rw[cidx], np.float64)
    texit_c = _box_exit(cam[None, :], dirs_c, lo, hi)[0]
    n_geo = max(8, int(steps) // 2)
    n_uni = max(8, int(steps) - n_geo)
    tnodes = Kn.ray_node_table(dirs_c, Dmax, n_geo, n_uni)
    T = np.exp(-od_D)
    return (Dcap, surf, dist_f, axes, gshape, nodes, probe, W, dw, zmap, occ, Tend, hit, blk, blk_pix, B, hit0, st, ys,
            xs, Dmax, Dc_own, dirs_c, texit_c, n_geo, n_uni, tnodes, T)


def _box_bounds(box, top, cam):
    """The fog box's corners ``lo``, ``hi`` (world frame; default: unbounded sideways, up to ``top``)."""
    if box is None:
        return np.array([-np.inf, -np.inf, -np.inf]), np.array([np.inf, np.inf, top])
    bx = np.asarray(box, np.float64).reshape(2, 3)
    lo, hi = np.minimum(bx[0], bx[1]), np.maximum(bx[0], bx[1])
    if not np.all((cam > lo) & (cam < hi)):
        raise StereofxError(f"medium_box_m {bx.tolist()} must contain the camera at {cam.tolist()} "
                            "(x right, y forward from the camera, z up from the fog base)")
    return lo, hi


def _transfer_solve(prep: "PhysicalFogScene", *, s, sigma0, top, falloff, mu_s, Es, Ls, rho_g, albedo, multiple,
                    shadows, box, ground, ground_extent, directions, steps, iterations, occlusion, orders=None,
                    lamp=None):
    """In-scattered light, transmittance and surface irradiance ratio by discrete-ordinates source
    iteration in a fog box (world frame of :class:`_Medium`); see the module docstring.

    The grid's problem (nodes × directions) is numpy and does not grow with the image; the per-pixel
    and per-ray work (view-ray extent, the view rays' quadrature on every ``prep.stride``-th pixel, its
    gather at each pixel's distance, the surfaces' irradiance ratio) is in numba kernels."""
    from .. import _physical_kernels as Kn

    img, z, camera, sky, hc = prep.img, prep.z, prep.camera, prep.sky, prep.hc
    R = prep.R
    cam = np.array([0.0, 0.0, hc])
    lo, hi = _box_bounds(box, top, cam)
    extent = None
    if ground_extent is not None:
        ge = np.asarray(ground_extent, np.float64).reshape(2, 2)
        extent = (tuple(np.minimum(ge[0], ge[1])), tuple(np.maximum(ge[0], ge[1])))
    s_w = R @ s
    med = _Medium(sigma0=sigma0, top=top, falloff=falloff, lo=lo, hi=hi, ground=bool(ground), ground_extent=extent,
                  Ls=Ls, Es=Es, s_w=s_w)
    clear = _Medium(sigma0=0.0, top=top, falloff=0.0, lo=lo, hi=hi, ground=bool(ground), ground_extent=extent,
                    Ls=Ls, Es=Es, s_w=s_w)
    shape = z.shape
    M = shape[0] * shape[1]
    rw = prep.rw
    # everything that depends on the layer (density, extent, box, grid) but not on the light: kept for
    # the latest layer in a scene that is re-rendered (a colour or sun change skips it)
    lkey = ("layer", sigma0, top, falloff, tuple(lo), tuple(hi), extent, bool(ground), int(directions), int(steps),
            bool(occlusion), lamp is None)
    cached = prep.cache.get("layer")
    if cached is not None and cached[0] == lkey:
        layer = cached[1]
    else:
        prep.cache.pop("layer", None)
        layer = _layer(prep, sigma0=sigma0, top=top, falloff=falloff, lo=lo, hi=hi, extent=extent, ground=ground,
                       directions=directions, steps=steps, occlusion=occlusion, lamp=lamp, med=med, clear=clear)
        if prep.keep_tables:
            prep.cache["layer"] = (lkey, layer)
    (Dcap, surf, dist_f, axes, gshape, nodes, probe, W, dw, zmap, occ, Tend, hit, blk, blk_pix, B, hit0, st, ys, xs,
     Dmax, Dc_own, dirs_c, texit_c, n_geo, n_uni, tnodes, T) = layer
    img_flat = img.reshape(-1, 3)
    blk_rad = img_flat[blk_pix].astype(np.float64)  # the occluding surfaces' clear radiance
    if lamp is not None:  # the lamps' own pixels: their light is the explicit lamps' (no double count)
        src = np.where(lamp["emitter"].reshape(z.shape)[..., None], 0.0, img.astype(np.float64))
        # cone tracing: each discrete ordinate stands for a cone of 4π/K sr; the surface it meets is
        # seen through the cone's footprint, not one pixel (a single hot pixel next to a lamp would
        # otherwise light 1/K of the sphere: the "ray effect"; Crassin et al. 2011, voxel cone tracing)
        pw_blk = cam + rw[blk_pix.ravel()].astype(np.float64) * dist_f[blk_pix.ravel(), None]
        blk_rad = _cone_radiance(src, z, sky, camera, pw_blk.reshape(blk_pix.shape + (3,)), nodes, blk_pix, dw)

    S_sun = albedo * med.sun_transmittance(nodes)[:, None] * Es[None, :] / (4.0 * math.pi)  # (N+1, 3)
    if lamp is not None and lamp.get("solver") and multiple:
        # the lamps' first-scattered light joins the direct source: the iteration adds its higher
        # orders to J (their single scattering itself is exact in the view-ray integral, _lamp_light)
        S_sun = S_sun + _lamp_source(lamp["lamps"], nodes, axes, sigma0=sigma0, top=top, falloff=falloff,
                                     albedo=albedo)
    upw = W[:, 2] > 0
    Y = _sh9(W)  # (K, 9)
    # clear day: the ground under the sun and the (partly occluded) sky; its SH at the nodes
    Lk0_probe = np.where(blk[-1, :, None], blk_rad[-1], Ls)
    Lg_clear = rho_g * (Es * mu_s + dw * np.sum(W[upw, 2, None] * Lk0_probe[upw], axis=0)) / math.pi
    Lk0 = np.where(blk[..., None], blk_rad, np.where((hit0 & ~blk)[..., None], Lg_clear, Ls))
    sh0 = np.ascontiguousarray(np.einsum("nkc,ki->nic", Lk0[:-1], Y).reshape(*gshape, 27) * dw)
    Ts_probe = float(med.sun_transmittance(probe[None, :])[0])

    def field(blk_fog):
        """Source iteration: ϖ × the mean diffuse radiance J on the grid and the radiance's SH there."""
        Lg = Lg_clear.copy()
        S = S_sun.copy()
        n_it = max(int(iterations), 1) if orders is None else max(int(orders), 1)
        n_it = n_it if multiple else 1
        prev = None
        for it in range(n_it):
            Sg = S[:-1].reshape(*gshape, 3)
            marched = np.zeros(Tend.shape + (3,)) if it == 0 else (B @ Sg.reshape(-1, 3)).reshape(Tend.shape + (3,))
            Lk = np.where(blk[..., None], blk_fog, np.where(hit[..., None], Lg, Ls)) * Tend[..., None] + marched
            if ground:  # the ground reflects what reaches it (Lambertian ρ_g), at the probe
                E_down = Es * mu_s * Ts_probe + dw * np.sum(W[upw, 2, None] * Lk[-1, upw], axis=0)
                Lg = rho_g * E_down / math.pi
            S_new = S_sun + albedo * Lk.mean(1)
            step = S_new - S
            S = S_new
            if it > 0 and np.max(np.abs(step)) <= 1e-4 * max(float(np.max(S)), 1e-12):
                break
            if orders is None and it > 1 and it == n_it - 1:
                # the orders left decay geometrically (ratio ρ of the last two steps): add their
                # sum ρ/(1 − ρ)·step (Aitken extrapolation of the Neumann series)
                rho = float(np.sum(np.abs(step)) / max(np.sum(np.abs(prev)), 1e-300))
                if 0.0 < rho < 0.98:
                    S = S + step * (rho / (1.0 - rho))
            prev = step
        J = np.ascontiguousarray((S - S_sun)[:-1].reshape(*gshape, 3))
        Lk_final = np.where(blk[..., None], blk_fog, np.where(hit[..., None], Lg, Ls)) * Tend[..., None] + \
            (B @ S[:-1]).reshape(Tend.shape + (3,))
        sh = np.ascontiguousarray(np.einsum("nkc,ki->nic", Lk_final[:-1], Y).reshape(*gshape, 27) * dw)
        return J, sh

    vis = _shadow(prep._geometry64()[2], np.where(sky, np.inf, z), camera, s) if shadows else np.ones(shape, bool)
    vis_f = vis.ravel().astype(np.float32)
    ax0, ax1, ax2 = (np.ascontiguousarray(a, np.float64) for a in axes)
    lampE = lamp is not None
    lamp_fog = lamp["E_fog"] if lampE else np.zeros((1, 3))
    lamp_clear = lamp["E_clear"] if lampE else np.zeros((1, 3))

    ratio = np.ones((M, 3), np.float32)  # 1 off the surfaces; both passes write the surface pixels they take

    # the sun's part of each surface pixel's irradiance (n·s, shadow, T_sun: 16 B/px) for this layer and
    # sun, kept in a scene that is re-rendered: a colour change reads it
    skey = ("sun_part", lkey, tuple(np.round(s_w, 12)), bool(shadows))
    kept = prep.cache.get("sun_part")
    if kept is not None and kept[0] == skey:
        sun_mode, sun_part = Kn.GATHER_READ, kept[1]
    elif prep.keep_tables:
        sun_mode = Kn.GATHER_KEEP
        sun_part = kept[1] if kept is not None else np.empty((M, 2))  # the last sun's table: overwritten
        prep.cache["sun_part"] = (skey, sun_part)
    else:
        sun_mode, sun_part = Kn.GATHER_FIND, np.zeros((1, 2))

    def ratio_at(mask, sh, mode=Kn.GATHER_FIND):
        if mask.any():
            Kn.surface_ratio_mask(mask.reshape(shape), rw, prep.dist, prep.nw, vis_f, cam, s_w, lo, hi, sigma0, top,
                                  falloff, np.asarray(Es, np.float64), sh, sh0, ax0, ax1, ax2, _SH_A, lampE, lamp_fog,
                                  lamp_clear, ratio, sun_part, mode, _NO_SPREAD if prep.spread is None else prep.spread)
            if lampE:
                ratio[lamp["emitter"]] = 1.0
        return ratio

    # the occluding surfaces first at their clear radiance, then at their fogged one (I·ratio): the
    # first pass needs the ratio only where the grid's rays end on a surface
    J, sh = field(blk_rad)
    if occ is not None and blk.any():
        seen = np.zeros(M, bool)  # surfaces the grid's rays end on
        seen[blk_pix[blk]] = True
        r1 = ratio_at(seen & surf, sh, Kn.GATHER_READ if sun_mode == Kn.GATHER_READ else Kn.GATHER_FIND)[blk_pix]
        J, sh = field(blk_rad * r1)
    ratio = ratio_at(surf, sh, sun_mode)
    # view rays: the quadrature on the coarse rays (every stride-th pixel; all with stride 1), each
    # pixel reading the rays around it at its own distance
    if occ is not None:
        # light shafts: the sun blocked where the depth map's scene is in the way (per sun and node set)
        key = ("shafts", tuple(np.round(s_w, 12)), hc, st, n_geo, n_uni, hash(Dmax.tobytes()))
        if key not in prep.cache:
            for old in [kk for kk in prep.cache if isinstance(kk, tuple) and kk[0] == "shafts"]:
                del prep.cache[old]  # one light-shaft table kept (the latest sun)
            prep.cache[key] = Kn.shaft_table(dirs_c, tnodes, cam, s_w, R, camera.focal_px, camera.cx,
                                                      camera.cy, zmap, Kn.SUN_STEPS)
        shafts = prep.cache[key]
    else:
        shafts = np.ones((1, 1))
    # what the view rays need that no light colour changes (per density, layer, sun): kept for the
    # latest one; the light (sun irradiance, sky, the grid's J) then costs one pass over the segments
    key = ("segments", lkey, tuple(np.round(s_w, 12)), albedo)
    if prep.cache.get("segments", (None,))[0] != key:
        prep.cache["segments"] = (key, Kn.inscatter_segments(dirs_c, texit_c, tnodes, shafts, occ is not None, cam,
                                                             s_w, lo, hi, sigma0, top, falloff, albedo))
    E, wseg, sunf, qmid = prep.cache["segments"][1]
    C = Kn.inscatter_table(wseg, sunf, qmid, np.asarray(Es, np.float64), J, ax0, ax1, ax2)
    L_in = np.empty(shape + (3,), np.float32)
    # each pixel's place on its coarse rays depends on the density and the layer only: kept (24 bytes a
    # pixel) when the scene is re-rendered (prep.keep_tables), so a colour or sun change only reads it
    gkey = ("gather", lkey)
    tables = prep.cache.get("gather")
    jtype = np.int16 if n_geo + n_uni < 32767 else np.int32
    if tables is not None and tables[0] == gkey:
        mode, jt, ft = Kn.GATHER_READ, tables[1], tables[2]
    elif prep.keep_tables:
        if tables is not None and tables[1].dtype == jtype:  # the last layer's tables: overwritten
            jt, ft = tables[1], tables[2]
        else:
            jt, ft = np.empty(shape + (4,), jtype), np.empty(shape + (4,), np.float32)
        mode = Kn.GATHER_KEEP
        prep.cache["gather"] = (gkey, jt, ft)
    else:
        mode, jt, ft = Kn.GATHER_FIND, np.zeros((1, 1, 4), np.int16), np.zeros((1, 1, 4), np.float32)
    if mode == Kn.GATHER_READ:
        Kn.gather_read(Dcap, Dc_own, ys, xs, C, L_in, jt, ft)
    else:
        Kn.gather_inscatter(Dcap, Dc_own, ys, xs, dirs_c, texit_c, tnodes, C, E, cam, sigma0, top, falloff, L_in, jt,
                            ft, mode)
    return L_in, T, ratio.reshape(img.shape), vis
