"""Guided-filter refinement (He, Sun & Tang 2013, "Guided image filtering", PAMI 35(6)).

The colour guided filter: in every ``(2r+1)²`` window ``ω_k`` the output is an affine
function of the guide, ``q_i = a_kᵀ I_i + b_k``, with ``a_k = (Σ_k + εU)⁻¹ cov_k(I, p)``,
``b_k = p̄_k − a_kᵀ µ_k``; ``q_i`` averages the coefficients of the windows covering ``i``
(the paper's eq. 19–21, implemented with box filters, O(N) in the window size).

The guided filter has no notion of missing input, so holes are first filled with the
scanline background fill (:mod:`reference.refine.scanline`) and the filled map is
filtered. Peer in the benchmark: ``cv2.ximgproc.guidedFilter``.
"""

from __future__ import annotations

import numpy as np

from ..validation import positive
from ._common import finish, guide_of, inputs, int_option
from .scanline import scanline_fill

__all__ = ["guided_filter", "refine_guided"]


def guided_filter(guide, p, *, radius: int, eps: float) -> np.ndarray:
    """Colour guided filter of ``p`` (M, N) by ``guide`` (M, N, 3); returns float32 (M, N)."""
    import cv2

    I = np.ascontiguousarray(guide, dtype=np.float32)
    p = np.ascontiguousarray(p, dtype=np.float32)
    k = (2 * radius + 1, 2 * radius + 1)

    def box(x):
        return cv2.boxFilter(x, -1, k, normalize=True, borderType=cv2.BORDER_REFLECT)

    mu = box(I)
    mp = box(p)
    cov_ip = box(I * p[..., None]) - mu * mp[..., None]
    s = np.empty(I.shape[:2] + (3, 3), np.float32)
    for i in range(3):
        for j in range(i, 3):
            v = box(I[..., i] * I[..., j]) - mu[..., i] * mu[..., j]
            s[..., i, j] = v
            s[..., j, i] = v
    s += eps * np.eye(3, dtype=np.float32)
    a = np.empty_like(cov_ip)
    for y0 in range(0, a.shape[0], 256):  # float64 solve in row blocks: no (M, N, 3, 3) float64 copy at 12 MP
        y1 = y0 + 256
        a[y0:y1] = np.linalg.solve(s[y0:y1].astype(np.float64),
                                   cov_ip[y0:y1, ..., None].astype(np.float64))[..., 0].astype(np.float32)
    b = mp - (a * mu).sum(axis=2)
    return ((box(a) * I).sum(axis=2) + box(b)).astype(np.float32)


def refine_guided(disparity, image, *, radius: int | None = None, eps: float = 1e-3) -> np.ndarray:
    """Guided-filter refinement of a scanline-filled disparity map.

    Parameters
    ----------
    disparity : array_like, (M, N)
        Disparity in pixels, NaN missing.
    image : array_like, (M, N, 3)
        Base image, linear RGB (guide: its sRGB encoding in ``[0, 1]``).
    radius : int, optional
        Window half-width; default ``max(2, Ncols/60)``.
    eps : float
        Regulariser ε on the guide's ``[0, 1]`` scale (He et al. use 1e-3 to 1e-2).

    Returns
    -------
    ndarray, float32 (M, N), dense, clipped to the range of the valid input disparities.
    """
    d, img = inputs(disparity, image)
    r = max(2, int(round(d.shape[1] / 60))) if radius is None else int_option(radius, "radius", low=1)
    eps = positive(eps, "eps")
    if not np.isfinite(d).any():
        return np.zeros_like(d)
    filled = scanline_fill(d)
    # The local affine model can overshoot at edges; keep the result within the observed range.
    out = np.clip(guided_filter(guide_of(img), filled, radius=r, eps=eps), np.nanmin(d), np.nanmax(d))
    return finish(out)
