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
    """Simplified bilateral grid of an image: splat/slice through each pixel's vertex index, and
    the blur over occupied vertices.

    Memory: the vertex keys are built in row blocks and each pixel keeps one int32 vertex index
    (splat = ``bincount``, slice = gather), so no full-resolution float64 coordinate arrays
    or pixel × vertex sparse matrix exist (2.8 GB at 12 MP before).
    """

    _BLOCK_ROWS = 256

    def __init__(self, guide, *, sigma_spatial: float = 8.0, sigma_luma: float = 4.0, sigma_chroma: float = 4.0):
        import scipy.sparse as sp

        guide = np.asarray(guide)
        m, n = guide.shape[:2]
        xs = np.rint(np.arange(n) / sigma_spatial).astype(np.int64)
        sig = (sigma_luma, sigma_chroma, sigma_chroma)
        yuv = np.empty((m, n, 3), np.int16)  # rounded Y, U, V grid coordinates (|v| < 2^15 for any σ ≥ 0.01)
        for y0 in range(0, m, self._BLOCK_ROWS):
            g = np.asarray(guide[y0:y0 + self._BLOCK_ROWS], np.float64) * 255.0  # encoded RGB on 0–255
            r, gg, b = g[..., 0], g[..., 1], g[..., 2]
            yl = 0.299 * r + 0.587 * gg + 0.114 * b
            u = -0.168736 * r - 0.331264 * gg + 0.5 * b + 128
            v = 0.5 * r - 0.418688 * gg - 0.081312 * b + 128
            for c, (val, sg) in enumerate(zip((yl, u, v), sig)):
                yuv[y0:y0 + len(g), :, c] = np.rint(val / sg)
        lo = yuv.reshape(-1, 3).min(axis=0).astype(np.int64)
        hi = yuv.reshape(-1, 3).max(axis=0).astype(np.int64)
        ys_max = int(np.rint((m - 1) / sigma_spatial))
        span = np.array([xs[-1], ys_max, *(hi - lo)], np.int64) + 3  # room for ±1 neighbours without collisions
        mult = np.cumprod(np.concatenate([[1], span[:-1]])).astype(np.int64)

        def block_keys(y0, y1):
            yy = np.rint(np.arange(y0, y1) / sigma_spatial).astype(np.int64)
            k = xs[None, :] * mult[0] + yy[:, None] * mult[1]
            for c in range(3):
                k = k + (yuv[y0:y1, :, c].astype(np.int64) - lo[c]) * mult[2 + c]
            return k.ravel()

        step = self._BLOCK_ROWS
        ukeys = np.unique(np.concatenate([np.unique(block_keys(y0, min(m, y0 + step))) for y0 in range(0, m, step)]))
        inverse = np.empty(m * n, np.int32)
        for y0 in range(0, m, step):
            y1 = min(m, y0 + step)
            inverse[y0 * n:y1 * n] = np.searchsorted(ukeys, block_keys(y0, y1))
        del yuv
        self.inverse = inverse
        self.npixels, self.nvertices, self.dim = m * n, len(ukeys), 5
        self.shape = (m, n)
        self._blurs = []
        for d in range(5):
            nb = sp.csr_matrix((self.nvertices, self.nvertices))
            for off in (-1, 1):
                nkeys = ukeys + off * mult[d]
                pos = np.searchsorted(ukeys, nkeys)
                pos = np.minimum(pos, len(ukeys) - 1)
                hit = ukeys[pos] == nkeys
                src = np.flatnonzero(hit)
                nb = nb + sp.csr_matrix((np.ones(len(src)), (src, pos[hit])), shape=nb.shape)
            self._blurs.append(nb)
        self.B = sum(self._blurs[1:], self._blurs[0]) + sp.identity(self.nvertices, format="csr") * (2 * self.dim)

    def splat(self, x):
        return np.bincount(self.inverse, weights=np.asarray(x, np.float64).ravel(), minlength=self.nvertices)

    def slice(self, y):
        return np.asarray(y)[self.inverse].reshape(self.shape)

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
