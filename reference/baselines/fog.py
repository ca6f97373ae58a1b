"""Depth-free fog baselines (SPEC §7, thesis §4.5): what Photoshop tutorials do without depth.

* ``uniform`` — one haze layer of colour ``air`` over the whole photo at opacity
  ``amount``: ``L = (1 − a)·I + a·C_air``.
* ``gradient`` — the same layer behind a vertical gradient mask (the tutorials' "fill
  with white, add a black-to-white gradient layer mask"): the opacity runs linearly
  from ``top`` at row fraction ``start`` to ``bottom`` at row fraction ``end`` (constant
  outside), since in a landscape what is higher in the frame is usually farther.

Both mix in linear light by default; ``gamma_space=True`` mixes sRGB-encoded values, as
an image editor's "Normal" layer blending does. They take no depth by design.
"""

from __future__ import annotations

import numpy as np

from ..errors import StereofxError
from ..validation import as_image, in_range

__all__ = ["uniform", "gradient", "BASELINES", "baseline"]


def _air(air) -> np.ndarray:
    a = np.asarray(air, dtype=np.float32).ravel()
    if a.size == 1:
        a = np.repeat(a, 3)
    if a.size != 3 or not np.isfinite(a).all() or (a < 0).any():
        raise StereofxError(f"air must be three finite linear RGB values ≥ 0, got {air!r}")
    return a


def _blend(image, opacity, air, gamma_space: bool) -> np.ndarray:
    img = as_image(image, "image")
    c = _air(air)
    if gamma_space:
        from ..color import linear_to_srgb, srgb_to_linear

        enc = linear_to_srgb(img)
        ca = linear_to_srgb(c)
        return srgb_to_linear(enc + opacity * (ca - enc)).astype(np.float32)
    return (img + opacity * (c - img)).astype(np.float32)


def uniform(image, *, amount: float = 0.5, air=(0.8, 0.8, 0.8), gamma_space: bool = False) -> np.ndarray:
    """Uniform haze: ``(1 − amount)·I + amount·C_air`` everywhere.

    Parameters
    ----------
    image : (M, N, 3) linear RGB
    amount : float in [0, 1]
        Layer opacity.
    air : (3,) linear RGB
    gamma_space : bool
        Blend sRGB-encoded values (an image editor's default).

    Returns
    -------
    (M, N, 3) float32 linear RGB.
    """
    a = in_range(amount, "amount", 0.0, 1.0)
    return _blend(image, np.float32(a), air, gamma_space)


def gradient(image, *, top: float = 0.8, bottom: float = 0.0, start: float = 0.0, end: float = 1.0,
             air=(0.8, 0.8, 0.8), gamma_space: bool = False) -> np.ndarray:
    """Vertical-gradient haze: opacity ``top`` at row fraction ``start`` → ``bottom`` at ``end``.

    Parameters
    ----------
    image : (M, N, 3) linear RGB
    top, bottom : float in [0, 1]
        Layer opacity at the gradient's upper and lower ends.
    start, end : float in [0, 1], start < end
        Where the gradient begins and ends, as fractions of the image height (0 = top
        row, 1 = bottom row); constant outside.
    air : (3,) linear RGB
    gamma_space : bool

    Returns
    -------
    (M, N, 3) float32 linear RGB.
    """
    t = in_range(top, "top", 0.0, 1.0)
    b = in_range(bottom, "bottom", 0.0, 1.0)
    s = in_range(start, "start", 0.0, 1.0)
    e = in_range(end, "end", 0.0, 1.0)
    if not s < e:
        raise StereofxError(f"gradient start must be above its end (start < end), got start={s:g}, end={e:g}")
    img = as_image(image, "image")
    h = img.shape[0]
    rows = (np.arange(h, dtype=np.float64) + 0.5) / h
    frac = np.clip((rows - s) / (e - s), 0.0, 1.0)
    opacity = (t + (b - t) * frac).astype(np.float32)[:, None, None]
    return _blend(img, opacity, air, gamma_space)


#: name → baseline function ``f(image, **options)``.
BASELINES = {"uniform": uniform, "gradient": gradient}
#: the options each baseline takes (``--set KEY=VALUE``); a test checks them against the functions
OPTIONS = {"uniform": ("amount", "air", "gamma_space"),
           "gradient": ("top", "bottom", "start", "end", "air", "gamma_space")}


def baseline(image, *, method: str, **options) -> np.ndarray:
    """Run the depth-free fog baseline named ``method`` (one of :data:`BASELINES`)."""
    if method not in BASELINES:
        raise StereofxError(f"unknown fog baseline {method!r}; choose from {', '.join(BASELINES)}")
    func = BASELINES[method]
    valid = OPTIONS[method]
    unknown = sorted(set(options) - set(valid))
    if unknown:
        raise StereofxError(f"fog baseline {method!r} has no option(s) {unknown}; valid: {', '.join(valid)}")
    return func(image, **options)
