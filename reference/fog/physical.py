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
* **The fog's light field** (``solver="transfer"``, the default). The fog fills a box
  (``medium_box_m``; default: a layer unbounded sideways), over a Lambertian ground at the
  fog base (``ground_extent_m``: its horizontal extent, default unbounded; beyond it, and
  outside the box, the environment's radiance ``L_sky`` arrives from every direction, as
  from a uniform environment map). The source function ``S = ϖ(E_sun·T_sun/4π + J)``
  (isotropic phase function; ``J`` the mean diffuse radiance) is solved on a grid by
  **discrete ordinates with source iteration** (Chandrasekhar 1960, ch. I; Lewis & Miller
  1984, *Computational Methods of Neutron Transport*, ch. 3–4): along ``directions``
  Fibonacci-lattice directions from every node, the radiance is the background (sky,
  ground or an object, below) times the exact transmittance to the box's wall, plus the
  segment integrals ``∫σe^{−τ}S dt`` of the current ``S``; each iteration adds one
  scattering order, until it stops changing (``iterations`` at most; 1 =
  ``multiple_scattering=False``, single scattering). The ground reflects what reaches it
  (ρ_g/π times its irradiance, updated each iteration at a probe point under the scene).
  **Screen-space occlusion**: the scene in the depth map blocks the light field — a march
  point in the view frustum just behind a visible surface is inside that object, the ray
  ends there with that surface's clear radiance — and casts sun shadows into the fog
  (light shafts), as screen-space ambient occlusion does (Bavoil & Sainz 2008);
  ``occlusion=False`` turns it off. The view ray then integrates ``S`` (the sun's part
  exact at every point, ``J`` trilinear from the grid).
