"""Matching costs (thesis §3.2, SPEC §1): SSD (3.15), ZSSD (3.16–3.18), ZNCC (3.19–3.21), ZCEN census (3.22–3.23).

Every cost compares a ``(2·ry+1) × (2·rx+1)`` window of the base (left) image around
``p = (x, y)`` with the window of the match (right) image around ``q = (x − d, y)`` (left
base, ``x_right = x_left − d``; the thesis writes ``x + d`` for its other rig). Windows that
reach past the image border read the nearest border pixel (edge replication), in both
images. Where ``x − d < 0`` the match point lies outside the right image and the cost is
NaN: there is nothing to compare.

The costs work on a grey image: sRGB-encoded luminance of the linear input (perceptually
uniform, so shadows are not compressed into a few grey levels), with ``Gmax = 1``.

Implementations: SSD, ZSSD and ZNCC are box sums of per-pixel products (one box filter per
disparity, float64, so ZNCC's variances do not cancel); census builds mean-census bit
strings once per image (a 64-bit word per pixel for windows up to 64 pixels, more words
beyond) and takes Hamming distances with a compiled popcount.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange, types
from numba.extending import intrinsic

from ..errors import StereofxError
from ..validation import as_image, check_same_size

__all__ = ["COSTS", "cost_volume", "to_gray", "census_transform", "ssd", "zssd", "zncc", "census", "window_radius",
           "DEFAULT_RADIUS"]

#: Default window radius ``(ry, rx)`` per cost: 5×5 for all (census: 25 bits, as CNES Pandora's
#: census default; larger census windows, e.g. 7×9 = 63 bits, fatten foreground edges more).
DEFAULT_RADIUS = {"ssd": (2, 2), "zssd": (2, 2), "zncc": (2, 2), "census": (2, 2)}

# ZNCC of a window pair whose variance product is below this (grey values in [0, 1]) is
# undefined (a flat window); its cost is set to 1, "no evidence either way".
_ZNCC_EPS = 1e-12


def to_gray(image, name: str = "image") -> np.ndarray:
    """The grey image the costs compare: sRGB-encoded luminance, float32 ``(M, N)`` in ``[0, 1]``.

    Parameters
    ----------
    image : array_like, shape (M, N, 3) or (M, N)
        Linear RGB (or linear grey) ≥ 0; HDR values above 1 are clipped to 1 first.
    """
    from ..color import linear_to_srgb, luminance

    a = as_image(image, name, allow_gray=True)
    y = luminance(a) if a.ndim == 3 else a
    return linear_to_srgb(np.minimum(y, 1.0)).astype(np.float32)


def window_radius(radius, cost: str) -> tuple[int, int]:
    """``radius`` as ``(ry, rx)``: an int means a square window; ``None`` the cost's default."""
    if radius is None:
        return DEFAULT_RADIUS[cost]
    if np.ndim(radius) == 0:
        radius = (radius, radius)
    try:
        ry, rx = (int(r) for r in radius)
    except (TypeError, ValueError):
        raise StereofxError(f"radius must be an int or a pair (ry, rx), got {radius!r}") from None
    if ry < 0 or rx < 0 or ry > 32 or rx > 32:
        raise StereofxError(f"radius must be between 0 and 32 in each direction, got {radius!r}")
    if cost == "census" and (2 * ry + 1) * (2 * rx + 1) < 2:
        raise StereofxError("census needs a window of at least 2 pixels (radius ≥ 1 in some direction)")
    return ry, rx


def _box(a: np.ndarray, ry: int, rx: int) -> np.ndarray:
    """Sliding-window sums of a padded float64 array, 'valid' part only (shape shrinks by 2r)."""
    import cv2

    s = cv2.boxFilter(a, -1, (2 * rx + 1, 2 * ry + 1), normalize=False, borderType=cv2.BORDER_REPLICATE)
    return s[ry:a.shape[0] - ry, rx:a.shape[1] - rx]


def _pad(g: np.ndarray, ry: int, rx: int) -> np.ndarray:
    return np.pad(g.astype(np.float64), ((ry, ry), (rx, rx)), mode="edge")


def _check_pair(left, right, max_disparity):
    gl = left if (isinstance(left, np.ndarray) and left.ndim == 2 and left.dtype == np.float32) else to_gray(left, "left image")
    gr = right if (isinstance(right, np.ndarray) and right.ndim == 2 and right.dtype == np.float32) else to_gray(right, "right image")
    check_same_size(gl, gr)
    try:
        dmax = int(max_disparity)
    except (TypeError, ValueError):
        raise StereofxError(f"max_disparity must be an integer, got {max_disparity!r}") from None
    if dmax != max_disparity or not (0 <= dmax < gl.shape[1]):
        raise StereofxError(f"max_disparity must be an integer in [0, image width − 1 = {gl.shape[1] - 1}], "
                            f"got {max_disparity!r}")
    return gl, gr, dmax


