"""Weighted-least-squares refinement (Farbman, Fattal, Lischinski & Szeliski 2008,
"Edge-preserving decompositions for multi-scale tone and detail manipulation", SIGGRAPH).

``u = argmin Σ_p c_p (u_p − d_p)² + λ Σ_{p∼q} w_pq (u_p − u_q)²`` over 4-neighbours with
Farbman's edge weights ``w_pq = (|ℓ_p − ℓ_q|^α + ε)⁻¹``, ``ℓ`` the log luminance of the
guide, and data confidence ``c_p`` = 1 for valid disparities, 0 for missing ones
(optionally multiplied by a ``confidence`` map). With a right disparity map, pixels
failing the left–right consistency check (``|d_L(x) − d_R(x − d_L(x))| > 1``) get
confidence 0, as in the disparity post-filter of Min et al. 2014 (OpenCV's
``DisparityWLSFilter``, the peer in the benchmark, which solves the same energy
approximately with separable 1-D passes).

The sparse SPD system ``(C + λ L_w) u = C d`` (five-point stencil) is solved exactly by
sparse LU (SuperLU, symmetric minimum-degree ordering; conjugate gradients were 5–10× slower on these ill-conditioned
weights); a tiny data weight (1e-4) on missing pixels towards the scanline fill keeps
regions without any valid pixel well defined.
"""

from __future__ import annotations

import numpy as np

from ..validation import as_disparity, as_mask, positive
from ._common import finish, inputs
from .scanline import scanline_fill

__all__ = ["lr_consistency", "refine_wls", "wls_solve"]


def lr_consistency(disparity, disparity_right, *, threshold: float = 1.0) -> np.ndarray:
    """Boolean (M, N): left pixels whose right-view match agrees within ``threshold`` px."""
    dl = as_disparity(disparity)
    dr = as_disparity(disparity_right, "disparity_right", shape=dl.shape)
    m, n = dl.shape
    x = np.arange(n)[None, :] - np.nan_to_num(dl, nan=1e9)
    xi = np.rint(x).astype(np.int64)
    inside = (xi >= 0) & (xi < n) & np.isfinite(dl)
    rows = np.broadcast_to(np.arange(m)[:, None], dl.shape)
    other = np.full(dl.shape, np.nan, np.float32)
    other[inside] = dr[rows[inside], xi[inside]]
    with np.errstate(invalid="ignore"):
        return inside & (np.abs(dl - other) <= threshold)


#: Largest image solved in one piece: SuperLU's fill-in grows faster than the pixel count
#: (2.2 GB at 1 MP), so bigger images are solved in overlapping tiles of this size.
TILE_PIXELS = 2**19
_TILE, _OVERLAP = 512, 48


def wls_solve(target, confidence, guide_luma, *, lam: float, alpha: float, eps: float) -> np.ndarray:
    """Solve ``(C + λ L_w) u = C t``: exactly (sparse LU) up to :data:`TILE_PIXELS`, else in
    512×512 tiles with 48 px of overlap, blended with tent weights (the solution at a pixel
    depends on far pixels only through long runs of missing data, so the seams are
    invisible; memory stays bounded at 12 MP)."""
    m, n = target.shape
    if m * n <= TILE_PIXELS:
        return _wls_exact(target, confidence, guide_luma, lam=lam, alpha=alpha, eps=eps)
    acc = np.zeros((m, n), np.float32)
    wsum = np.zeros((m, n), np.float32)
    for y0 in range(0, m, _TILE):
        for x0 in range(0, n, _TILE):
            ya, yb = max(0, y0 - _OVERLAP), min(m, y0 + _TILE + _OVERLAP)
            xa, xb = max(0, x0 - _OVERLAP), min(n, x0 + _TILE + _OVERLAP)
            u = _wls_exact(target[ya:yb, xa:xb], confidence[ya:yb, xa:xb], guide_luma[ya:yb, xa:xb], lam=lam,
                           alpha=alpha, eps=eps)
            ty = np.minimum(np.arange(ya, yb) - ya + 1, yb - np.arange(ya, yb)).astype(np.float32)
            tx = np.minimum(np.arange(xa, xb) - xa + 1, xb - np.arange(xa, xb)).astype(np.float32)
            # weights ramp up over the overlap (≥ 1 everywhere, so a border covered once is kept as is)
            w = np.minimum(ty, _OVERLAP)[:, None] * np.minimum(tx, _OVERLAP)[None, :]
            acc[ya:yb, xa:xb] += w * u
            wsum[ya:yb, xa:xb] += w
    return acc / wsum


