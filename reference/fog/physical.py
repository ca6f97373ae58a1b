"""Physically grounded fog from depth: a fog layer lit by the sun and the sky (issue 11).

The thesis model (4.6)–(4.8) (:func:`reference.fog.fog`, kept as the named option
``"thesis"``) mixes each pixel with one fog colour by Koschmieder's law. A real fog layer
does more: it dims the sun and sky light that reaches every surface (softer sun, weaker
shadows, darker under a thick layer), and its in-scattered light depends on how much sun
reaches each point of the view ray (brighter high up in the layer, darker low down). This
module models that from the depth map, per pixel ``p`` with viewing ray ``r`` and distance
``D`` to the surface (the layer's top for the sky)::

    L(p)   = T(0, D) · I(p) · E_fog(x_D) / E_clear(x_D)  +  ∫₀^D ϖ σ(h(t)) T(0, t) J(h(t)) dt

* **Layer geometry.** Extinction ``σ(h) = σ₀`` (homogeneous) or ``σ₀·e^{−k h}`` (height
  fog) for heights ``h`` (m above the fog base, the ground) below the layer's top
  ``layer_top_m``, 0 above. The column depth ``C(h) = ∫_h^top σ`` is closed form, and the
  optical depth of any straight segment is ``|C(h₁) − C(h₂)| / |u|`` (``u`` = cosine between
  the segment and "up"), so every transmittance ``T = e^{−OD}`` is exact.
* **Light reaching a point** at height ``h``: the sun through ``C(h)/μ_s`` (``μ_s`` the
  sine of the sun's elevation), the sky (radiance ``L_sky`` from the upper hemisphere)
  averaged over directions: mean radiance ``L_sky·E₂(C)/2`` and horizontal irradiance
  ``2π·L_sky·E₃(C)`` (``Eₙ`` the exponential integrals; Chandrasekhar 1960, *Radiative
  Transfer*, §I.3), light reflected by the ground below, and — for the surface — a
  screen-space shadow test toward the sun.
* **Multiple scattering** — an honest approximation, not a solution: the diffusion
  approximation of the diffuse light field. The total downward flux of sun and sky decays
  with the diffusion eigenvalue, ``F(h) = F₀·e^{−κ C(h)}``, ``κ = √(3(1 − ϖ))`` for
  isotropic scattering (Ishimaru 1978, *Wave Propagation and Scattering in Random Media*,
  §9; the ``σ_tr = √(3σ_a σ_t')`` of Jensen et al. 2001); what is not in the direct beam
  any more is diffuse light, ``F − μ_s E_sun e^{−C/μ_s}``, arriving from above with
  radiance ``F_d/π`` and from below with ``ρ_g`` of that (the ground's share). The view ray
  then scatters the direct beam and this diffuse field once (quadrature with ``steps``
  segments, exact transmittance per segment). ``multiple_scattering=False`` keeps single
  scattering of the sun and the directly transmitted sky only.
* **Surfaces**: the clear image ``I`` is divided by its clear-day irradiance
  ``E_clear = E_sun·max(n·s, 0)·V + π L_sky·(1 + n·up)/2`` (normals from the depth map)
  and multiplied by the fogged one, so each surface keeps its own reflectance.
* **Glow** around light sources (pixels far brighter than the sky, e.g. lamps): their
  light scattered once towards the camera, ``(1 − T)·ϖ`` of it spread with the radial
  kernel of a point source in a homogeneous medium (the small-angle form of Sun et al.
  2005, "A practical analytic single scattering model for real time rendering",
  ``∝ 1/(γ² + γ₀²)``), energy-normalised.

Photographer's parameters: ``visibility_m`` (meteorological visibility, ``σ₀ = 3.912/V``,
Koschmieder's 2 % contrast threshold), ``layer_top_m`` (how high the fog reaches),
``height_falloff_per_m`` (0 = a flat-topped layer), the sun as ``(elevation°, azimuth°)``
with azimuth measured from the view direction, positive to the right, or ``"auto"``
(estimated from the shading of the depth map's normals), and the sun irradiance and sky
radiance in the image's linear units or ``"auto"`` (sky: the median of the sky pixels;
sun: from the lit/unlit contrast).
"""