def _window_sums(gl, gr, dmax, ry, rx, kind):
    """SSD / ZSSD / ZNCC volumes from box sums of products (float64 inside)."""
    m, n = gl.shape
    lp, rp = _pad(gl, ry, rx), _pad(gr, ry, rx)
    cnt = float((2 * ry + 1) * (2 * rx + 1))
    sl, sll = _box(lp, ry, rx), _box(lp * lp, ry, rx)
    sr, srr = _box(rp, ry, rx), _box(rp * rp, ry, rx)
    out = np.full((m, n, dmax + 1), np.nan, np.float32)
    cols = np.arange(rp.shape[1])
    for d in range(dmax + 1):
        if d >= n:
            break
        rs = rp[:, np.maximum(cols - d, 0)]  # right image shifted by d, edge-clamped
        slr = _box(lp * rs, ry, rx)[:, d:]
        a, aa = sl[:, d:], sll[:, d:]
        b, bb = sr[:, : n - d], srr[:, : n - d]
        if kind == "ssd":
            c = aa + bb - 2.0 * slr
        else:
            var_l = aa - a * a / cnt
            var_r = bb - b * b / cnt
            cov = slr - a * b / cnt
            if kind == "zssd":
                c = var_l + var_r - 2.0 * cov
            else:  # zncc
                prod = np.maximum(var_l, 0.0) * np.maximum(var_r, 0.0)
                ok = prod > _ZNCC_EPS * cnt * cnt
                c = np.ones_like(cov)
                c[ok] = 1.0 - cov[ok] / np.sqrt(prod[ok])
                c = np.clip(c, 0.0, 2.0)
        if kind != "zncc":
            c = np.maximum(c, 0.0)
        out[:, d:, d] = c
    return out


# ----------------------------------------------------------------------------- census (compiled)
@njit(cache=True, parallel=True, fastmath=True)
def _census_bits(gp, mean, ry, rx, nwords):
    m, n = mean.shape
    out = np.zeros((m, n, nwords), np.uint64)
    for y in prange(m):
        acc = np.zeros(n, np.uint64)
        mrow = mean[y]
        k = 0
        word = 0
        for i in range(2 * ry + 1):
            row = gp[y + i]
            for j in range(2 * rx + 1):
                sh = np.uint64(k)
                for x in range(n):  # vectorised over x
                    acc[x] |= np.uint64(row[x + j] > mrow[x]) << sh
                k += 1
                if k == 64:
                    out[y, :, word] = acc
                    acc[:] = 0
                    k = 0
                    word += 1
        if k > 0:
            out[y, :, word] = acc
    return out


@intrinsic
def _ctpop(typingctx, v):
    """LLVM's ``ctpop`` (a single POPCNT instruction where the CPU has it)."""
    sig = types.uint64(types.uint64)

    def codegen(context, builder, signature, args):
        return builder.ctpop(args[0])

    return sig, codegen


@njit(cache=True, parallel=True)
def _hamming_volume(cl, cr, dmax, out, fill):
    m, n, nw = cl.shape
    for y in prange(m):
        if nw == 1:  # one word per pixel (windows up to 64 pixels): contiguous row copies
            a = cl[y, :, 0].copy()
            b = cr[y, :, 0].copy()
            for x in range(n):
                lim = min(dmax, x)
                av = a[x]
                for d in range(lim + 1):
                    out[y, x, d] = _ctpop(av ^ b[x - d])
                for d in range(lim + 1, dmax + 1):
                    out[y, x, d] = fill
        else:
            for x in range(n):
                lim = min(dmax, x)
                for d in range(lim + 1):
                    s = np.uint64(0)
                    for w in range(nw):
                        s += _ctpop(cl[y, x, w] ^ cr[y, x - d, w])
                    out[y, x, d] = s
                for d in range(lim + 1, dmax + 1):
                    out[y, x, d] = fill
    return out


def census_transform(gray, *, radius=(2, 2)) -> np.ndarray:
    """Mean-census bit strings (ZCEN, thesis 3.22): bit ``k`` is set when window pixel ``k`` is
    brighter than the window mean.

    Parameters
    ----------
    gray : (M, N) float32
    radius : int or (ry, rx)

    Returns
    -------
    (M, N, W) uint64
        ``W = ceil((2ry+1)(2rx+1) / 64)`` words; window pixels in row-major order.
    """
    import cv2

    ry, rx = window_radius(radius, "census")
    g = np.ascontiguousarray(gray, dtype=np.float32)
    # Window means in float64 (exact enough that ties with a pixel value are decided as the
    # formula says), compared in float32 like the pixels.
    gp = cv2.copyMakeBorder(g, ry, ry, rx, rx, cv2.BORDER_REPLICATE)
    mean = (_box(gp.astype(np.float64), ry, rx) / float((2 * ry + 1) * (2 * rx + 1))).astype(np.float32)
    nwords = ((2 * ry + 1) * (2 * rx + 1) + 63) // 64
    return _census_bits(gp, mean, ry, rx, nwords)


