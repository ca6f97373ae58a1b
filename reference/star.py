"""Depth-aware star effect (thesis ch. 6, eqs. 6.6–6.8; SPEC §6).

Every registered highlight (:mod:`reference.highlights`, 5.26–5.32) gets a star: a
texture ``α`` scaled to edge length ``N_S = C_star · sqrt(V_S)`` (6.6), ``V_S`` the
luminance recovered from the highlight's disparity, added in linear light with the
highlight's recovered colour ``c_S``: ``I(p_S + p) = Ib(p_S + p) + α_S(p) · c_S`` (6.7).
Optional variations merge seeded, slightly rotated copies (6.8):
``α̂ = (α + Σ_k ω_k rot_θk(α)) / (1 + Σ_k ω_k)``. The sum is then clipped or tone-mapped.

Textures (:func:`get_texture`)
------------------------------
- physical: any aperture spec of :func:`reference.aperture.get_aperture` —
  ``"blades:N[:rotation_deg[:curvature]]"``, ``"circle"``, ``"heart"``, … — becomes its
  spectral Fraunhofer pattern (:func:`reference.diffraction.star_texture`): ``blades:6``
  gives 6 spikes, ``blades:7`` 14;
- star-filter (cross-screen) textures ``"filter:4"``, ``"filter:6"``, ``"filter:8"`` (any
  even count): thin straight rays, what a star filter in front of the lens makes;
- non-realistic patterns (thesis Fig. 6.13): ``"sparkle"``, ``"snowflake"``, ``"halo"``,
  ``"burst"``;
- an image file (its stored values, brightest = 1) or an array.

Deviations from the thesis (switches that reproduce it)
-------------------------------------------------------
- Light is added in linear RGB; ``gamma_space=True`` adds on sRGB-encoded values as the
  thesis does.
- A highlight without valid disparity falls back to the disparity around it and is
  reported (``depth_source == "fallback"``); ``fallback="none"`` gives it no star
  (thesis Fig. 6.14).
- Every detected lamp gets a star (issue 17): the default ``luminance="depth"`` keeps regions
  from one clipped pixel up (the thesis' ``R_S > 2`` px drops the lamps of a small photo) and
  reads 8-bit/JPEG clipping a few codes below 255 (:func:`reference.highlights.clipped_regions`);
  ``luminance="thesis"`` is the thesis' detection (5.26–5.27) exactly.
- In a night exposure the default also gives a region that fails the shape filter its lamp core
  (:func:`lamp_cores`), skips small spots on a lit ring (:data:`SPOT_SURROUND`) and draws no star under
  :data:`MIN_STAR_FRACTION` of the longer side (``min_star_px=0`` is the thesis' size).
"""

from __future__ import annotations

import dataclasses
import functools
import math
from pathlib import Path

import numpy as np

from .errors import StereofxError
from .highlights import DEFAULTS as _HIGHLIGHTS
from .validation import as_disparity, positive

__all__ = ["star", "render_stars", "get_texture", "TEXTURES", "TONES", "tone_map", "star_size_px",
           "energy_highlights", "DEFAULTS", "LUMINANCES", "DEFAULT_STAR_SHARE", "SMALL_LAMP_PX", "AUTO_STAR_FRACTION",
           "auto_strength", "MIN_STAR_FRACTION", "CORE_RADIUS_PX", "lamp_cores"]

#: how a star's luminance is found (issue 17): "depth" (the default) is the thesis' V_S (5.32) on every
#: detected lamp from one clipped pixel up (8-bit/JPEG clipping read); "thesis" adds its shape filter
#: R_S > 2 px (5.27) and its exact R = G = B = Gmax, 4-connected rule (5.26); "energy" sizes by recovered flux
LUMINANCES = ("depth", "thesis", "energy")
#: ``luminance="depth"``: regions of at most this many pixels (a 3×3 block) skip the aspect test — a one-
#: or two-pixel lamp has no shape to speak of (a 2×1 region's aspect is 2); larger ones must be round
SMALL_LAMP_PX = 9
#: share of a lamp's flux its star's texture carries (``luminance="energy"``): a diffraction
#: pattern's spikes and halo hold ~1 % of the light outside its core at f/8-f/16 (the rest is
#: the core the clipped pixels already show); a visual constant, not fitted on scored scenes
DEFAULT_STAR_SHARE = 0.01

TONES = ("clip", "reinhard", "none")

#: Defaults of :func:`star`'s options, each written once (:class:`reference.params.StarParams`, the
#: command line and this module's helpers read them): the 6-blade Fraunhofer pattern, the luminance
#: estimate's ``C_intensity`` and fallback (:data:`reference.highlights.DEFAULTS`), no variations,
#: ``C_star`` = 1 (6.6) and ±10° rotations (6.8) as in the thesis, clipped output.
DEFAULTS = {"texture": "blades:6", "strength": _HIGHLIGHTS["strength"], "variations": 0, "tone": "clip",
            "fallback": _HIGHLIGHTS["fallback"], "gamma_space": False, "luminance": "depth", "c_star": 1.0,
            "max_rotation_deg": 10.0}

#: Default texture edge length (px, odd so the centre is a pixel).
TEXTURE_SIZE = 255


