"""Closed-form matting from scribbles (Levin, Lischinski & Weiss 2008, "A closed-form
solution to natural image matting", PAMI 30(2); thesis (3.41)–(3.50)).

The matte minimises ``αᵀ L α + λ (α − s)ᵀ D (α − s)`` (3.50), ``L`` the matting
Laplacian of ``(2r+1)²`` windows (r = 1: Levin's 3×3),

``L_ij = Σ_{k | i,j ∈ w_k} ( δ_ij − (1 + (I_i − µ_k)ᵀ (Σ_k + ε/|w| U)⁻¹ (I_j − µ_k)) / |w| )``,

``D`` the diagonal of scribbled pixels, ``s`` their values (1 foreground, 0 background)
and ``λ = 100`` (here by default ``λ → ∞``: hard constraints). The SPD system ``(L + λD) α = λ D s`` is solved by conjugate gradients
with a Jacobi preconditioner, **matrix-free**: ``L p`` is evaluated through the per-window
affine coefficients ``a_k = Δ_k⁻¹ (mean_k(I p) − µ_k p̄_k)``, ``b_k = p̄_k − a_kᵀ µ_k``,
``(L p)_i = n_i p_i − Σ_{k∋i} (a_kᵀ I_i + b_k)`` (He, Sun & Tang 2010, "Fast matting
using large kernel matting Laplacian matrices", CVPR), which is algebraically the same
operator without storing its 25 non-zeros per row. Only windows lying entirely inside the
image are used, as in Levin's code.

Speed: coarse-to-fine. Large images are solved first at half resolution (recursively),
the matte is upsampled as the starting point, and CG at full resolution runs to a
relative residual of ``tol`` or ``max_iter`` steps. The result is the same minimiser when
CG converges; with the default caps the remaining residual is reported in the benchmark.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from ..errors import StereofxError
from ..validation import as_image, positive

__all__ = ["closed_form_matte", "matting_laplacian", "matting_laplacian_apply", "scribble_masks", "EPSILON", "LAMBDA"]

#: Levin et al.'s regulariser ε (for images in [0, 1]).
EPSILON = 1e-7
#: Weight of the scribble constraints (Levin et al.'s λ).
LAMBDA = 100.0


@njit(parallel=True, cache=True)
def _window_stats(img, r, eps, mu, dinv):
    """Per interior window centre: mean colour µ (3) and (Σ + ε/|w| U)⁻¹ (3×3)."""
    m, n = img.shape[0], img.shape[1]
    nw = (2 * r + 1) ** 2
    for y in prange(r, m - r):
        for x in range(r, n - r):
            s = np.zeros(3)
            for yy in range(y - r, y + r + 1):
                for xx in range(x - r, x + r + 1):
                    for c in range(3):
                        s[c] += img[yy, xx, c]
            for c in range(3):
                mu[y, x, c] = s[c] / nw
            # two-pass covariance: positive semi-definite even in flat (dark, clipped) windows
            a = np.zeros((3, 3))
            for yy in range(y - r, y + r + 1):
                for xx in range(x - r, x + r + 1):
                    for c in range(3):
                        dc = img[yy, xx, c] - mu[y, x, c]
                        for e in range(3):
                            a[c, e] += dc * (img[yy, xx, e] - mu[y, x, e])
            for c in range(3):
                for e in range(3):
                    a[c, e] /= nw
                a[c, c] += eps / nw
            # 3×3 SPD inverse via Cholesky A = L Lᵀ, A⁻¹ = L⁻ᵀ L⁻¹ (stable where Σ is nearly
            # singular, i.e. flat or clipped windows; cofactors lose definiteness there)
            l00 = np.sqrt(a[0, 0])
            l10 = a[1, 0] / l00
            l20 = a[2, 0] / l00
            l11 = np.sqrt(max(a[1, 1] - l10 * l10, 1e-300))
            l21 = (a[2, 1] - l20 * l10) / l11
            l22 = np.sqrt(max(a[2, 2] - l20 * l20 - l21 * l21, 1e-300))
            # M = L⁻¹ (lower triangular)
            m00 = 1.0 / l00
            m11 = 1.0 / l11
            m22 = 1.0 / l22
            m10 = -l10 * m00 / l11
            m21 = -l21 * m11 / l22
            m20 = -(l20 * m00 + l21 * m10) / l22
            # A⁻¹ = Mᵀ M
            dinv[y, x, 0] = m00 * m00 + m10 * m10 + m20 * m20
            dinv[y, x, 1] = m10 * m11 + m20 * m21
            dinv[y, x, 2] = m20 * m22
            dinv[y, x, 3] = m11 * m11 + m21 * m21
            dinv[y, x, 4] = m21 * m22
            dinv[y, x, 5] = m22 * m22


@njit(cache=True)
def _sym(dinv, y, x, i, j):
    # packed order: 00 01 02 11 12 22
    if i > j:
        i, j = j, i
    if i == 0:
        return dinv[y, x, j]
    if i == 1:
        return dinv[y, x, 2 + j]
    return dinv[y, x, 5]


@njit(parallel=True, cache=True)
def _diagonal(img, r, mu, dinv, out):
    """diag(L)_i = Σ_{k∋i} (1 − (1 + (I_i−µ_k)ᵀ Δ_k⁻¹ (I_i−µ_k)) / |w|)."""
    m, n = img.shape[0], img.shape[1]
    nw = (2 * r + 1) ** 2
    for y in prange(m):
        for x in range(n):
            acc = 0.0
            for ky in range(max(r, y - r), min(m - r, y + r + 1)):
                for kx in range(max(r, x - r), min(n - r, x + r + 1)):
                    d0 = img[y, x, 0] - mu[ky, kx, 0]
                    d1 = img[y, x, 1] - mu[ky, kx, 1]
                    d2 = img[y, x, 2] - mu[ky, kx, 2]
                    q = (d0 * (dinv[ky, kx, 0] * d0 + dinv[ky, kx, 1] * d1 + dinv[ky, kx, 2] * d2)
                         + d1 * (dinv[ky, kx, 1] * d0 + dinv[ky, kx, 3] * d1 + dinv[ky, kx, 4] * d2)
                         + d2 * (dinv[ky, kx, 2] * d0 + dinv[ky, kx, 4] * d1 + dinv[ky, kx, 5] * d2))
                    acc += 1.0 - (1.0 + q) / nw
            out[y, x] = acc


@njit(cache=True)
def _coefficients(img, p, r, mu, dinv, ab, y0, y1):
    """Window coefficients (a_k, b_k) of rows ``y0 ≤ k_y < y1``, stored at ``ab[k_y − y0]``."""
    m, n = img.shape[0], img.shape[1]
    nw = (2 * r + 1) ** 2
    for y in range(max(r, y0), min(m - r, y1)):
        for x in range(r, n - r):
            sp = 0.0
            s0 = 0.0
            s1 = 0.0
            s2 = 0.0
            for yy in range(y - r, y + r + 1):
                for xx in range(x - r, x + r + 1):
                    v = p[yy, xx]
                    sp += v
                    s0 += img[yy, xx, 0] * v
                    s1 += img[yy, xx, 1] * v
                    s2 += img[yy, xx, 2] * v
            pm = sp / nw
            v0 = s0 / nw - mu[y, x, 0] * pm
            v1 = s1 / nw - mu[y, x, 1] * pm
            v2 = s2 / nw - mu[y, x, 2] * pm
            a0 = dinv[y, x, 0] * v0 + dinv[y, x, 1] * v1 + dinv[y, x, 2] * v2
            a1 = dinv[y, x, 1] * v0 + dinv[y, x, 3] * v1 + dinv[y, x, 4] * v2
            a2 = dinv[y, x, 2] * v0 + dinv[y, x, 4] * v1 + dinv[y, x, 5] * v2
            ab[y - y0, x, 0] = a0
            ab[y - y0, x, 1] = a1
            ab[y - y0, x, 2] = a2
            ab[y - y0, x, 3] = pm - (a0 * mu[y, x, 0] + a1 * mu[y, x, 1] + a2 * mu[y, x, 2])


@njit(cache=True)
def _apply(img, p, r, ab, ab_y0, wy, wx, extra, out, y0, y1):
    """Rows ``y0 ≤ y < y1`` of out = L p + extra ⊙ p, from the window coefficients ``ab``
    (row ``k_y`` at ``ab[k_y − ab_y0]``); ``wy[y]·wx[x]`` windows contain pixel (y, x)."""
    m, n = img.shape[0], img.shape[1]
    for y in range(y0, y1):
        for x in range(n):
            s0 = 0.0
            s1 = 0.0
            s2 = 0.0
            sb = 0.0
            for ky in range(max(r, y - r), min(m - r, y + r + 1)):
                for kx in range(max(r, x - r), min(n - r, x + r + 1)):
                    s0 += ab[ky - ab_y0, kx, 0]
                    s1 += ab[ky - ab_y0, kx, 1]
                    sb += ab[ky - ab_y0, kx, 3]
                    s2 += ab[ky - ab_y0, kx, 2]
            count = float(wy[y] * wx[x])
            out[y, x] = (count + extra[y, x]) * p[y, x] - (
                s0 * img[y, x, 0] + s1 * img[y, x, 1] + s2 * img[y, x, 2] + sb)


@njit(parallel=True, cache=True)
def _apply_banded(img, p, r, mu, dinv, wy, wx, extra, out, band):
    """out = L p + extra ⊙ p in bands of ``band`` rows, one parallel launch: each band computes
    its window coefficients (with ``r`` rows of halo) in its own small buffer."""
    m, n = img.shape[0], img.shape[1]
    nb = (m + band - 1) // band
    for c in prange(nb):
        y0 = c * band
        y1 = min(m, y0 + band)
        a0 = max(0, y0 - r)
        a1 = min(m, y1 + r)
        ab = np.zeros((a1 - a0, n, 4))
        _coefficients(img, p, r, mu, dinv, ab, a0, a1)
        _apply(img, p, r, ab, a0, wy, wx, extra, out, y0, y1)


class _Operator:
    """The matting Laplacian of one image (plus an optional diagonal), matrix-free.

    ``L p`` is evaluated in bands of 64 rows: the window coefficients of a band (and its
    ``r`` rows of halo) live in the band's own buffer, not a full-size (M, N, 4) float64 array
    (384 MB at 12 MP); the same arithmetic, so the same values.
    """

    _BAND = 64

    def __init__(self, img, r, eps):
        m, n = img.shape[:2]
        self.img, self.r = img, r
        self.mu = np.zeros((m, n, 3))
        self.dinv = np.zeros((m, n, 6))
        _window_stats(img, r, eps, self.mu, self.dinv)
        def windows(length):  # centres k with |k − i| ≤ r and r ≤ k < length − r
            i = np.arange(length)
            return np.clip(np.minimum(length - r, i + r + 1) - np.maximum(r, i - r), 0, None)

        self.wy, self.wx = windows(m).astype(np.int64), windows(n).astype(np.int64)
        self.diag = np.empty((m, n))
        _diagonal(img, r, self.mu, self.dinv, self.diag)

    def apply(self, p, extra):
        out = np.empty_like(p)
        _apply_banded(self.img, p, self.r, self.mu, self.dinv, self.wy, self.wx, extra, out, self._BAND)
        return out


def matting_laplacian_apply(image, p, *, radius: int = 1, epsilon: float = EPSILON) -> np.ndarray:
    """``L p`` for the matting Laplacian of ``image`` (values as given, usually in [0, 1]).

    Exposed for tests and for comparison with an explicit sparse Laplacian.
    """
    img = np.ascontiguousarray(image, dtype=np.float64)
    op = _Operator(img, int(radius), float(epsilon))
    return op.apply(np.ascontiguousarray(p, dtype=np.float64), np.zeros(img.shape[:2]))


def matting_laplacian(image, *, radius: int = 1, epsilon: float = EPSILON):
    """The explicit sparse matting Laplacian (scipy CSR, ``MN × MN``), Levin et al. (2008) eq. (12).

    Used for the direct solve at the coarsest level and in tests; large images use the
    matrix-free :func:`matting_laplacian_apply`.
    """
    import scipy.sparse as sp

    img = np.ascontiguousarray(image, dtype=np.float64)
    m, n = img.shape[:2]
    r = int(radius)
    mu = np.zeros((m, n, 3))
    dinv = np.zeros((m, n, 6))
    _window_stats(img, r, float(epsilon), mu, dinv)
    if m < 2 * r + 1 or n < 2 * r + 1:
        return sp.csr_matrix((m * n, m * n))
    ky, kx = np.mgrid[r:m - r, r:n - r]
    ky, kx = ky.ravel(), kx.ravel()
    mk = mu[ky, kx]
    di = dinv[ky, kx]
    inv = np.empty((len(ky), 3, 3))
    for (i, j), c in zip([(0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2)], range(6)):
        inv[:, i, j] = di[:, c]
        inv[:, j, i] = di[:, c]
    offs = [(dy, dx) for dy in range(-r, r + 1) for dx in range(-r, r + 1)]
    nw = len(offs)
    cen = [img[ky + dy, kx + dx] - mk for dy, dx in offs]  # (K, 3) each
    proj = [np.einsum("kij,kj->ki", inv, c) for c in cen]
    idx = [(ky + dy) * n + (kx + dx) for dy, dx in offs]
    rows, cols, vals = [], [], []
    for a in range(nw):
        for b in range(nw):
            v = -(1.0 + (cen[a] * proj[b]).sum(axis=1)) / nw
            if a == b:
                v = v + 1.0
            rows.append(idx[a])
            cols.append(idx[b])
            vals.append(v)
    return sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(m * n, m * n))


def _direct(guide, fg, bg, r, eps):
    """Exact hard-constraint solve ``L_uu α_u = −L_uk s_k`` (small images only)."""
    import scipy.sparse.linalg as sla

    L = matting_laplacian(guide, radius=r, epsilon=eps)
    known = (fg | bg).ravel()
    u = ~known
    x = fg.ravel().astype(np.float64)
    if u.any():
        Lu = L[u]
        A = Lu[:, u].tocsc()
        b = -(Lu[:, known] @ x[known])
        # L_uu is singular only for unknown pixels no window links to a scribble; a tiny shift keeps it solvable.
        import scipy.sparse as sp

        A = A + sp.identity(A.shape[0], format="csc") * 1e-12
        x[u] = sla.spsolve(A, b)
    return x.reshape(fg.shape)


def scribble_masks(scribbles, shape) -> tuple[np.ndarray, np.ndarray]:
    """``(foreground, background)`` boolean masks from a scribble image.

    Accepts uint8 (255 fg, 0 bg, anything else unmarked, as DESIGN's ``scribbles0.png``),
    uint16 (65535 / 0) or float (1 / 0, others unmarked), shape ``(M, N)`` or ``(M, N, C)``.
    """
    s = np.asarray(scribbles)
    if s.ndim == 3:
        s = s[..., 0]
    if s.shape != tuple(shape[:2]):
        raise StereofxError(f"scribbles have shape {s.shape} but the image is {tuple(shape[:2])}")
    if np.issubdtype(s.dtype, np.integer):
        top = np.iinfo(s.dtype).max
        return s == top, s == 0
    if s.dtype == bool:
        raise StereofxError("scribbles must be 255 (foreground) / 0 (background) / 128 (unmarked), not a boolean mask")
    s = s.astype(np.float64)
    return s == 1.0, s == 0.0


def _solve(op, known, values, x0, lam, tol, max_iter):
    """Preconditioned CG on ``(L + λD) α = λ D s``.

    With ``lam = inf`` the scribbles are hard constraints: CG runs on the unknown pixels
    only (``L_uu α_u = −L_uk s_k``), which is better conditioned and makes the relative
    residual measure the unknown region alone.
    """
    hard = not np.isfinite(lam)
    # known/values may be boolean masks (0/1: the same values as float64, 1/8 of the memory)
    free = 1.0 - known if hard else np.ones(known.shape)
    zero = np.zeros(known.shape)
    extra = zero if hard else lam * known
    if hard:
        xk = known * values * 1.0
        b = -free * op.apply(xk, zero)
        x = free * x0 + xk
        del xk
        res = b - free * op.apply(free * x, zero)
    else:
        b = lam * known * values
        x = x0.copy()
        res = b - op.apply(x, extra)
    pre = free / np.maximum(op.diag + extra, 1e-12)
    op.diag = None  # only the preconditioner needs it
    z = pre * res
    p = z.copy()
    rz = float((res * z).sum())
    bnorm = max(float(np.sqrt((b * b).sum())), 1e-30)
    rel = float(np.sqrt((res * res).sum())) / bnorm
    it = 0
    best_x, best_rel = x.copy(), rel
    while it < max_iter and rel > tol:
        q = free * op.apply(p, extra)
        pq = float((p * q).sum())
        if not np.isfinite(pq) or pq <= 0.0:
            break  # loss of positive definiteness in floating point (near-flat colour regions)
        alpha = rz / pq
        x += alpha * p
        res -= alpha * q
        rel = float(np.sqrt((res * res).sum())) / bnorm
        if not np.isfinite(rel):
            break
        if rel < best_rel:
            best_x, best_rel = x.copy(), rel
        z = pre * res
        rz_new = float((res * z).sum())
        if not np.isfinite(rz_new) or rz_new <= 0.0:
            break
        p = z + (rz_new / rz) * p
        rz = rz_new
        it += 1
    if rel > best_rel or not np.isfinite(rel):
        x, rel = best_x, best_rel
    return x, it, rel


def _nearest_known(fg, bg):
    from scipy import ndimage

    known = fg | bg
    idx = ndimage.distance_transform_edt(~known, return_distances=False, return_indices=True)
    return fg[idx[0], idx[1]].astype(np.float32)


def closed_form_matte(image, scribbles, *, radius: int = 1, epsilon: float = EPSILON, lam: float = float("inf"),
                      tol: float = 1e-5, max_iter: int = 200, coarse_to_fine: bool = True,
                      min_coarse_pixels: int = 5_000, info: dict | None = None) -> np.ndarray:
    """Closed-form matte α from foreground/background scribbles (3.41)–(3.50).

    Parameters
    ----------
    image : array_like, (M, N, 3)
        Linear RGB image; matting runs on its sRGB encoding in ``[0, 1]`` (the colour-line
        model of Levin et al. was fitted on encoded photos).
    scribbles : array_like, (M, N)
        uint8: 255 foreground, 0 background, other values unmarked (see :func:`scribble_masks`).
    radius : int
        Window half-width (1 = Levin's 3×3 windows).
    epsilon : float
        Regulariser ε (Levin et al.: 1e-7).
    lam : float
        Constraint weight λ. Default ``inf``: scribbles are hard constraints and CG runs
        on the unmarked pixels only (better conditioned; the minimiser differs from
        Levin's soft λ = 100 by O(1/λ)). ``lam=100`` reproduces Levin et al. and the thesis.
    tol, max_iter : float, int
        CG stopping rule (relative residual, iteration cap) at each level finer than the
        coarsest; the coarsest level (≤ ``4·min_coarse_pixels`` pixels, cheap) runs to
        ``tol/10`` or ``10·max_iter`` steps.
    coarse_to_fine : bool
        Solve at half resolution first (recursively, down to ``min_coarse_pixels``).
    info : dict, optional
        Filled with ``iterations`` (per level, finest last) and ``residual``.

    Returns
    -------
    ndarray, float32 (M, N), α clipped to ``[0, 1]``.

    Notes
    -----
    With no foreground (background) scribble the matte is 0 (1) everywhere; with no
    scribble at all a StereofxError is raised. Images too small for one window get the
    nearest scribble's value.
    """
    from ._common import guide_of

    img = as_image(image)
    fg, bg = scribble_masks(scribbles, img.shape)
    if not (fg.any() or bg.any()):
        raise StereofxError("scribbles mark no pixel: expected some 255 (foreground) and 0 (background) pixels")
    if not fg.any():
        return np.zeros(img.shape[:2], np.float32)
    if not bg.any():
        return np.ones(img.shape[:2], np.float32)
    radius = int(radius)
    if radius < 1:
        raise StereofxError(f"radius must be an integer ≥ 1, got {radius}")
    positive(epsilon, "epsilon")
    lam = float("inf") if lam is None or lam == float("inf") else positive(lam, "lam")
    guide = guide_of(img).astype(np.float64)
    its: list[int] = []
    alpha, rel = _matte(guide, fg, bg, radius, epsilon, lam, tol, max_iter, coarse_to_fine, min_coarse_pixels, its)
    if not np.isfinite(alpha).all():
        bad = ~np.isfinite(alpha)
        alpha = np.where(bad, _nearest_known(fg, bg), alpha)
    if info is not None:
        info.update(iterations=its, residual=rel)
    return np.clip(alpha, 0.0, 1.0).astype(np.float32)


def _matte(guide, fg, bg, r, eps, lam, tol, max_iter, c2f, min_px, its, direct_max_pixels=25_000):
    import cv2

    m, n = fg.shape
    if m < 2 * r + 1 or n < 2 * r + 1:
        its.append(0)
        return _nearest_known(fg, bg).astype(np.float64), 0.0
    known = fg | bg  # boolean: _solve treats them as 0/1
    values = fg
    x0 = None
    coarsest = True
    if c2f and m * n >= 4 * min_px and m >= 8 and n >= 8:
        hm, hn = (m + 1) // 2, (n + 1) // 2
        g2 = cv2.resize(guide, (hn, hm), interpolation=cv2.INTER_AREA)
        f2 = cv2.resize(fg.astype(np.float32), (hn, hm), interpolation=cv2.INTER_AREA)
        b2 = cv2.resize(bg.astype(np.float32), (hn, hm), interpolation=cv2.INTER_AREA)
        # a coarse pixel is marked when any of its fine pixels is (thin strokes survive), unless both kinds are
        fg2, bg2 = (f2 > 0) & ~(b2 > 0), (b2 > 0) & ~(f2 > 0)
        if fg2.any() and bg2.any():
            a2, _ = _matte(g2, fg2, bg2, r, eps, lam, tol, max_iter, c2f, min_px, its)
            a2 = np.clip(np.nan_to_num(a2, nan=0.5), 0.0, 1.0)
            x0 = cv2.resize(a2, (n, m), interpolation=cv2.INTER_LINEAR)
            coarsest = False
    if x0 is None:
        x0 = np.where(known > 0, values, 0.5 * np.ones_like(values))
    x0 = np.where(known > 0, values, x0)
    op = _Operator(np.ascontiguousarray(guide), r, eps)
    if coarsest and np.isinf(lam) and m * n <= direct_max_pixels:
        its.append(0)
        x = _direct(guide, fg, bg, r, eps)
        if np.isfinite(x).all():
            return x, 0.0
        x0 = _nearest_known(fg, bg).astype(np.float64)  # singular in floating point: fall back to CG
    if coarsest:
        tol, max_iter = tol / 10.0, 10 * max_iter
    x, it, rel = _solve(op, known, values, x0, lam, tol, max_iter)
    its.append(it)
    return x, rel