def ssd(left, right, *, max_disparity, radius=None) -> np.ndarray:
    """Sum of squared differences (3.15): ``Σ (Ib(p+w) − Im(q+w))²`` over the window."""
    gl, gr, dmax = _check_pair(left, right, max_disparity)
    return _window_sums(gl, gr, dmax, *window_radius(radius, "ssd"), "ssd")


def zssd(left, right, *, max_disparity, radius=None) -> np.ndarray:
    """Zero-mean SSD (3.16–3.18): ``Σ ((Ib − B̄) − (Im − M̄))²``, B̄/M̄ the window means."""
    gl, gr, dmax = _check_pair(left, right, max_disparity)
    return _window_sums(gl, gr, dmax, *window_radius(radius, "zssd"), "zssd")


def zncc(left, right, *, max_disparity, radius=None) -> np.ndarray:
    """Zero-mean normalised cross-correlation cost (3.19–3.21): ``1 − Σ(Ib−B̄)(Im−M̄) / sqrt(σp² σq²)``.

    In ``[0, 2]``; 1 where either window is flat (correlation undefined).
    """
    gl, gr, dmax = _check_pair(left, right, max_disparity)
    return _window_sums(gl, gr, dmax, *window_radius(radius, "zncc"), "zncc")


def census(left, right, *, max_disparity, radius=None) -> np.ndarray:
    """ZCEN (3.22–3.23): Hamming distance between the mean-census bit strings of the two windows.

    Integer-valued in ``[0, (2ry+1)(2rx+1)]`` (stored as float32).
    """
    gl, gr, dmax = _check_pair(left, right, max_disparity)
    r = window_radius(radius, "census")
    cl, cr = census_transform(gl, radius=r), census_transform(gr, radius=r)
    out = np.empty((gl.shape[0], gl.shape[1], dmax + 1), np.float32)
    return _hamming_volume(cl, cr, dmax, out, np.float32(np.nan))


def census_int(left, right, *, max_disparity, radius=None) -> np.ndarray:
    """Census costs as an integer ``(M, N, D)`` volume for the compiled SGM (uint8 for windows
    up to 255 pixels, else uint16); where ``x − d < 0`` the cost is the window size (the
    largest possible), not NaN."""
    gl, gr, dmax = _check_pair(left, right, max_disparity)
    ry, rx = window_radius(radius, "census")
    cl, cr = census_transform(gl, radius=(ry, rx)), census_transform(gr, radius=(ry, rx))
    npx = (2 * ry + 1) * (2 * rx + 1)
    dtype = np.uint8 if npx <= 255 else np.uint16
    out = np.empty((gl.shape[0], gl.shape[1], dmax + 1), dtype)
    return _hamming_volume(cl, cr, dmax, out, dtype(npx))


#: name → cost-volume function ``f(left, right, *, max_disparity, radius=None) -> (M, N, D)``.
COSTS = {"ssd": ssd, "zssd": zssd, "zncc": zncc, "census": census}


def cost_volume(left, right, *, cost: str = "census", max_disparity: int = 64, radius=None) -> np.ndarray:
    """Data-cost volume of a rectified pair (SPEC §1, thesis 3.15–3.23).

    Parameters
    ----------
    left, right : array_like, shape (M, N, 3) or (M, N)
        Rectified pair, linear RGB (or grey) ≥ 0, left is the base image.
    cost : {"ssd", "zssd", "zncc", "census"}
    max_disparity : int
        Largest disparity searched; labels are ``0 … max_disparity`` (``D = max_disparity + 1``).
    radius : int or (ry, rx), optional
        Window half-size: ``(2ry+1) × (2rx+1)``. Default :data:`DEFAULT_RADIUS`.

    Returns
    -------
    ndarray, float32, shape (M, N, D)
        ``C[y, x, d]``: lower is a better match; NaN where ``x − d < 0``.

    Examples
    --------
    >>> import numpy as np
    >>> rng = np.random.default_rng(0)
    >>> left = rng.random((8, 12, 3)).astype(np.float32)
    >>> right = np.roll(left, -2, axis=1)
    >>> c = cost_volume(left, right, cost="census", max_disparity=4)
    >>> c.shape
    (8, 12, 5)
    """
    if cost not in COSTS:
        raise StereofxError(f"unknown cost {cost!r}; choose from {', '.join(sorted(COSTS))}")
    return COSTS[cost](left, right, max_disparity=max_disparity, radius=radius)