# ----------------------------------------------------------------------------- textures
def _polar(n: int):
    c = n // 2
    yy, xx = np.mgrid[:n, :n].astype(np.float64)
    dx, dy = xx - c, c - yy  # y up
    return np.hypot(dx, dy) / (n / 2.0), np.arctan2(dy, dx)


def _rays(n: int, angles_deg, lengths, *, width: float = 0.012, falloff: float = 1.6) -> np.ndarray:
    """Thin rays from the centre: Gaussian cross-section (``width`` of the half-size),
    tapering, intensity ``(1 − r/L)^falloff``."""
    r, th = _polar(n)
    out = np.zeros((n, n))
    for ang, length in zip(angles_deg, lengths):
        a = math.radians(ang)
        along = r * np.cos(th - a)
        across = r * np.sin(th - a)
        t = np.clip(1.0 - along / length, 0.0, 1.0) * (along > 0)
        w = width * (0.35 + 0.65 * t) + 1e-6
        out = np.maximum(out, t**falloff * np.exp(-0.5 * (across / w) ** 2))
    return out


def _glow(n: int, radius: float = 0.08) -> np.ndarray:
    r, _ = _polar(n)
    return np.exp(-0.5 * (r / radius) ** 2)


def star_filter(n: int, points: int = 4) -> np.ndarray:
    """Cross-screen star-filter texture: ``points`` thin rays (``points/2`` lines), a soft core."""
    if points < 2 or points % 2:
        raise StereofxError(f"a star filter has an even number of points ≥ 2, got {points}")
    angles = [90.0 + 360.0 * k / points for k in range(points)]
    a = np.maximum(_rays(n, angles, [0.98] * points), _glow(n, 0.06))
    return a


def _sparkle(n: int) -> np.ndarray:
    long = _rays(n, [90, 180, 270, 0], [0.98] * 4, width=0.014)
    short = _rays(n, [45, 135, 225, 315], [0.45] * 4, width=0.010)
    return np.maximum(np.maximum(long, 0.8 * short), _glow(n, 0.07))


def _snowflake(n: int) -> np.ndarray:
    out = _rays(n, [90 + 60 * k for k in range(6)], [0.95] * 6, width=0.010, falloff=1.0)
    r, th = _polar(n)
    for k in range(6):
        a = math.radians(90 + 60 * k)
        for pos, ln in ((0.35, 0.25), (0.6, 0.18)):
            # side branches at ±60° from the arm, starting at distance `pos` along it
            ox, oy = pos * math.cos(a), pos * math.sin(a)
            for side in (-60.0, 60.0):
                b = a + math.radians(side)
                dx = r * np.cos(th) - ox
                dy = r * np.sin(th) - oy
                along = dx * math.cos(b) + dy * math.sin(b)
                across = -dx * math.sin(b) + dy * math.cos(b)
                t = np.clip(1.0 - along / ln, 0.0, 1.0) * (along > 0)
                out = np.maximum(out, 0.8 * t * np.exp(-0.5 * (across / 0.008) ** 2))
    return np.maximum(out, _glow(n, 0.06))


def _halo(n: int) -> np.ndarray:
    r, _ = _polar(n)
    ring = 0.55 * np.exp(-0.5 * ((r - 0.55) / 0.025) ** 2)
    return np.maximum(np.maximum(_rays(n, [90, 180, 270, 0], [0.98] * 4, width=0.008), ring), _glow(n, 0.08))


def _burst(n: int) -> np.ndarray:
    rng = np.random.default_rng(6)  # a fixed pattern, not per-call randomness
    k = 24
    angles = np.sort(rng.uniform(0, 360, k))
    lengths = rng.uniform(0.35, 0.98, k)
    return np.maximum(_rays(n, angles, lengths, width=0.007, falloff=1.2), _glow(n, 0.09))


#: Non-physical named textures: name -> f(size) → (size, size) in [0, 1].
TEXTURES = {
    "sparkle": _sparkle,
    "snowflake": _snowflake,
    "halo": _halo,
    "burst": _burst,
}

_VALID = ("blades:N[:rotation_deg[:curvature]] (physical), circle, heart, star, drip (physical pupils), "
          "filter:4|6|8 (star filter), " + ", ".join(TEXTURES) + ", a PATH to an image, or an array")


def _square(a: np.ndarray, size: int) -> np.ndarray:
    import cv2

    a = np.asarray(a, dtype=np.float32)
    if a.ndim == 2:
        a = np.repeat(a[..., None], 3, axis=2)
    if a.ndim != 3 or a.shape[2] not in (3, 4):
        raise StereofxError(f"a texture must be (N, N) or (N, N, 3), got shape {a.shape}")
    a = a[..., :3]
    if not np.isfinite(a).all() or a.min() < 0 or a.max() <= 0:
        raise StereofxError("a texture must be finite, ≥ 0 and not all zero")
    a = a / float(a.max())
    s = max(a.shape[:2])
    if a.shape[0] != a.shape[1]:
        sq = np.zeros((s, s, 3), np.float32)
        y0, x0 = (s - a.shape[0]) // 2, (s - a.shape[1]) // 2
        sq[y0:y0 + a.shape[0], x0:x0 + a.shape[1]] = a
        a = sq
    if s != size:
        a = cv2.resize(a, (size, size), interpolation=cv2.INTER_AREA if size < s else cv2.INTER_LINEAR)
    return np.clip(a, 0.0, 1.0).astype(np.float32)


