"""Gaussian fill: the thesis' baseline of Fig. 4.13 (normalised Gaussian convolution).

Normalised convolution (Knutsson & Westin 1993, "Normalized and differential
convolution", CVPR): ``d'(p) = (G_σ ⋆ (v·d))(p) / (G_σ ⋆ v)(p)`` with ``v`` the validity
mask. It fills holes and blurs everything, edges included — the behaviour the thesis
shows to motivate edge-aware refinement.
"""

from __future__ import annotations

import numpy as np

from ..validation import positive
from ._common import finish, inputs

__all__ = ["normalized_gaussian", "refine_gaussian"]


def normalized_gaussian(disparity, *, sigma: float) -> np.ndarray:
    """One pass of normalised Gaussian convolution; NaN where no valid pixel is within reach.

    "Within reach" means a total normalised weight below 1e-6 (about 5σ away).
    """
    import cv2

    d, _ = inputs(disparity, None, need_image=False)
    sigma = positive(sigma, "sigma")
    v = np.isfinite(d).astype(np.float32)
    x = np.where(v > 0, d, 0.0).astype(np.float32)
    k = int(min(2 * np.ceil(4 * sigma) + 1, 2 * max(d.shape) + 1))
    num = cv2.GaussianBlur(x, (k, k), sigma, borderType=cv2.BORDER_REPLICATE)
    den = cv2.GaussianBlur(v, (k, k), sigma, borderType=cv2.BORDER_REPLICATE)
    out = np.full(d.shape, np.nan, np.float32)
    ok = den > 1e-6
    out[ok] = num[ok] / den[ok]
    return out


def refine_gaussian(disparity, image=None, *, sigma: float | None = None) -> np.ndarray:
    """Normalised Gaussian fill (thesis Fig. 4.13 baseline).

    Parameters
    ----------
    disparity : array_like, (M, N)
        Disparity in pixels, NaN missing.
    image : ignored
        Accepted for the common signature (the filter is not guided).
    sigma : float, optional
        Standard deviation in pixels; default ``Ncols / 100`` (at least 1). Holes wider
        than the kernel's reach are filled by repeating with σ doubled, only there.

    Returns
    -------
    ndarray, float32 (M, N), dense. All-NaN input gives zeros (infinitely far).
    """
    d, _ = inputs(disparity, image, need_image=False)
    if not np.isfinite(d).any():
        return np.zeros_like(d)
    s = max(1.0, d.shape[1] / 100.0) if sigma is None else positive(sigma, "sigma")
    out = normalized_gaussian(d, sigma=s)
    while not np.isfinite(out).all() and s < 4 * max(d.shape):
        s *= 2
        wider = normalized_gaussian(d, sigma=s)
        hole = ~np.isfinite(out)
        out[hole] = wider[hole]
    return finish(out)
