"""Iterative (coarse-to-fine) SGM after Hermann & Klette (2012), as SPEC §1 describes it.

No public code of iSGM exists; this is a faithful "iterative SGM" under the published
description:

1. an image pyramid (factor 2 per level, area averaging);
2. full-range SGM at the coarsest level;
3. at each finer level the coarser disparity is doubled and upsampled, and every pixel
   searches only a narrow band ``[min − band, max + band]`` of the upsampled values in
   its 5×5 neighbourhood (so depth edges keep both sides); labels outside the band get
   the largest data cost, so structures found at coarse levels (where thin objects are
   wide enough to match) survive at full resolution. Pixels without a coarse value
   search the full range;
4. path weights favour the horizontal directions (default horizontal 2, vertical and
   diagonal 1), as Hermann & Klette weight paths for driver-assistance images.

The checks (left–right, uniqueness, speckles) run at every level.

Reference: S. Hermann, R. Klette, "Iterative semi-global matching for robust driver
assistance systems", ACCV 2012, LNCS 7726, pp. 465–478.
"""

from __future__ import annotations

import numpy as np

from ..errors import StereofxError

__all__ = ["isgm", "band_limits"]


def band_limits(prior, *, band: int, max_disparity: int, size: int = 5):
    """Per-pixel search band ``(lo, hi)`` (int32, inclusive) around a prior disparity with NaN."""
    import scipy.ndimage as ndi

    p = np.asarray(prior, dtype=np.float32)
    lo = ndi.minimum_filter(np.where(np.isfinite(p), p, np.inf), size=size, mode="nearest")
    hi = ndi.maximum_filter(np.where(np.isfinite(p), p, -np.inf), size=size, mode="nearest")
    unknown = ~np.isfinite(lo)
    lo = np.where(unknown, 0, np.floor(lo) - band)
    hi = np.where(unknown, max_disparity, np.ceil(hi) + band)
    return np.clip(lo, 0, max_disparity).astype(np.int32), np.clip(hi, 0, max_disparity).astype(np.int32)


def _mask_band(q, lo, hi, worst):
    d = np.arange(q.shape[2], dtype=np.int32)[None, None, :]
    out = q.copy()
    out[(d < lo[..., None]) | (d > hi[..., None])] = worst
    return out


def isgm(left, right, *, cost: str = "census", max_disparity: int = 64, levels: int = 3, band: int = 2,
         radius=None, paths: int = 8, c1: float | None = None, p2: float | None = None, edge_threshold: float = 8.0,
         path_weights=(2, 1, 1), subpixel: str = "parabola", lr_tolerance: float | None = 1.0,
         uniqueness: float = 0.05, speckle_size: int | None = None, speckle_diff: float = 1.0,
         median: bool = True) -> np.ndarray:
    """Coarse-to-fine SGM: each level searches a band around the upsampled coarser result.

    Parameters
    ----------
    left, right : (M, N, 3) float32 linear RGB
        Rectified pair, left is the base image.
    cost : str
        Data cost (:data:`reference.stereo.COSTS`).
    max_disparity : int
        Labels ``0 … max_disparity`` at full resolution.
    levels : int
        Pyramid levels (1 = plain SGM); fewer are used if the coarsest would be
        smaller than 16 pixels or search fewer than 4 disparities.
    band : int
        Half-width of the search band around the coarse estimate, pixels at the finer level.
    path_weights : (int, int, int)
        Horizontal, vertical, diagonal path weights.
    Other parameters
        As :func:`reference.stereo.sgm.sgm`.

    Returns
    -------
    (M, N) float32
        Disparity, NaN invalid.
    """
    import cv2

    from ..progress import progress
    from .costs import to_gray
    from .sgm import _sweeps, finish, quantized_cost

    if int(levels) != levels or levels < 1:
        raise StereofxError(f"levels must be an integer ≥ 1, got {levels!r}")
    if int(band) != band or band < 0:
        raise StereofxError(f"band must be an integer ≥ 0, got {band!r}")
    gl0, gr0 = to_gray(left, "left image"), to_gray(right, "right image")
    m, n = gl0.shape
    nlev = 1
    while (nlev < levels and min(m, n) >> nlev >= 16 and (max_disparity >> nlev) >= 4):
        nlev += 1
    grays = [(gl0, gr0)]
    for _ in range(1, nlev):
        a, b = grays[-1]
        size = ((a.shape[1] + 1) // 2, (a.shape[0] + 1) // 2)
        grays.append((cv2.resize(a, size, interpolation=cv2.INTER_AREA),
                      cv2.resize(b, size, interpolation=cv2.INTER_AREA)))
    prior = None
    with progress(nlev, "isgm") as bar:
        for k in range(nlev - 1, -1, -1):
            gl, gr = grays[k]
            dmax_k = min(int(np.ceil(max_disparity / 2**k)), gl.shape[1] - 1)
            q, scale, dc1, dp2 = quantized_cost(gl, gr, cost=cost, max_disparity=dmax_k, radius=radius)
            if prior is not None:
                up = cv2.resize(prior, (gl.shape[1], gl.shape[0]), interpolation=cv2.INTER_NEAREST) * 2.0
                lo, hi = band_limits(up, band=band, max_disparity=dmax_k)
                q = _mask_band(q, lo, hi, int(q.max()))
            cc1 = dc1 if c1 is None else float(c1)
            cp2 = dp2 if p2 is None else float(p2)
            two = _sweeps(q, gl, paths=paths, c1=cc1 * scale, p2=max(cp2, cc1) * scale,
                          edge_threshold=edge_threshold, path_weights=path_weights)
            del q
            ss = speckle_size if speckle_size is None else max(0, int(speckle_size) >> (2 * k))
            prior = finish(two, max_disparity=dmax_k, subpixel=subpixel, lr_tolerance=lr_tolerance,
                           uniqueness=uniqueness, speckle_size=ss, speckle_diff=speckle_diff, median=median)
            bar.update(note=f"level {k}")
    return prior