def _wls_exact(target, confidence, guide_luma, *, lam: float, alpha: float, eps: float) -> np.ndarray:
    """Solve ``(C + λ L_w) u = C t`` on the pixel grid exactly (sparse LU, SuperLU)."""
    import scipy.sparse as sp
    import scipy.sparse.linalg as sla

    m, n = target.shape
    ell = np.log(np.maximum(guide_luma.astype(np.float64), 1e-4))
    wx = lam / (np.abs(np.diff(ell, axis=1)) ** alpha + eps)  # (m, n-1)
    wy = lam / (np.abs(np.diff(ell, axis=0)) ** alpha + eps)  # (m-1, n)
    idx = np.arange(m * n).reshape(m, n)
    diag = confidence.astype(np.float64).copy()
    diag[:, :-1] += wx
    diag[:, 1:] += wx
    diag[:-1, :] += wy
    diag[1:, :] += wy
    rows = np.concatenate([idx[:, :-1].ravel(), idx[:-1, :].ravel()])
    cols = np.concatenate([idx[:, 1:].ravel(), idx[1:, :].ravel()])
    vals = -np.concatenate([wx.ravel(), wy.ravel()])
    A = sp.csr_matrix((np.concatenate([diag.ravel(), vals, vals]),
                       (np.concatenate([idx.ravel(), rows, cols]), np.concatenate([idx.ravel(), cols, rows]))),
                      shape=(m * n, m * n))
    b = (confidence * target).astype(np.float64).ravel()
    # SPD: symmetric minimum-degree ordering and diagonal pivots (1.5-1.7x faster than spsolve's
    # default COLAMD on these grids, same solution)
    lu = sla.splu(A.tocsc(), permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0, options=dict(SymmetricMode=True))
    u = lu.solve(b)
    del lu
    return u.reshape(m, n).astype(np.float32)


def refine_wls(disparity, image, *, lam: float = 0.1, exponent: float = 1.2, eps: float = 1e-4,
               disparity_right=None, confidence=None, lr_threshold: float = 1.0) -> np.ndarray:
    """WLS refinement (Farbman et al. 2008 energy, confidence-weighted data term).

    Parameters
    ----------
    disparity : array_like, (M, N)
        Disparity in pixels, NaN missing.
    image : array_like, (M, N, 3)
        Base image, linear RGB (weights from its log luminance).
    lam, exponent, eps : float
        Farbman's λ (smoothness; 0.1, at the low end of his 0.1–1 range so valid disparities
        dominate), α (gradient exponent, 1.2–2) and ε (1e-4).
    disparity_right : array_like, (M, N), optional
        Right-view disparity for the left–right check (confidence 0 where it fails).
    confidence : array_like, (M, N), optional
        Data weights in ``[0, 1]``.
    lr_threshold : float
        Left–right tolerance in pixels.

    Returns
    -------
    ndarray, float32 (M, N), dense.
    """
    from ..color import luminance

    d, img = inputs(disparity, image)
    lam, exponent, eps = positive(lam, "lam"), positive(exponent, "exponent"), positive(eps, "eps")
    if not np.isfinite(d).any():
        return np.zeros_like(d)
    c = np.isfinite(d).astype(np.float32)
    if confidence is not None:
        c *= as_mask(confidence, "confidence", shape=d.shape)
    if disparity_right is not None:
        c *= lr_consistency(d, disparity_right, threshold=lr_threshold)
    if not (c > 0).any():
        c = np.isfinite(d).astype(np.float32)
    fill = scanline_fill(np.where(c > 0, d, np.nan))
    target = np.where(c > 0, d, fill)
    c = np.maximum(c, 1e-4)
    return finish(wls_solve(target, c, luminance(img), lam=lam, alpha=exponent, eps=eps))
