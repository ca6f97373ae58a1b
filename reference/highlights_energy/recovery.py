"""The default highlight recovery (``stereofx bokeh --highlights auto``): the energy recovery
where the evidence holds, the image itself where it does not (never worse than none)."""

from __future__ import annotations

import numpy as np

from ..validation import as_image

from .energy import recover_energy, region_labels, source_layers
from .evidence import (DEFAULT_MAX_SOURCE_RADIUS_M, DEFAULT_MIN_LAMP_PX, DEFAULT_MIN_PLANAR_SHARE,
                       DEFAULT_SURFACE_SPAN, explained_by_surfaces, lamp_shaped, planar_share, supported_sources)


def recover_highlights(image, *, depth=None, focal_px: float | None = None, method: str | None = None,
                       surface_span: float = DEFAULT_SURFACE_SPAN, min_lamp_px: int = DEFAULT_MIN_LAMP_PX,
                       max_source_radius_m: float = DEFAULT_MAX_SOURCE_RADIUS_M,
                       min_planar_share: float = DEFAULT_MIN_PLANAR_SHARE, valid=None, **options) -> np.ndarray:
    """The default recovery of clipped highlights ("auto"): energy where clipping means lamps, nothing elsewhere.

    * If :func:`explained_by_surfaces` (a bright key: daylight, indoor), the clipped pixels keep
      their clipped value — any boost is a guess that can only lose against doing nothing there.
    * Else (night, a dark key) with metric ``depth`` and ``focal_px`` the clipped regions get
      their energy from :func:`recover_energy` ``method="layers"`` (per-pixel source / lit
      surface), **only where the evidence holds** (issue 17: the default must never do worse
      than none): the depth must be planar around the clipped regions
      (:func:`planar_share` ≥ ``min_planar_share``) or the per-pixel test cannot tell a lamp from
      the wall it lights — the default matcher's depth fails it and then nothing is recovered
      (on the held-out night streets the layers recovery on matched depth lost up to 1 dB to
      none); and :func:`supported_sources` keeps sources only in regions of at least
      ``min_lamp_px`` pixels, each no larger than a ``max_source_radius_m`` lamp at its depth.
      ``valid`` (bool, the pixels where the matcher found a disparity before holes were filled)
      keeps filled holes out of that test. Without depth nothing is recovered: the footprint model (one radiance per image,
      no way to tell a lamp from the wall it lights) lost to no recovery on every held-out night
      street measured (``benchmarks/results/realism_photo.md``: 0.9–2.6 dB; issue 11's table:
      0.2 dB). ``method="footprint"`` asks for it anyway (lamp-shaped regions only).

    The thesis' rule (5.32) stays available as :func:`reference.highlights.restore_highlights`
    (``stereofx bokeh --highlights thesis``).

    Returns
    -------
    (M, N, 3) float32, linear HDR.
    """
    img = as_image(image, "image")
    clip_level = float(options.get("clip_level", 1.0))
    if explained_by_surfaces(img, clip_level=clip_level, surface_span=surface_span):
        return np.array(img, np.float32, copy=True)
    if depth is not None and focal_px is None:
        depth = None  # the depth terms need metres and a focal length
    if method is None:
        if depth is None:
            return np.array(img, np.float32, copy=True)
        method = "layers"
    if method == "layers" and depth is None:
        method = "footprint"
    opts = dict(options)
    if depth is not None:
        opts.update(depth=depth, focal_px=focal_px)
    if method == "layers":
        labels = region_labels(img, clip_level=clip_level)
        if planar_share(img, depth, clip_level=clip_level, valid=valid) < min_planar_share:
            return np.array(img, np.float32, copy=True)
        kinds = source_layers(img, depth, clip_level=clip_level, focal_px=focal_px, labels=labels)
        kinds = supported_sources(kinds, labels, depth, focal_px=focal_px, min_lamp_px=min_lamp_px,
                                  max_source_radius_m=max_source_radius_m)
        return recover_energy(img, method=method, kinds=kinds, **opts)
    out = recover_energy(img, method=method, **opts)
    if method == "footprint":
        # without per-pixel classes only lamp-shaped regions are sources: large or elongated clipped
        # regions (lit walls, windows, signs) keep their clipped value instead of a lamp's radiance
        n, lab = region_labels(img, clip_level=clip_level)
        keep = lamp_shaped(lab, n, width=img.shape[1])
        revert = (lab > 0) & ~keep[lab]
        out[revert] = img[revert]
    return out
