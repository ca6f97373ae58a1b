"""Hidden background behind foreground edges, for partial occlusion (beyond the thesis).

A blurred foreground edge is semi-transparent: through its inner fringe one should
see the background that the photo never recorded (it was hidden behind the object).
Without it the fringe is filled by normalisation with foreground colour alone, which
leaves a sharp inner edge, or darkens where nothing is normalised. We extend every
farther surface *behind* the nearer one by a morphological push: step by step (8-
neighbourhood), a foreground pixel ``p`` that has a neighbour whose (visible or
already extended) surface lies behind it by more than ``threshold_px`` of signed
circle of confusion receives that surface — colour and depth averaged over the
neighbours that share the farthest depth — up to ``max(R_p, R_hidden)`` steps from the
edge, ``R`` the CoC radii: exactly the band in which either blur can reveal it.
The extended pixels are extra light sources at the hidden depth; the occlusion rule
hides them wherever the foreground is opaque. This is the layered-disocclusion idea
of Kraus & Strengert ("Depth-of-field rendering by pyramidal image processing",
Eurographics 2007) and Lee et al. ("Real-time lens blur effects and focus control",
SIGGRAPH 2010), done here with a distance-limited push instead of a pyramid.
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["extend_background"]


@njit(cache=True)
def _candidate(signed, hs, hrgb, rgb, y, x, threshold, step, out_rgb):
    """Best (farthest) hidden surface offered to pixel (y, x) by its 8 neighbours; NaN if none."""
    h, w = signed.shape
    sp = signed[y, x]
    best = np.inf
    for dy in range(-1, 2):
        for dx in range(-1, 2):
            if dy == 0 and dx == 0:
                continue
            yy = y + dy
            xx = x + dx
            if yy < 0 or yy >= h or xx < 0 or xx >= w:
                continue
            q = hs[yy, xx]
            if np.isnan(q):
                q = signed[yy, xx]
            if q < sp - threshold and q < best:
                best = q
    if best == np.inf:
        return np.nan
    if step > 0.5 * max(abs(sp), abs(best)) + 1.0:
        return np.nan
    n = 0
    r = 0.0
    g = 0.0
    b = 0.0
    for dy in range(-1, 2):
        for dx in range(-1, 2):
            if dy == 0 and dx == 0:
                continue
            yy = y + dy
            xx = x + dx
            if yy < 0 or yy >= h or xx < 0 or xx >= w:
                continue
            if not np.isnan(hs[yy, xx]):
                q = hs[yy, xx]
                src = hrgb
            else:
                q = signed[yy, xx]
                src = rgb
            if q <= best + 0.5 * threshold:
                n += 1
                r += src[yy, xx, 0]
                g += src[yy, xx, 1]
                b += src[yy, xx, 2]
    out_rgb[0] = r / n
    out_rgb[1] = g / n
    out_rgb[2] = b / n
    return best


@njit(cache=True)
def _extend(signed, rgb, threshold, max_steps):
    h, w = signed.shape
    hs = np.full((h, w), np.nan)
    hrgb = np.zeros((h, w, 3))
    step_of = np.zeros((h, w), np.int32)
    seen = np.zeros((h, w), np.int32)  # last step a pixel was queued as a candidate
    # Step-1 candidates: pixels with a neighbour behind them.
    cand = np.empty(h * w, np.int64)
    nc = 0
    for y in range(h):
        for x in range(w):
            sp = signed[y, x]
            hit = False
            for dy in range(-1, 2):
                for dx in range(-1, 2):
                    yy = y + dy
                    xx = x + dx
                    if 0 <= yy < h and 0 <= xx < w and signed[yy, xx] < sp - threshold:
                        hit = True
            if hit:
                cand[nc] = y * w + x
                nc += 1
    new_idx = np.empty(h * w, np.int64)
    new_s = np.empty(h * w)
    new_rgb = np.empty((h * w, 3))
    tmp = np.empty(3)
    for step in range(1, max_steps + 1):
        nn = 0
        for i in range(nc):
            y = cand[i] // w
            x = cand[i] % w
            if not np.isnan(hs[y, x]):
                continue
            best = _candidate(signed, hs, hrgb, rgb, y, x, threshold, step, tmp)
            if np.isnan(best):
                continue
            new_idx[nn] = cand[i]
            new_s[nn] = best
            new_rgb[nn, 0] = tmp[0]
            new_rgb[nn, 1] = tmp[1]
            new_rgb[nn, 2] = tmp[2]
            nn += 1
        if nn == 0:
            break
        nc = 0
        for i in range(nn):
            y = new_idx[i] // w
            x = new_idx[i] % w
            hs[y, x] = new_s[i]
            hrgb[y, x, 0] = new_rgb[i, 0]
            hrgb[y, x, 1] = new_rgb[i, 1]
            hrgb[y, x, 2] = new_rgb[i, 2]
            step_of[y, x] = step
        for i in range(nn):
            y = new_idx[i] // w
            x = new_idx[i] % w
            for dy in range(-1, 2):
                for dx in range(-1, 2):
                    yy = y + dy
                    xx = x + dx
                    if 0 <= yy < h and 0 <= xx < w and np.isnan(hs[yy, xx]) and seen[yy, xx] != step:
                        seen[yy, xx] = step
                        cand[nc] = yy * w + xx
                        nc += 1
    return hs, hrgb, step_of


def extend_background(image, signed_coc, *, threshold_px: float = 1.0, max_steps: int | None = None):
    """Hidden surfaces behind foreground edges.

    Parameters
    ----------
    image : (M, N, 3) float
        Linear light.
    signed_coc : (M, N) float
        Signed CoC in pixels, larger = nearer (:func:`reference.bokeh.coc.signed_coc_px`).
    threshold_px : float
        A neighbour counts as "behind" when its signed CoC is smaller by more than this.
    max_steps : int, optional
        Cap on the extension width (default: half the largest CoC + 2).

    Returns
    -------
    hidden_signed : (M, N) float64, NaN where nothing is hidden
    hidden_rgb : (M, N, 3) float64
    steps : (M, N) int32 distance (in pushes) from the visible edge, 0 where none
    """
    s = np.ascontiguousarray(signed_coc, dtype=np.float64)
    if max_steps is None:
        max_steps = int(np.ceil(0.5 * float(np.nanmax(np.abs(s))) if s.size else 0)) + 2
    return _extend(s, np.ascontiguousarray(image, dtype=np.float64), float(threshold_px), int(max_steps))
