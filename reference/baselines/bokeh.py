"""Depth-free bokeh (SPEC §7): blur everything except the matted main object, equally.

This stands for the Photoshop-tutorial version the thesis' study compared against:
duplicate the layer, apply one lens blur (same aperture shape) to the whole picture,
and mask the main object back in. No depth, no occlusion: the background gets one
blur size and the object's colours bleed into a halo around it.
"""

from __future__ import annotations

import numpy as np

from ..errors import StereofxError
from ..validation import as_image, as_mask, positive

__all__ = ["BASELINES", "baseline", "depth_free"]


def depth_free(image, *, alpha, coc_px: float, aperture="circle") -> np.ndarray:
    """``α·I + (1 − α)·(K_φ ⋆ I)``: one blur of diameter ``coc_px`` everywhere but the object.

    Parameters
    ----------
    image : (M, N, 3) float
        Linear RGB.
    alpha : (M, N) in [0, 1]
        Matte of the main object (kept sharp).
    coc_px : float ≥ 0
        Blur diameter in pixels (disc-equivalent, mean-transmission rule (5.36)).
    aperture : str or array
        Any spec of :func:`reference.aperture.get_aperture`.

    Returns
    -------
    (M, N, 3) float32, linear. Borders are normalised (no dark frame).
    """
    from scipy.signal import fftconvolve

    from .. import aperture as ap

    img = as_image(image, "image")
    a = as_mask(alpha, "alpha", shape=img.shape)
    phi = positive(coc_px, "coc_px", allow_zero=True)
    k = ap.scale_to_coc(ap.get_aperture(aperture, 192), phi).astype(np.float64)
    ones = np.ones(img.shape[:2])
    norm = fftconvolve(ones, k, mode="same")
    blur = np.stack([fftconvolve(img[..., c].astype(np.float64), k, mode="same") for c in range(3)], axis=-1)
    blur = np.maximum(blur / np.maximum(norm, 1e-12)[..., None], 0.0)
    out = a[..., None] * img + (1.0 - a[..., None]) * blur
    return out.astype(np.float32)


#: name → baseline function ``f(image, **options)``.
BASELINES: dict = {"depth-free": depth_free}


def baseline(image, *, method: str = "depth-free", **options) -> np.ndarray:
    """Run the depth-free bokeh baseline named ``method`` (see :data:`BASELINES`)."""
    if method not in BASELINES:
        raise StereofxError(f"unknown bokeh baseline {method!r}; valid: {', '.join(sorted(BASELINES))}")
    return BASELINES[method](image, **options)
