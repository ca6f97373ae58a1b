"""Soft circles of confusion at depth discontinuities: no sharp shards along silhouettes (issue 17).

A depth map's edge and the photo's edge rarely coincide: a matcher fattens the nearer
surface by a pixel or two, and even exact depth gives each anti-aliased edge pixel, which
mixes both surfaces' light, one surface's depth. At a wide aperture an in-focus subject
before a blurred background then keeps a seam of *background-coloured* pixels at the
subject's (sharp) circle of confusion — the sharp shards along silhouettes — or blurs
subject-coloured pixels into the background.

:func:`soft_edge_coc` decides those pixels by colour, as a soft matte would. Within
``band_px`` of a jump in the signed circle of confusion (between 4-neighbours, more than
``max(min_jump_px, rel_jump·|CoC|)``), every pixel ``p`` splits its ``(4·band_px+1)²``
window at the midpoint of the signed CoCs within ``band_px`` of it into the near side ``N``
and the far side ``F``, and takes their mean colours ``c_N``, ``c_F`` and mean signed CoCs
``s_N``, ``s_F`` from their pixels **outside the band** (a fattened edge and the mixed pixels
are inside it, so they cannot pull a side's colour towards the other's). The pixel's matte is the projection ``α = ⟨I_p − c_F, c_N − c_F⟩ / |c_N − c_F|²``
(clipped to [0, 1]; the two-colour model of Chuang et al. 2001 and Levin et al. 2008, with
the two colours taken from the depth sides). A pixel whose colour contradicts its depth side
(on the near side with ``α < ½``, or on the far side with ``α > ½``) gets the CoC
``s_F + α (s_N − s_F)``; the others keep theirs (a textured surface keeps its depth).
Where the two sides have nearly the same colour (``|c_N − c_F|`` below ``min_contrast`` of
their mean, or below ``SEPARATION`` times the larger side's RMS colour spread), or the pixel is
no mix of the two (farther than ``|c_N − c_F|/2`` from the line between them), colour says
nothing and the CoC is kept.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from ..errors import StereofxError

__all__ = ["soft_edge_coc", "coc_discontinuities"]

#: half-width (px) of the band and window around a CoC jump
DEFAULT_BAND_PX = 3
#: a jump between neighbours of more than max(MIN_JUMP_PX, REL_JUMP·|CoC|) is a discontinuity
MIN_JUMP_PX = 2.0
REL_JUMP = 0.25
#: smallest colour difference between the sides (relative to their mean brightness) that decides
MIN_CONTRAST = 0.1
#: ... and it must exceed this many times the larger side's RMS colour spread
SEPARATION = 1.5
#: band pixels decided per pass by the numpy reference :func:`_decide` (memory: CHUNK · (4·band+1)² · 4 doubles)
CHUNK = 20000


def coc_discontinuities(signed_coc, *, min_jump_px: float = MIN_JUMP_PX, rel_jump: float = REL_JUMP) -> np.ndarray:
    """Boolean ``(M, N)``: pixels with a 4-neighbour whose signed CoC differs by more than
    ``max(min_jump_px, rel_jump · max(|a|, |b|))``."""
    s = np.asarray(signed_coc, np.float64)
    edge = np.zeros(s.shape, bool)
    for a, b, ea, eb in ((s[:, 1:], s[:, :-1], (slice(None), slice(1, None)), (slice(None), slice(None, -1))),
                         (s[1:, :], s[:-1, :], (slice(1, None), slice(None)), (slice(None, -1), slice(None)))):
        thr = np.maximum(min_jump_px, rel_jump * np.maximum(np.abs(a), np.abs(b)))
        j = np.abs(a - b) > thr
        edge[ea] |= j
        edge[eb] |= j
    return edge


def soft_edge_coc(signed_coc, image, *, band_px: int = DEFAULT_BAND_PX, min_jump_px: float = MIN_JUMP_PX,
                  rel_jump: float = REL_JUMP, min_contrast: float = MIN_CONTRAST) -> np.ndarray:
    """Signed CoC with the pixels near depth discontinuities set by their colour (module doc).

    Parameters
    ----------
    signed_coc : (M, N) float
        Signed circle of confusion (px), larger = nearer (as :func:`reference.bokeh.signed_coc_px`).
    image : (M, N, 3) float
        Linear RGB.
    band_px : int
        Half-width of the band around a jump and of the window that finds both sides.

    Returns
    -------
    (M, N) float64, a new array (equal to the input away from discontinuities).
    """
    s = np.asarray(signed_coc, np.float64)
    img = np.asarray(image)
    if img.ndim != 3 or img.shape[2] != 3:
        raise StereofxError(f"image must have shape (M, N, 3), got {img.shape}")
    if img.dtype not in (np.float32, np.float64):
        img = img.astype(np.float32)  # the kernel reads either float type; no float64 copy of a photo
    if img.shape[:2] != s.shape:
        raise StereofxError(f"signed_coc has shape {s.shape}, the image {img.shape[:2]}")
    b = int(band_px)
    if b < 1:
        raise StereofxError(f"band_px must be an integer ≥ 1, got {band_px!r}")
    out = s.copy()
    band = _band(s, b, min_jump_px, rel_jump)
    if band is None:
        return out
    ys_all, xs_all = np.nonzero(band)
    core = ~band
    # compiled, one band pixel per iteration (the numpy :func:`_decide` below is the same rule,
    # kept as the readable reference the tests compare against; it was ~100× slower at 1 Mpx)
    _decide_kernel(s, np.ascontiguousarray(img), core, out, ys_all.astype(np.int64), xs_all.astype(np.int64), b,
                   float(min_jump_px), float(min_contrast), float(SEPARATION))
    return out


def _band(s, b, min_jump_px, rel_jump):
    """Pixels within ``b`` of a CoC jump (boolean ``(M, N)``), or None where there is no jump."""
    edge = coc_discontinuities(s, min_jump_px=min_jump_px, rel_jump=rel_jump)
    if not edge.any():
        return None
    from scipy import ndimage

    return ndimage.binary_dilation(edge, structure=np.ones((3, 3), bool), iterations=b)


def _soft_edge_coc_numpy(signed_coc, image, *, band_px: int = DEFAULT_BAND_PX, min_jump_px: float = MIN_JUMP_PX,
                         rel_jump: float = REL_JUMP, min_contrast: float = MIN_CONTRAST) -> np.ndarray:
    """:func:`soft_edge_coc` through the vectorised numpy :func:`_decide` (test reference)."""
    s = np.asarray(signed_coc, np.float64)
    img = np.asarray(image, np.float64)
    b = int(band_px)
    out = s.copy()
    band = _band(s, b, min_jump_px, rel_jump)
    if band is None:
        return out
    ys_all, xs_all = np.nonzero(band)
    core = ~band
    for c0 in range(0, ys_all.size, CHUNK):  # bounded memory: (chunk, window, 3) at a time
        _decide(s, img, core, out, ys_all[c0:c0 + CHUNK], xs_all[c0:c0 + CHUNK], b, min_jump_px, min_contrast)
    return out


@njit(parallel=True, cache=True, fastmath=False)
def _decide_kernel(s, img, core, out, ys, xs, b, min_jump_px, min_contrast, separation):
    """:func:`_decide` for every band pixel: the same window (clamped borders, so a border
    pixel counts once per offset that lands on it), sides, tests and matte."""
    h, w = s.shape
    r = 2 * b
    for i in prange(ys.size):
        y = ys[i]
        x = xs[i]
        lo = np.inf
        hi = -np.inf
        for dy in range(-b, b + 1):
            yy = min(max(y + dy, 0), h - 1)
            for dx in range(-b, b + 1):
                xx = min(max(x + dx, 0), w - 1)
                v = s[yy, xx]
                lo = min(lo, v)
                hi = max(hi, v)
        mid = 0.5 * (lo + hi)
        n_n = 0
        n_f = 0
        cn0 = cn1 = cn2 = 0.0
        cf0 = cf1 = cf2 = 0.0
        sn = sf = 0.0
        for dy in range(-r, r + 1):
            yy = min(max(y + dy, 0), h - 1)
            for dx in range(-r, r + 1):
                xx = min(max(x + dx, 0), w - 1)
                if not core[yy, xx]:
                    continue
                v = s[yy, xx]
                if v > mid:
                    n_n += 1
                    cn0 += img[yy, xx, 0]
                    cn1 += img[yy, xx, 1]
                    cn2 += img[yy, xx, 2]
                    sn += v
                else:
                    n_f += 1
                    cf0 += img[yy, xx, 0]
                    cf1 += img[yy, xx, 1]
                    cf2 += img[yy, xx, 2]
                    sf += v
        if n_n == 0 or n_f == 0 or not (hi - lo > min_jump_px):
            continue
        cn0 /= n_n
        cn1 /= n_n
        cn2 /= n_n
        cf0 /= n_f
        cf1 /= n_f
        cf2 /= n_f
        sn /= n_n
        sf /= n_f
        d0 = cn0 - cf0
        d1 = cn1 - cf1
        d2_ = cn2 - cf2
        d2 = d0 * d0 + d1 * d1 + d2_ * d2_
        dist = np.sqrt(d2)
        scale = 0.5 * ((cn0 + cf0) + (cn1 + cf1) + (cn2 + cf2)) / 3.0
        if not (dist > min_contrast * max(scale, 1e-6)):
            continue
        vn = 0.0
        vf = 0.0
        for dy in range(-r, r + 1):
            yy = min(max(y + dy, 0), h - 1)
            for dx in range(-r, r + 1):
                xx = min(max(x + dx, 0), w - 1)
                if not core[yy, xx]:
                    continue
                if s[yy, xx] > mid:
                    e0 = img[yy, xx, 0] - cn0
                    e1 = img[yy, xx, 1] - cn1
                    e2 = img[yy, xx, 2] - cn2
                    vn += e0 * e0 + e1 * e1 + e2 * e2
                else:
                    e0 = img[yy, xx, 0] - cf0
                    e1 = img[yy, xx, 1] - cf1
                    e2 = img[yy, xx, 2] - cf2
                    vf += e0 * e0 + e1 * e1 + e2 * e2
        spread = max(np.sqrt(vn / n_n), np.sqrt(vf / n_f))
        if not (dist > separation * spread):
            continue
        p0 = img[y, x, 0] - cf0
        p1 = img[y, x, 1] - cf1
        p2 = img[y, x, 2] - cf2
        alpha = (p0 * d0 + p1 * d1 + p2 * d2_) / max(d2, 1e-12)
        alpha = min(max(alpha, 0.0), 1.0)
        q0 = p0 - alpha * d0
        q1 = p1 - alpha * d1
        q2 = p2 - alpha * d2_
        if not (np.sqrt(q0 * q0 + q1 * q1 + q2 * q2) < 0.5 * dist):
            continue
        own = s[y, x]
        if (own > mid and alpha < 0.5) or (own <= mid and alpha > 0.5):
            out[y, x] = sf + alpha * (sn - sf)


def _decide(s, img, core, out, ys, xs, b, min_jump_px, min_contrast):
    """:func:`soft_edge_coc` on the band pixels ``(ys, xs)``, written into ``out``."""
    h, w = s.shape
    r = 2 * b  # the sides' colours come from outside the band, so the window reaches past it
    offs = [(dy, dx) for dy in range(-r, r + 1) for dx in range(-r, r + 1)]
    # window values of every band pixel: (n, K) CoCs and (n, K, 3) colours (clamped borders)
    yy = np.clip(ys[:, None] + np.array([o[0] for o in offs])[None, :], 0, h - 1)
    xx = np.clip(xs[:, None] + np.array([o[1] for o in offs])[None, :], 0, w - 1)
    ws = s[yy, xx]
    wc = img[yy, xx]
    inner = (np.abs(yy - ys[:, None]) <= b) & (np.abs(xx - xs[:, None]) <= b)
    lo = np.where(inner, ws, np.inf).min(axis=1)
    hi = np.where(inner, ws, -np.inf).max(axis=1)
    mid = 0.5 * (lo + hi)
    # each side's colour from its pixels outside the band: a fattened edge or mixed pixels are all
    # inside it, so they cannot pull the side's colour towards the other side's
    wcore = core[yy, xx]
    near = (ws > mid[:, None]) & wcore
    far = (ws <= mid[:, None]) & wcore
    n_n, n_f = near.sum(axis=1), far.sum(axis=1)
    ok = (n_n > 0) & (n_f > 0) & (hi - lo > min_jump_px)
    c_n = (wc * near[..., None]).sum(axis=1) / np.maximum(n_n, 1)[:, None]
    c_f = (wc * far[..., None]).sum(axis=1) / np.maximum(n_f, 1)[:, None]
    s_n = (ws * near).sum(axis=1) / np.maximum(n_n, 1)
    s_f = (ws * far).sum(axis=1) / np.maximum(n_f, 1)
    d = c_n - c_f
    d2 = (d * d).sum(axis=1)
    scale = 0.5 * (c_n + c_f).mean(axis=1)
    ok &= np.sqrt(d2) > min_contrast * np.maximum(scale, 1e-6)
    # colour decides only when the sides differ more than they vary within (RMS spread) and the
    # pixel lies near the line between them (a mix of the two, not a third colour)
    spread_n = np.sqrt((((wc - c_n[:, None]) ** 2).sum(axis=2) * near).sum(axis=1) / np.maximum(n_n, 1))
    spread_f = np.sqrt((((wc - c_f[:, None]) ** 2).sum(axis=2) * far).sum(axis=1) / np.maximum(n_f, 1))
    ok &= np.sqrt(d2) > SEPARATION * np.maximum(spread_n, spread_f)
    px = img[ys, xs]
    alpha_raw = ((px - c_f) * d).sum(axis=1) / np.maximum(d2, 1e-12)
    alpha = np.clip(alpha_raw, 0.0, 1.0)
    resid = np.sqrt(((px - c_f - alpha[:, None] * d) ** 2).sum(axis=1))
    ok &= resid < 0.5 * np.sqrt(d2)
    new = s_f + alpha * (s_n - s_f)
    # only pixels whose colour contradicts their depth side move (a textured side keeps its depth)
    own = s[ys, xs]
    flip = ok & (((own > mid) & (alpha < 0.5)) | ((own <= mid) & (alpha > 0.5)))
    out[ys[flip], xs[flip]] = new[flip]
