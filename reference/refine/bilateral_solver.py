"""The fast bilateral solver (Barron & Poole 2016, "The fast bilateral solver", ECCV).

Minimises ``λ/2 Σ_ij Ŵ_ij (x_i − x_j)² + Σ_i c_i (x_i − t_i)²`` with ``Ŵ`` a bistochastised
bilateral affinity, solved in bilateral space: pixels are *splatted* onto the vertices of
a simplified bilateral grid over ``(x/σ_xy, y/σ_xy, Y/σ_l, U/σ_uv, V/σ_uv)`` (each pixel to
its one nearest vertex, rounding), the problem becomes the small SPD system
``(λ(D_m − D_n B̄ D_n) + diag(S c)) y = S(c·t)`` over the occupied vertices (``B̄`` the
[1 2 1] blur along each of the five grid axes, ``D_n``, ``D_m`` from Sinkhorn-style
bistochastisation), solved by Jacobi-preconditioned CG, and *sliced* back to pixels.
OpenCV's pip build lacks ``ximgproc.createFastBilateralSolverFilter``, so this is our own
implementation after the paper; its defaults (σ_xy = 8, σ_l = σ_uv = 4 on 0–255 YUV,
λ = 128, 10 bistochastisation steps, 25 CG steps) follow the paper's stereo experiments.

Here the target ``t`` is the disparity with missing pixels replaced by the scanline
fill, and the confidence ``c`` is 1 on valid pixels (times ``confidence=`` if given) and
1e-3 on missing ones, so holes are mostly filled by the bilateral smoothness.
"""

from __future__ import annotations

import numpy as np

from ..validation import as_mask, positive
from ._common import finish, guide_of, inputs, int_option
from .scanline import scanline_fill

__all__ = ["BilateralGrid", "bilateral_solve", "refine_bilateral_solver"]


class BilateralGrid:
    """Simplified bilateral grid of an image: splat/slice matrices and the blur over occupied vertices."""

    def __init__(self, guide, *, sigma_spatial: float = 8.0, sigma_luma: float = 4.0, sigma_chroma: float = 4.0):
        import scipy.sparse as sp

        g = np.asarray(guide, np.float64) * 255.0  # encoded RGB on 0–255
        r, gg, b = g[..., 0], g[..., 1], g[..., 2]
        yl = 0.299 * r + 0.587 * gg + 0.114 * b
        u = -0.168736 * r - 0.331264 * gg + 0.5 * b + 128
        v = 0.5 * r - 0.418688 * gg - 0.081312 * b + 128
        m, n = yl.shape
        yy, xx = np.mgrid[:m, :n]
        coords = np.stack([xx / sigma_spatial, yy / sigma_spatial, yl / sigma_luma, u / sigma_chroma,
                           v / sigma_chroma], axis=-1).reshape(-1, 5)
        coords = np.rint(coords).astype(np.int64)
        coords -= coords.min(axis=0)
        span = coords.max(axis=0) + 3  # room for ±1 neighbours without collisions
        mult = np.cumprod(np.concatenate([[1], span[:-1]])).astype(np.int64)
        keys = coords @ mult
        ukeys, inverse = np.unique(keys, return_inverse=True)
        self.npixels, self.nvertices, self.dim = m * n, len(ukeys), 5
        self.shape = (m, n)
        self.S = sp.csr_matrix((np.ones(m * n), (inverse.ravel(), np.arange(m * n))),
                               shape=(self.nvertices, m * n))
        self._blurs = []
        vcoords_keys = ukeys
        for d in range(5):
            nb = sp.csr_matrix((self.nvertices, self.nvertices))
            for off in (-1, 1):
                nkeys = vcoords_keys + off * mult[d]
                pos = np.searchsorted(ukeys, nkeys)
                pos = np.minimum(pos, len(ukeys) - 1)
                hit = ukeys[pos] == nkeys
                src = np.flatnonzero(hit)
                nb = nb + sp.csr_matrix((np.ones(len(src)), (src, pos[hit])), shape=nb.shape)
            self._blurs.append(nb)
        self.B = sum(self._blurs[1:], self._blurs[0]) + sp.identity(self.nvertices, format="csr") * (2 * self.dim)

    def splat(self, x):
        return self.S @ np.asarray(x, np.float64).ravel()

    def slice(self, y):
        return (self.S.T @ y).reshape(self.shape)

    def blur(self, y):
        return self.B @ y


