"""The fog medium: a layer (or box) of extinction over the ground — its density with height, optical
depths along rays, the camera frame and the sun's direction, shadow tests against the depth map;
the defaults and named constants (Koschmieder's 3.912)."""

from __future__ import annotations

import math

import numpy as np

from ...camera import StereoCamera


#: Defaults of :func:`physical_fog` (and of :class:`reference.params.PhysicalFogParams`, which reads
#: the ones it shares from here: each written once). ``ground_albedo`` is the value "auto" falls back
#: to where it finds no ground (the keyword's default is "auto").
PHYSICAL_DEFAULTS = {"visibility_m": 200.0, "albedo": 0.9, "layer_top_m": 60.0, "height_falloff_per_m": 0.0,
                     "camera_height_m": 1.6, "pitch_deg": 0.0, "roll_deg": 0.0, "sun": "auto",
                     "sun_irradiance": "auto", "sky_radiance": "auto", "glow": True, "multiple_scattering": True,
                     "solver": "transfer", "lamp_multiple": "orders", "steps": 48, "directions": 48,
                     "iterations": 12, "ground_albedo": 0.15}


#: how the lamps' light is multiply scattered (``lamp_multiple``; see :func:`_lamp_light`)
LAMP_MULTIPLE = ("orders", "diffusion", "absorption", "solver")


#: how the scattered light field is solved (see the module docstring)
SOLVERS = ("transfer", "diffusion")


#: optical depth beyond which the view ray contributes nothing (e^-15 ≈ 3e-7)
_OD_MAX = 15.0


#: Koschmieder's constant: −ln(0.02)
KOSCHMIEDER = 3.912


def column_depth(h, *, sigma0: float, top: float, falloff: float) -> np.ndarray:
    """``C(h) = ∫_h^top σ(h') dh'`` for ``σ = σ₀·e^{−k h'}`` (``k = falloff``; 0 = homogeneous) below ``top``."""
    h = np.asarray(h, np.float64)
    hc = np.minimum(h, top)
    if falloff <= 0:
        return sigma0 * (top - hc)
    hc = np.maximum(hc, -50.0 / falloff)  # far below the base (a wrong depth): density held at e^50·σ₀
    return sigma0 / falloff * (np.exp(-falloff * hc) - math.exp(-falloff * top))


def _density(h, sigma0, top, falloff):
    h = np.asarray(h, np.float64)
    d = sigma0 * (np.exp(-falloff * np.maximum(h, -50.0 / falloff)) if falloff > 0 else np.ones_like(h))
    return np.where(h <= top, d, 0.0)


def _segment_od(h0, u, t, sigma0, top, falloff):
    """Optical depth from height ``h0`` along direction cosine ``u`` over length ``t`` (exact)."""
    h1 = h0 + u * t
    small = np.abs(u) < 1e-6
    with np.errstate(invalid="ignore", divide="ignore"):
        od = np.abs(column_depth(h0, sigma0=sigma0, top=top, falloff=falloff)
                    - column_depth(h1, sigma0=sigma0, top=top, falloff=falloff)) / np.where(small, 1.0, np.abs(u))
    flat = _density(h0, sigma0, top, falloff) * np.where(np.isfinite(t), t, 1e9)
    return np.where(small, flat, np.nan_to_num(od, nan=0.0, posinf=1e9))


def _frame(camera: StereoCamera, pitch_deg: float, roll_deg: float):
    p, r = math.radians(pitch_deg), math.radians(roll_deg)
    up = np.array([math.sin(r) * math.cos(p), -math.cos(r) * math.cos(p), math.sin(p)])
    fwd = np.array([0.0, 0.0, 1.0]) - up * up[2]
    fwd /= np.linalg.norm(fwd)
    right = np.cross(fwd, up)  # (0, 0, 1) × (0, −1, 0) = (1, 0, 0): image right
    return up, fwd, right


def sun_vector(elevation_deg: float, azimuth_deg: float, up, fwd, right) -> np.ndarray:
    """Unit vector towards the sun in camera coordinates (azimuth from the view direction, + right)."""
    el, az = math.radians(elevation_deg), math.radians(azimuth_deg)
    return math.cos(el) * (math.sin(az) * right + math.cos(az) * fwd) + math.sin(el) * up


