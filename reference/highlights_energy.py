"""Energy of clipped highlights from the size of the clipped region and the image's key.

Beyond the thesis (issue 11). The thesis' rule (5.32, :func:`reference.highlights.estimate_luminance`)
gives a highlight the energy ``V_S = C_intensity · C_color · d²`` — a few units of the clip
level at typical disparities — while a street lamp exposed for the street carries 10³–10⁴
times the clip level per pixel it covers. That energy is what a blurred lamp spreads into its
bokeh disc (and what a star's size follows), so a clipped photo renders dim, grey discs.

Model (per clipped region, 8-connected pixels with any channel ``≥ clip_level``):

* **Area of the source.** A pixel clips when a source of exposed radiance ``L ≫ 1`` covers
  more than ``1/L`` of it, i.e. essentially whenever the source touches it; the clipped
  region of a disc of radius ``r`` (px) is then its Minkowski sum with the pixel square,
  ``n = πr² + 4r + 1`` pixels. We invert this for ``r`` and take the source area
  ``A = πr²`` (``A = n`` with ``pixel_dilation=False``, e.g. for an image whose clipped
  regions are the sources themselves). Regions of one or two pixels are sub-pixel sources
  whose area is unknown below one pixel: ``A ≥ min_area_px``.
* **Radiance.** ``L = key_ratio · K``, ``K`` the image's key (log-average luminance of the
  unclipped pixels, Reinhard et al. 2002, "Photographic tone reproduction"): a lamp that
  lights a scene is a roughly fixed factor brighter than the surfaces it lights (street
  lamps ~10⁴ cd/m² over streets of ~1 cd/m², IES RP-8 and CIE 115 road-lighting figures).
  The factor is an explicit parameter; its default was fitted on synthetic night streets of
  seeds 500–501 (never on scored scenes; see ``docs/realism.md``).
* **Light cast on the surroundings** (with depth): a brighter source lights the surfaces
  around it more. ``G`` = the unclipped luminance within ``glow_window_m`` (3 m at the
  source's depth) of the region times ``(z/f_px)²`` (the surface area one pixel covers
  there), so ``G ∝`` the source's intensity for a given albedo and geometry; each flux is
  scaled by ``G / median(G)`` over the image's sources.
* **Depth bound.** No source is larger than ``source_radius_m`` at its nearest depth; the
  rest of a larger region (more than ``bound_above_px`` pixels) is clipped lit surface at
  ``surface_level`` clip units per pixel.
* **Colour.** The hue of the light in a ring around the region (minus the local
  background), normalised to luminance 1; white when nothing is coloured.

The recovered flux ``Φ = (L · A + surface_level · surplus pixels) · G / median(G)``
(luminance × px²) is spread uniformly over the region's
clipped pixels in the region's colour (never below their clipped value), which keeps both
the position and the shape of the source for bokeh and stars.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from .errors import StereofxError
from .validation import as_image, positive

__all__ = ["LampEstimate", "DEFAULT_KEY_RATIO", "image_key", "source_area_px", "estimate_energy",
           "recover_energy", "region_labels", "DEFAULT_SOURCE_RADIUS_M", "DEFAULT_SURFACE_LEVEL"]

#: exposed lamp luminance / image key; fitted on synth night streets, seeds 500–501 (docs/realism.md)
DEFAULT_KEY_RATIO = 2.0e4
#: largest plausible source radius (m): a street-lamp globe
DEFAULT_SOURCE_RADIUS_M = 0.1
#: exposed luminance of clipped lit surface around a source (clip level = 1)
DEFAULT_SURFACE_LEVEL = 20.0
#: regions of at most this many pixels (a 3×3 block) are one source: no depth bound on them
DEFAULT_BOUND_ABOVE_PX = 9
#: window (m) and exponent of the light a source casts on its surroundings (with depth)
DEFAULT_GLOW_WINDOW_M = 3.0
DEFAULT_GLOW_EXPONENT = 1.0


@dataclass(frozen=True)
class LampEstimate:
    """One clipped region's recovered source.

    ``label`` (in :func:`region_labels`), centroid ``x, y`` (px), ``pixels`` (clipped),
    ``radius_px`` and ``area_px`` (source disc), ``radiance`` (luminance, exposed units,
    1 = clip), ``flux`` (``radiance · area_px``), ``color`` (linear RGB, luminance 1),
    ``glow`` (ring excess luminance).
    """

    label: int
    x: float
    y: float
    pixels: int
    radius_px: float
    area_px: float
    radiance: float
    flux: float
    color: tuple
    glow: float

    def as_dict(self) -> dict:
        d = asdict(self)
        d["color"] = [float(c) for c in self.color]
        return d


def _luma(a):
    return 0.2126 * a[..., 0] + 0.7152 * a[..., 1] + 0.0722 * a[..., 2]


def image_key(image, *, clip_level: float = 1.0, eps: float = 1e-4) -> float:
    """Log-average luminance of the pixels with no channel clipped (Reinhard et al. 2002)."""
    img = np.asarray(image, np.float64)
    y = _luma(img)
    ok = img.max(axis=-1) < clip_level
    if not ok.any():
        return 1.0
    return float(np.exp(np.mean(np.log(eps + y[ok]))))


def source_area_px(pixels, *, pixel_dilation: bool = True, min_area_px: float = 0.5) -> np.ndarray:
    """Area (px²) of a disc whose clipped footprint has ``pixels`` pixels (``πr² + 4r + 1 = n``)."""
    n = np.asarray(pixels, np.float64)
    if not pixel_dilation:
        return np.maximum(n, min_area_px)
    # π r² + 4 r + (1 − n) = 0
    r = (-4.0 + np.sqrt(16.0 + 4.0 * math.pi * np.maximum(n - 1.0, 0.0))) / (2.0 * math.pi)
    return np.maximum(math.pi * r * r, min_area_px)


def region_labels(image, *, clip_level: float = 1.0):
    """``(n, labels)``: 8-connected regions of pixels with every channel ``≥ clip_level`` (label 0 = none)."""
    from scipy import ndimage

    img = np.asarray(image)
    mask = img.min(axis=-1) >= clip_level
    labels, n = ndimage.label(mask, structure=np.ones((3, 3), bool))
    return int(n), labels


def estimate_energy(image, *, key_ratio: float = DEFAULT_KEY_RATIO, clip_level: float = 1.0,
                    depth=None, focal_px: float | None = None, source_radius_m: float = DEFAULT_SOURCE_RADIUS_M,
                    surface_level: float = DEFAULT_SURFACE_LEVEL, pixel_dilation: bool = True,
                    min_area_px: float = 0.5, ring_px: int = 2, min_pixels: int = 1,
                    bound_above_px: int = DEFAULT_BOUND_ABOVE_PX, glow_window_m: float = DEFAULT_GLOW_WINDOW_M,
                    glow_exponent: float = DEFAULT_GLOW_EXPONENT,
                    labels=None) -> list[LampEstimate]:
    """Recover the source of every clipped region (module doc).

    Parameters
    ----------
    image : (M, N, 3) float
        Linear RGB, clipped pixels at ``clip_level`` (1.0 for decoded 8-bit images).
    key_ratio : float
        Exposed source luminance over the image key.
    clip_level : float
        ``Gmax``.
    depth : (M, N) float, optional
        z-depth (m) for the source-size bound; with ``focal_px`` (px).
    source_radius_m : float
        Largest plausible source radius (m): a region larger than a disc of this size at its
        (nearest) depth is the source plus the surface it lights.
    bound_above_px : int
        Only regions of more pixels get that bound (smaller ones are a single, possibly
        sub-pixel source: their footprint is all there is to go by).
    surface_level : float
        Exposed luminance of clipped lit surface (units of the clip level).
    pixel_dilation : bool
        Clipped regions are the source dilated by one pixel (a sharp camera at high
        source radiance); ``False``: the region is the source.
    min_area_px : float
        Smallest source area (sub-pixel sources).
    ring_px : int
        Width of the ring whose light (over the local background) gives the colour.
    glow_window_m, glow_exponent : float
        With ``depth``: the light a source casts on its surroundings. ``G`` = unclipped
        luminance within ``glow_window_m`` (m, at the source's depth) of the region, times
        ``(z/f_px)²`` (the area it covers: ``G ∝`` the source's intensity for surfaces at
        a given distance); each flux is scaled by ``(G / median G)^glow_exponent`` over
        the image's regions. ``glow_exponent=0`` turns it off.
    min_pixels : int
        Smaller regions are ignored.
    labels : (n, labels), optional
        Precomputed :func:`region_labels`.

    Returns
    -------
    list of LampEstimate, one per region (in label order).
    """
    from scipy import ndimage

    img = as_image(image, "image").astype(np.float64)
    key_ratio = positive(key_ratio, "key_ratio")
    clip_level = positive(clip_level, "clip_level")
    surface_level = positive(surface_level, "surface_level", allow_zero=True)
    n, lab = region_labels(img, clip_level=clip_level) if labels is None else labels
    if n == 0:
        return []
    key = image_key(img, clip_level=clip_level)
    radiance = key_ratio * key
    idx = np.arange(1, n + 1)
    ones = np.ones(lab.shape)
    counts = np.asarray(ndimage.sum(ones, lab, idx), np.float64)
    cy, cx = (np.array(c) for c in zip(*ndimage.center_of_mass(ones, lab, idx)))
    area = source_area_px(counts, pixel_dilation=pixel_dilation, min_area_px=min_area_px)
    if depth is not None:
        if focal_px is None:
            raise StereofxError("depth needs focal_px (the camera's focal length in pixels)")
        z = np.asarray(depth, np.float64)
        if z.shape != lab.shape:
            raise StereofxError(f"depth has shape {z.shape}, the image {lab.shape}")
        zr = np.where(np.isfinite(z) & (z > 0), z, np.inf)
        zmin = np.asarray(ndimage.minimum(zr, lab, idx), np.float64)
        r_max = positive(focal_px, "focal_px") * positive(source_radius_m, "source_radius_m") / zmin
        bounded = np.minimum(area, np.maximum(math.pi * r_max ** 2, min_area_px))
        area = np.where(counts > bound_above_px, bounded, area)
    glow_scale = np.ones(n)
    if depth is not None and glow_exponent > 0:
        yy, xx = np.mgrid[:lab.shape[0], :lab.shape[1]]
        ylum = _luma(img)
        free = lab == 0
        g = np.zeros(n)
        for i in range(n):
            zi = zmin[i] if np.isfinite(zmin[i]) else np.nan
            if not np.isfinite(zi):
                continue
            rp = max(2.0, focal_px * glow_window_m / zi)
            y0, y1 = max(0, int(cy[i] - rp)), min(lab.shape[0], int(cy[i] + rp) + 2)
            x0, x1 = max(0, int(cx[i] - rp)), min(lab.shape[1], int(cx[i] + rp) + 2)
            m = ((yy[y0:y1, x0:x1] - cy[i]) ** 2 + (xx[y0:y1, x0:x1] - cx[i]) ** 2 <= rp * rp) & free[y0:y1, x0:x1]
            g[i] = float(ylum[y0:y1, x0:x1][m].sum()) * (zi / focal_px) ** 2
        ok = g > 0
        if ok.any():
            ref = float(np.median(g[ok]))
            glow_scale = np.where(ok, (np.maximum(g, 1e-30) / ref) ** float(glow_exponent), 1.0)
    r = np.sqrt(area / math.pi)
    footprint = (math.pi * r * r + 4.0 * r + 1.0) if pixel_dilation else area
    surface = np.maximum(counts - footprint, 0.0)
    flux = (radiance * area + surface_level * surface) * glow_scale
    # colour: light in a ring around the region over the local background
    grown = ndimage.grey_dilation(lab, footprint=np.ones((2 * ring_px + 1,) * 2, bool))
    ring = (lab == 0) & (grown > 0)
    outer = ndimage.grey_dilation(grown, footprint=np.ones((2 * ring_px + 3,) * 2, bool))
    back = np.where((grown == 0) & (outer > 0), outer, 0)
    ring_lab = np.where(ring, grown, 0)
    ring_n = np.maximum(np.asarray(ndimage.sum(ones, ring_lab, idx), np.float64), 1.0)
    back_n = np.asarray(ndimage.sum(ones, back, idx), np.float64)
    excess = np.zeros((n, 3))
    for c in range(3):
        bm = np.asarray(ndimage.sum(img[..., c], back, idx), np.float64) / np.maximum(back_n, 1.0)
        excess[:, c] = np.maximum(np.asarray(ndimage.sum(img[..., c], ring_lab, idx)) / ring_n - bm, 0.0)
    out = []
    for i in range(n):
        if counts[i] < min_pixels:
            continue
        c = excess[i]
        lc = float(_luma(c))
        col = c / lc if lc > 1e-6 else np.ones(3)
        out.append(LampEstimate(label=i + 1, x=float(cx[i]), y=float(cy[i]), pixels=int(counts[i]),
                                radius_px=float(r[i]), area_px=float(area[i]),
                                radiance=float(radiance * glow_scale[i]),
                                flux=float(flux[i]), color=tuple(float(v) for v in col), glow=lc))
    return out


def recover_energy(image, *, return_estimates: bool = False, **options):
    """HDR image with every clipped region carrying its recovered flux (module doc).

    Parameters
    ----------
    image : (M, N, 3) float
        Linear RGB with clipped highlights.
    return_estimates : bool
        Also return the list of :class:`LampEstimate`.
    **options
        Passed to :func:`estimate_energy`.

    Returns
    -------
    hdr : (M, N, 3) float32
    estimates : list of LampEstimate (with ``return_estimates``)

    Examples
    --------
    >>> img = np.full((20, 20, 3), 0.01, np.float32)
    >>> img[8:11, 8:11] = 1.0
    >>> hdr, est = recover_energy(img, key_ratio=1000.0, return_estimates=True)
    >>> len(est), round(float(hdr[..., 1].sum() - 0.01 * 391) / est[0].flux, 3)
    (1, 1.0)
    """
    img = as_image(image, "image")
    clip_level = float(options.get("clip_level", 1.0))
    labels = region_labels(img, clip_level=clip_level)
    est = estimate_energy(img, labels=labels, **options)
    hdr = np.array(img, dtype=np.float32, copy=True)
    lab = labels[1]
    for e in est:
        m = lab == e.label
        per = e.flux / float(m.sum())
        val = (per * np.asarray(e.color, np.float64)).astype(np.float32)
        hdr[m] = np.maximum(hdr[m], val[None, :])
    if not np.isfinite(hdr).all():
        raise StereofxError("energy recovery produced non-finite values")
    return (hdr, est) if return_estimates else hdr
