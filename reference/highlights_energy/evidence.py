"""Is a clipped region a lamp? The checks that keep recovery and stars off lit surfaces: a bright
exposure, non-planar or unmatched depth, regions too small, sources too large for a lamp, spots on
a lit ring, shapes no lamp has."""

from __future__ import annotations

import math

import numpy as np

from ..validation import as_image, positive

from .energy import (DEFAULT_BOUND_ABOVE_PX, DEFAULT_CONTINUE_TOL, NONE, SOURCE, SURFACE, _luma, image_key,
                     region_labels, source_layers)


#: under one light the brightest diffuse surface (albedo ~0.9) is ~5-10 times the scene's log-average
#: (mean albedos ~0.1-0.2): an image whose key is above ``clip / DEFAULT_SURFACE_SPAN`` (an exposure
#: for a lit scene: daylight, indoor) can clip on surfaces alone; a darker key means an exposure set
#: for a dark scene, whose clipped pixels see sources (or the surfaces right next to them)
DEFAULT_SURFACE_SPAN = 10.0


#: :func:`supported_sources` (the default recovery): smallest clipped region that can hold a source of radius
#: ≥ 1 px (``π + 4 + 1``), and the largest source radius (m; the synthetic street lamps go to 0.25 m)
DEFAULT_MIN_LAMP_PX = 8


DEFAULT_MAX_SOURCE_RADIUS_M = 0.25


#: the default recovery trusts a depth map for the per-pixel source test only where at least this share
#: of the unclipped pixels around the clipped regions is planar (:func:`planar_share`; dev night streets,
#: seeds 10 and 12: exact depth 0.91-0.93, the default matcher's depth 0.18-0.27)
DEFAULT_MIN_PLANAR_SHARE = 0.6


#: a clipped region under ``DEFAULT_MIN_LAMP_PX`` pixels is a (sub-pixel) lamp only where the one-pixel ring around
#: it stays below this share of the clip level (:func:`dark_surround`): a lit surface just above the clip level has
#: neighbours near the clip. A visual constant (dev night streets, seeds 10 and 12), not fitted on scored scenes
DEFAULT_SPOT_SURROUND = 0.25


def explained_by_surfaces(image, *, clip_level: float = 1.0, surface_span: float = DEFAULT_SURFACE_SPAN) -> bool:
    """True when the image's clipping needs no light source: its key (log-average luminance of the
    unclipped pixels) is at least ``clip_level / surface_span``.

    Under one illuminant the brightest diffuse surface (albedo ~0.9) is about 5–10 times the
    log-average of a scene (mean albedos ~0.1–0.2), so in an image exposed that brightly (daylight,
    indoor: keys 0.1–0.5 of the clip level) a clipped pixel may well be white paper, sky or a
    sunlit wall whose true radiance is just above the clip level; when the clip level is more
    than ``surface_span`` keys above the scene (night: the synthetic night streets have keys
    ≈ 0.05) the exposure was set for a dark scene and its clipped pixels see light sources or
    the surfaces right next to them.
    """
    return image_key(image, clip_level=clip_level) * positive(surface_span, "surface_span") >= clip_level


def planar_share(image, depth, *, clip_level: float = 1.0, ring_px: int = 4,
                 continue_tol: float = DEFAULT_CONTINUE_TOL, valid=None) -> float:
    """Share of the unclipped pixels within ``ring_px`` of a clipped region whose inverse depth is
    planar along both image axes (second difference within ``continue_tol``, relative): how far the
    depth around the highlights can carry :func:`source_layers`' planar-continuation test. Exact
    depth of a scene of planes and smooth objects is planar almost everywhere off its edges; a
    matched depth map is noisy at that scale. 1.0 when nothing is clipped.

    A pixel counts only when it and its four neighbours carry depth: NaN (unknown) and pixels outside
    ``valid`` (an ``(M, N)`` bool mask, e.g. where the matcher found a disparity before the holes were
    filled: a filled hole is smooth by construction, no evidence) count as not planar."""
    import cv2

    n, lab = region_labels(image, clip_level=clip_level)
    if n == 0:
        return 1.0
    z = np.asarray(depth, np.float64)
    inv = np.where(np.isfinite(z) & (z > 0), 1.0 / np.where(z > 0, z, 1.0), 0.0)
    clipped = (lab > 0).astype(np.uint8)
    near = cv2.dilate(clipped, np.ones((2 * ring_px + 1,) * 2, np.uint8)) > 0
    near &= cv2.dilate(clipped, np.ones((3, 3), np.uint8)) == 0
    p = np.pad(inv, 1, mode="edge")
    tol = continue_tol * np.maximum(inv, 1e-12)
    flat_x = np.abs(p[1:-1, 2:] - 2.0 * inv + p[1:-1, :-2]) <= tol
    flat_y = np.abs(p[2:, 1:-1] - 2.0 * inv + p[:-2, 1:-1]) <= tol
    known = ~np.isnan(z)
    if valid is not None:
        known &= np.asarray(valid, bool)
    known = cv2.erode(known.astype(np.uint8), np.array([[0, 1, 0], [1, 1, 1], [0, 1, 0]], np.uint8),
                      borderType=cv2.BORDER_REPLICATE) > 0
    flat_x &= known
    if not near.any():
        return 1.0
    return float((flat_x & flat_y)[near].mean())