* ``solver="diffusion"`` (the earlier model, kept): a horizontally unbounded layer whose
  total downward flux of sun and sky decays with the diffusion eigenvalue,
  ``F(h) = F₀·e^{−κ C(h)}``, ``κ = √(3(1 − ϖ))`` (Ishimaru 1978, *Wave Propagation and
  Scattering in Random Media*, §9; the ``σ_tr = √(3σ_a σ_t')`` of Jensen et al. 2001); what is
  not in the direct beam any more is diffuse light, ``F − μ_s E_sun e^{−C/μ_s}``, arriving
  from above with radiance ``F_d/π`` and from below with ``ρ_g`` of that. The view ray then
  scatters the direct beam and this diffuse field once (quadrature with ``steps``
  segments). ``multiple_scattering=False`` keeps single scattering of the sun and the
  directly transmitted sky only.
* **Surfaces**: the clear image ``I`` is divided by its clear-day irradiance and multiplied
  by the fogged one (normals from the depth map), so each surface keeps its own
  reflectance. Transfer solver: both irradiances from the order-2 spherical-harmonic
  projection of the radiance at the grid's nodes (fog; clear: the same geometry with
  σ = 0), convolved with the clamped cosine (Ramamoorthi & Hanrahan 2001), plus the sun
  through ``T_sun``. Diffusion solver:
  ``E_clear = E_sun·max(n·s, 0)·V + π L_sky·(1 + n·up)/2``.
* **Glow** around light sources (pixels far brighter than the sky, e.g. lamps): their
  light scattered once towards the camera, ``(1 − T)·ϖ`` of it spread with the radial
  kernel of a point source in a homogeneous medium (the small-angle form of Sun et al.
  2005, "A practical analytic single scattering model for real time rendering",
  ``∝ 1/(γ² + γ₀²)``), energy-normalised.

* **Point lamps** (``lights=[…]``, night fog): each lamp's single scattering along every view
  ray (Sun et al. 2005's angle substitution, Gauss–Legendre, exact transmittances), its
  irradiance on the surfaces dimmed along lamp → surface (at the diffusion decay rate, or
  absorption only, or single scattering, or the lamps' higher orders from the transfer solver: ``lamp_multiple``), its
  disc in the image an emitter; :func:`lamps_from_image` recovers the lamps in view from a
  clipped photo and its depth. See :func:`_lamp_light`.

**Speed** (issue 23): :func:`prepare_physical_fog` keeps what no fog or light parameter changes
(rays, distances, normals, the sky's edge, the lighting fits' samples) and ``render`` caches the
light shafts per sun; the grid's problem (nodes × directions, numpy) does not grow with the
image, the per-pixel and per-ray work runs in numba kernels (:mod:`._physical_kernels`). The
view-ray quadrature runs on every ``ray_stride_px``-th pixel only: each pixel reads the
cumulative in-scattered light of the four coarse rays around it *at its own distance*, inside
the segment through that ray's exact transmittance, leaving out rays that a nearer surface stops
short of it (depth guidance); its own transmittance stays exact.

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

__all__ = ["physical_fog", "prepare_physical_fog", "PhysicalFogScene", "PHYSICAL_DEFAULTS", "SOLVERS", "column_depth", "estimate_lighting", "FOG_MODELS",
           "fog_model", "lamps_from_image"]

#: Defaults of :func:`physical_fog`.
PHYSICAL_DEFAULTS = {"visibility_m": 200.0, "albedo": 0.9, "layer_top_m": 60.0, "height_falloff_per_m": 0.0,
                     "camera_height_m": 1.6, "steps": 48, "directions": 48, "iterations": 12,
                     "ground_albedo": 0.15}  # used when "auto" finds no ground

#: how the lamps' light is multiply scattered (``lamp_multiple``; see :func:`_lamp_light`)
LAMP_MULTIPLE = ("diffusion", "absorption", "solver")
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
    from ._physical_kernels import normals, world_rays

    img = as_image(image, "image")
    z = np.asarray(depth, np.float32)
    sky = ~np.isfinite(z)
    frame = _frame(camera, pitch_deg, roll_deg)
    R = np.stack([frame[2], frame[1], frame[0]])
    rw, dist = world_rays(z, float(camera.focal_px), float(camera.cx), float(camera.cy), R)
    return _lighting(img, sky, normals(rw, dist, sky), R, frame, sun=sun, sky_radiance=sky_radiance,
                     sun_irradiance=sun_irradiance, cache={})


#: most surface pixels the lighting fits use (an even subsample beyond: statistics, not per-pixel work)
_FIT_PIXELS = 1_000_000


def _lighting(img, sky, nw, R, frame, *, sun, sky_radiance, sun_irradiance, cache) -> dict:
    """:func:`estimate_lighting` on prepared world-frame normals ``nw`` (M·N, 3; ``R`` camera → world); ``cache`` keeps the per-image parts
    (sky colour, the surface samples, the "auto" sun search) between renders of one prepared scene."""
    from ..color import luminance

    up, fwd, right = frame
    out = {}
    if isinstance(sky_radiance, str):
        if "sky" not in cache:
            cand = sky & ~_clipped(img)
            cache["sky"] = np.median(img[cand], axis=0).astype(np.float64) if cand.sum() >= 10 else None
        if cache["sky"] is None:
            raise StereofxError("sky_radiance='auto' needs unclipped sky pixels (depth = inf); give sky_radiance=(r, g, b)")
        out["sky_radiance"] = cache["sky"].copy()
    else:
        out["sky_radiance"] = np.asarray(sky_radiance, np.float64).reshape(3)
    if "surf" not in cache:
        surf = ~sky.ravel() & ~_clipped(img).ravel() & (np.einsum("ic,ic->i", nw, nw) > 0.25)
        idx = np.flatnonzero(surf)
        if idx.size > _FIT_PIXELS:
            idx = idx[:: int(math.ceil(idx.size / _FIT_PIXELS))]
        lum = luminance(img.reshape(-1, 3)[idx].reshape(-1, 1, 3)).reshape(-1).astype(np.float64)
        ns = nw[idx].astype(np.float64) @ R  # world → camera frame
        cache["surf"] = (lum, ns, float((0.5 * (1 + ns @ up)).mean()) if ns.size else float("nan"))
    lum, ns, vf_mean = cache["surf"]
    if isinstance(sun, str):
        if "sun_auto" not in cache:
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
            cache["sun_auto"] = best
        best = cache["sun_auto"]
        out["sun"] = (best[1], best[2])
        ratio = best[3] / max(best[4], 1e-9)
    else:
        out["sun"] = (float(sun[0]), float(sun[1]))
        key = ("ratio", out["sun"])
        if key not in cache:
            s = sun_vector(out["sun"][0], out["sun"][1], up, fwd, right)
            c = np.maximum(ns @ s, 0.0)
            A = np.stack([np.ones_like(c), c], 1)
            coef, *_ = np.linalg.lstsq(A, lum, rcond=None)
            cache[key] = max(coef[1], 0.0) / max(coef[0], 1e-9)
        ratio = cache[key]
    if isinstance(sun_irradiance, str):
        sky_l = float(luminance(out["sky_radiance"].reshape(1, 1, 3).astype(np.float32))[0, 0])
        out["sun_irradiance"] = np.full(3, ratio * math.pi * sky_l * vf_mean)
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


def prepare_physical_fog(image, depth, *, camera: StereoCamera,
                         camera_height_m: float = PHYSICAL_DEFAULTS["camera_height_m"], pitch_deg: float = 0.0,
                         roll_deg: float = 0.0, ray_stride_px: int | None = None) -> "PhysicalFogScene":
    """Prepare :func:`physical_fog` on one photo and depth map: what no fog, light or sun parameter
    changes (rays, distances, normals, the sky's edge, the lighting fits' samples) is computed once, and
    :meth:`PhysicalFogScene.render` takes the rest of :func:`physical_fog`'s keywords, caching between
    calls what a change leaves alone (the light shafts per sun and fog extent, the "auto" sun search).

    ``ray_stride_px``: the view-ray quadrature runs on every ``ray_stride_px``-th pixel in each
    direction and each pixel reads those around it at its own distance (see :func:`physical_fog`);
    default ``max(1, round(√(M·N / 20000)))`` (every pixel up to ~45 000 pixels)."""
    return PhysicalFogScene(image, depth, camera=camera, camera_height_m=camera_height_m, pitch_deg=pitch_deg,
                            roll_deg=roll_deg, ray_stride_px=ray_stride_px)


#: half-width (px) of the window the surface normals are averaged over (0: the raw central differences);
#: stereo depth is noisy at the matcher's window scale, a few pixels, whatever the image size
_NORMAL_RADIUS_PX = 2
_NORMAL_BLEND = False

#: how far beyond the frame (fraction of its longer side) the light field's screen-space occluder
#: takes the surfaces at the border to go on (clamp to edge)
_EDGE_MARGIN = 0.5

#: coarse view rays aimed at (the default ``ray_stride_px`` keeps about this many)
_COARSE_RAYS = 20_000


class PhysicalFogScene:
    """A photo and its depth prepared for :func:`physical_fog` (:func:`prepare_physical_fog`)."""

    def __init__(self, image, depth, *, camera, camera_height_m, pitch_deg, roll_deg, ray_stride_px):
        from scipy.ndimage import binary_dilation

        from ._physical_kernels import normals, robust_normals, world_rays

        img = as_image(image, "image")
        z = np.asarray(depth, np.float32)
        if z.shape != img.shape[:2]:
            raise StereofxError(f"depth is {z.shape} but image is {img.shape[:2]}")
        if not isinstance(camera, StereoCamera):
            raise StereofxError("physical fog needs a metric camera (camera=StereoCamera)")
        self.img = np.ascontiguousarray(img, np.float32)
        self.z, self.camera = z, camera
        self.hc = float(camera_height_m)
        self.pitch_deg, self.roll_deg = float(pitch_deg), float(roll_deg)
        h, w = z.shape
        if ray_stride_px is None:
            ray_stride_px = max(1, int(round(math.sqrt(h * w / _COARSE_RAYS))))
        if int(ray_stride_px) != ray_stride_px or ray_stride_px < 1:
            raise StereofxError(f"ray_stride_px must be an integer ≥ 1, got {ray_stride_px!r}")
        self.stride = int(ray_stride_px)
        self.frame = _frame(camera, pitch_deg, roll_deg)
        up, fwd, right = self.frame
        self.R = np.stack([right, fwd, up])  # camera → world rotation (rows)
        self.sky = ~np.isfinite(z)
        # world-frame rays (x right, y forward, z up), distances and normals: float32, one pass each
        self.rw, self.dist = world_rays(z, float(camera.focal_px), float(camera.cx), float(camera.cy), self.R)
        raw = normals(self.rw, self.dist, self.sky)
        raw[self.sky.ravel()] = (0.0, 0.0, 1.0)  # the sky: only its "up" is used
        # the lighting fits ("auto" sun) keep the raw normals: their pixel-scale detail is the shading
        # the fit explains (averaged normals lost 0.5–1 dB of auto light on a dev landscape); they are
        # dropped once the fits' samples are taken (the first render)
        self.nw_fit = raw
        self.nw = raw
        if _NORMAL_RADIUS_PX > 0:  # the surfaces' irradiance: robust to an estimated depth's noise (robust_normals)
            self.nw = robust_normals(raw, self.rw, self.dist, self.sky, _NORMAL_RADIUS_PX, _NORMAL_BLEND)
            self.nw[self.sky.ravel()] = (0.0, 0.0, 1.0)
        band = binary_dilation(self.sky) & binary_dilation(~self.sky)
        self.band = np.nonzero(band)
        self.pure_sky = self.sky & ~band
        self.cache = {}

    # arrays the numpy parts (diffusion solver, lamps, shadows) take, in float64 (made on demand)
    def _geometry64(self):
        if "geo64" not in self.cache:
            shape = self.z.shape + (3,)
            rays = (self.rw.astype(np.float64) @ self.R).reshape(shape)  # world → camera frame
            n = (self.nw.astype(np.float64) @ self.R).reshape(shape)
            dist = self.dist.astype(np.float64)
            self.cache["geo64"] = (rays, dist, rays * dist[..., None], n)
        return self.cache["geo64"]

    def render(self, *, visibility_m: float | None = None, density_per_m: float | None = None,
               albedo: float = PHYSICAL_DEFAULTS["albedo"], layer_top_m: float = PHYSICAL_DEFAULTS["layer_top_m"],
               height_falloff_per_m: float = PHYSICAL_DEFAULTS["height_falloff_per_m"], sun="auto",
               sun_irradiance="auto", sky_radiance="auto", ground_albedo="auto", multiple_scattering: bool = True,
               upwelling: str = "ground", shadows: bool = False, glow: bool = True,
               steps: int = PHYSICAL_DEFAULTS["steps"], solver: str = "transfer", medium_box_m=None,
               ground: bool = True, ground_extent_m=None, directions: int = PHYSICAL_DEFAULTS["directions"],
               iterations: int = PHYSICAL_DEFAULTS["iterations"], occlusion: bool = True,
               scattering_orders: int | None = None, sky_edges: bool = True, lights=None, lamp_shadows: bool = True,
               lamp_multiple: str = "diffusion", return_info: bool = False):
        """The fogged image for these parameters (:func:`physical_fog`'s keywords, less the prepared ones)."""
        from . import _physical_kernels as K

        img, z, camera, sky = self.img, self.z, self.camera, self.sky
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
        if upwelling not in ("ground", "fog"):
            raise StereofxError(f"upwelling must be 'ground' or 'fog', got {upwelling!r}")
        if solver not in SOLVERS:
            raise StereofxError(f"solver must be one of {', '.join(SOLVERS)}, got {solver!r}")
        if lamp_multiple not in LAMP_MULTIPLE:
            raise StereofxError(f"lamp_multiple must be one of {', '.join(LAMP_MULTIPLE)}, got {lamp_multiple!r}")
        if lamp_multiple == "solver" and solver != "transfer":
            raise StereofxError("lamp_multiple='solver' needs solver='transfer'")
        lamps = _parse_lights(lights)
        light = _lighting(img, sky, self.nw_fit, self.R, self.frame, sun=sun, sky_radiance=sky_radiance,
                          sun_irradiance=sun_irradiance, cache=self.cache)
        if "surf" in self.cache:
            self.nw_fit = self.nw  # the fits' samples are taken: the raw normals are not needed again
        Es, Ls = light["sun_irradiance"], light["sky_radiance"]
        up, fwd, right = self.frame
        s = sun_vector(light["sun"][0], light["sun"][1], up, fwd, right)
        mu_s = max(float(s @ up), 0.02)
        hc = self.hc
        rho_g = self._ground_albedo(ground_albedo, s, Es, Ls)
        w_alb = float(albedo)
        lamp = None
        if lamps:
            rays, dist, pts, n = self._geometry64()
            lamp = _lamp_light(lamps, img=img.astype(np.float64), z=z.astype(np.float64), camera=camera, rays=rays,
                               dist=dist, pts=pts, n=n, sky=sky, frame=self.frame, hc=hc, sigma0=sigma0, top=top,
                               falloff=k, albedo=w_alb,
                               multiple=multiple_scattering and lamp_multiple != "solver",
                               diffusion=lamp_multiple == "diffusion", steps=steps,
                               box=medium_box_m if solver == "transfer" else None, shadows=lamp_shadows)
            lamp["solver"] = lamp_multiple == "solver"
        if solver == "transfer":
            L_in, T, ratio, vis = _transfer_solve(
                self, s=s, sigma0=sigma0, top=top, falloff=k, mu_s=mu_s, Es=Es, Ls=Ls, rho_g=rho_g, albedo=w_alb,
                multiple=multiple_scattering, shadows=shadows, box=medium_box_m, ground=ground,
                ground_extent=ground_extent_m, directions=directions, steps=steps, iterations=iterations,
                occlusion=occlusion, orders=scattering_orders, lamp=lamp)
        else:
            L_in, T, ratio, vis = self._diffusion(s=s, sigma0=sigma0, top=top, k=k, mu_s=mu_s, Es=Es, Ls=Ls,
                                                  rho_g=rho_g, w_alb=w_alb, multiple=multiple_scattering,
                                                  upwelling=upwelling, shadows=shadows, steps=steps, lamp=lamp)
        if lamp is not None:
            L_in = L_in + lamp["inscatter"].reshape(img.shape)
        out = np.empty(img.shape, np.float32)
        K.composite(img, T, ratio, L_in, out)
        if sky_edges and self.band[0].size:
            out = _unmix_sky_edges(img, sky, self.band, self.pure_sky, T, ratio, L_in, out)
        if glow and lamp is None:
            out += _glow(img, z, T, Ls, w_alb, camera)
        out = np.maximum(out, 0.0).astype(np.float32)
        if return_info:
            return out, {"transmittance": T.astype(np.float32), "inscatter": L_in.astype(np.float32),
                         "irradiance_ratio": ratio.astype(np.float32), "sun_visible": vis, "sun": light["sun"],
                         "sun_irradiance": Es, "sky_radiance": Ls, "sigma0": sigma0}
        return out

    def _ground_albedo(self, ground_albedo, s, Es, Ls):
        if not isinstance(ground_albedo, str):
            return np.broadcast_to(np.asarray(ground_albedo, np.float64), (3,)).copy()
        key = ("rho_g", tuple(np.round(s, 12)), tuple(Es), tuple(Ls))
        if key not in self.cache:
            # "auto": the clear image over its clear-day irradiance on surfaces facing up
            nu = self.nw[:, 2]  # n · up (world frame)
            up_facing = ~self.sky.ravel() & (nu > 0.8)
            # the ground lies at the fog base: a surface facing up well above it (a table, or a wall
            # whose noisy estimated depth tilts its normals up) is not the ground that lights the fog
            d = np.where(self.sky.ravel(), 0.0, self.dist.ravel())
            h = self.hc + self.rw[:, 2] * d
            near_base = np.abs(h) <= max(0.25, 0.15 * abs(self.hc)) + 0.03 * d
            cand = np.flatnonzero(up_facing & near_base)
            if cand.size < 10:  # no ground at the given camera height (a guessed one): any up-facing surface
                cand = np.flatnonzero(up_facing)
            if cand.size > _FIT_PIXELS:
                cand = cand[:: int(math.ceil(cand.size / _FIT_PIXELS))]
            nc = self.nw[cand].astype(np.float64)
            cs0 = np.maximum(nc @ (self.R @ s), 0.0)
            e0 = cs0[:, None] * Es + (math.pi * 0.5 * (1 + nu[cand].astype(np.float64)))[:, None] * Ls
            ic = self.img.reshape(-1, 3)[cand].astype(np.float64)
            ok = (e0.min(axis=-1) > 1e-6) & ~_clipped(ic)
            if ok.sum() >= 10:
                val = np.clip(np.median(math.pi * ic[ok] / e0[ok], axis=0), 0.0, 1.0)  # Lambertian: ρ = πL/E
            else:
                val = np.full(3, PHYSICAL_DEFAULTS["ground_albedo"])
            self.cache[key] = val
        return self.cache[key].copy()

    def _diffusion(self, *, s, sigma0, top, k, mu_s, Es, Ls, rho_g, w_alb, multiple, upwelling, shadows, steps, lamp):
        """The earlier solver (the module docstring): numpy, per pixel."""
        rays, dist, pts, n = self._geometry64()
        up = self.frame[0]
        z, sky, img, hc = self.z, self.sky, self.img, self.hc
        u = rays @ up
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
        F0 = Es * mu_s + math.pi * Ls  # horizontal irradiance entering the layer's top (3,)
        kd = math.sqrt(max(3.0 * (1.0 - w_alb), 0.0)) if multiple else None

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
        Kq = int(steps)
        od_prev = np.zeros(M)
        for j in range(Kq):
            t1 = Df * (j + 1) / Kq
            tm = Df * (j + 0.5) / Kq
            od1 = _segment_od(hc, uf, t1, sigma0, top, k)
            seg = np.exp(-od_prev) - np.exp(-od1)  # = ∫ σ e^{−OD} dt over the segment
            L_in += w_alb * seg[:, None] * mean_radiance(hc + uf * tm)
            od_prev = od1
        L_in = L_in.reshape(img.shape)
        T = np.exp(-od_D)
        # surfaces: clear-day irradiance → fogged irradiance, same reflectance
        hs = hc + u * D
        cos_s = np.maximum(np.sum(n * s, axis=-1), 0.0)
        vis = _shadow(pts, np.where(sky, np.inf, z), self.camera, s) if shadows else np.ones(z.shape, bool)
        vf = 0.5 * (1 + np.sum(n * up, axis=-1))
        direct = cos_s * vis
        E_clear = direct[..., None] * Es + (math.pi * vf)[..., None] * Ls
        beam, diffuse = light_at(hs)
        E_fog = direct[..., None] * beam + vf[..., None] * diffuse
        if lamp is not None:  # the lamps' irradiance beside the sun's and the sky's
            E_clear = E_clear + lamp["E_clear"].reshape(E_clear.shape)
            E_fog = E_fog + lamp["E_fog"].reshape(E_fog.shape)
        ratio = np.where(E_clear > 1e-9, E_fog / np.maximum(E_clear, 1e-9), 1.0)
        ratio = np.where(sky[..., None], 1.0, ratio)
        if lamp is not None:
            ratio = np.where(lamp["emitter"].reshape(z.shape)[..., None], 1.0, ratio)
        return L_in, T, ratio, vis


def physical_fog(image, depth, *, camera: StereoCamera, visibility_m: float | None = None,
                 density_per_m: float | None = None, albedo: float = PHYSICAL_DEFAULTS["albedo"],
                 layer_top_m: float = PHYSICAL_DEFAULTS["layer_top_m"],
                 height_falloff_per_m: float = PHYSICAL_DEFAULTS["height_falloff_per_m"],
                 camera_height_m: float = PHYSICAL_DEFAULTS["camera_height_m"], pitch_deg: float = 0.0,
                 roll_deg: float = 0.0, sun="auto", sun_irradiance="auto", sky_radiance="auto",
                 ground_albedo="auto", multiple_scattering: bool = True, upwelling: str = "ground",
                 shadows: bool = False, glow: bool = True, steps: int = PHYSICAL_DEFAULTS["steps"],
                 solver: str = "transfer", medium_box_m=None, ground: bool = True, ground_extent_m=None,
                 directions: int = PHYSICAL_DEFAULTS["directions"], iterations: int = PHYSICAL_DEFAULTS["iterations"],
                 occlusion: bool = True, scattering_orders: int | None = None, sky_edges: bool = True,
                 lights=None, lamp_shadows: bool = True, lamp_multiple: str = "diffusion",
                 ray_stride_px: int | None = None, return_info: bool = False):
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
    solver : {"transfer", "diffusion"}
        How the fog's scattered light is found (module docstring): discrete-ordinates source
        iteration in the fog box (default) or the earlier diffusion approximation of an
        unbounded layer (``medium_box_m``, ``ground_extent_m``, ``occlusion``,
        ``directions`` and ``iterations`` are then unused; ``upwelling`` is used by it only).
    medium_box_m : ((x0, y0, z0), (x1, y1, z1)), optional
        The box the fog fills, metres: x to the right and y forward (both horizontal, from
        the camera), z up from the fog base; must contain the camera. Default: unbounded
        sideways, from below the ground to ``layer_top_m``.
    ground : bool
        A Lambertian ground (``ground_albedo``) at the fog base; False: the environment's
        light also comes from below.
    ground_extent_m : ((x0, y0), (x1, y1)), optional
        Horizontal extent of the ground (same frame); default unbounded.
    occlusion : bool
        Screen-space occlusion of the fog's light and the sun by the scene in the depth map.
    directions : int
        Number of discrete directions (Fibonacci lattice) of the transfer solver.
    iterations : int
        Most source iterations of the transfer solver before the remaining scattering orders
        are summed as a geometric tail (Aitken).
    scattering_orders : int, optional
        Keep exactly the first ``n`` scattering orders (no tail), as a path tracer limited to
        ``max_depth = n + 1`` path vertices does; default: all orders.
    sky_edges : bool
        Unmix the pixels on the sky's edge (thin branches, outlines) into foreground and sky
        and fog each at its own distance (see :func:`_unmix_sky_edges`).
    lights : list of dict, optional
        Point lamps (night fog; see :func:`_lamp_light`): each ``{"position_m": (x, y, z),
        "intensity": (r, g, b)}`` with the position in the frame of ``medium_box_m`` (x right,
        y forward from the camera, z up from the fog base, metres) and the radiant intensity
        in the image's linear units per steradian (a sphere lamp of radiance ``L`` and radius
        ``r`` seen from outside: ``I = L·π r²``); optional ``"radius_m"`` (surface pixels
        within 1.5 radii of the centre are the lamp itself: emitters, not lit surfaces).
        Their light lands on the surfaces (dimmed along lamp → surface) and is scattered
        into every view ray. The image-space ``glow`` is then left out (the lamps' own
        in-scattering is their halo). Default: no lamps.
    lamp_shadows : bool
        Screen-space visibility of each lamp from each surface point (the depth map's scene
        in the way), used by both the clear and the fogged lamp irradiance.
    lamp_multiple : {"diffusion", "absorption", "solver"}
        Multiple scattering of the lamps' light (with ``multiple_scattering``):
        ``"diffusion"`` (default) — lamp → point paths dimmed at the diffusion decay rate
        ``σ√(3(1−ϖ))``; ``"absorption"`` (the earlier default) — dimmed by absorption only (see
        :func:`_lamp_light`); ``"solver"`` (transfer solver only) — their first-scattered light
        is a source of the transfer solver on its grid, which adds the higher orders (to the
        view rays and, through the fog's radiance, to the surfaces). On the dev night streets
        "solver" over-brightens the surfaces next to the lamps (the grid is coarse against
        the lamps' 1/d² fields): docs/fog.md.
    ray_stride_px : int, optional
        Run the view-ray quadrature on every ``ray_stride_px``-th pixel (each direction); every
        pixel then reads the cumulative in-scattered light of the four rays around it at its own
        distance, through its own exact transmittance, leaving out rays stopped by a nearer
        surface (:func:`prepare_physical_fog`; default: every pixel up to ~45 000 pixels).
    return_info : bool
        Also return a dict with the transmittance, in-scattered light and lighting used.

    Returns
    -------
    (M, N, 3) float32 linear RGB (and the info dict with ``return_info``).
    """
    prep = prepare_physical_fog(image, depth, camera=camera, camera_height_m=camera_height_m, pitch_deg=pitch_deg,
                                roll_deg=roll_deg, ray_stride_px=ray_stride_px)
    return prep.render(visibility_m=visibility_m, density_per_m=density_per_m, albedo=albedo, layer_top_m=layer_top_m,
                       height_falloff_per_m=height_falloff_per_m, sun=sun, sun_irradiance=sun_irradiance,
                       sky_radiance=sky_radiance, ground_albedo=ground_albedo, multiple_scattering=multiple_scattering,
                       upwelling=upwelling, shadows=shadows, glow=glow, steps=steps, solver=solver,
                       medium_box_m=medium_box_m, ground=ground, ground_extent_m=ground_extent_m, directions=directions,
                       iterations=iterations, occlusion=occlusion, scattering_orders=scattering_orders,
                       sky_edges=sky_edges, lights=lights, lamp_shadows=lamp_shadows, lamp_multiple=lamp_multiple,
                       return_info=return_info)


def _unmix_sky_edges(img, sky, band, pure_sky, T, ratio, L_in, out, *, r: int = 3):
    """Pixels on the sky's edge mix a foreground surface and the sky, ``I = αF + (1 − α)B``,
    while the depth map gives them one distance. With the sky's clear colour ``B`` known
    (the nearest pure-sky pixels within ``r`` pixels) and ``F`` the most foreground-like
    surface pixel there, ``α`` is the projection of ``B − I`` on ``B − F`` (matting against
    a known backing, Smith & Blinn 1996, "Blue screen matting"); the foreground part is
    fogged at the surface's distance and the sky part as the sky next to it."""
    from ._physical_kernels import unmix_sky_edges

    res = out.copy()
    unmix_sky_edges(img, sky, band[0].astype(np.int64), band[1].astype(np.int64), pure_sky, T, ratio, L_in, out, res, r)
    return res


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


# ----------------------------------------------------------------------------- point lamps (night fog)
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
                     camera_height_m: float = PHYSICAL_DEFAULTS["camera_height_m"], pitch_deg: float = 0.0, roll_deg: float = 0.0, clip_level: float = 1.0, **energy_options) -> list:
    """Lamps for :func:`physical_fog` (``lights=``) recovered from a clipped photo and its depth.

    Each clipped region's source (:func:`reference.highlights_energy.estimate_energy`, with the
    depth: its disc radius ``r_px``, radiance ``L`` and colour) becomes a sphere lamp at the
    region's centroid pixel, at the region's nearest depth plus its radius (``r = r_px·z/f``),
    with intensity ``I = L·colour·π r²`` (exposed units). Only lamps the camera sees are found:
    lamps outside the frame or hidden light nothing here.

    Returns a list of ``{"position_m", "intensity", "radius_m"}`` in the frame of ``medium_box_m``.
    """
    from ..highlights_energy import estimate_energy, region_labels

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
                multiple, steps, box, shadows, diffusion: bool = True):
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
      lost) and the earlier ``diffusion=False`` approximation, absorption only
      (``e^{−(1−ϖ)τ_k}``: all of it stays in the beam, exact for ϖ = 0 and σ → 0). Near a
      lamp (τ ≲ 1) the true fluence of direct + first-scattered light is
      ``(1 + (π²ϖ/4 − 1)τ)`` times the direct one (first order in τ, from
      ``∫ d³x'/(|x'|² |x − x'|²) = π³/|x|``): both undershoot it there, absorption-only
      overshoots far away (τ ≫ 1), where κ is the decay rate. On the dev night streets κ beats
      absorption-only by 0.2–0.3 dB. Without ``multiple``: single scattering exactly.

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
    f_lamp = (min(1.0, math.sqrt(3.0 * (1.0 - albedo))) if diffusion else (1.0 - albedo)) if multiple else 1.0
    inscatter = np.zeros((M, 3))
    E_clear = np.zeros((M, 3))
    E_fog = np.zeros((M, 3))
    emitter = np.zeros(M, bool)
    occ = _depth_occluder(img, z, camera, R, cam) if shadows else None
    ps, ns = pw[surf], nw[surf]
    yy, xx = np.divmod(np.arange(M), shape[1])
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
            front = z.ravel() >= pc[2] - 2.0 * radius  # not a surface in front of the lamp
            emitter |= surf & front & ((xx - u_px) ** 2 + (yy - v_px) ** 2 <= rad_px * rad_px)
        # --- view rays
        v = pos - cam
        t0 = rw @ v
        b = np.maximum(np.linalg.norm(v[None, :] - t0[:, None] * rw, axis=1), 1e-6)
        xa, xb = np.arctan2(-t0, b), np.arctan2(D - t0, b)
        half = 0.5 * (xb - xa)
        xi = half[:, None] * xg[None, :] + 0.5 * (xa + xb)[:, None]
        t = np.clip(t0[:, None] + b[:, None] * np.tan(xi), 0.0, D[:, None])
        d = b[:, None] / np.cos(xi)
        h = hc + rw[:, 2, None] * t
        od_view = _segment_od(hc, np.broadcast_to(rw[:, 2, None], t.shape), t, sigma0, top, falloff)
        od_lamp = _segment_od(pos[2], (h - pos[2]) / d, d, sigma0, top, falloff)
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
        cos = np.maximum(np.sum(ns * vs, axis=1) / r, 0.0)
        vis = np.ones(r.shape)
        if occ is not None:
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


# ----------------------------------------------------------------------------- transfer solver (discrete ordinates)
def _fibonacci_sphere(k: int) -> np.ndarray:
    """``k`` nearly uniform unit directions (Fibonacci lattice; González 2010), world frame (x, y, z = up)."""
    i = np.arange(k) + 0.5
    z = 1.0 - 2.0 * i / k
    phi = i * math.pi * (3.0 - math.sqrt(5.0))
    r = np.sqrt(np.maximum(1.0 - z * z, 0.0))
    return np.stack([r * np.cos(phi), r * np.sin(phi), z], -1)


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


def _transfer_solve(prep: "PhysicalFogScene", *, s, sigma0, top, falloff, mu_s, Es, Ls, rho_g, albedo, multiple,
                    shadows, box, ground, ground_extent, directions, steps, iterations, occlusion, orders=None,
                    lamp=None):
    """In-scattered light, transmittance and surface irradiance ratio by discrete-ordinates source
    iteration in a fog box (world frame of :class:`_Medium`); see the module docstring.

    The grid's problem (nodes × directions) is numpy and does not grow with the image; the per-pixel
    and per-ray work (view-ray extent, the view rays' quadrature on every ``prep.stride``-th pixel, its
    gather at each pixel's distance, the surfaces' irradiance ratio) is in numba kernels."""
    from scipy.ndimage import maximum_filter1d

    from . import _physical_kernels as Kn

    img, z, camera, sky, hc = prep.img, prep.z, prep.camera, prep.sky, prep.hc
    R = prep.R
    cam = np.array([0.0, 0.0, hc])
    if box is None:
        lo, hi = np.array([-np.inf, -np.inf, -np.inf]), np.array([np.inf, np.inf, top])
    else:
        bx = np.asarray(box, np.float64).reshape(2, 3)
        lo, hi = np.minimum(bx[0], bx[1]), np.maximum(bx[0], bx[1])
        if not np.all((cam > lo) & (cam < hi)):
            raise StereofxError(f"medium_box_m {bx.tolist()} must contain the camera at {cam.tolist()} "
                                "(x right, y forward from the camera, z up from the fog base)")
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
    # the view ray inside the fog: to the surface or out of the box (the sky); capped where opaque
    D, od_D, Dcap = Kn.view_extent(rw, prep.dist, sky, cam, lo, hi, sigma0, top, falloff, _OD_MAX)
    surf = ~sky.ravel()
    dist_f = prep.dist.ravel()
    # grid over the fog the view rays and surfaces see, a few mean free paths beyond (clipped to
    # the box); one node along a horizontal axis the problem does not depend on
    dc = Dcap.ravel()
    bb_lo = np.array([min(float(np.min(rw[:, a] * dc)), 0.0) for a in range(3)]) + cam
    bb_hi = np.array([max(float(np.max(rw[:, a] * dc)), 0.0) for a in range(3)]) + cam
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
    img_flat = img.reshape(-1, 3)
    blk_rad = img_flat[blk_pix].astype(np.float64)  # the occluding surfaces' clear radiance
    if lamp is not None:  # the lamps' own pixels: their light is the explicit lamps' (no double count)
        src = np.where(lamp["emitter"].reshape(z.shape)[..., None], 0.0, img.astype(np.float64))
        # cone tracing: each discrete ordinate stands for a cone of 4π/K sr; the surface it meets is
        # seen through the cone's footprint, not one pixel (a single hot pixel next to a lamp would
        # otherwise light 1/K of the sphere: the "ray effect"; Crassin et al. 2011, voxel cone tracing)
        pw_blk = cam + rw[blk_pix.ravel()].astype(np.float64) * dist_f[blk_pix.ravel(), None]
        blk_rad = _cone_radiance(src, z, sky, camera, pw_blk.reshape(blk_pix.shape + (3,)), nodes, blk_pix, dw)

    def coords(p):
        return [np.zeros(p.shape[:-1]) if len(ax) == 1
                else np.interp(p[..., a], ax, np.arange(len(ax), dtype=np.float64)) for a, ax in enumerate(axes)]

    B = _trilinear_matrix(coords(X), wts, gshape)  # (N+1)·K rows: Σ_m w_m S(X_m) = B @ S_grid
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
    _, hit0 = clear.trace(nodes, W)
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

    def ratio_at(mask, sh):
        ratio = np.ones((M, 3), np.float32)
        if mask.any():
            Kn.surface_ratio_mask(mask.reshape(shape), rw, prep.dist, prep.nw, vis_f, cam, s_w, lo, hi, sigma0, top,
                                  falloff, np.asarray(Es, np.float64), sh, sh0, ax0, ax1, ax2, _SH_A, lampE, lamp_fog,
                                  lamp_clear, ratio)
            if lampE:
                ratio[lamp["emitter"]] = 1.0
        return ratio

    # the occluding surfaces first at their clear radiance, then at their fogged one (I·ratio): the
    # first pass needs the ratio only where the grid's rays end on a surface
    J, sh = field(blk_rad)
    if occ is not None and blk.any():
        seen = np.zeros(M, bool)  # surfaces the grid's rays end on
        seen[blk_pix[blk]] = True
        r1 = ratio_at(seen & surf, sh)
        J, sh = field(blk_rad * r1[blk_pix])
    ratio = ratio_at(surf, sh)
    # view rays: the quadrature on the coarse rays (every stride-th pixel; all with stride 1), each
    # pixel reading the rays around it at its own distance
    st = prep.stride
    h, w = shape
    ys = np.unique(np.append(np.arange(0, h, st), h - 1)).astype(np.int64)
    xs = np.unique(np.append(np.arange(0, w, st), w - 1)).astype(np.int64)
    Dmax = Dcap if st == 1 else maximum_filter1d(maximum_filter1d(Dcap, 2 * st + 1, axis=0), 2 * st + 1, axis=1)
    Dmax = np.ascontiguousarray(Dmax[np.ix_(ys, xs)].ravel())
    Dc_own = np.ascontiguousarray(Dcap[np.ix_(ys, xs)].ravel())
    cidx = (ys[:, None] * w + xs[None, :]).ravel()
    dirs_c = np.ascontiguousarray(rw[cidx], np.float64)
    texit_c = _box_exit(cam[None, :], dirs_c, lo, hi)[0]
    n_geo = max(8, int(steps) // 2)
    n_uni = max(8, int(steps) - n_geo)
    tnodes = Kn.ray_node_table(dirs_c, Dmax, n_geo, n_uni)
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
    C, E = Kn.inscatter_table(dirs_c, texit_c, tnodes, shafts, occ is not None, cam, s_w, lo, hi, sigma0, top,
                              falloff, albedo, np.asarray(Es, np.float64), J, ax0, ax1, ax2)
    L_in = np.empty(shape + (3,), np.float32)
    Kn.gather_inscatter(Dcap, Dc_own, ys, xs, dirs_c, texit_c, tnodes, C, E, cam, sigma0, top, falloff, L_in)
    T = np.exp(-od_D)
    return L_in, T, ratio.reshape(img.shape), vis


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