def _shadow(points, depth, camera, s, *, steps: int = 20, max_m: float = 60.0):
    """Screen-space sun visibility (1 lit, 0 shadowed): march from each point towards the sun
    and test the depth map (an occluder is in front of the marched point by at most a
    thickness of 1.5 m + 10 % of its depth)."""
    h, w = depth.shape
    vis = np.ones((h, w), bool)
    finite = np.isfinite(depth)
    dist = 0.15 * (max_m / 0.15) ** (np.arange(steps) / (steps - 1))
    zmap = np.where(finite, depth, 1e9)
    for d in dist:
        q = points + d * s
        qz = q[..., 2]
        ok = finite & (qz > 0.05)
        with np.errstate(invalid="ignore", divide="ignore"):
            x = np.rint(camera.focal_px * q[..., 0] / qz + camera.cx)
            y = np.rint(camera.focal_px * q[..., 1] / qz + camera.cy)
        ok &= (x >= 0) & (x < w) & (y >= 0) & (y < h)
        xi = np.where(ok, x, 0).astype(np.int64)
        yi = np.where(ok, y, 0).astype(np.int64)
        zo = zmap[yi, xi]
        gap = qz - zo
        occ = ok & (gap > 0.02 * qz + 0.05) & (gap < 1.5 + 0.1 * zo)
        vis &= ~occ
    return vis


def at_ground_height(rw, dist, sky, hc):
    """(M,) bool: surface points at the fog base's height (the ground), within 0.25 m or 15 % of the
    camera height, plus 3 % of their distance (an estimated depth's error grows with it)."""
    d = np.where(sky.ravel(), 0.0, dist.ravel())
    h = hc + rw[:, 2] * d
    return ~sky.ravel() & (np.abs(h) <= max(0.25, 0.15 * abs(hc)) + 0.03 * d)


def _box_exit(p, w, lo, hi) -> np.ndarray:
    """Distance from points ``p`` (N, 3) along directions ``w`` (K, 3) to the box's boundary (N, K)."""
    t = np.full((p.shape[0], w.shape[0]), np.inf)
    with np.errstate(divide="ignore", invalid="ignore"):
        for a in range(3):
            wa = w[None, :, a]
            pa = p[:, a, None]
            ta = np.where(wa > 1e-12, (hi[a] - pa) / np.where(wa > 1e-12, wa, 1.0),
                          np.where(wa < -1e-12, (lo[a] - pa) / np.where(wa < -1e-12, wa, 1.0), np.inf))
            t = np.minimum(t, np.nan_to_num(ta, nan=np.inf))
    return np.maximum(t, 0.0)


def _depth_occluder(img, z, camera, R, cam, *, edge_margin: float = 0.0):
    """Screen-space occlusion of the light field by the scene in the depth map: a point in the
    view frustum more than a thickness (1.5 m + 10 % of the depth, and the march's step) behind
    the visible surface is inside that object; the ray ends there, on that pixel's surface
    (its flat index is returned), as in screen-space ambient occlusion (Bavoil & Sainz 2008).

    ``edge_margin`` (fraction of the frame's longer side): points projecting that far beyond the
    frame test the surface at its edge (clamp to edge: the surfaces at the border go on), as the
    sun's light shafts do (:func:`._physical_kernels.occluded`)."""
    h, w = z.shape
    zmap = np.where(np.isfinite(z), z, np.inf)

    def occ(X, seg_len):
        P = (X - cam) @ R  # world → camera coordinates (R's rows are the camera axes)
        pz = P[..., 2]
        with np.errstate(invalid="ignore", divide="ignore"):
            xi = np.rint(camera.focal_px * P[..., 0] / pz + camera.cx)
            yi = np.rint(camera.focal_px * P[..., 1] / pz + camera.cy)
        m = edge_margin * max(h, w)  # beyond the frame: clamp to its edge (see the docstring)
        ok = (pz > 0.05) & (xi >= -m) & (xi < w + m) & (yi >= -m) & (yi < h + m)
        xi = np.clip(np.where(ok, xi, 0), 0, w - 1).astype(np.int64)
        yi = np.clip(np.where(ok, yi, 0), 0, h - 1).astype(np.int64)
        zo = zmap[yi, xi]
        gap = pz - zo
        inside = ok & np.isfinite(zo) & (gap > 0.02 * zo + 0.05) & (gap < 1.5 + 0.1 * zo + seg_len)
        return inside, yi * w + xi

    return occ