from __future__ import annotations

import math

import numpy as np

from ..camera import StereoCamera
from ..errors import StereofxError
from ..validation import as_image, positive

__all__ = ["physical_fog", "PHYSICAL_DEFAULTS", "column_depth", "estimate_lighting", "FOG_MODELS", "fog_model"]

#: Defaults of :func:`physical_fog`.
PHYSICAL_DEFAULTS = {"visibility_m": 200.0, "albedo": 0.9, "layer_top_m": 60.0, "height_falloff_per_m": 0.0,
                     "camera_height_m": 1.6, "steps": 48,
                     "ground_albedo": 0.15}  # used when "auto" finds no ground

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


def _normals(points: np.ndarray) -> np.ndarray:
    """Unit normals of a point map (M, N, 3), facing the camera; NaN-free (sky → up is set later)."""
    P = np.where(np.isfinite(points), points, 0.0)
    dx = np.zeros_like(P)
    dy = np.zeros_like(P)
    dx[:, 1:-1] = P[:, 2:] - P[:, :-2]
    dx[:, 0], dx[:, -1] = P[:, 1] - P[:, 0], P[:, -1] - P[:, -2]
    dy[1:-1] = P[2:] - P[:-2]
    dy[0], dy[-1] = P[1] - P[0], P[-1] - P[-2]
    n = np.cross(dx, dy)
    norm = np.linalg.norm(n, axis=-1, keepdims=True)
    n = np.where(norm > 0, n / np.maximum(norm, 1e-12), 0.0)
    flip = np.sum(n * P, axis=-1, keepdims=True) > 0
    return np.where(flip, -n, n)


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


