"""Depth-free star effects (SPEC §7, thesis §6.6, Fig. 6.11): what the study compared against.

- ``"uniform"`` — the Photoshop tutorials (thesis refs. [79, 132]): one star of the same
  size on *every* clipped region (no shape filter, so sparkles on water and windows get
  one too), monochromatic (white): the clipped pixels carry no colour and the tutorials
  do not recover it.
- ``"random"`` — the thesis' "random-sized star effect": the depth-aware method's
  registration and colours but star sizes drawn at random (seeded) instead of from depth.

Both render with :func:`reference.star.render_stars`, so only the size (and, for
``uniform``, the choice of regions and colour) differs from the depth-aware effect.
"""

from __future__ import annotations

import numpy as np

from ..errors import StereofxError
from ..star import DEFAULTS as _STAR
from ..star import TEXTURE_SIZE
from ..validation import as_image, positive

__all__ = ["BASELINES", "baseline", "uniform", "random_sized"]


def uniform(image, *, texture=_STAR["texture"], size_px: float | None = None, color=(1.0, 1.0, 1.0), seed: int = 0,
            variations: int = _STAR["variations"], tone: str = _STAR["tone"], texture_size: int = TEXTURE_SIZE,
            return_highlights: bool = False):
    """Equal stars on every clipped region (the tutorials' uniform-sized star effect).

    Parameters
    ----------
    image : (M, N, 3) float
        Linear RGB, clipped pixels exactly 1.
    texture : str, Path or array
        As for :func:`reference.star.get_texture`.
    size_px : float, optional
        Star edge length; default 8 % of the image width.
    color : RGB triple
        Linear colour of every star (white: the tutorials' monochrome stars).
    seed, variations, tone, texture_size
        As for :func:`reference.star.star`.
    """
    from ..highlights import find_highlights
    from ..star import get_texture, render_stars, tone_map, with_luminance

    img = as_image(image)
    n = 0.08 * img.shape[1] if size_px is None else positive(size_px, "size_px")
    hs = find_highlights(img, shape_filter=False)
    hs = with_luminance(hs, [n] * len(hs), color=color)
    out = render_stars(img, hs, get_texture(texture, size=texture_size), variations=variations,
                       rng=np.random.default_rng(seed))
    out = tone_map(out, tone)
    return (out, hs) if return_highlights else out


def random_sized(image, *, texture=_STAR["texture"], size_range_px=None, seed: int = 0,
                 variations: int = _STAR["variations"], tone: str = _STAR["tone"], texture_size: int = TEXTURE_SIZE,
                 return_highlights: bool = False, **find_options):
    """Stars of random size on the registered highlights (Fig. 6.11, "random-sized").

    Parameters
    ----------
    size_range_px : (float, float), optional
        Edge lengths drawn uniformly (seeded); default 2–12 % of the image width.
    **find_options
        Passed to :func:`reference.highlights.find_highlights`.

    Other parameters as for :func:`uniform`; stars keep the recovered highlight colours.
    """
    from ..highlights import find_highlights
    from ..star import get_texture, render_stars, tone_map, with_luminance

    img = as_image(image)
    w = img.shape[1]
    lo, hi = (0.02 * w, 0.12 * w) if size_range_px is None else (float(v) for v in size_range_px)
    if not (0 < lo <= hi):
        raise StereofxError(f"size_range_px must be (low, high) with 0 < low ≤ high, got {size_range_px!r}")
    rng = np.random.default_rng(seed)
    hs = find_highlights(img, **find_options)
    hs = with_luminance(hs, rng.uniform(lo, hi, len(hs)))
    out = render_stars(img, hs, get_texture(texture, size=texture_size), variations=variations, rng=rng)
    out = tone_map(out, tone)
    return (out, hs) if return_highlights else out


#: name → baseline function ``f(image, **options)``.
BASELINES: dict = {"uniform": uniform, "random": random_sized}


def baseline(image, *, method: str = "uniform", **options):
    """Run the depth-free star baseline named ``method`` (see :data:`BASELINES`)."""
    if method not in BASELINES:
        raise StereofxError(f"unknown star baseline {method!r}; valid: {', '.join(sorted(BASELINES))}")
    return BASELINES[method](image, **options)
