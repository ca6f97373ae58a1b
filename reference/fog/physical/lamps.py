"""Point lamps in night fog: lamps given or found in the image, their light on surfaces and scattered
along the view rays, and their source term on the solver grid."""

from __future__ import annotations

import math

import numpy as np

from ...camera import StereoCamera
from ...errors import StereofxError
from ...validation import as_image

from .medium import PHYSICAL_DEFAULTS, _box_exit, _density, _depth_occluder, _frame, _segment_od
from .normals import expected_clamped_cosine
from .point_fluence import fluence_factor, scatter_probability


def _parse_lights(lights) -> list:
    """``lights`` (see :func:`physical_fog`) → list of (position (3,), intensity (3,), radius) in float64."""
    if lights is None:
        return []
    if isinstance(lights, (str, bytes)) or not hasattr(lights, "__iter__"):
        raise StereofxError(f"lights must be a list of {{'position_m': (x, y, z), 'intensity': (r, g, b)}}, "
                            f"got {lights!r}")
    out = []
    for i, lamp in enumerate(lights):
        if not isinstance(lamp, dict) or "position_m" not in lamp or "intensity" not in lamp:
            raise StereofxError(f"lights[{i}] must be a dict with 'position_m' (x, y, z) and 'intensity' (r, g, b), "
                                f"got {lamp!r}")
        pos = np.asarray(lamp["position_m"], np.float64).reshape(-1)
        inten = np.broadcast_to(np.asarray(lamp["intensity"], np.float64).reshape(-1), (3,)).copy() \
            if np.size(lamp["intensity"]) in (1, 3) else None
        if pos.shape != (3,) or not np.all(np.isfinite(pos)):
            raise StereofxError(f"lights[{i}]['position_m'] must be 3 finite metres (x, y, z), "
                                f"got {lamp['position_m']!r}")
        if inten is None or not np.all(np.isfinite(inten)) or np.any(inten < 0):
            raise StereofxError(f"lights[{i}]['intensity'] must be 3 finite values ≥ 0 (r, g, b), "
                                f"got {lamp['intensity']!r}")
        radius = float(lamp.get("radius_m", 0.0))
        if not radius >= 0:
            raise StereofxError(f"lights[{i}]['radius_m'] must be ≥ 0, got {lamp.get('radius_m')!r}")
        out.append((pos, inten, radius))
    return out


def lamps_from_image(image, depth, *, camera: StereoCamera,
                     camera_height_m: float = PHYSICAL_DEFAULTS["camera_height_m"],
                     pitch_deg: float = PHYSICAL_DEFAULTS["pitch_deg"], roll_deg: float = PHYSICAL_DEFAULTS["roll_deg"],
                     clip_level: float = 1.0, **energy_options) -> list:
    """Lamps for :func:`physical_fog` (``lights=``) recovered from a clipped photo and its depth.

    Each clipped region's source (:func:`reference.highlights_energy.estimate_energy`, with the
    depth: its disc radius ``r_px``, radiance ``L`` and colour) becomes a sphere lamp at the
    region's centroid pixel, at the region's nearest depth plus its radius (``r = r_px·z/f``),
    with intensity ``I = L·colour·π r²`` (exposed units). Only lamps the camera sees are found:
    lamps outside the frame or hidden light nothing here.

    Returns a list of ``{"position_m", "intensity", "radius_m"}`` in the frame of ``medium_box_m``.
    """
    from ...highlights_energy import estimate_energy, region_labels

    img = as_image(image, "image").astype(np.float64)
    z = np.asarray(depth, np.float64)
    if z.shape != img.shape[:2]:
        raise StereofxError(f"depth is {z.shape} but image is {img.shape[:2]}")
    clipped = np.minimum(img, clip_level)
    _, lab = region_labels(clipped, clip_level=clip_level)
    found = estimate_energy(clipped.astype(np.float32), depth=z, focal_px=camera.focal_px, clip_level=clip_level,
                            **energy_options)
    up, fwd, right = _frame(camera, pitch_deg, roll_deg)
    R = np.stack([right, fwd, up])
    out = []
    for e in found:
        zr = z[lab == e.label]
        zr = zr[np.isfinite(zr)]
        if zr.size == 0:
            continue  # a clipped region in the sky: no distance
        z0 = float(zr.min())
        r_m = float(e.radius_px) * z0 / camera.focal_px
        zc = z0 + r_m
        pc = np.array([(e.x - camera.cx) * zc / camera.focal_px, (e.y - camera.cy) * zc / camera.focal_px, zc])
        inten = float(e.radiance) * np.asarray(e.color, np.float64) * math.pi * r_m * r_m
        if not np.any(inten > 0):
            continue  # a lit surface, not a source
        out.append({"position_m": (R @ pc + [0.0, 0.0, float(camera_height_m)]).tolist(),
                    "intensity": inten.tolist(), "radius_m": r_m})
    return out


