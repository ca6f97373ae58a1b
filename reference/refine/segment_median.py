"""Segment-constrained median refinement for fog (thesis §4.3).

Pipeline (SPEC §2): mean-shift segmentation of the base image
(:func:`reference.refine.segmentation.segment`), sky rule (4.1), left-band outlier removal
(4.2)–(4.3), then the segment-constrained median (4.4)
``D_refined(p) = median{ D_pre(q) valid : q ∈ W_p ∩ S_p }`` run once over every pixel and
then repeatedly over the pixels still missing until none is left.

The median is exact (quickselect over the window's valid same-segment values, numba,
parallel over rows). Two cases the thesis leaves open are defined here: a missing pixel
whose window never meets a valid pixel of its own segment (a segment without any valid
disparity) is filled, once no same-segment progress is possible, by the median over the
window regardless of segment; an all-missing map becomes 0 (infinitely far).
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from ..errors import StereofxError
from ._common import finish, inputs, int_option
from .rules import C_RELAX, T_OUTLIER, T_SKY, remove_left_band_outliers, sky_rule

__all__ = ["segment_median", "segment_median_pass", "refine_segment_median"]


@njit(cache=True)
def _select(buf, n, k):
    """k-th smallest of buf[:n] (0-based), partially reordering buf (Hoare quickselect)."""
    lo = 0
    hi = n - 1
    while lo < hi:
        pivot = buf[(lo + hi) // 2]
        i = lo
        j = hi
        while i <= j:
            while buf[i] < pivot:
                i += 1
            while buf[j] > pivot:
                j -= 1
            if i <= j:
                t = buf[i]
                buf[i] = buf[j]
                buf[j] = t
                i += 1
                j -= 1
        if k <= j:
            hi = j
        elif k >= i:
            lo = i
        else:
            return buf[k]
    return buf[k]


@njit(cache=True)
def _median(buf, n):
    h = n // 2
    upper = _select(buf, n, h)
    if n % 2 == 1:
        return upper
    lower = buf[0]
    for i in range(1, h):  # after selection, buf[:h] holds the h smallest values
        if buf[i] > lower:
            lower = buf[i]
    return 0.5 * (lower + upper)


@njit(parallel=True, cache=True)
def _median_kernel(d, labels, target, k, use_labels, out):
    m, n = d.shape
    w = 2 * k + 1
    for y in prange(m):
        buf = np.empty(w * w, np.float32)
        for x in range(n):
            if not target[y, x]:
                out[y, x] = d[y, x]
                continue
            lab = labels[y, x]
            cnt = 0
            for yy in range(max(0, y - k), min(m, y + k + 1)):
                for xx in range(max(0, x - k), min(n, x + k + 1)):
                    v = d[yy, xx]
                    if v == v and (not use_labels or labels[yy, xx] == lab):
                        buf[cnt] = v
                        cnt += 1
            out[y, x] = _median(buf, cnt) if cnt > 0 else np.nan


def segment_median_pass(disparity, labels, *, k: int, target=None, use_labels: bool = True) -> np.ndarray:
    """One pass of (4.4): each target pixel gets the median of valid same-segment values in its window.

    Parameters
    ----------
    disparity : ndarray, (M, N) float32, NaN missing.
    labels : ndarray, (M, N) int segment labels.
    k : int
        Window half-width; the window is ``(2k+1)²``.
    target : ndarray of bool, optional
        Pixels to compute (others are copied); default all.
    use_labels : bool
        False drops the segment restriction (a plain masked median).

    Returns
    -------
    ndarray, float32 (M, N); NaN where a target pixel found no valid value.
    """
    d = np.ascontiguousarray(disparity, dtype=np.float32)
    lab = np.ascontiguousarray(labels, dtype=np.int32)
    if lab.shape != d.shape:
        raise StereofxError(f"labels have shape {lab.shape} but disparity has {d.shape}")
    tgt = np.ones(d.shape, np.uint8) if target is None else np.ascontiguousarray(target, dtype=np.uint8)
    out = np.empty_like(d)
    _median_kernel(d, lab, tgt, int(k), bool(use_labels), out)
    return out


def segment_median(disparity, labels, *, k: int, max_iterations: int = 100000) -> tuple[np.ndarray, int]:
    """(4.4) with the thesis' iteration: one pass over all pixels, then passes over the
    still-missing pixels until no gap is left.

    Returns ``(dense disparity, number of passes)``. Only missing pixels whose window gained
    a value in the previous pass are recomputed (a missing pixel's result depends on its
    window alone, and valid values never change after the first pass, so the others would
    come out missing again: the same result as recomputing every hole, at 12 MP 126 passes
    over the whole band of stuck holes otherwise).
    """
    import cv2

    d = np.ascontiguousarray(disparity, dtype=np.float32)
    if not np.isfinite(d).any():
        return np.zeros_like(d), 0
    cur = segment_median_pass(d, labels, k=k)
    passes = 1
    kernel = np.ones((2 * k + 1, 2 * k + 1), np.uint8)

    def near(mask):
        return cv2.dilate(mask.view(np.uint8), kernel, borderType=cv2.BORDER_CONSTANT, borderValue=0) > 0

    prev_hole = None
    while passes < max_iterations:
        hole = ~np.isfinite(cur)
        if not hole.any():
            break
        # after the full pass every valid value may have changed; later, only the new fills
        changed = ~hole if prev_hole is None else prev_hole & ~hole
        target = hole & near(changed)
        nxt = segment_median_pass(cur, labels, k=k, target=target)
        passes += 1
        if not np.isfinite(nxt[target]).any():
            # No same-segment value reaches any hole: relax the segment restriction this pass
            # (over every hole a valid value reaches).
            reach = hole & near(~hole)
            nxt = segment_median_pass(cur, labels, k=k, target=reach, use_labels=False)
            if not np.isfinite(nxt[reach]).any():
                break  # nothing can change any more (k = 0)
        prev_hole = hole
        cur = nxt
    return finish(cur), passes


def refine_segment_median(disparity, image, *, k: int = 5, sky: bool = True, sky_threshold: float = T_SKY,
                          sky_encoded: bool = True, left_band: bool = True, relax: float = C_RELAX, outlier: float = T_OUTLIER,
                          bin_size: float | None = None, bandwidth: float | None = None, segments=None,
                          confidence=None) -> np.ndarray:
    """Segment-constrained median refinement (fog, thesis §4.3).

    Parameters
    ----------
    disparity : array_like, (M, N)
        Raw disparity in pixels, NaN missing.
    image : array_like, (M, N, 3)
        Base image, linear RGB.
    k : int
        Median window half-width (4.4), a user parameter in the thesis; default 5 (11×11).
    sky : bool
        Apply the sky rule (4.1) with ``sky_threshold`` (× Gmax) on the sRGB-encoded blue
        value (``sky_encoded=False``: on the linear value).
    left_band : bool
        Apply the left-band outlier removal (4.2)–(4.3) with ``relax`` (× Ncols) and
        ``outlier`` (× dmax).
    bin_size, bandwidth : float, optional
        Mean-shift histogram bin size and kernel radius (0–255 scale), see
        :func:`~reference.refine.segmentation.segment`.
    segments : array_like of int, (M, N), optional
        Ready segment labels instead of the mean-shift segmentation.
    confidence : array_like, (M, N), optional
        Pixels with confidence 0 are treated as missing before refinement.

    Returns
    -------
    ndarray, float32 (M, N), dense.
    """
    from .segmentation import BIN_SIZE, segment

    d, img = inputs(disparity, image)
    k = int_option(k, "k", low=0)
    if confidence is not None:
        from ..validation import as_mask

        d[as_mask(confidence, "confidence", shape=d.shape) <= 0] = np.nan
    from ..progress import progress

    bar = progress(2, "segment-median")
    if segments is None:
        labels = segment(img, bin_size=BIN_SIZE if bin_size is None else bin_size, bandwidth=bandwidth)
    else:
        labels = np.asarray(segments)
        if labels.shape != d.shape or not np.issubdtype(labels.dtype, np.integer):
            raise StereofxError(f"segments must be integer labels of shape {d.shape}, got {labels.dtype} {labels.shape}")
    if sky:
        d = sky_rule(d, img, threshold=sky_threshold, encoded=sky_encoded)
    if left_band:
        d = remove_left_band_outliers(d, relax=relax, outlier=outlier)
    bar.update(note="segmented")
    with bar:
        out, _ = segment_median(d, labels, k=k)
        bar.update(note="median")
    return out