def estimate_lighting(image, depth, *, camera: StereoCamera, pitch_deg: float = 0.0, roll_deg: float = 0.0,
                      sun="auto", sky_radiance="auto", sun_irradiance="auto") -> dict:
    """Sun direction, sun irradiance and sky radiance for :func:`physical_fog` ("auto" values).

    * sky radiance: median colour of the sky pixels (``depth = inf``) that are not clipped;
    * sun direction: the (elevation, azimuth) on a 5° grid whose ``max(n·s, 0)`` (normals
      of the depth map) best explains the surfaces' luminance by a straight-line fit
      ``lum ≈ a + b·max(n·s, 0)`` (largest R²);
    * sun irradiance: from the same fit, ``b/a`` is the ratio of direct sun to sky light on
      an average surface: ``E_sun = (b/a)·π·L_sky·v̄`` (``v̄`` the mean sky-view factor), the
      sky's luminance with a neutral (white) colour.

    Returns ``{"sun": (el, az), "sky_radiance": rgb, "sun_irradiance": rgb}``.
    """
    from ..color import luminance

    img = as_image(image, "image")
    z = np.asarray(depth, np.float64)
    up, fwd, right = _frame(camera, pitch_deg, roll_deg)
    sky = ~np.isfinite(z)
    out = {}
    if isinstance(sky_radiance, str):
        cand = sky & ~_clipped(img)
        if cand.sum() < 10:
            raise StereofxError("sky_radiance='auto' needs unclipped sky pixels (depth = inf); give sky_radiance=(r, g, b)")
        out["sky_radiance"] = np.median(img[cand], axis=0).astype(np.float64)
    else:
        out["sky_radiance"] = np.asarray(sky_radiance, np.float64).reshape(3)
    rays = camera.rays(z.shape).astype(np.float64)
    pts = rays * camera.ray_distance(np.where(sky, 0, z)).astype(np.float64)[..., None]
    n = _normals(pts)
    surf = ~sky & ~_clipped(img) & (np.linalg.norm(n, axis=-1) > 0.5)
    lum = luminance(img)[surf].astype(np.float64)
    ns = n[surf]
    vf = 0.5 * (1 + ns @ up)
    if isinstance(sun, str):
        best = (-1.0, 45.0, 0.0, 0.0, 1.0)
        sub = slice(None, None, max(1, lum.size // 20000))
        lv, nv = lum[sub], ns[sub]
        for el in range(5, 86, 5):
            for az in range(-180, 180, 5):
                c = np.maximum(nv @ sun_vector(el, az, up, fwd, right), 0.0)
                A = np.stack([np.ones_like(c), c], 1)
                coef, *_ = np.linalg.lstsq(A, lv, rcond=None)
                pred = A @ coef
                r2 = 1 - np.sum((lv - pred) ** 2) / max(np.sum((lv - lv.mean()) ** 2), 1e-12)
                if coef[1] > 0 and r2 > best[0]:
                    best = (r2, float(el), float(az), coef[1], coef[0])
        out["sun"] = (best[1], best[2])
        ratio = best[3] / max(best[4], 1e-9)
    else:
        out["sun"] = (float(sun[0]), float(sun[1]))
        s = sun_vector(out["sun"][0], out["sun"][1], up, fwd, right)
        c = np.maximum(ns @ s, 0.0)
        A = np.stack([np.ones_like(c), c], 1)
        coef, *_ = np.linalg.lstsq(A, lum, rcond=None)
        ratio = max(coef[1], 0.0) / max(coef[0], 1e-9)
    if isinstance(sun_irradiance, str):
        sky_l = float(luminance(out["sky_radiance"].reshape(1, 1, 3).astype(np.float32))[0, 0])
        out["sun_irradiance"] = np.full(3, ratio * math.pi * sky_l * float(vf.mean()))
    else:
        out["sun_irradiance"] = np.asarray(sun_irradiance, np.float64).reshape(3)
    return out


def _clipped(img) -> np.ndarray:
    """Pixels at a camera's white clip (max channel within 0.1 % of 1.0); HDR values above are kept."""
    m = img.max(axis=-1)
    return np.abs(m - 1.0) < 1e-3


def _expn(n, x):
    from scipy.special import expn

    x = np.asarray(x, np.float64)
    return np.where(x > 0, expn(n, np.maximum(x, 1e-300)), 1.0 / (n - 1))


def physical_fog(image, depth, *, camera: StereoCamera, visibility_m: float | None = None,
                 density_per_m: float | None = None, albedo: float = PHYSICAL_DEFAULTS["albedo"],
                 layer_top_m: float = PHYSICAL_DEFAULTS["layer_top_m"],
                 height_falloff_per_m: float = PHYSICAL_DEFAULTS["height_falloff_per_m"],
                 camera_height_m: float = PHYSICAL_DEFAULTS["camera_height_m"], pitch_deg: float = 0.0,
                 roll_deg: float = 0.0, sun="auto", sun_irradiance="auto", sky_radiance="auto",
                 ground_albedo="auto", multiple_scattering: bool = True, upwelling: str = "ground",
                 shadows: bool = False, glow: bool = True, steps: int = PHYSICAL_DEFAULTS["steps"],
                 return_info: bool = False):
    """Physically grounded fog on a clear photo from its depth (see the module docstring).

    Parameters
    ----------
    image : (M, N, 3) array
        Clear image, linear RGB ≥ 0 (HDR allowed).
    depth : (M, N) array
        Dense z-depth (m), ``+inf`` for the sky.
    camera : StereoCamera
        Metric calibration (focal length, principal point): gives each pixel's ray.
    visibility_m : float, optional
        Meteorological visibility at the fog base (m): ``σ₀ = 3.912 / V``. Default 200 m.
    density_per_m : float, optional
        Extinction σ₀ (1/m) at the fog base instead of ``visibility_m``.
    albedo : float
        Single-scattering albedo ϖ in ``[0, 1]`` (fog droplets: ~0.9–1).
    layer_top_m : float
        Height of the layer's top above the fog base (m).
    height_falloff_per_m : float
        ``k ≥ 0``: density ``σ₀·e^{−k h}`` (0 = homogeneous up to the top).
    camera_height_m : float
        Camera height above the fog base (m).
    pitch_deg, roll_deg : float
        Camera orientation (upward tilt, roll), degrees; world "up" as in
        :class:`reference.fog.HeightFog`.
    sun : "auto" or (elevation_deg, azimuth_deg)
        Direction towards the sun; azimuth from the view direction, positive to the right.
    sun_irradiance, sky_radiance : "auto" or (3,) floats
        In the image's linear units (the clear image's exposure); see :func:`estimate_lighting`.
    ground_albedo : "auto", float or (3,) floats
        Reflectance of the ground (light bounced up into the fog); "auto": the median of
        ``π·I/E_clear`` over the surfaces that face up (0.15 where there are none).
    multiple_scattering : bool
        Diffusion approximation of the scattered light (default) or single scattering only.
    upwelling : {"ground", "fog"}
        What lights the fog from below: the ground's reflection of the diffuse light
        (default), or also the fog column below each point, reflecting as a two-stream slab
        (``A = (1 − √(1−ϖ))/(1 + √(1−ϖ))`` blended with the ground by ``e^{−2κτ_below}``);
        "fog" brightens the sky seen through a height fog, darkens nothing.
    shadows : bool
        Screen-space sun shadows in the clear-day irradiance (otherwise every surface
        that faces the sun counts as lit).
    glow : bool
        Scatter the light of sources far brighter than the sky (lamps, the sun disc).
    steps : int
        Quadrature steps along each view ray for the in-scattered light.
    return_info : bool
        Also return a dict with the transmittance, in-scattered light and lighting used.

    Returns
    -------
    (M, N, 3) float32 linear RGB (and the info dict with ``return_info``).
    """
    img = as_image(image, "image").astype(np.float64)
    z = np.asarray(depth, np.float64)
    if z.shape != img.shape[:2]:
        raise StereofxError(f"depth is {z.shape} but image is {img.shape[:2]}")
    if not isinstance(camera, StereoCamera):
        raise StereofxError("physical fog needs a metric camera (camera=StereoCamera)")
    if density_per_m is None:
        v = PHYSICAL_DEFAULTS["visibility_m"] if visibility_m is None else positive(visibility_m, "visibility_m")
        sigma0 = KOSCHMIEDER / float(v)
    else:
        sigma0 = float(density_per_m)
        if not sigma0 >= 0:
            raise StereofxError(f"density_per_m must be ≥ 0, got {density_per_m!r}")
    if not 0 <= float(albedo) <= 1:
        raise StereofxError(f"albedo must be in [0, 1], got {albedo!r}")
    top = positive(layer_top_m, "layer_top_m")
    k = float(height_falloff_per_m)
    if k < 0:
        raise StereofxError(f"height_falloff_per_m must be ≥ 0, got {height_falloff_per_m!r}")
    light = estimate_lighting(img.astype(np.float32), z, camera=camera, pitch_deg=pitch_deg, roll_deg=roll_deg,
                              sun=sun, sky_radiance=sky_radiance, sun_irradiance=sun_irradiance)
    Es, Ls = light["sun_irradiance"], light["sky_radiance"]
    up, fwd, right = _frame(camera, pitch_deg, roll_deg)
    s = sun_vector(light["sun"][0], light["sun"][1], up, fwd, right)
    mu_s = max(float(s @ up), 0.02)
    hc = float(camera_height_m)
    sky = ~np.isfinite(z)
    rays = camera.rays(z.shape).astype(np.float64)
    u = rays @ up
    dist = np.where(sky, 0.0, camera.ray_distance(np.where(sky, 0, z)).astype(np.float64))
    pts = rays * dist[..., None]
    # the sky: up to the layer's top (rays that never leave the layer: infinitely far)
    with np.errstate(divide="ignore", invalid="ignore"):
        t_top = np.where(u > 1e-6, (top - hc) / np.where(u > 1e-6, u, 1.0), np.inf)
    D = np.where(sky, np.maximum(t_top, 0.0), dist)
    od_D = _segment_od(hc, u, D, sigma0, top, k)
    # cap the quadrature where the view ray's optical depth reaches _OD_MAX (bisection)
    Dcap = np.where(np.isfinite(D), D, 1e6)
    need = od_D > _OD_MAX
    if need.any():
        lo = np.zeros(int(need.sum()))
        hi = Dcap[need].copy()
        uu = u[need]
        for _ in range(40):
            mid = 0.5 * (lo + hi)
            big = _segment_od(hc, uu, mid, sigma0, top, k) > _OD_MAX
            hi = np.where(big, mid, hi)
            lo = np.where(big, lo, mid)
        Dcap[need] = hi
    # ground bounce
    n = _normals(pts)
    n = np.where(sky[..., None], up, n)
    vf0 = 0.5 * (1 + np.sum(n * up, axis=-1))
    if isinstance(ground_albedo, str):
        # "auto": the clear image over its clear-day irradiance on surfaces facing up
        cs0 = np.maximum(np.sum(n * s, axis=-1), 0.0)
        e0 = cs0[..., None] * Es + (math.pi * vf0)[..., None] * Ls
        flat = ~sky & (np.sum(n * up, axis=-1) > 0.8) & (e0.min(axis=-1) > 1e-6) & ~_clipped(img)
        if flat.sum() >= 10:
            rho_g = np.clip(np.median(math.pi * img[flat] / e0[flat], axis=0) / math.pi, 0.0, 1.0)
        else:
            rho_g = np.full(3, PHYSICAL_DEFAULTS["ground_albedo"])
    else:
        rho_g = np.broadcast_to(np.asarray(ground_albedo, np.float64), (3,)).copy()
    w_alb = float(albedo)
    if upwelling not in ("ground", "fog"):
        raise StereofxError(f"upwelling must be 'ground' or 'fog', got {upwelling!r}")

    F0 = Es * mu_s + math.pi * Ls  # horizontal irradiance entering the layer's top (3,)
    kd = math.sqrt(max(3.0 * (1.0 - w_alb), 0.0)) if multiple_scattering else None

    def light_at(h):
        """Direct sun beam (normal irradiance) and diffuse downward irradiance at heights h (…, 3)."""
        C = column_depth(h, sigma0=sigma0, top=top, falloff=k)
        beam = np.exp(-C / mu_s)[..., None] * Es
        if kd is None:  # single scattering: the sky only through its direct transmittance
            diffuse = (math.pi * 2.0 * _expn(3, C))[..., None] * Ls
        else:  # diffusion: total flux decays as e^{−k C}, what leaves the beam becomes diffuse
            diffuse = np.maximum(np.exp(-kd * C)[..., None] * F0 - beam * mu_s, 0.0)
        return beam, diffuse

    # diffuse reflectance of the fog below a point: a semi-infinite isotropic medium reflects
    # A = (1 − s)/(1 + s), s = √(1 − ϖ) (two-stream, e.g. Bohren & Clothiaux 2006 §6); a
    # slab of optical depth τ_b over the ground blends towards ρ_g as e^{−2κτ_b}
    s2 = math.sqrt(max(1.0 - w_alb, 0.0))
    A_fog = (1.0 - s2) / (1.0 + s2)
    C_ground = float(column_depth(0.0, sigma0=sigma0, top=top, falloff=k))

    def mean_radiance(h):
        beam, diffuse = light_at(h)
        if upwelling == "fog" and kd is not None:
            tb = np.maximum(C_ground - column_depth(np.maximum(h, 0.0), sigma0=sigma0, top=top, falloff=k), 0.0)
            w = np.exp(-2.0 * kd * tb)[..., None]
            beta = w * rho_g[None, :] + (1.0 - w) * A_fog
        else:
            beta = rho_g[None, :]
        # sun beam through the isotropic phase function; diffuse light from above (radiance
        # diffuse/π over the upper hemisphere) and from below (β of it)
        return beam / (4.0 * math.pi) + diffuse / math.pi * (0.5 * (1.0 + beta))

    M = img.shape[0] * img.shape[1]
    uf, Df = u.ravel(), Dcap.ravel()
    L_in = np.zeros((M, 3))
    K = int(steps)
    od_prev = np.zeros(M)
    for j in range(K):
        t1 = Df * (j + 1) / K
        tm = Df * (j + 0.5) / K
        od1 = _segment_od(hc, uf, t1, sigma0, top, k)
        seg = np.exp(-od_prev) - np.exp(-od1)  # = ∫ σ e^{−OD} dt over the segment
        L_in += w_alb * seg[:, None] * mean_radiance(hc + uf * tm)
        od_prev = od1
    L_in = L_in.reshape(img.shape)
    T = np.exp(-od_D)
    # surfaces: clear-day irradiance → fogged irradiance, same reflectance
    hs = hc + u * D
    cos_s = np.maximum(np.sum(n * s, axis=-1), 0.0)
    vis = _shadow(pts, np.where(sky, np.inf, z), camera, s) if shadows else np.ones(z.shape, bool)
    vf = 0.5 * (1 + np.sum(n * up, axis=-1))
    direct = cos_s * vis
    E_clear = direct[..., None] * Es + (math.pi * vf)[..., None] * Ls
    beam, diffuse = light_at(hs)
    E_fog = direct[..., None] * beam + vf[..., None] * diffuse
    ratio = np.where(E_clear > 1e-9, E_fog / np.maximum(E_clear, 1e-9), 1.0)
    ratio = np.where(sky[..., None], 1.0, ratio)
    out = T[..., None] * img * ratio + L_in
    if glow:
        out += _glow(img, z, T, Ls, w_alb, camera)
    out = np.maximum(out, 0.0).astype(np.float32)
    if return_info:
        return out, {"transmittance": T.astype(np.float32), "inscatter": L_in.astype(np.float32),
                     "irradiance_ratio": ratio.astype(np.float32), "sun_visible": vis, "sun": light["sun"],
                     "sun_irradiance": Es, "sky_radiance": Ls, "sigma0": sigma0}
    return out


def _glow(img, z, T, Ls, albedo, camera, *, factor: float = 4.0):
    """Forward-scattered halo of sources much brighter than the sky (lamps): the part of their
    light the fog scatters, ``ϖ(1 − T)``, spread with an energy-normalised ``1/(γ² + γ₀²)``
    kernel (small-angle point-source single scattering, Sun et al. 2005), γ₀ one pixel."""
    from scipy.signal import fftconvolve

    thresh = factor * max(float(np.max(Ls)), 1e-6)
    src = np.where((img.max(axis=-1) > thresh)[..., None], img, 0.0)
    if not src.any():
        return 0.0
    h, w = z.shape
    r = max(8, min(h, w) // 4)
    y, x = np.mgrid[-r:r + 1, -r:r + 1]
    ker = 1.0 / (x * x + y * y + 1.0)
    ker[r, r] = 0.0
    ker /= ker.sum()
    energy = src * (albedo * (1.0 - T))[..., None]
    out = np.stack([fftconvolve(energy[..., c], ker, mode="same") for c in range(3)], -1)
    return np.maximum(out, 0.0)  # what left the sources (T already removed it) lands around them


# ----------------------------------------------------------------------------- named models
def _thesis(image, depth, **kw):
    from .model import fog

    return fog(image, depth, **kw)


#: the named fog models: "thesis" (reference.fog.fog, (4.6)–(4.11)) and "physical"
FOG_MODELS = {"thesis": _thesis, "physical": physical_fog}


def fog_model(name: str):
    """The fog function registered as ``name`` (:data:`FOG_MODELS`)."""
    if name not in FOG_MODELS:
        raise StereofxError(f"unknown fog model {name!r}; choose from {', '.join(FOG_MODELS)}")
    return FOG_MODELS[name]