def supported_sources(kinds, labels, depth, *, focal_px: float, min_lamp_px: int = DEFAULT_MIN_LAMP_PX,
                      max_source_radius_m: float = DEFAULT_MAX_SOURCE_RADIUS_M) -> np.ndarray:
    """:func:`source_layers` classes kept only where the 8-bit image and the depth support a lamp.

    A wrong source costs far more than a missed one (it puts ``key_ratio · K`` — thousands of clip
    levels — where the scene has a surface barely above the clip), so:

    * a clipped region of fewer than ``min_lamp_px`` pixels keeps its clipped value (class
      :data:`NONE`): a source of radius ≥ 1 px at ``L ≫ 1`` clips every pixel it touches, ``π + 4 + 1
      ≈ 8`` of them; smaller regions are sub-pixel sources or, far more often, lit surface just above
      the clip level (on the dev night streets, seeds 10 and 12: ~250 clipped regions of ≤ 9 px,
      none a lamp of ``lights.json``);
    * a region's source pixels are at most those of a disc of ``max_source_radius_m`` at the
      region's nearest depth, dilated by a pixel (``πr² + 4r + 1``, ``r = f·R/z``), the most central
      ones; the rest become lit surface. Matched depth is noisy on a clipped (textureless) region and
      makes the per-pixel test call large lit patches sources; the physical size of a lamp does not
      depend on that noise (and an infinite depth allows no source at all).

    Returns
    -------
    (M, N) uint8, a new array.
    """
    from scipy import ndimage

    n, lab = labels
    out = np.array(kinds, np.uint8, copy=True)
    if n == 0:
        return out
    min_lamp_px = int(min_lamp_px)
    f = positive(focal_px, "focal_px")
    rmax = positive(max_source_radius_m, "max_source_radius_m")
    z = np.asarray(depth, np.float64)
    z = np.where(np.isfinite(z) & (z > 0), z, np.inf)
    for k, sl in enumerate(ndimage.find_objects(lab, max_label=n), start=1):
        if sl is None:
            continue
        reg = lab[sl] == k
        sub = out[sl]
        if int(reg.sum()) < min_lamp_px:
            sub[reg] = NONE
            continue
        src = reg & (sub == SOURCE)
        ns = int(src.sum())
        if ns == 0:
            continue
        r = f * rmax / float(np.median(z[sl][reg]))  # median: one near outlier must not open the cap
        cap = int(math.floor(math.pi * r * r + 4.0 * r + 1.0)) if np.isfinite(r) else 0
        if ns > cap:
            ys, xs = np.nonzero(src)
            d2 = (ys - ys.mean()) ** 2 + (xs - xs.mean()) ** 2
            drop = np.argsort(d2, kind="stable")[cap:]
            sub[ys[drop], xs[drop]] = SURFACE
    return out


def dark_surround(image, labels, *, level: float = DEFAULT_SPOT_SURROUND, clip_level: float = 1.0) -> np.ndarray:
    """Boolean per label (index 0 False): the median luminance of the one-pixel ring around the region is below
    ``level · clip_level`` — a source standing out of its surroundings, not lit surface just above the clip."""
    import cv2
    from scipy import ndimage

    n, lab = labels
    out = np.zeros(n + 1, bool)
    if n == 0:
        return out
    ring_lab = cv2.dilate(lab.astype(np.float32), np.ones((3, 3), np.uint8)).astype(np.int32)
    ring = (lab == 0) & (ring_lab > 0)
    y = _luma(np.asarray(image, np.float32))
    med = np.asarray(ndimage.median(y[ring], ring_lab[ring], np.arange(1, n + 1)), np.float64) if ring.any() \
        else np.zeros(n)
    out[1:] = np.nan_to_num(med, nan=0.0) < float(level) * float(clip_level)
    return out


