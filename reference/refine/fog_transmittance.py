"""Depth for a fog: the distance whose transmittance is its neighbours' mean (issue 23).

A fog image is, per pixel, close to affine in the transmittance ``T = exp(−σ·z)``:
``out ≈ I·T·r + S·(1 − T)``. When the distance ``z`` is uncertain, the fog image with the
least expected squared error therefore uses the *expected transmittance*, not the
transmittance of the expected (or median) distance. This strategy estimates that
expectation from a colour-weighted window — the pixels that look like this one are
samples of its distance — and returns the disparity whose transmittance it is:

    T̄(p) = Σ_q w(p, q)·exp(−k / d_q) / Σ_q w(p, q),      d*(p) = k / (−ln T̄(p))

with ``k = σ·f·B`` (extinction × focal length in px × baseline: the optical depth at a
disparity of 1 px) and ``w`` a Gaussian in image distance and in sRGB colour difference.
Where the window agrees (a plane, a clean surface) ``d* ≈ d``; where it does not (a
depth edge the matcher cannot place, foreground disparity fattened over the background
showing between hair strands, noise on a far wall) the fog is what it would be on
average over the plausible distances rather than a guess at one of them.

Before that, a disparity of 0 (infinitely far) is kept only where it is sky: a zero
region touching the top of the frame and covering at least ``sky_min_fraction`` of it,
(beyond the left band), or a pixel of the thesis sky rule (4.1). Anywhere else a 0 is a failed match (a pixel of
the left band, with no counterpart in the right image, takes the smallest disparity the
search allows) and becomes a hole, filled like every other hole by the scanline
background fill (:mod:`reference.refine.scanline`); the filled map is then smoothed by the
joint bilateral filter (``presmooth``) before the mean.

With the right image (``right=``), a bright upper region of the thesis sky rule (4.1) that
touches the top of the frame is made sky (infinitely far) when the pair agrees it is:
the left image matches the right one at the far plane's disparity as well as at the
matcher's own, within one 8-bit level per channel (:func:`far_sky`). A textureless sky
matches at every disparity, and the matcher's smoothness gives it the horizon's 3–5 px
(dev landscapes); a pale textured wall matches only at its own. Regions most of whose
pixels are clipped in every channel (a lamp, a lit wall in a night shot) carry no colour to
match and are not made sky.

A map larger than ``WORK_PIXELS`` is refined on every s-th pixel (disparity, calibration and
window scaled, so the transmittance is the same) and the window's mean transmittance brought
back to full size by joint bilateral upsampling guided by the image (Kopf et al. 2007): the
window is 5 % of the width, so a 12 MP photo's extra detail costs time (25 s) and adds little
(benchmarks/results/fog.md, sixth run).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from ..errors import StereofxError
from ..validation import as_disparity, as_image, check_same_size
from .rules import left_band_mask, sky_mask
from .scanline import scanline_fill

__all__ = ["refine_fog_transmittance", "sky_zeros", "far_sky", "RADIUS_FRACTION", "SIGMA_COLOR", "SKY_MIN_FRACTION",
           "SKY_MATCH_TOLERANCE", "WORK_PIXELS"]

#: window radius as a fraction of the image width (8 px at 160 px): the scale of the matcher's gross errors
RADIUS_FRACTION = 0.05
#: colour tolerance of the window's weights (sRGB-encoded units)
SIGMA_COLOR = 0.2
#: a zero-disparity region is sky when it touches the top row and covers at least this share of the frame
SKY_MIN_FRACTION = 0.01
#: at most this many taps along each axis of the window (the window is sampled sparsely beyond)
MAX_TAPS = 9
#: far_sky: the far plane must match the pair within this much of the matcher's disparity (sum of the three
#: sRGB channels' absolute differences, 3×3 mean): one 8-bit level per channel
SKY_MATCH_TOLERANCE = 3 / 255
#: larger maps are refined on every s-th pixel (at most this many) and the mean transmittance brought back
#: to full size guided by the image: the window is 5 % of the width and the smoothing a 30th, so a photo's
#: detail beyond this adds cost, not information (a 12 MP photo: 25 s at full size)
WORK_PIXELS = 1_000_000


def sky_zeros(disparity, image, *, min_fraction: float = SKY_MIN_FRACTION) -> np.ndarray:
    """Boolean mask of the zero (or negative) disparities that are sky.

    A connected zero region beyond the left band (4.2) is sky when it touches the top row and
    covers at least ``min_fraction`` of the frame (the band's pixels have no counterpart in
    the right image: its zeros are not sky, they are filled from their row); a zero pixel of
    the thesis sky rule (4.1) is sky too.
    """
    from scipy import ndimage

    d = np.asarray(disparity)
    zero = np.isfinite(d) & (d <= 0)
    if not zero.any():
        return zero
    # beyond the left band (4.2) only: a band of failed matches runs the frame's height and would join
    # any sky; the band's zeros become holes, filled from their row (sky again beside a sky)
    beyond = ~left_band_mask(np.where(zero, np.nan, d))
    labels, n = ndimage.label(zero & beyond)
    sizes = np.bincount(labels.ravel(), minlength=n + 1)
    top = np.zeros(n + 1, bool)
    top[labels[0]] = True
    keep = top & (sizes >= float(min_fraction) * zero.size)
    keep[0] = False
    return keep[labels] | (zero & sky_mask(image))


def far_sky(disparity, image, right, *, far_px: float = 0.0, tolerance: float = SKY_MATCH_TOLERANCE) -> np.ndarray:
    """Boolean mask of the pixels of the sky rule (4.1) that the pair places infinitely far.

    A connected region of the rule that touches the top row is sky when at least half its
    pixels match the right image at the far plane's disparity ``far_px`` (−doffs) as well as at
    their own (``disparity``, rounded; NaN counts as the far plane), within ``tolerance``, and
    fewer than half are clipped in every channel (no colour left to match).
    """
    from scipy import ndimage
    from scipy.ndimage import uniform_filter

    from ..color import linear_to_srgb

    img, rgt = as_image(image), as_image(right, "right")
    check_same_size(img, rgt, "image", "right")
    d = np.asarray(disparity, np.float32)
    rule = sky_mask(img)
    if not rule[0].any():
        return np.zeros(d.shape, bool)
    h, w = d.shape
    gl = linear_to_srgb(np.clip(img, 0.0, 1.0))
    gr = linear_to_srgb(np.clip(rgt, 0.0, 1.0))
    rows = np.arange(h)[:, None]

    def cost(shift):  # 3×3 mean of Σ_c |L(x) − R(x − shift)|
        xs = np.clip(np.arange(w)[None, :] - np.rint(shift).astype(np.int64), 0, w - 1)
        return uniform_filter(np.abs(gl - gr[rows, xs]).sum(-1), 3)

    own = np.where(np.isfinite(d), d, float(far_px))
    agrees = cost(np.full(d.shape, float(far_px))) <= cost(own) + float(tolerance)
    clipped = (img >= 0.999).all(-1)
    labels, n = ndimage.label(rule)
    idx = np.arange(1, n + 1)
    keep = np.zeros(n + 1, bool)
    keep[1:] = (np.asarray(ndimage.mean(agrees, labels, idx)) >= 0.5) & \
        (np.asarray(ndimage.mean(clipped, labels, idx)) < 0.5)
    top = np.zeros(n + 1, bool)
    top[labels[0]] = True
    keep &= top
    keep[0] = False
    return keep[labels]


@njit(cache=True, parallel=True, fastmath=True)
def _upsample_transmittance(Tl, gl, g, s, off, inv2sc2, T_own, out):
    """Joint bilateral upsampling (Kopf et al. 2007) of the transmittance of every s-th pixel: each pixel
    takes its 4×4 nearest samples, weighted bilinearly-wide in space and by colour likeness. A pixel none
    of whose samples resembles it (colour 3σ away: a thin branch against the sky, missed by the stride)
    keeps its own matched transmittance ``T_own`` where it has one (≥ 0), else the samples' in space."""
    h, w = out.shape
    hl, wl = Tl.shape
    # sample (i, j) sits at pixel (i·s + off, j·s + off)
    for y in prange(h):
        fy = (y - off) / s
        y0 = int(math.floor(fy))
        for x in range(w):
            fx = (x - off) / s
            x0 = int(math.floor(fx))
            num = 0.0
            den = 0.0
            num_s = 0.0
            den_s = 0.0
            for iy in range(y0 - 1, y0 + 3):
                yy = min(max(iy, 0), hl - 1)
                wy = max(0.0, 1.0 - abs(fy - iy) / 2.0)
                for ix in range(x0 - 1, x0 + 3):
                    xx = min(max(ix, 0), wl - 1)
                    ws = wy * max(0.0, 1.0 - abs(fx - ix) / 2.0)
                    a = gl[yy, xx, 0] - g[y, x, 0]
                    b = gl[yy, xx, 1] - g[y, x, 1]
                    c = gl[yy, xx, 2] - g[y, x, 2]
                    wq = ws * math.exp(-(a * a + b * b + c * c) * inv2sc2)
                    num += wq * Tl[yy, xx]
                    den += wq
                    num_s += ws * Tl[yy, xx]
                    den_s += ws
            if den > 0.0111 * den_s:  # some sample within 3σ of its colour (e^-4.5)
                out[y, x] = num / den
            elif T_own[y, x] >= 0.0:
                out[y, x] = T_own[y, x]
            else:
                out[y, x] = num / den if den > 1e-12 else num_s / den_s
    return out