def _bistochastize(grid: BilateralGrid, iterations: int = 10):
    m = grid.splat(np.ones(grid.npixels))
    nvec = np.ones(grid.nvertices)
    for _ in range(iterations):
        nvec = np.sqrt(nvec * m / np.maximum(grid.blur(nvec), 1e-12))
    m = nvec * grid.blur(nvec)
    return nvec, m


def bilateral_solve(target, confidence, guide, *, lam: float = 128.0, sigma_spatial: float = 8.0,
                    sigma_luma: float = 4.0, sigma_chroma: float = 4.0, cg_iterations: int = 25,
                    cg_tol: float = 1e-5) -> np.ndarray:
    """Barron & Poole's solver for one channel; ``target``/``confidence`` (M, N), guide (M, N, 3) in [0, 1]."""
    import scipy.sparse as sp
    import scipy.sparse.linalg as sla

    grid = BilateralGrid(guide, sigma_spatial=sigma_spatial, sigma_luma=sigma_luma, sigma_chroma=sigma_chroma)
    nvec, mvec = _bistochastize(grid)
    Dn = sp.diags(nvec)
    A_smooth = sp.diags(mvec) - Dn @ grid.B @ Dn
    c_splat = grid.splat(confidence)
    A = lam * A_smooth + sp.diags(c_splat)
    b = grid.splat(np.asarray(confidence, np.float64) * target)
    pre = sp.diags(1.0 / np.maximum(A.diagonal(), 1e-5))
    y0 = b / np.maximum(c_splat, 1e-12)
    y, _ = sla.cg(A.tocsr(), b, x0=y0, rtol=cg_tol, maxiter=int(cg_iterations), M=pre)
    return grid.slice(y).astype(np.float32)


def refine_bilateral_solver(disparity, image, *, lam: float = 128.0, sigma_spatial: float = 8.0,
                            sigma_luma: float = 4.0, sigma_chroma: float = 4.0, cg_iterations: int = 25,
                            confidence=None) -> np.ndarray:
    """Fast-bilateral-solver refinement (Barron & Poole 2016).

    Parameters
    ----------
    disparity : array_like, (M, N)
        Disparity in pixels, NaN missing.
    image : array_like, (M, N, 3)
        Base image (guide: sRGB encoding → YUV on 0–255).
    lam : float
        Smoothness weight λ.
    sigma_spatial, sigma_luma, sigma_chroma : float
        Grid cell sizes (pixels; 0–255 luma/chroma units).
    cg_iterations : int
        Conjugate-gradient steps in bilateral space.
    confidence : array_like, (M, N), optional
        Per-pixel confidence in ``[0, 1]`` (multiplies the validity).

    Returns
    -------
    ndarray, float32 (M, N), dense.
    """
    d, img = inputs(disparity, image)
    lam = positive(lam, "lam")
    for name, val in (("sigma_spatial", sigma_spatial), ("sigma_luma", sigma_luma), ("sigma_chroma", sigma_chroma)):
        positive(val, name)
    cg_iterations = int_option(cg_iterations, "cg_iterations", low=1)
    if not np.isfinite(d).any():
        return np.zeros_like(d)
    c = np.isfinite(d).astype(np.float64)
    if confidence is not None:
        c *= as_mask(confidence, "confidence", shape=d.shape)
    fill = scanline_fill(np.where(c > 0, d, np.nan))
    target = np.where(c > 0, d, fill).astype(np.float64)
    c = np.maximum(c, 1e-3)
    out = bilateral_solve(target, c, guide_of(img), lam=lam, sigma_spatial=sigma_spatial, sigma_luma=sigma_luma,
                          sigma_chroma=sigma_chroma, cg_iterations=cg_iterations)
    return finish(out)
