"""Light from the photo: the sun's direction and irradiance and the sky radiance estimated from the
shading of the depth map's normals (``sun="auto"`` and friends)."""

from __future__ import annotations

import math

import numpy as np

from ...camera import StereoCamera
from ...errors import StereofxError
from ...validation import as_image

from .medium import PHYSICAL_DEFAULTS, _frame, sun_vector


def estimate_lighting(image, depth, *, camera: StereoCamera, pitch_deg: float = PHYSICAL_DEFAULTS["pitch_deg"],
                      roll_deg: float = PHYSICAL_DEFAULTS["roll_deg"], sun=PHYSICAL_DEFAULTS["sun"],
                      sky_radiance=PHYSICAL_DEFAULTS["sky_radiance"],
                      sun_irradiance=PHYSICAL_DEFAULTS["sun_irradiance"]) -> dict:
    """Sun direction, sun irradiance and sky radiance for :func:`physical_fog` ("auto" values).

    * sky radiance: median colour of the sky pixels (``depth = inf``) that are not clipped; with
      no sky in view (an indoor scene, a wall behind the subject), the colour of the brightest
      unclipped surfaces (the top 2 % by luminance): what a near-white surface that faces the sky
      shows, the only witness of the sky's light such a photo has;
    * sun direction: the (elevation, azimuth) on a 5° grid whose ``max(n·s, 0)`` (normals
      of the depth map) best explains the surfaces' luminance by a straight-line fit
      ``lum ≈ a + b·max(n·s, 0)`` (largest R²);
    * sun irradiance: from the same fit, ``b/a`` is the ratio of direct sun to sky light on
      an average surface: ``E_sun = (b/a)·π·L_sky·v̄`` (``v̄`` the mean sky-view factor), the
      sky's luminance with a neutral (white) colour.

    Returns ``{"sun": (el, az), "sky_radiance": rgb, "sun_irradiance": rgb}``.
    """
    from .._physical_kernels import normals, world_rays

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


def _lighting(img, sky, nw, R, frame, *, sun, sky_radiance, sun_irradiance, cache, fit_samples: int | None = None) -> dict:
    """:func:`estimate_lighting` on prepared world-frame normals ``nw`` (M·N, 3; ``R`` camera → world); ``cache`` keeps the per-image parts
    (sky colour, the surface samples, the "auto" sun search) between renders of one prepared scene.
    ``fit_samples``: the given sun's irradiance fit on about this many of the samples, evenly spread (a
    preview's; None: all of them)."""
    from ...color import luminance

    up, fwd, right = frame
    out = {}
    if isinstance(sky_radiance, str):
        if "sky" not in cache:
            cand = sky & ~_clipped(img)
            cache["sky"] = np.median(img[cand], axis=0).astype(np.float64) if cand.sum() >= 10 else \
                _sky_from_surfaces(img, sky)
        if cache["sky"] is None:
            raise StereofxError("sky_radiance='auto' needs unclipped sky pixels (depth = inf) or unclipped surfaces; "
                                "give sky_radiance=(r, g, b)")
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
        st = 1 if fit_samples is None else max(1, lum.size // int(fit_samples))
        key = ("ratio", out["sun"]) if st == 1 else ("ratio", out["sun"], st)
        if key not in cache:
            s = sun_vector(out["sun"][0], out["sun"][1], up, fwd, right)
            c = np.maximum(ns[::st] @ s, 0.0)
            A = np.stack([np.ones_like(c), c], 1)
            coef, *_ = np.linalg.lstsq(A, lum[::st], rcond=None)
            cache[key] = max(coef[1], 0.0) / max(coef[0], 1e-9)
        ratio = cache[key]
    if isinstance(sun_irradiance, str):
        sky_l = float(luminance(out["sky_radiance"].reshape(1, 1, 3).astype(np.float32))[0, 0])
        out["sun_irradiance"] = np.full(3, ratio * math.pi * sky_l * vf_mean)
    else:
        out["sun_irradiance"] = np.asarray(sun_irradiance, np.float64).reshape(3)
    return out


#: no sky in view: the sky radiance is the mean colour of this top share of the unclipped surfaces by luminance
_BRIGHT_SURFACES = 0.02


def _sky_from_surfaces(img, sky):
    """The sky radiance when no sky is in view: the brightest unclipped surfaces' mean colour (None if too few)."""
    from ...color import luminance

    cand = ~sky & ~_clipped(img)
    if cand.sum() < 10:
        return None
    px = img[cand]
    lum = luminance(px.reshape(-1, 1, 3)).reshape(-1)
    top = px[lum >= np.quantile(lum, 1.0 - _BRIGHT_SURFACES)]
    col = top.mean(axis=0).astype(np.float64)
    return col if float(col.max()) > 0 else None


def _clipped(img) -> np.ndarray:
    """Pixels at a camera's white clip (max channel within 0.1 % of 1.0); HDR values above are kept."""
    m = img.max(axis=-1)
    return np.abs(m - 1.0) < 1e-3


def _expn(n, x):
    from scipy.special import expn

    x = np.asarray(x, np.float64)
    return np.where(x > 0, expn(n, np.maximum(x, 1e-300)), 1.0 / (n - 1))