@njit(cache=True, parallel=True, fastmath=True)
def _mean_transmittance(T, g, offsets, spatial, inv2sc2):
    h, w = T.shape
    out = np.empty((h, w), np.float32)
    for y in prange(h):
        for x in range(w):
            num = 0.0
            den = 0.0
            g0 = g[y, x, 0]
            g1 = g[y, x, 1]
            g2 = g[y, x, 2]
            for i in range(offsets.shape[0]):
                yy = min(max(y + offsets[i, 0], 0), h - 1)
                xx = min(max(x + offsets[i, 1], 0), w - 1)
                a = g[yy, xx, 0] - g0
                b = g[yy, xx, 1] - g1
                c = g[yy, xx, 2] - g2
                wq = spatial[i] * math.exp(-(a * a + b * b + c * c) * inv2sc2)
                num += wq * T[yy, xx]
                den += wq
            out[y, x] = num / den
    return out


def refine_fog_transmittance(disparity, image, *, extinction_px: float | None = None, doffs_px: float = 0.0,
                             radius: int | None = None,
                             sigma_color: float = SIGMA_COLOR, sky_min_fraction: float = SKY_MIN_FRACTION,
                             presmooth: bool = True, right=None, work_pixels: int | None = WORK_PIXELS,
                             confidence=None) -> np.ndarray:
    """Dense disparity whose fog transmittance is the colour-weighted mean of its window's.

    Parameters
    ----------
    disparity : array_like, shape (M, N)
        Raw disparity in pixels, NaN where missing.
    image : array_like, shape (M, N, 3)
        The left image, linear RGB ≥ 0 (the weights compare its sRGB-encoded colours).
    extinction_px : float, optional
        ``σ·f·B``: the fog's extinction (per metre) × the focal length (px) × the baseline (m),
        so that ``T = exp(−extinction_px / d)``; > 0. The physical fog's pipeline passes its
        fog's (:func:`reference.pipeline.fog_refine_options`); without one, the optical depth
        is 1 at the median disparity.
    doffs_px : float
        The calibration's ``doffs`` (``z = f·B / (d + doffs)``); 0 for identical cameras.
    radius : int, optional
        Window radius in pixels; default ``RADIUS_FRACTION`` of the width (at least 2).
    sigma_color : float
        Colour tolerance of the weights (sRGB units, > 0).
    sky_min_fraction : float
        Smallest share of the frame a zero region touching the top must cover to stay sky.
    presmooth : bool
        Smooth the filled disparity with the joint bilateral filter (its defaults,
        :mod:`reference.refine.joint_bilateral`) before the mean: the matcher's noise on dark,
        weakly textured surfaces (dev night streets: +1.2 to +2.3 dB on the fog image).
    right : array_like, shape (M, N, 3), optional
        The right image (linear RGB): bright upper regions that the pair places infinitely far
        become sky (:func:`far_sky`). Without it only zero disparities can be sky.
    work_pixels : int, optional
        A map of more pixels is refined on every ``s``-th pixel (``s`` the smallest stride that
        leaves at most ``work_pixels``; the disparity, calibration and window scaled with it) and
        the mean transmittance brought back to full size by joint bilateral upsampling guided by
        ``image``; ``None`` refines at full size.
    confidence : ignored
        Accepted like every strategy's shared extra.

    Returns
    -------
    ndarray, float32, shape (M, N)
        Dense disparity (``−doffs_px``, infinitely far, only where the window's fog is opaque).
    """
    if extinction_px is not None:
        k = float(extinction_px)
        if not (math.isfinite(k) and k > 0):
            raise StereofxError(f"extinction_px must be a finite number > 0, got {extinction_px!r}")
    if not (math.isfinite(float(sigma_color)) and float(sigma_color) > 0):
        raise StereofxError(f"sigma_color must be a finite number > 0, got {sigma_color!r}")
    if not (0.0 <= float(sky_min_fraction) <= 1.0):
        raise StereofxError(f"sky_min_fraction must be in [0, 1], got {sky_min_fraction!r}")
    d = as_disparity(disparity)
    img = as_image(image)
    check_same_size(img, d, "image", "disparity")
    h, w = d.shape
    r = max(2, int(round(RADIUS_FRACTION * w))) if radius is None else int(radius)
    if r < 1:
        raise StereofxError(f"radius must be ≥ 1 pixel, got {radius!r}")
    off = float(doffs_px)
    if not math.isfinite(off):
        raise StereofxError(f"doffs_px must be a finite number, got {doffs_px!r}")
    d = np.where(np.isfinite(d), d, np.nan).astype(np.float32)
    if work_pixels is not None and not (isinstance(work_pixels, (int, np.integer)) and int(work_pixels) >= 1):
        raise StereofxError(f"work_pixels must be a whole number ≥ 1 or None, got {work_pixels!r}")
    if work_pixels is not None and h * w > int(work_pixels):
        return _refine_strided(d, img, right, k=None if extinction_px is None else k, off=off, r=r,
                               sigma_color=float(sigma_color), sky_min_fraction=float(sky_min_fraction),
                               presmooth=presmooth, work_pixels=int(work_pixels))
    floor = max(0.0, -off)  # the matcher's smallest disparity, or infinitely far: sky or a failed match
    if right is not None:  # a textureless sky the matcher gave the horizon's disparity
        d[far_sky(d, img, right, far_px=-off)] = floor
    zero = np.isfinite(d) & (d <= floor)
    d[zero & ~sky_zeros(d, img, min_fraction=sky_min_fraction)] = np.nan  # a failed match, not sky
    d = scanline_fill(d)
    if presmooth:
        from .joint_bilateral import refine_joint_bilateral

        d = refine_joint_bilateral(d, img)
    e = np.maximum(d + off, 0.0)  # ∝ 1 / z
    if extinction_px is None:  # no fog given: optical depth 1 at the median distance
        pos = e[e > 0]
        k = float(np.median(pos)) if pos.size else 1.0
    with np.errstate(divide="ignore"):
        T = np.exp(-k / e).astype(np.float32)  # infinitely far → T = 0
    from ..color import linear_to_srgb

    g = np.ascontiguousarray(linear_to_srgb(np.clip(img, 0.0, 1.0)), np.float32)
    step = max(1, -(-r // (MAX_TAPS // 2)))  # sparse taps: the cost does not grow with the image
    ax = np.arange(-r, r + 1, step)
    oy, ox = np.meshgrid(ax, ax, indexing="ij")
    offsets = np.stack([oy.ravel(), ox.ravel()], 1).astype(np.int64)
    s = r / 2.0
    spatial = np.exp(-(offsets ** 2).sum(1) / (2 * s * s)).astype(np.float32)
    Tm = _mean_transmittance(T, g, offsets, spatial, np.float32(1.0 / (2 * float(sigma_color) ** 2)))
    Tm = np.clip(Tm, 0.0, 1.0)
    out = _disparity_of(Tm, k, off)
    # a window that agrees keeps its own value exactly (float rounding must not move a clean plane)
    same = np.abs(Tm - T) <= 1e-6
    return np.where(same, d, out).astype(np.float32)


def _refine_strided(d, img, right, *, k, off, r, sigma_color, sky_min_fraction, presmooth, work_pixels):
    """:func:`refine_fog_transmittance` on every s-th pixel, its mean transmittance upsampled."""
    import cv2

    from ..color import linear_to_srgb

    h, w = d.shape
    st = int(math.ceil(math.sqrt(h * w / work_pixels)))
    while -(-h // st) * -(-w // st) > work_pixels:
        st += 1
    hl, wl = -(-h // st), -(-w // st)
    c = (st - 1) // 2  # the sample of each s×s block: its centre pixel (NaN and zeros keep their meaning)
    ys = np.minimum(np.arange(hl) * st + c, h - 1)
    xs = np.minimum(np.arange(wl) * st + c, w - 1)
    # disparity, doffs and k = σ·f·B all scale with the width: T = exp(−k / (d + doffs)) is unchanged
    dl = np.ascontiguousarray(d[np.ix_(ys, xs)] / st, np.float32)

    def small(a):
        return np.ascontiguousarray(cv2.resize(np.asarray(a, np.float32), (wl, hl), interpolation=cv2.INTER_AREA))

    il = small(img)
    if right is not None:
        right = as_image(right, "right")
        check_same_size(img, right, "image", "right")
    rl = None if right is None else small(right)
    if k is None:  # no fog given: optical depth 1 at the median matched distance
        e = d + off
        pos = e[np.isfinite(e) & (e > 0)]
        k = float(np.median(pos)) if pos.size else 1.0
    out_l = refine_fog_transmittance(dl, il, extinction_px=k / st, doffs_px=off / st, radius=max(1, round(r / st)),
                                     sigma_color=sigma_color, sky_min_fraction=sky_min_fraction, presmooth=presmooth,
                                     right=rl, work_pixels=None)
    with np.errstate(divide="ignore"):
        Tl = np.exp(-(k / st) / np.maximum(out_l + off / st, 0.0)).astype(np.float32)
    g = np.ascontiguousarray(linear_to_srgb(np.clip(img, 0.0, 1.0)), np.float32)
    gl = np.ascontiguousarray(g[np.ix_(ys, xs)])
    # the matcher's own value where it found one (not a zero: sky or a failed match, decided at the stride)
    e_own = d + off
    with np.errstate(divide="ignore", invalid="ignore"):
        T_own = np.where(np.isfinite(e_own) & (d > max(0.0, -off)), np.exp(-k / np.maximum(e_own, 1e-12)), -1.0)
    Tm = _upsample_transmittance(Tl, gl, g, st, c, np.float32(1.0 / (2 * sigma_color ** 2)),
                                 np.ascontiguousarray(T_own, np.float32), np.empty((h, w), np.float32))
    return _disparity_of(np.clip(Tm, 0.0, 1.0), k, off).astype(np.float32)


def _disparity_of(T, k, off):
    """The disparity whose transmittance is ``T`` (``T = exp(−k / (d + off))``; 0 → the far plane, −off)."""
    with np.errstate(divide="ignore"):
        return np.where(T > 0, k / -np.log(np.minimum(T, np.float32(1 - 1e-7))), 0.0) - off
