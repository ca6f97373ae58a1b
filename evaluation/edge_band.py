"""Edge-band error: how an effect does within a few pixels of the ground truth's depth discontinuities (issue 17).

Halos, rims and shards live in a thin band around silhouettes, where a whole-image PSNR
hardly sees them (a 3-px band around a portrait's outline is ~3 % of the pixels). The band
here is defined by the **ground-truth** depth only, never by the method's own depth, so
methods that move edges are scored on the same pixels:

* :func:`depth_discontinuities` — pixels with a 4-neighbour whose inverse depth (disparity up to
  a constant) differs by more than ``rel_jump`` of the larger one: a relative jump, so one
  threshold serves metres and pixels of disparity; sky (``+inf``, inverse depth 0) against a
  surface always jumps; NaN (unknown) pixels are no edge;
* :func:`edge_band` — those pixels grown by ``width_px`` (8-neighbourhood, both sides);
* :func:`band_scores` — PSNR on the 8-bit sRGB outputs (as :func:`evaluation.realism.psnr_8bit`)
  and the mean absolute error in 8-bit code values, inside the band and outside it.
"""

from __future__ import annotations

import numpy as np

from reference.errors import StereofxError

__all__ = ["depth_discontinuities", "edge_band", "band_scores", "DEFAULT_REL_JUMP", "DEFAULT_WIDTH_PX"]

#: an inverse-depth jump of 10 % between neighbours is a discontinuity (a slanted plane seen at
#: 320 px changes by far less per pixel)
DEFAULT_REL_JUMP = 0.10
#: half-width of the band (px)
DEFAULT_WIDTH_PX = 3


def depth_discontinuities(depth=None, *, disparity=None, rel_jump: float = DEFAULT_REL_JUMP) -> np.ndarray:
    """Boolean ``(M, N)``: discontinuity pixels of a ground-truth ``depth`` (m, ``+inf`` sky) or ``disparity`` (px)."""
    if (depth is None) == (disparity is None):
        raise StereofxError("give depth or disparity (one of them)")
    if depth is not None:
        z = np.asarray(depth, np.float64)
        inv = np.where(np.isposinf(z), 0.0, 1.0 / np.where(np.isfinite(z) & (z > 0), z, np.nan))
    else:
        d = np.asarray(disparity, np.float64)
        inv = np.where(np.isposinf(d), np.nan, d)
    if inv.ndim != 2:
        raise StereofxError(f"depth/disparity must be (M, N), got shape {inv.shape}")
    if not 0 < float(rel_jump) < 1:
        raise StereofxError(f"rel_jump must be in (0, 1), got {rel_jump!r}")
    edge = np.zeros(inv.shape, bool)
    for a, b, ea, eb in ((inv[:, 1:], inv[:, :-1], np.s_[:, 1:], np.s_[:, :-1]),
                         (inv[1:, :], inv[:-1, :], np.s_[1:, :], np.s_[:-1, :])):
        with np.errstate(invalid="ignore"):
            j = np.abs(a - b) > rel_jump * np.maximum(np.abs(a), np.abs(b))
        j &= np.isfinite(a) & np.isfinite(b)
        edge[ea] |= j
        edge[eb] |= j
    return edge


def edge_band(depth=None, *, disparity=None, width_px: int = DEFAULT_WIDTH_PX,
              rel_jump: float = DEFAULT_REL_JUMP) -> np.ndarray:
    """Boolean ``(M, N)``: pixels within ``width_px`` of a ground-truth discontinuity."""
    from scipy import ndimage

    w = int(width_px)
    if w < 0:
        raise StereofxError(f"width_px must be ≥ 0, got {width_px!r}")
    edge = depth_discontinuities(depth, disparity=disparity, rel_jump=rel_jump)
    if w == 0 or not edge.any():
        return edge
    return ndimage.binary_dilation(edge, structure=np.ones((3, 3), bool), iterations=w)


from reference.quality import psnr_of_mse  # noqa: E402
from reference.quality import quantise_8bit as _q8  # noqa: E402  (the 8-bit outputs, as psnr_8bit compares them)


def band_scores(reference, image, band) -> dict:
    """``{"band_psnr_db", "band_mae8", "rest_psnr_db", "rest_mae8", "band_share"}`` on the 8-bit outputs."""
    r, e = _q8(reference), _q8(image)
    if r.shape != e.shape:
        raise StereofxError(f"reference is {r.shape}, image {e.shape}")
    m = np.asarray(band, bool)
    if m.shape != r.shape[:2]:
        raise StereofxError(f"band is {m.shape}, images {r.shape[:2]}")
    out = {"band_share": float(m.mean())}
    for name, sel in (("band", m), ("rest", ~m)):
        if not sel.any():
            out[f"{name}_psnr_db"] = out[f"{name}_mae8"] = float("nan")
            continue
        d = r[sel] - e[sel]
        mse = float(np.mean(d ** 2)) / 255.0 ** 2
        out[f"{name}_psnr_db"] = psnr_of_mse(mse)
        out[f"{name}_mae8"] = float(np.mean(np.abs(d)))
    return out