@functools.lru_cache(maxsize=16)
def _named_texture(name: str, size: int) -> np.ndarray:
    if name.startswith("filter:"):
        try:
            points = int(name.split(":", 1)[1])
        except ValueError:
            raise StereofxError(f"texture 'filter' needs 'filter:N' with an even N, got {name!r}") from None
        return _square(star_filter(size, points), size)
    return _square(TEXTURES[name](size), size)


def get_texture(texture=DEFAULTS["texture"], *, size: int = TEXTURE_SIZE) -> np.ndarray:
    """Star texture ``α``: ``(size, size, 3)`` float32 in ``[0, 1]``, peak 1 at the centre.

    Parameters
    ----------
    texture : str, Path or array
        See the module docstring: an aperture spec (physical Fraunhofer pattern),
        ``"filter:N"``, a name in :data:`TEXTURES`, an image path or an array (``(N, N)``
        or ``(N, N, 3)``, scaled so its maximum is 1 and padded to a square).
    size : int
        Edge length (px); odd keeps the centre on a pixel.

    >>> get_texture("filter:4", size=33).shape
    (33, 33, 3)
    """
    try:
        n = int(size)
    except (TypeError, ValueError):
        raise StereofxError(f"texture size must be an integer ≥ 9, got {size!r}") from None
    if n < 9 or n != size:
        raise StereofxError(f"texture size must be an integer ≥ 9, got {size!r}")
    if isinstance(texture, np.ndarray):
        return _square(texture, n)
    if not isinstance(texture, (str, Path)):
        raise StereofxError(f"texture must be a name, a path or an array, got {type(texture).__name__}")
    text = str(texture).strip()
    low = text.lower()
    if low.startswith("filter:") or low in TEXTURES:
        return _named_texture(low, n).copy()
    p = Path(text)
    if p.suffix and p.exists():
        from . import io

        return _square(io.read_image(p, linear=False), n)
    from .diffraction import star_texture

    try:
        return star_texture(text, size=n)
    except StereofxError as exc:
        if "unknown aperture" in str(exc) or "does not exist" in str(exc):
            what = "texture image" if p.suffix else "texture"
            tail = "does not exist" if p.suffix else "is unknown"
            raise StereofxError(f"{what} {text!r} {tail}; valid textures: {_VALID}") from None
        raise


# ----------------------------------------------------------------------------- rendering
def star_size_px(luminance: float, c_star: float = DEFAULTS["c_star"]) -> float:
    """Texture edge length ``N_S = C_star · sqrt(V_S)`` (6.6), px."""
    return float(c_star) * math.sqrt(max(float(luminance), 0.0))


