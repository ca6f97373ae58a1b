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
#: band pixels decided per pass (memory: CHUNK · (2·band+1)² · 4 doubles)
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
    img = np.asarray(image, np.float64)
    if img.shape[:2] != s.shape:
        raise StereofxError(f"signed_coc has shape {s.shape}, the image {img.shape[:2]}")
    b = int(band_px)
    if b < 1:
        raise StereofxError(f"band_px must be an integer ≥ 1, got {band_px!r}")
    out = s.copy()
    edge = coc_discontinuities(s, min_jump_px=min_jump_px, rel_jump=rel_jump)
    if not edge.any():
        return out
    from scipy import ndimage

    band = ndimage.binary_dilation(edge, structure=np.ones((3, 3), bool), iterations=b)
    ys_all, xs_all = np.nonzero(band)
    core = ~band
    for c0 in range(0, ys_all.size, CHUNK):  # bounded memory: (chunk, window, 3) at a time
        _decide(s, img, core, out, ys_all[c0:c0 + CHUNK], xs_all[c0:c0 + CHUNK], b, min_jump_px, min_contrast)
    return out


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