def _lamp_light(lamps, *, img, z, camera, rays, dist, pts, n, sky, frame, hc, sigma0, top, falloff, albedo,
                multiple, steps, box, shadows, mode: str = PHYSICAL_DEFAULTS["lamp_multiple"], spread=None):
    """The lamps' light in the fog: what they scatter into each view ray and what reaches each surface.

    World frame of :class:`_Medium`; lamp ``k`` at ``p_k`` with intensity ``I_k``, every
    transmittance exact for the layer (:func:`_segment_od`).

    * **In-scattering** (single scattering of a point source, isotropic phase as the
      reference's medium): ``L = ∫₀^D ϖσ(t) T(0, t) I T_k(t)/(4π d(t)²) dt`` along the view
      ray, ``d`` the distance to the lamp. With ``b`` the ray's closest approach to the lamp
      and ``t = t₀ + b tan ξ``, ``dt/d² = dξ/b``: the integrand in ``ξ`` is bounded and smooth
      even for rays that graze the lamp — the change of variables behind the closed form of
      Sun, Ramamoorthi, Narasimhan & Nayar 2005 ("A practical analytic single scattering model
      for real time rendering", their F function), here integrated by Gauss–Legendre with
      ``steps`` nodes (which also takes height fog).
    * **Surfaces**: clear irradiance ``Σ I_k cos θ_k / r_k²`` (normals from the depth map,
      screen-space visibility of the lamp with ``shadows``), fogged: each term times the
      lamp → surface transmittance ``T_k = e^{−τ_k}``.
    * **Multiple scattering** (``multiple``): lamp → point paths are dimmed at the rate the
      diffusion theory gives the fluence of a point source far from it,
      ``T_k = e^{−κτ_k}``, ``κ = √(3(1−ϖ))`` (at most 1; Ishimaru 1978 §9, the ``σ_tr`` of
      Jensen et al. 2001) — between single scattering (``e^{−τ_k}``, light scattered out is
      lost) and the earlier ``mode="absorption"`` approximation, absorption only
      (``e^{−(1−ϖ)τ_k}``: all of it stays in the beam, exact for ϖ = 0 and σ → 0). Near a
      lamp (τ ≲ 1) the true fluence of direct + first-scattered light is
      ``(1 + (π²ϖ/4 − 1)τ)`` times the direct one (first order in τ, from
      ``∫ d³x'/(|x'|² |x − x'|²) = π³/|x|``): both undershoot it there, absorption-only
      overshoots far away (τ ≫ 1), where κ is the decay rate. On the dev night streets κ beats
      absorption-only by 0.2–0.3 dB. Without ``multiple``: single scattering exactly.
    * **Orders** (``mode="orders"`` with ``multiple``; the default): the view rays' fog
      is lit by the lamp's fluence order by order of scattering (:mod:`.point_fluence`: exact for
      an infinite fog, orders beyond the first weighted by the lamp's probability of scattering
      again before its light leaves the fog) — for isotropic scattering the in-scattered light is
      ``ϖσφ/(4π)`` exactly, where ``e^{−κτ}`` undershoots the fluence near the lamp (0.58 against
      0.87 at τ = 1 in a street with ``P = 0.3``). The surfaces keep ``e^{−κτ}``: their irradiance
      needs the scattered light's directions, which the fluence does not hold. On fresh dev night
      streets (512 spp): 25.7 dB against 24.2 with ``e^{−κτ}`` (benchmarks/results/realism_fog_fast.md).

    Returns a dict of flat (M, 3) arrays ``inscatter``, ``E_clear``, ``E_fog`` (0 off the
    surfaces) and the (M,) bool ``emitter`` (surface pixels on a lamp itself).
    """
    up, fwd, right = frame
    R = np.stack([right, fwd, up])
    cam = np.array([0.0, 0.0, hc])
    shape = z.shape
    M = shape[0] * shape[1]
    rw = rays.reshape(-1, 3) @ R.T
    if box is None:
        lo, hi = np.array([-np.inf, -np.inf, -np.inf]), np.array([np.inf, np.inf, top])
    else:
        bx = np.asarray(box, np.float64).reshape(2, 3)
        lo, hi = np.minimum(bx[0], bx[1]), np.maximum(bx[0], bx[1])
    t_exit = _box_exit(cam[None, :], rw, lo, hi)[0]
    D = np.where(sky.ravel(), t_exit, np.minimum(dist.ravel(), t_exit))
    D = np.where(np.isfinite(D), D, 1e6)
    surf = ~sky.ravel()
    pw = pts.reshape(-1, 3) @ R.T + cam
    nw = n.reshape(-1, 3) @ R.T
    xg, wg = np.polynomial.legendre.leggauss(max(int(steps), 16))
    # lamp → point paths: extinction at the diffusion rate κσ (κ = √(3(1 − ϖ)), at most 1), or
    # absorption only (the earlier approximation), or all of it (single scattering)
    f_lamp = (1.0 - albedo if mode == "absorption" else min(1.0, math.sqrt(3.0 * (1.0 - albedo)))) if multiple else 1.0
    inscatter = np.zeros((M, 3))
    E_clear = np.zeros((M, 3))
    E_fog = np.zeros((M, 3))
    emitter = np.zeros(M, bool)
    use_orders = multiple and mode == "orders"
    occ = _depth_occluder(img, z, camera, R, cam) if (shadows or use_orders) else None
    ps, ns = pw[surf], nw[surf]
    yy, xx = np.divmod(np.arange(M), shape[1])
    white = img.reshape(M, -1).max(axis=1) >= 1.0
    for pos, inten, radius in lamps:
        # the lamp's disc in the image (1.5 px beyond its rim: pixels mixing the lamp and what is
        # behind it): emitters, whose light is this lamp's — kept out of the surfaces' irradiance
        # ratio and of the transfer solver's occluder radiance (a discrete ordinate hitting such a
        # pixel would stand for 4π/K sr of lamp light: the "ray effect")
        pc = R.T @ (pos - cam)
        if pc[2] > 1e-3 and radius > 0:
            u_px = camera.focal_px * pc[0] / pc[2] + camera.cx
            v_px = camera.focal_px * pc[1] / pc[2] + camera.cy
            rad_px = camera.focal_px * radius / pc[2] + 1.5
            # not a surface in front of the lamp — or, whatever the depth says, at or above white: a
            # matcher's depth often puts a clipped disc in front of its lamp, and as an occluder's
            # radiance that pixel would light the fog with the lamp's light a second time
            front = (z.ravel() >= pc[2] - 2.0 * radius) | white
            emitter |= surf & front & ((xx - u_px) ** 2 + (yy - v_px) ** 2 <= rad_px * rad_px)
        # --- view rays
        v = pos - cam
        t0 = rw @ v
        b = np.maximum(np.linalg.norm(v[None, :] - t0[:, None] * rw, axis=1), 1e-6)
        # a ray that meets the lamp's sphere ends there (no fog inside a lamp): the depth map does
        # this when it is exact, an estimated one may put the surface behind the lamp
        Dk = D
        if radius > 0:
            hit = (b < radius) & (t0 > 0)
            Dk = np.where(hit, np.minimum(D, np.maximum(t0 - np.sqrt(np.maximum(radius * radius - b * b, 0.0)), 0.0)),
                          D)
        xa, xb = np.arctan2(-t0, b), np.arctan2(Dk - t0, b)
        half = 0.5 * (xb - xa)
        xi = half[:, None] * xg[None, :] + 0.5 * (xa + xb)[:, None]
        t = np.clip(t0[:, None] + b[:, None] * np.tan(xi), 0.0, Dk[:, None])
        d = b[:, None] / np.cos(xi)
        h = hc + rw[:, 2, None] * t
        od_view = _segment_od(hc, np.broadcast_to(rw[:, 2, None], t.shape), t, sigma0, top, falloff)
        od_lamp = _segment_od(pos[2], (h - pos[2]) / d, d, sigma0, top, falloff)
        if use_orders:
            tab_t, tab_g = _fluence_table(pos, radius, occ=occ, sigma0=sigma0, top=top, falloff=falloff, lo=lo,
                                          hi=hi, albedo=albedo)
            f = _density(h, sigma0, top, falloff) * np.exp(-od_view) * np.interp(od_lamp, tab_t, tab_g, right=0.0)
        else:
            f = _density(h, sigma0, top, falloff) * np.exp(-od_view - f_lamp * od_lamp)
        integ = (f @ wg) * half / b  # ∫ σ T T_k / d² dt
        inscatter += (albedo / (4.0 * math.pi)) * integ[:, None] * inten[None, :]
        # --- surfaces
        if not surf.any():
            continue
        vs = pos[None, :] - ps
        r = np.maximum(np.linalg.norm(vs, axis=1), 1e-6)
        on_lamp = r < 1.5 * radius
        emitter[np.flatnonzero(surf)[on_lamp]] = True
        cos = np.sum(ns * vs, axis=1) / r
        cos = np.maximum(cos, 0.0) if spread is None else expected_clamped_cosine(cos, spread[surf])
        vis = np.ones(r.shape)
        if shadows:
            lit = cos > 0
            if lit.any():
                # march towards the lamp from 0.15 m off the surface to 1.5 radii short of it
                fr = (np.arange(12) + 0.5) / 12
                a0 = 0.15
                a1 = np.maximum(r[lit] - 1.5 * radius, a0)
                ts = a0 + (a1 - a0)[:, None] * fr[None, :]
                wdir = vs[lit] / r[lit, None]
                X = ps[lit, None, :] + ts[..., None] * wdir[:, None, :]
                seg = np.broadcast_to(((a1 - a0) / 12)[:, None], ts.shape)
                inside, _ = occ(X, seg)
                vis[lit] = (~inside.any(-1)).astype(np.float64)
        e = (cos * vis / (r * r))[:, None] * inten[None, :]
        od_s = _segment_od(ps[:, 2], (pos[2] - ps[:, 2]) / r, r, sigma0, top, falloff)
        E_clear[surf] += e
        E_fog[surf] += e * np.exp(-f_lamp * od_s)[:, None]
    return {"inscatter": inscatter, "E_clear": E_clear, "E_fog": E_fog, "emitter": emitter, "lamps": lamps}


