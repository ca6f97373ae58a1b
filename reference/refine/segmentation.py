"""Mean-shift colour segmentation on an L*a*b* histogram (thesis §3.3 and §4.3, step 1).

Following the thesis (after Comaniciu & Meer 2002, "Mean shift: a robust approach toward
feature space analysis", PAMI 24(5), and the histogram variant of its ref. [102]):

1. Convert the base image to L*a*b* and scale each channel to ``[0, Gmax]`` with
   ``Gmax = 255`` (L*·255/100, a* + 128, b* + 128, clipped).
2. Build a 3-D colour histogram with bin size ``0.125·Gmax − 1`` per axis; spatial
   position is *not* a feature, so a segment may be disconnected.
3. From the centroid of every non-empty bin, climb by mean shift with a flat kernel of
   radius ``bandwidth`` over the count-weighted bin centroids until the shift is below
   1e-3 of the bandwidth (or 100 steps).
4. Modes closer than ``bandwidth/2`` merge; bins whose climbs end in the same merged
   mode form one class, and a class's pixels form one segment.

Labels are ordered by segment size (0 = largest). The result is an over-segmentation,
which the segment-constrained median prefers.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from ..validation import as_image, positive

__all__ = ["segment", "segment_preview", "lab_features", "GMAX", "BIN_SIZE"]

GMAX = 255.0
#: Thesis bin size ``0.125·Gmax − 1`` per axis (≈ 30.9 on the 0–255 scale).
BIN_SIZE = 0.125 * GMAX - 1.0


def lab_features(image) -> np.ndarray:
    """(M, N, 3) float32 L*a*b* with every channel scaled to ``[0, 255]`` (step 1)."""
    from ..color import rgb_to_lab

    img = as_image(image)
    lab = rgb_to_lab(np.minimum(img, 1.0))
    f = np.empty(lab.shape, np.float32)
    f[..., 0] = lab[..., 0] * (GMAX / 100.0)
    f[..., 1] = lab[..., 1] + 128.0
    f[..., 2] = lab[..., 2] + 128.0
    return np.clip(f, 0.0, GMAX)


@njit(parallel=True, cache=True)
def _bin_pixels(img, mat, white, bin_size, nb, flat, feats):
    """Per pixel: L*a*b* (scaled to 0–255) and flat histogram bin index (fused for speed)."""
    m, n = img.shape[0], img.shape[1]
    d = 6.0 / 29.0
    for y in prange(m):
        for x in range(n):
            r = min(img[y, x, 0], 1.0)
            g = min(img[y, x, 1], 1.0)
            b = min(img[y, x, 2], 1.0)
            f = np.empty(3)
            for c in range(3):
                t = (mat[c, 0] * r + mat[c, 1] * g + mat[c, 2] * b) / white[c]
                f[c] = np.cbrt(t) if t > d * d * d else t / (3 * d * d) + 4.0 / 29.0
            lab0 = (116.0 * f[1] - 16.0) * (255.0 / 100.0)
            lab1 = 500.0 * (f[0] - f[1]) + 128.0
            lab2 = 200.0 * (f[1] - f[2]) + 128.0
            lab0 = min(max(lab0, 0.0), 255.0)
            lab1 = min(max(lab1, 0.0), 255.0)
            lab2 = min(max(lab2, 0.0), 255.0)
            feats[y, x, 0] = lab0
            feats[y, x, 1] = lab1
            feats[y, x, 2] = lab2
            q0 = min(int(lab0 / bin_size), nb - 1)
            q1 = min(int(lab1 / bin_size), nb - 1)
            q2 = min(int(lab2 / bin_size), nb - 1)
            flat[y, x] = (q0 * nb + q1) * nb + q2


def _mean_shift_modes(points, weights, bandwidth, max_steps=100):
    """Climb from every point; returns the converged positions (K, 3)."""
    pos = points.copy()
    h2 = bandwidth * bandwidth
    tol = 1e-3 * bandwidth
    active = np.ones(len(pos), bool)
    for _ in range(max_steps):
        if not active.any():
            break
        p = pos[active]
        d2 = ((p[:, None, :] - points[None, :, :]) ** 2).sum(axis=2)
        w = (d2 <= h2) * weights[None, :]
        new = (w @ points) / np.maximum(w.sum(axis=1, keepdims=True), 1e-12)
        shift = np.sqrt(((new - p) ** 2).sum(axis=1))
        pos[active] = new
        idx = np.flatnonzero(active)
        active[idx[shift < tol]] = False
    return pos


def _merge(modes, weights, radius):
    """Greedy merge of modes closer than ``radius``, heaviest first; class index per mode."""
    order = np.argsort(-weights, kind="stable")
    centres: list[np.ndarray] = []
    cls = np.empty(len(modes), np.int64)
    for i in order:
        for c, centre in enumerate(centres):
            if ((modes[i] - centre) ** 2).sum() < radius * radius:
                cls[i] = c
                break
        else:
            cls[i] = len(centres)
            centres.append(modes[i])
    return cls


def segment(image, *, bin_size: float = BIN_SIZE, bandwidth: float | None = None) -> np.ndarray:
    """Mean-shift segmentation of ``image`` in L*a*b* on a colour histogram.

    Parameters
    ----------
    image : array_like, (M, N, 3)
        Linear RGB image ≥ 0 (values above 1 are treated as 1).
    bin_size : float
        Histogram bin size on the 0–255 feature scale; thesis ``0.125·Gmax − 1``.
    bandwidth : float, optional
        Mean-shift kernel radius on the same scale; default ``bin_size``.

    Returns
    -------
    ndarray, int32 (M, N)
        Segment labels ``0 … K−1`` (0 = largest segment). Segments need not be connected.

    Examples
    --------
    >>> img = np.zeros((4, 6, 3), np.float32); img[:, 3:] = [0.8, 0.1, 0.1]
    >>> segment(img)[0]
    array([0, 0, 0, 1, 1, 1], dtype=int32)
    """
    from ..color import _RGB_TO_XYZ, _WHITE_D65

    img = as_image(image)
    bin_size = positive(bin_size, "bin_size")
    bandwidth = bin_size if bandwidth is None else positive(bandwidth, "bandwidth")
    nb = int(np.floor(GMAX / bin_size)) + 1
    feats = np.empty(img.shape, np.float32)
    flat2 = np.empty(img.shape[:2], np.int64)
    _bin_pixels(img, _RGB_TO_XYZ, np.asarray(_WHITE_D65, np.float64), float(bin_size), nb, flat2, feats)
    flat = flat2.ravel()
    all_counts = np.bincount(flat, minlength=nb**3)
    used = np.flatnonzero(all_counts)
    counts = all_counts[used]
    index_of = np.zeros(nb**3, np.int64)
    index_of[used] = np.arange(len(used))
    inverse = index_of[flat]
    sums = np.zeros((len(used), 3), np.float64)
    fr = feats.reshape(-1, 3)
    for c in range(3):
        sums[:, c] = np.bincount(inverse, weights=fr[:, c], minlength=len(used))
    centroids = sums / counts[:, None]
    weights = counts.astype(np.float64)
    modes = _mean_shift_modes(centroids, weights, bandwidth)
    cls = _merge(modes, weights, bandwidth / 2.0)
    # Order classes by pixel count, largest first.
    size = np.bincount(cls, weights=weights)
    rank = np.empty(len(size), np.int64)
    rank[np.argsort(-size, kind="stable")] = np.arange(len(size))
    labels = rank[cls][inverse]
    return labels.reshape(feats.shape[:2]).astype(np.int32)


def segment_preview(image, labels) -> np.ndarray:
    """Colour every segment with its mean colour (as the thesis' Fig. 3.8 and 4.4 show them).

    Returns a float32 ``(M, N, 3)`` linear image (write it with :func:`reference.io.write_image`).
    """
    img = as_image(image)
    lab = np.asarray(labels)
    if lab.shape != img.shape[:2]:
        from ..errors import StereofxError

        raise StereofxError(f"labels have shape {lab.shape} but the image is {img.shape[:2]}")
    flat = lab.ravel().astype(np.int64)
    flat = flat - flat.min() if flat.size else flat
    n = int(flat.max()) + 1 if flat.size else 0
    cnt = np.maximum(np.bincount(flat, minlength=n), 1)
    out = np.empty((flat.size, 3), np.float32)
    src = img.reshape(-1, 3)
    for c in range(3):
        mean = np.bincount(flat, weights=src[:, c], minlength=n) / cnt
        out[:, c] = mean[flat]
    return out.reshape(img.shape)