def _pyramid(tex: np.ndarray) -> list:
    import cv2

    levels = [tex]
    while levels[-1].shape[0] > 12:
        s = levels[-1].shape[0]
        levels.append(cv2.resize(levels[-1], (s // 2, s // 2), interpolation=cv2.INTER_AREA))
    return levels


def render_stars(image, highlights, texture, *, c_star: float = DEFAULTS["c_star"],
                 variations: int = DEFAULTS["variations"], rng=None,
                 max_rotation_deg: float = DEFAULTS["max_rotation_deg"], gamma_space: bool = DEFAULTS["gamma_space"],
                 max_size_px: float | None = None) -> np.ndarray:
    """Add one star per highlight (6.6–6.8); linear result, not clipped.

    Parameters
    ----------
    image : (M, N, 3) float array
        Linear RGB base image ``Ib``.
    highlights : list of Highlight
        With ``luminance`` set (:func:`reference.highlights.estimate_luminance`); those
        with NaN or 0 luminance get no star.
    texture : (T, T, 3) float array
        From :func:`get_texture`, peak 1 at pixel ``T // 2`` (its geometric centre).
    c_star : float
        ``C_star`` of (6.6).
    variations : int
        Number ``K`` of rotated copies merged per star (6.8); rotations ``θ_k`` uniform
        in ``±max_rotation_deg``, weights ``ω_k`` uniform in ``[0, 1]``, drawn from ``rng``
        per highlight.
    rng : numpy.random.Generator, optional
        Default: seed 0.
    gamma_space : bool
        Add on sRGB-encoded values (the thesis' maths) and decode back.
    max_size_px : float, optional
        Cap on ``N_S`` (default: twice the image's larger side).

    Returns
    -------
    (M, N, 3) float32 linear RGB.
    """
    from .highlights import checked_image

    return _render_stars(checked_image(image), highlights, texture, c_star=c_star, variations=variations, rng=rng,
                         max_rotation_deg=max_rotation_deg, gamma_space=gamma_space, max_size_px=max_size_px)


def _render_stars(img, highlights, texture, *, c_star, variations, rng, max_rotation_deg, gamma_space, max_size_px,
                  min_size_px=0.0):
    """:func:`render_stars` on an already checked image."""
    import cv2

    from .color import linear_to_srgb, srgb_to_linear

    tex = np.ascontiguousarray(texture, dtype=np.float32)
    if tex.ndim != 3 or tex.shape[0] != tex.shape[1] or tex.shape[2] != 3:
        raise StereofxError(f"texture must be (T, T, 3), got {tex.shape}; use get_texture()")
    k_var = int(variations)
    if k_var < 0 or k_var != variations:
        raise StereofxError(f"variations must be an integer ≥ 0, got {variations!r}")
    c_star = positive(c_star, "c_star")
    rng = np.random.default_rng(0) if rng is None else rng
    rows, cols = img.shape[:2]
    cap = 2.0 * max(rows, cols) if max_size_px is None else positive(max_size_px, "max_size_px")
    out = linear_to_srgb(np.clip(img, 0.0, 1.0)) if gamma_space else img.copy()
    levels = _pyramid(tex)
    sizes = [lv.shape[0] for lv in levels]
    for h in highlights:
        v = h.luminance
        n_s = star_size_px(v, c_star) if np.isfinite(v) else 0.0
        if n_s > 0:  # every lamp's star visible; larger ones as V_S says
            n_s = max(n_s, min_size_px)
        # Draw the variation parameters for every highlight so one star's randomness
        # does not depend on whether another one was drawn.
        thetas = rng.uniform(-max_rotation_deg, max_rotation_deg, k_var)
        omegas = rng.uniform(0.0, 1.0, k_var)
        if n_s < 1.0:
            continue
        n_s = min(n_s, cap)
        li = 0
        for i, s in enumerate(sizes):
            if s >= n_s:
                li = i
        src = levels[li]
        s_l = sizes[li]
        c_l = (s_l - 1) / 2.0
        half = n_s / 2.0 + 1.0
        x0, x1 = max(0, int(math.floor(h.x - half))), min(cols, int(math.ceil(h.x + half)) + 1)
        y0, y1 = max(0, int(math.floor(h.y - half))), min(rows, int(math.ceil(h.y + half)) + 1)
        if x1 <= x0 or y1 <= y0:
            continue
        w, hh = x1 - x0, y1 - y0
        copies = [(0.0, 1.0)] + list(zip(thetas, omegas))
        total = float(sum(om for _, om in copies))
        col = np.asarray(h.color, np.float32)
        if gamma_space:
            col = linear_to_srgb(col)
        acc = None
        for theta, omega in copies:
            t = math.radians(theta)
            k = s_l / n_s
            a = k * np.array([[math.cos(t), math.sin(t)], [-math.sin(t), math.cos(t)]])
            off = np.array([c_l, c_l]) - a @ np.array([h.x - x0, h.y - y0])
            mat = np.hstack([a, off[:, None]])
            warped = cv2.warpAffine(src, mat, (w, hh), flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
                                    borderMode=cv2.BORDER_CONSTANT, borderValue=(0.0, 0.0, 0.0))
            weight = tuple(float(v) * float(omega) / total for v in col) + (0.0,)
            # OpenCV's per-channel scalar ops on the (strided) window: several times numpy's
            if acc is None:
                acc = cv2.multiply(warped, weight, dst=warped)
            else:
                cv2.add(acc, cv2.multiply(warped, weight, dst=warped), dst=acc)
        view = out[y0:y1, x0:x1]
        cv2.add(view, acc, dst=view)
    if gamma_space:
        out = srgb_to_linear(np.clip(out, 0.0, 1.0))
    return out.astype(np.float32, copy=False)


def tone_map(image, tone: str = DEFAULTS["tone"]) -> np.ndarray:
    """Map a linear HDR result for output.

    ``"clip"`` clips to ``[0, 1]``; ``"reinhard"`` applies Reinhard et al. (2002, eq. 4) to
    luminance with the white point at the image's brightest luminance (nothing clips;
    chromaticity kept, channels still above 1 clipped); ``"none"`` returns it unchanged.
    """
    from .color import luminance

    img = np.asarray(image, dtype=np.float32)
    if tone == "clip":
        return np.clip(img, 0.0, 1.0)
    if tone == "none":
        return img.copy()
    if tone != "reinhard":
        raise StereofxError(f"tone must be one of {', '.join(TONES)}, got {tone!r}")
    lum = luminance(img).astype(np.float64)
    white = max(float(lum.max()), 1.0)
    mapped = lum * (1.0 + lum / (white * white)) / (1.0 + lum)
    scale = np.where(lum > 0, mapped / np.where(lum > 0, lum, 1.0), 0.0)
    return np.clip(img * scale[..., None], 0.0, 1.0).astype(np.float32)


def star(image, disparity, *, texture=DEFAULTS["texture"], strength: float = DEFAULTS["strength"],
         variations: int = DEFAULTS["variations"], seed: int = 0, tone: str = DEFAULTS["tone"], highlights=None,
         c_star: float = DEFAULTS["c_star"], max_rotation_deg: float = DEFAULTS["max_rotation_deg"],
         fallback: str = DEFAULTS["fallback"], texture_size: int = TEXTURE_SIZE,
         gamma_space: bool = DEFAULTS["gamma_space"], return_highlights: bool = False,
         luminance: str = DEFAULTS["luminance"], min_star_px: float | None = None, **find_options):
    """Depth-aware diffraction stars on the clipped highlights of a photo (thesis ch. 6).

    Parameters
    ----------
    image : (M, N, 3) float array
        Linear RGB base image; clipped pixels exactly 1.0.
    disparity : (M, N) float array or None
        Pixels, NaN invalid (relative disparity from a self-calibrated pair is fine).
        May be None when ``highlights`` already carry their luminance.
    texture : str, Path or array
        See :func:`get_texture`; default the 6-blade Fraunhofer pattern.
    strength : float
        ``C_intensity`` of (5.32): star size grows with ``sqrt(strength)``.
    variations : int
        Rotated copies merged per star (6.8), seeded by ``seed``.
    seed : int
        Same seed → identical image.
    tone : {"clip", "reinhard", "none"}
        Output mapping, :func:`tone_map`.
    highlights : list of Highlight, optional
        Use these (from :func:`reference.highlights.find_highlights`, possibly edited)
        instead of detecting; their luminance is (re)estimated from ``disparity`` unless
        ``disparity`` is None.
    c_star : float
        ``C_star`` of (6.6), 1 in the thesis.
    max_rotation_deg : float
        Range of the variations' rotations.
    fallback : {"median", "far", "none"}
        Depth for highlights without valid disparity
        (:func:`reference.highlights.estimate_luminance`); "none" is the thesis.
    texture_size : int
        Edge length of the generated texture (px).
    gamma_space : bool
        The thesis' maths on sRGB-encoded values.
    return_highlights : bool
        Also return the list of :class:`~reference.highlights.Highlight` used (with
        ``depth_source`` saying which ones used the fallback).
    luminance : {"depth", "thesis", "energy"}
        ``"depth"`` (default): ``V_S`` from the disparity (5.32) on every detected lamp from one
        clipped pixel up (:func:`reference.highlights.clipped_regions`' default rule, which reads
        8-bit/JPEG clipping; regions above ``SMALL_LAMP_PX`` pixels must pass the aspect and size
        tests of 5.27). ``"thesis"``: the thesis exactly — ``R = G = B = Gmax``, 4-connected
        (5.26), the shape filter with ``R_S > 2`` px (5.27) and ``V_S`` (5.32).
        ``"energy"`` (issue 17): every clipped region from one pixel up is a lamp, its star
        carries a share of the lamp's recovered flux (:func:`energy_highlights`; no disparity
        needed, ``disparity`` may be None).
    min_star_px : float, optional
        Smallest star edge (px): ``N = max(N_S, min_star_px)`` for every highlight with a luminance.
        Default: :data:`MIN_STAR_FRACTION` of the image's longer side for ``luminance="depth"`` on a night
        exposure (clipping not explained by lit surfaces, :func:`reference.highlights_energy.explained_by_surfaces`:
        a far lamp's ``V_S ∝ d²`` left its star a few pixels wide, invisible — issue 17), 0 otherwise (the thesis).
    **find_options
        Passed to :func:`reference.highlights.find_highlights` (``max_aspect``, …).

    Returns
    -------
    image : (M, N, 3) float32
        Linear RGB (in ``[0, 1]`` unless ``tone="none"``).
    highlights : list of Highlight
        Only with ``return_highlights``.

    Examples
    --------
    >>> img = np.full((64, 400, 3), 0.02, np.float32)
    >>> img[30:36, 100:106] = 1.0
    >>> out, hs = star(img, np.full((64, 400), 40.0, np.float32), texture="filter:4",
    ...                return_highlights=True)
    >>> len(hs), hs[0].depth_source, out.shape
    (1, 'region', (64, 400, 3))
    """
    from .highlights import _find_highlights, checked_image, estimate_luminance

    img = checked_image(image)
    if tone not in TONES:
        raise StereofxError(f"tone must be one of {', '.join(TONES)}, got {tone!r}")
    strength = positive(strength, "strength", allow_zero=True)
    tex = get_texture(texture, size=texture_size)
    if luminance not in LUMINANCES:
        raise StereofxError(f"luminance must be one of {', '.join(LUMINANCES)}, got {luminance!r}")
    if luminance == "energy" and highlights is None:
        unknown = set(find_options) - {"clip_level", "max_aspect", "max_radius_frac"}
        if unknown:
            raise StereofxError(f"unknown option(s) {', '.join(sorted(unknown))} for luminance='energy'; valid: "
                                "clip_level, max_aspect, max_radius_frac and the parameters of star()")
        highlights = energy_highlights(img, texture=tex, strength=strength, c_star=c_star, **find_options)
        disparity = None
    lit = None  # explained_by_surfaces(img), when already computed
    if highlights is None:
        if disparity is None:
            raise StereofxError("star needs a disparity map (or highlights with their luminance)")
        thesis = luminance == "thesis"
        opts = dict(clip_level=1.0, max_aspect=1.5, min_radius_px=2.0 if thesis else 0.0, max_radius_frac=0.03,
                    neighborhood=1.5, shape_filter=True, gamma_space=False, clip_rule="exact" if thesis else "auto")
        unknown = set(find_options) - set(opts)
        if unknown:
            raise StereofxError(f"unknown option(s) {', '.join(sorted(unknown))}; valid: {', '.join(opts)} "
                                "and the parameters of star()")
        opts.update(find_options)
        if thesis or not opts["shape_filter"]:
            hs = _find_highlights(img, **opts)
        else:
            from .highlights_energy import explained_by_surfaces

            lit = explained_by_surfaces(img, clip_level=float(opts["clip_level"]))  # once: it reads every pixel
            hs = _small_or_shaped(img, opts, disparity=disparity, surfaces_lit=lit)
    else:
        hs = list(highlights)
    if disparity is not None:
        disp = disparity
        if not (isinstance(disp, np.ndarray) and disp.dtype == np.float32 and disp.shape == img.shape[:2]):
            disp = as_disparity(disparity, shape=img.shape)  # converts and names a size mismatch
        hs = estimate_luminance(hs, disp, strength=strength, fallback=fallback)
    elif any(h.depth_source == "unset" for h in hs):
        raise StereofxError("highlights without luminance need a disparity map")
    if min_star_px is None:  # a night photo's far lamps; in a bright exposure the stars keep V_S's sizes
        from .highlights_energy import explained_by_surfaces

        night = luminance == "depth" and hs and not (lit if lit is not None else explained_by_surfaces(img))
        min_star_px = MIN_STAR_FRACTION * max(img.shape[:2]) if night else 0.0
    min_star_px = positive(min_star_px, "min_star_px", allow_zero=True)
    rng = np.random.default_rng(seed)
    out = _render_stars(img, hs, tex, c_star=c_star, variations=variations, rng=rng,
                        max_rotation_deg=max_rotation_deg, gamma_space=gamma_space, max_size_px=None,
                        min_size_px=min_star_px)
    if tone == "clip":  # our own fresh array: clip in place
        np.clip(out, 0.0, 1.0, out=out)
    else:
        out = tone_map(out, tone)
    return (out, hs) if return_highlights else out


def _small_or_shaped(img, opts, disparity=None, surfaces_lit=None) -> list:
    """Highlights for ``luminance="depth"``: every clipped region of at most ``SMALL_LAMP_PX`` pixels
    (no shape to test; in a dark-keyed image only those on a dark ring, :data:`SPOT_SURROUND`), the larger
    ones through the shape filter (5.27) with ``opts``; in a night exposure the regions that fail it keep their lamp
    cores (:func:`lamp_cores`, ``disparity`` for the depth step of a lamp in front of the surface it lights)."""
    from .highlights import _find_highlights

    every = _find_highlights(img, **{**opts, "shape_filter": False})
    # the shape filter (5.27) on the regions already measured (the same test _find_highlights applies)
    max_r = float(opts["max_radius_frac"]) * img.shape[1]
    shaped = {(h.bbox, h.area_px) for h in every
              if h.aspect < float(opts["max_aspect"]) and float(opts["min_radius_px"]) < h.radius_px < max_r}
    from .highlights import _clipped_components
    from .highlights_energy import dark_surround

    n, lab, _, _ = _clipped_components(img, float(opts["clip_level"]), opts["clip_rule"], bool(opts["gamma_space"]))
    if surfaces_lit is None:
        from .highlights_energy import explained_by_surfaces

        surfaces_lit = explained_by_surfaces(img, clip_level=float(opts["clip_level"]))
    if surfaces_lit:
        # a bright exposure (daylight, indoor): its small clipped spots are glints, the highlights a star is for
        dark = np.ones(n, bool)
    else:  # a night exposure: a small spot on a bright ring is lit surface just above the clip, no lamp
        dark = dark_surround(img, (n - 1, lab), level=SPOT_SURROUND, clip_level=float(opts["clip_level"]))

    def stands_out(h):  # the region under the highlight's bounding box with its pixel count
        x0, y0, x1, y1 = h.bbox
        ks, cs = np.unique(lab[y0:y1, x0:x1], return_counts=True)
        k = ks[(ks > 0) & (cs == h.area_px)]
        return bool(dark[k[0]]) if k.size else True

    keep = [h for h in every if (h.area_px <= SMALL_LAMP_PX and stands_out(h))
            or (h.area_px > SMALL_LAMP_PX and (h.bbox, h.area_px) in shaped)]
    if not surfaces_lit:  # a night exposure: a lamp inside a larger lit clipped region still gets a star
        keep += lamp_cores(lab, [h for h in every if h.area_px > SMALL_LAMP_PX and (h.bbox, h.area_px) not in shaped],
                           max_radius_px=float(opts["max_radius_frac"]) * img.shape[1], disparity=disparity)
    return [dataclasses.replace(h, index=i) for i, h in enumerate(keep)]


#: a clipped region that fails the shape filter holds a lamp core where its distance transform (to the nearest
#: unclipped pixel centre) reaches this radius (px): a 3×3 block fits inside, as in the smallest lamp region of
#: ``SMALL_LAMP_PX``+ pixels; a one- or two-pixel-wide strip (lit edge, window frame) has none. Dev night
#: streets, seeds 10 and 12: 7 of the 16 visible lamps sit inside such regions; a visual constant.
CORE_RADIUS_PX = 2.0
#: ... and only where the region is at most this many times the core's disc: a lamp with a short lit stretch
#: beside it (its housing, the top of its pole: dev seeds 10, 12, 14 ratios 1.4–6.2), not one thick spot of a lit
#: facade or a long pole (ratios 6.2–17; 13 of those 15 cores are ≥ 7.7 and none is a lamp)
CORE_MAX_REGION_RATIO = 7.0
#: a blob of a clipped region is a lamp in front of its surface where its disparity exceeds the region's median by
#: this factor (dev seed 10, exact depth: the lamp on a lit facade 1.37 px against 1.01); a geometric constant
CORE_DEPTH_STEP = 1.1


def _depth_step_core(mask, disp, step):
    """``(row, col, pixels)`` of the largest round blob of ``mask`` nearer than the rest, or None."""
    if disp is None:
        return None
    from scipy import ndimage

    d = np.where(mask & np.isfinite(disp), disp, np.nan)
    if np.count_nonzero(np.isfinite(d)) < 2 * SMALL_LAMP_PX:
        return None
    med = float(np.nanmedian(d))
    if not med > 0:
        return None
    near = np.nan_to_num(d, nan=-np.inf) > step * med
    lab, n = ndimage.label(near, structure=np.ones((3, 3)))
    best = None
    for j, sl in enumerate(ndimage.find_objects(lab), start=1):
        blob = lab[sl] == j
        area = int(blob.sum())
        hh, ww = blob.shape
        if area < SMALL_LAMP_PX or 2 * area > mask.sum() or max(hh, ww) / min(hh, ww) >= 1.5:
            continue
        if best is None or area > best[2]:
            yy, xx = np.nonzero(blob)
            best = (sl[0].start + float(yy.mean()), sl[1].start + float(xx.mean()), area)
    return best


def lamp_cores(labels, highlights, *, min_radius_px: float = CORE_RADIUS_PX, max_radius_px: float = np.inf,
               max_region_ratio: float = CORE_MAX_REGION_RATIO, disparity=None,
               depth_step: float = CORE_DEPTH_STEP) -> list:
    """One lamp core per region of ``highlights`` (rejected by the shape filter): the centre of the plateau of its
    distance transform (the thickest spot: a lamp on a pole, a lamp in its lit housing) when that radius is at
    least ``min_radius_px`` and below ``max_radius_px`` and the region holds at most ``max_region_ratio`` times
    the core's disc. Where ``disparity`` is given and a round blob of the region lies nearer than the rest (its
    disparity more than ``depth_step`` times the region's median, at least ``SMALL_LAMP_PX`` pixels, under half
    the region: a lamp in front of the facade or pole it lights, which the 8-bit image cannot separate) that
    blob is the core instead, radius from its area. The core is a Highlight at that point, ``radius_px`` the
    distance, ``area_px`` the disc's pixels; colour and shape fields are the region's."""
    from scipy import ndimage

    out = []
    for h in highlights:
        x0, y0, x1, y1 = h.bbox
        sub = labels[y0:y1, x0:x1]
        ks, cs = np.unique(sub, return_counts=True)
        k = ks[(ks > 0) & (cs == h.area_px)]
        if not k.size:
            continue
        m = sub == k[0]
        step = _depth_step_core(m, None if disparity is None else disparity[y0:y1, x0:x1], depth_step)
        if step is not None:
            cy, cx, area = step
            out.append(dataclasses.replace(h, x=float(x0 + cx), y=float(y0 + cy), radius_px=math.sqrt(area / math.pi) + 0.5,
                                           area_px=int(area), aspect=1.0))
            continue
        dt = ndimage.distance_transform_edt(np.pad(m, 1))[1:-1, 1:-1]
        r = float(dt.max())
        if r < min_radius_px or r >= max_radius_px or h.area_px > max_region_ratio * math.pi * r * r:
            continue
        yy, xx = np.nonzero(dt >= r - 1e-6)
        i = int(np.argmin((yy - yy.mean()) ** 2 + (xx - xx.mean()) ** 2))  # the plateau's most central pixel
        out.append(dataclasses.replace(h, x=float(x0 + xx[i]), y=float(y0 + yy[i]), radius_px=r,
                                       area_px=int(round(math.pi * r * r)), aspect=1.0))
    return out


#: a clipped region of at most ``SMALL_LAMP_PX`` pixels is a lamp only where the pixels around it stay below this
#: share of the clip level (median luminance of the one-pixel ring, :func:`reference.highlights_energy.dark_surround`):
#: a sub-pixel source stands out of its surroundings, a lit surface just above the clip level has neighbours near
#: it (dev night streets, seeds 10 and 12: 238 of the 250 clipped regions of ≤ 9 px sit on a brighter ring, and
#: none of the 250 is a lamp of lights.json). A visual constant, not fitted on scored scenes.
#: The star reads a tighter ring than the physical star's sources (``DEFAULT_SPOT_SURROUND`` = 0.25): a small spot
#: whose ring median is 0.05–0.25 of the clip is a lit glint on a surface (dev seeds 10, 12, 14: every such spot sat
#: ≥ 5 px from any lamp of lights.json, the two lamps of ≤ 9 px had rings of 0.01; the near glints, large V_S, got
#: the biggest stars: seeds 10–16, exact depth, no minimum size, 33.9 → 34.9 dB); a sub-pixel lamp on a night sky
#: keeps a ring near black
SPOT_SURROUND = 0.05


#: ``stereofx star`` without ``--strength``: the largest star's edge is this fraction of the image's longer
#: side (issue 17: C_intensity = 1 gave 22 px stars on the 741 px Quick-start pair, invisible)
AUTO_STAR_FRACTION = 0.08  # as the uniform baseline's default star size
#: ``luminance="depth"``: the smallest star's edge as a fraction of the image's longer side (``max(N_S, ·)``):
#: V_S ∝ d² left far lamps' stars 1–3 px wide beside the largest at ``AUTO_STAR_FRACTION``. Dev night streets
#: (seeds 10, 12, 14, 15, 16), lamps with a visible star exact / matched depth and PSNR exact: 0 → 43 / 35 %,
#: 34.9 dB; 0.04 → 74 / 73 %, 35.5; 0.05 → 87 / 82 %, 35.4; 0.06 → 92 / 85 %, 35.4; 0.07 → 95 / 88 %, 35.2; 0.08 →
#: 95 / 88 %, 34.8 (today's star: 14 / 13 %, 33.9). The knee, 0.06; visual, not fitted on scored scenes
MIN_STAR_FRACTION = 0.06


def auto_strength(highlights, shape, *, strength: float = DEFAULTS["strength"],
                  fraction: float = AUTO_STAR_FRACTION) -> float | None:
    """The strength that makes the largest star of ``highlights`` (luminances at ``strength``)
    ``fraction`` of the image's longer side (size ∝ sqrt(strength)); None when none has a luminance."""
    lum = [h.luminance for h in highlights if h.luminance == h.luminance and h.luminance > 0]
    if not lum:
        return None
    target = positive(fraction, "fraction") * max(shape[:2])
    return float(strength) * target ** 2 / max(lum)


def with_luminance(highlights, sizes_px, *, c_star: float = DEFAULTS["c_star"], color=None) -> list:
    """Highlights whose luminance gives star edge lengths ``sizes_px`` (for depth-free
    baselines): ``V = (N / C_star)²``; optionally one ``color`` for all."""
    out = []
    for h, n in zip(highlights, sizes_px):
        kw = dict(luminance=float((n / c_star) ** 2), depth_source="none", disparity=float("nan"))
        if color is not None:
            kw["color"] = tuple(float(v) for v in color)
        out.append(dataclasses.replace(h, **kw))
    return out


def energy_highlights(image, *, texture, strength: float = DEFAULTS["strength"], c_star: float = DEFAULTS["c_star"],
                      star_share: float = DEFAULT_STAR_SHARE, clip_level: float = 1.0, max_aspect: float = 1.5,
                      max_radius_frac: float = 0.03, elongated_above_px: int = 9) -> list:
    """Every clipped lamp as a :class:`~reference.highlights.Highlight` whose star energy follows its flux.

    Regions are the clipped regions of :func:`reference.highlights.clipped_regions` (8-bit/JPEG clipping read,
    8-connected) from **one pixel up** (the thesis'
    ``R_S > 2`` drops the lamps of a small photo). Regions larger than ``elongated_above_px``
    pixels must still be round (``aspect < max_aspect``: window strips and lit edges are no
    lamps); none may exceed ``max_radius_frac`` of the width. Each region's flux ``Φ`` is
    :func:`reference.highlights_energy.estimate_energy` (footprint model: source area from the
    region size, radiance from the image key) — or, when the image's clipping can be lit
    surfaces (:func:`reference.highlights_energy.explained_by_surfaces`), its clipped pixels
    at the clip level. The star's edge ``N`` is chosen so that the texture carries
    ``strength · star_share · Φ``: ``N² · mean(texture) = strength · star_share · Φ`` —
    so star energy is proportional to the recovered flux and size to its square root.

    Returns
    -------
    list of Highlight, ``depth_source="energy"``, ``luminance = (N / c_star)²`` (6.6).
    """
    from .highlights import _clipped_components, _find_highlights, checked_image
    from .color import LUMINANCE_WEIGHTS
    from .highlights_energy import estimate_energy, explained_by_surfaces

    img = checked_image(image)
    strength = positive(strength, "strength", allow_zero=True)
    star_share = positive(star_share, "star_share")
    c_star = positive(c_star, "c_star")
    tex = np.asarray(texture, np.float32)
    tau = float((tex @ np.array(LUMINANCE_WEIGHTS, np.float32)).mean())
    if tau <= 0:
        raise StereofxError("the star texture is black")
    # every region, numbered as _components numbers them (same order as find_highlights without a filter)
    hs = _find_highlights(img, clip_level=clip_level, max_aspect=1.0, min_radius_px=0.0, max_radius_frac=1.0,
                          neighborhood=1.5, shape_filter=False, gamma_space=False)
    if not hs:
        return []
    n, labels, _, _ = _clipped_components(img, float(clip_level))
    est = {e.label: e for e in estimate_energy(img, method="footprint", labels=(n - 1, labels),
                                                 clip_level=clip_level)}
    surfaces = explained_by_surfaces(img, clip_level=clip_level)
    luma = np.array(LUMINANCE_WEIGHTS)
    out = []
    max_r = max_radius_frac * img.shape[1]
    for k, h in enumerate(hs):
        e = est.get(k + 1)
        if e is None or h.radius_px >= max_r or (h.area_px > elongated_above_px and h.aspect >= max_aspect):
            continue
        # the light's colour from the ring around the lamp (the single most saturated neighbour
        # of (5.29) is often a noise pixel in a dark photo), max channel 1
        col = np.asarray(e.color, np.float64)
        col = col / col.max() if col.max() > 0 else np.ones(3)
        flux = float(h.area_px) if surfaces else e.flux
        # texture energy N²·τ·Y(colour) = strength · share · Φ
        size = math.sqrt(strength * star_share * flux / (tau * float(luma @ col)))
        out.append(dataclasses.replace(h, index=len(out), luminance=float((size / c_star) ** 2),
                                       color=tuple(float(v) for v in col), depth_source="energy"))
    return out