def _fluence_table(pos, radius, *, occ, sigma0, top, falloff, lo, hi, albedo) -> tuple:
    """``(τ, g)`` of :func:`.point_fluence.fluence_factor` for the lamp at ``pos``: its probability of
    scattering again before leaving the fog from the scene around it (depth map, ground, box)."""
    p = scatter_probability(pos, radius, occluder=occ, box_exit=lambda q, w: _box_exit(q, w, lo, hi),
                            optical_depth=lambda q, w, t: _segment_od(q[:, 2], w[:, 2], t, sigma0, top, falloff))
    return fluence_factor(albedo, p)


def _cone_radiance(src, z, sky, camera, pw_hit, nodes, pix, dw) -> np.ndarray:
    """Radiance of the surfaces met by the solver's discrete ordinates, averaged over each cone's
    footprint: the clear image (sky left out) prefiltered at octave Gaussian widths, the width
    picked per ray as the cone's radius ``s·√(dω/π)`` at the hit distance ``s``, in pixels at the
    pixel's depth (normalised convolution over the surface pixels)."""
    from scipy.ndimage import gaussian_filter

    m = (~sky).astype(np.float64)
    levels = [src.reshape(-1, 3)]
    for lv in range(1, 8):
        sg = 2.0 ** (lv - 1)
        wsum = gaussian_filter(m, sg, mode="nearest")
        lev = np.stack([gaussian_filter(src[..., c] * m, sg, mode="nearest") for c in range(3)], -1)
        levels.append((lev / np.maximum(wsum, 1e-6)[..., None]).reshape(-1, 3))
    zf = np.where(np.isfinite(z), z, 1e9).ravel()
    s_hit = np.linalg.norm(pw_hit - nodes[:, None, :], axis=-1)  # pw_hit: the hit pixels' points (N, K, 3)
    foot = camera.focal_px * s_hit * math.sqrt(dw / math.pi) / np.maximum(zf[pix], 1e-3)
    lvl = np.clip(np.rint(np.log2(np.maximum(foot, 1e-3)) + 1.0), 0, 7).astype(np.int64)
    out = np.zeros(pix.shape + (3,))
    for lv in range(8):
        sel = lvl == lv
        if sel.any():
            out[sel] = levels[lv][pix[sel]]
    return out


def _lamp_source(lamps, nodes, axes, *, sigma0, top, falloff, albedo) -> np.ndarray:
    """First-scattered lamp light as a source of the transfer solver at its ``nodes`` (N, 3):
    ``ϖ Σ_k I_k e^{−τ_k}/(4π (d_k² + a²))``, ``a`` half the grid's local cell size (the node
    stands for its cell; the 1/d² peak itself is in the exact view-ray integral)."""
    cell = np.zeros(nodes.shape[0])
    for a, ax in enumerate(axes):
        if len(ax) > 1:
            sp = np.gradient(ax)
            cell += np.interp(nodes[:, a], ax, sp) ** 2
    a2 = 0.25 * cell
    S = np.zeros((nodes.shape[0], 3))
    for pos, inten, _ in lamps:
        v = pos[None, :] - nodes
        d = np.maximum(np.linalg.norm(v, axis=1), 1e-6)
        od = _segment_od(nodes[:, 2], v[:, 2] / d, d, sigma0, top, falloff)
        S += (albedo * np.exp(-od) / (4.0 * math.pi * (d * d + a2)))[:, None] * inten[None, :]
    return S