def lamp_sources(image, depth, *, focal_px: float, labels=None, clip_level: float = 1.0,
                 min_planar_share: float = DEFAULT_MIN_PLANAR_SHARE, min_lamp_px: int = DEFAULT_MIN_LAMP_PX,
                 max_source_radius_m: float = DEFAULT_MAX_SOURCE_RADIUS_M,
                 spot_surround: float = DEFAULT_SPOT_SURROUND):
    """Per-pixel :data:`SOURCE` / :data:`SURFACE` / :data:`NONE` classes for spreading lamp light (the physical star).

    Where the depth is planar around the clipped regions (:func:`planar_share`) the per-pixel test of
    :func:`source_layers`; where it is not (depth matched from the pair) the lamp-shaped regions
    (:func:`lamp_shaped`) are source candidates whole and the others keep the per-pixel test's sources
    only. Then :func:`supported_sources`' physical size cap (a ``max_source_radius_m`` lamp at the
    region's median depth, the most central pixels), and in a dark-keyed image regions under
    ``min_lamp_px`` pixels stay sources only when their surroundings are dark (:func:`dark_surround`: a
    sub-pixel lamp, not a lit spot; in a bright exposure they are glints and stay). Without trusted depth
    the rest of a region keeps its clipped value (:data:`NONE`). Dev night streets (seeds 10, 12, matched
    depth): flux Spearman 0.48 / −0.34 (ungated: 0.02 / −0.61), star PSNR 32.8 / 32.1 dB (31.5 / 30.8)."""
    img = as_image(image, "image")
    labels = region_labels(img, clip_level=clip_level) if labels is None else labels
    n, lab = labels
    trusted = planar_share(img, depth, clip_level=clip_level) >= min_planar_share
    if trusted:
        kinds = source_layers(img, depth, clip_level=clip_level, focal_px=focal_px, labels=labels)
    else:  # weak per-pixel evidence: lamp-shaped regions hold a source, in the rest the layers' sources
        kinds = source_layers(img, depth, clip_level=clip_level, focal_px=focal_px, labels=labels)
        kinds[kinds == SURFACE] = NONE
        kinds[lamp_shaped(lab, n, width=img.shape[1])[lab]] = SOURCE
    kinds = supported_sources(kinds, labels, depth, focal_px=focal_px, min_lamp_px=1,
                              max_source_radius_m=max_source_radius_m)
    if n:
        from scipy import ndimage

        counts = np.r_[0, np.asarray(ndimage.sum(np.ones(lab.shape), lab, np.arange(1, n + 1)), np.int64)]
        spot = (counts < int(min_lamp_px)) & ~dark_surround(img, labels, level=spot_surround, clip_level=clip_level)
        spot[0] = False
        if explained_by_surfaces(img, clip_level=clip_level):  # daylight: small clipped spots are glints
            spot[:] = False
        kinds[spot[lab]] = NONE
    if not trusted:
        kinds[kinds == SURFACE] = NONE
    return kinds


def lamp_shaped(labels, n: int, *, width: int, max_radius_frac: float = 0.03, max_aspect: float = 1.5,
                elongated_above_px: int = DEFAULT_BOUND_ABOVE_PX) -> np.ndarray:
    """Boolean per label (index 0 = background, False): regions that can be one lamp's image — the
    thesis' shape filter (5.27) without its lower size bound: bounding box ``< max_radius_frac``
    of the width across, and, above ``elongated_above_px`` pixels, an aspect ratio below ``max_aspect``."""
    from scipy import ndimage

    ok = np.zeros(n + 1, bool)
    for k, sl in enumerate(ndimage.find_objects(labels, max_label=n), start=1):
        if sl is None:
            continue
        hh, ww = sl[0].stop - sl[0].start, sl[1].stop - sl[1].start
        area = int((labels[sl] == k).sum())
        aspect = max(hh, ww) / max(1, min(hh, ww))
        ok[k] = max(hh, ww) / 2.0 < max_radius_frac * width and (area <= elongated_above_px or aspect < max_aspect)
    return ok
