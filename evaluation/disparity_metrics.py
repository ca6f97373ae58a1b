"""Disparity metrics as Middlebury v3 and KITTI 2015 define them, plus boundary metrics.

Definitions (all fractions are in ``[0, 1]``; multiply by 100 for the percentages the
benchmark sites print):

* **Evaluated pixels** ``E``: ground truth finite, inside the region mask (``all``: every
  pixel with known ground truth; ``nonocc``: Middlebury ``mask0nocc.png == 255``;
  ``disc``: near depth discontinuities, see :func:`discontinuity_mask`).
* **Invalid** estimate: NaN (the project's missing value; Middlebury writes ``inf``).
  ``invalid = |{p ∈ E : d(p) invalid}| / |E|``.
* **bad-t** (Middlebury v3 ``bad``): ``|{p ∈ E : d(p) valid, |d(p) − g(p)| > t}| / |E|``;
  ``total_bad-t = bad-t + invalid`` — the number Middlebury ranks by (its SDK ``evaldisp``
  counts invalid pixels apart and adds them for the total).
* **avgerr**, **rms**: mean and root mean square of ``|d − g|`` over the *valid* pixels of
  ``E`` (Middlebury's "sparse" evaluation; ``avgerr = Σerr / (n − invalid)``).
* **A50/A90/A95/A99**: quantiles of ``|d − g|`` over the valid pixels of ``E``, with the
  "lower" rule (an actually observed error, as Middlebury's sorted-array lookup).
* **KITTI D1** (Menze & Geiger 2015): a pixel is an outlier when
  ``|d − g| > 3 px`` **and** ``|d − g| > 5 % · g``. As the KITTI devkit does, invalid
  estimates are first filled by background interpolation (:func:`interpolate_background`),
  so D1 covers every evaluated pixel; the density before filling is ``1 − invalid``.
* **Discontinuity mask** (Scharstein & Szeliski 2002, IJCV 47, §5.1, used for the 2001/2003
  Middlebury "disc" column): pixels whose neighbouring ground-truth disparities differ by
  more than ``gap = 2`` px, dilated by a ``9 × 9`` box, restricted to known (and, when a
  non-occlusion mask is given, non-occluded) ground truth.
* **Edge bleeding** (this project): among valid estimates in the discontinuity band, the
  fraction whose value lies strictly *between* the local background and foreground
  (``min + tol < d < max − tol`` of the ground truth in the ``9 × 9`` window) while
  being wrong (``|d − g| > tol``). Blurring across a silhouette — a halo in fog, a smeared
  bokeh edge — shows up here, while a depth that snaps to the wrong side does not.
* **Soft-edge error** (this project): in the same band, the error normalised by the local
  step, ``min(|d − g| / (max − min), 1)``, averaged; 0 = edges exact, 1 = every edge pixel
  a full step off. Invalid estimates count as 1 (an effect has to fill them somehow).

Example
-------
>>> import numpy as np
>>> g = np.array([[1.0, 2.0], [3.0, np.nan]], np.float32)
>>> d = np.array([[1.2, np.nan], [6.0, 5.0]], np.float32)
>>> m = disparity_metrics(d, g)
>>> m["n"], m["invalid"], m["bad-1"], m["total_bad-1"]
(3, 0.3333333333333333, 0.3333333333333333, 0.6666666666666666)
"""

from __future__ import annotations

import numpy as np

from reference.errors import StereofxError
from reference.validation import as_disparity, size_text

__all__ = [
    "BAD_THRESHOLDS",
    "QUANTILES",
    "METRIC_NAMES",
    "disparity_metrics",
    "region_masks",
    "discontinuity_mask",
    "interpolate_background",
    "kitti_d1",
    "edge_metrics",
]

BAD_THRESHOLDS = (0.5, 1.0, 2.0, 4.0)
QUANTILES = (50, 90, 95, 99)


def _fmt(t: float) -> str:
    return f"{t:g}"


METRIC_NAMES = (
    ["n", "invalid"]
    + [f"bad-{_fmt(t)}" for t in BAD_THRESHOLDS]
    + [f"total_bad-{_fmt(t)}" for t in BAD_THRESHOLDS]
    + ["avgerr", "rms"]
    + [f"A{q}" for q in QUANTILES]
    + ["D1"]
)


def _region(mask, shape, name):
    if mask is None:
        return np.ones(shape, bool)
    m = np.asarray(mask)
    if m.ndim == 3:
        m = m[..., 0]
    if m.shape != tuple(shape):
        raise StereofxError(f"{name} is {size_text(m.shape)} but the disparity is {size_text(shape)}")
    return m.astype(bool) if m.dtype != bool else m


def disparity_metrics(disparity, ground_truth, *, mask=None, thresholds=BAD_THRESHOLDS, quantiles=QUANTILES,
                      d1: bool = True) -> dict:
    """Middlebury v3 and KITTI scores of one disparity map over one region.

    Parameters
    ----------
    disparity : array_like, ``(M, N)``
        Estimate in pixels, NaN (or ±inf) = invalid.
    ground_truth : array_like, ``(M, N)``
        Ground truth in pixels, NaN/inf = unknown (never evaluated).
    mask : array_like of bool, ``(M, N)``, optional
        Region to evaluate (``True`` = evaluate); default: all pixels with known ground truth.
    thresholds : sequence of float
        Error thresholds in pixels for ``bad-t`` (default 0.5, 1, 2, 4 as Middlebury v3).
    quantiles : sequence of float
        Error quantiles in percent (default 50, 90, 95, 99).
    d1 : bool
        Also compute KITTI D1 (needs a background-interpolation pass).

    Returns
    -------
    dict
        ``n`` (evaluated pixels), ``invalid``, ``bad-t``, ``total_bad-t``, ``avgerr``,
        ``rms``, ``A<q>`` (px), ``D1``. Fractions in ``[0, 1]``; NaN where undefined
        (no evaluated pixel, or no valid estimate for the error statistics).
    """
    g = as_disparity(ground_truth, "ground_truth")
    d = as_disparity(disparity, "disparity", shape=g.shape)
    region = _region(mask, g.shape, "mask") & np.isfinite(g)
    n = int(region.sum())
    out: dict = {"n": n}
    valid = region & np.isfinite(d)
    nv = int(valid.sum())
    out["invalid"] = (n - nv) / n if n else float("nan")
    err = np.abs(d[valid].astype(np.float64) - g[valid].astype(np.float64))
    for t in thresholds:
        bad = int((err > t).sum())
        out[f"bad-{_fmt(t)}"] = bad / n if n else float("nan")
        out[f"total_bad-{_fmt(t)}"] = (bad + n - nv) / n if n else float("nan")
    if nv:
        out["avgerr"] = float(err.mean())
        out["rms"] = float(np.sqrt((err * err).mean()))
        for q in quantiles:
            out[f"A{_fmt(q)}"] = float(np.percentile(err, q, method="lower"))
    else:
        out["avgerr"] = out["rms"] = float("nan")
        for q in quantiles:
            out[f"A{_fmt(q)}"] = float("nan")
    if d1:
        out["D1"] = kitti_d1(d, g, mask=region) if n else float("nan")
    return out


def interpolate_background(disparity) -> np.ndarray:
    """Fill invalid pixels as the KITTI devkit does before scoring (``interpolateBackground``).

    Along each row, a gap between two valid pixels takes the *smaller* of the two
    disparities (the background, so foreground does not grow into holes); gaps touching
    the left/right border take the nearest valid value. Rows with no valid pixel are then
    filled from the nearest filled row above or below. An all-invalid map stays NaN.
    """
    d = as_disparity(disparity)
    out = d.copy()
    h, w = d.shape
    row_ok = np.zeros(h, bool)
    for y in range(h):
        row = out[y]
        ok = np.flatnonzero(np.isfinite(row))
        if ok.size == 0:
            continue
        row_ok[y] = True
        if ok.size == w:
            continue
        xs = np.arange(w)
        # index of the previous / next valid pixel for every column
        prev_i = np.searchsorted(ok, xs, side="right") - 1
        next_i = np.searchsorted(ok, xs, side="left")
        prev_v = np.where(prev_i >= 0, row[ok[np.clip(prev_i, 0, ok.size - 1)]], np.nan)
        next_v = np.where(next_i < ok.size, row[ok[np.clip(next_i, 0, ok.size - 1)]], np.nan)
        fill = np.fmin(prev_v, next_v)  # fmin ignores NaN: border gaps take the one neighbour
        bad = ~np.isfinite(row)
        row[bad] = fill[bad]
    if row_ok.any() and not row_ok.all():
        ys = np.flatnonzero(row_ok)
        for y in np.flatnonzero(~row_ok):
            nearest = ys[np.argmin(np.abs(ys - y))]
            out[y] = out[nearest]
    return out


def kitti_d1(disparity, ground_truth, *, mask=None, abs_px: float = 3.0, rel: float = 0.05) -> float:
    """KITTI 2015 D1: fraction of evaluated pixels with ``|d−g| > 3 px`` and ``> 5 %`` of ``g``.

    Invalid estimates are filled with :func:`interpolate_background` first (as the KITTI
    devkit does); an all-invalid estimate scores 1.
    """
    g = as_disparity(ground_truth, "ground_truth")
    d = as_disparity(disparity, "disparity", shape=g.shape)
    region = _region(mask, g.shape, "mask") & np.isfinite(g)
    n = int(region.sum())
    if n == 0:
        return float("nan")
    if not np.isfinite(d).any():
        return 1.0
    f = interpolate_background(d)
    e = np.abs(f[region].astype(np.float64) - g[region].astype(np.float64))
    outlier = (e > abs_px) & (e > rel * np.abs(g[region]))
    return float(outlier.sum() / n)


def _box_max_min(g: np.ndarray, width: int):
    """Max and min of the finite ground truth over a ``width × width`` box (NaN ignored)."""
    from scipy import ndimage

    big = np.where(np.isfinite(g), g, -np.inf)
    small = np.where(np.isfinite(g), g, np.inf)
    gmax = ndimage.maximum_filter(big, size=width, mode="nearest")
    gmin = ndimage.minimum_filter(small, size=width, mode="nearest")
    return gmax, gmin


def discontinuity_mask(ground_truth, *, gap: float = 2.0, width: int = 9, nonocc=None) -> np.ndarray:
    """Pixels near depth discontinuities of the ground truth (Scharstein & Szeliski 2002, §5.1).

    A pixel is a jump when a 4-neighbour's known disparity differs by more than ``gap``
    pixels; the jumps are dilated by a ``width × width`` box and the result restricted to
    known ground truth (and to ``nonocc`` when given, as the Middlebury "disc" masks are).

    Parameters
    ----------
    ground_truth : array_like ``(M, N)``, px, NaN unknown.
    gap : float
        Jump threshold in pixels (2.0 in the paper).
    width : int
        Dilation box width in pixels (9 in the paper).
    nonocc : array_like of bool, optional
        Non-occluded pixels.

    Returns
    -------
    ndarray of bool ``(M, N)``
    """
    from scipy import ndimage

    g = as_disparity(ground_truth, "ground_truth")
    if width < 1:
        raise StereofxError(f"width must be >= 1 pixel, got {width}")
    jump = np.zeros(g.shape, bool)
    with np.errstate(invalid="ignore"):
        dx = np.abs(np.diff(g, axis=1)) > gap  # NaN comparisons are False: unknown never jumps
        dy = np.abs(np.diff(g, axis=0)) > gap
    jump[:, :-1] |= dx
    jump[:, 1:] |= dx
    jump[:-1, :] |= dy
    jump[1:, :] |= dy
    band = ndimage.binary_dilation(jump, structure=np.ones((width, width), bool)) if jump.any() else jump
    band &= np.isfinite(g)
    if nonocc is not None:
        band &= _region(nonocc, g.shape, "nonocc")
    return band


def region_masks(ground_truth, *, mask_nocc=None, gap: float = 2.0, width: int = 9) -> dict:
    """The three evaluation regions: ``all``, ``nonocc`` and ``disc``.

    ``mask_nocc`` is Middlebury's ``mask0nocc.png`` (uint8: 255 non-occluded, 128
    occluded, 0 unknown) or a boolean non-occlusion mask. Without it, ``nonocc`` equals
    ``all`` (no occlusion information: said so in the benchmark table's ``note``).
    """
    g = as_disparity(ground_truth, "ground_truth")
    known = np.isfinite(g)
    if mask_nocc is None:
        nonocc = known.copy()
        all_ = known
    else:
        m = np.asarray(mask_nocc)
        if m.ndim == 3:
            m = m[..., 0]
        if m.shape != g.shape:
            raise StereofxError(f"mask_nocc is {size_text(m.shape)} but the ground truth is {size_text(g.shape)}")
        if m.dtype == bool:
            nonocc = m & known
            all_ = known
        else:
            top = 255 if m.dtype == np.uint8 or m.max() <= 255 else int(np.iinfo(m.dtype).max)
            nonocc = (m == top) & known
            all_ = (m > 0) & known
    return {"all": all_, "nonocc": nonocc, "disc": discontinuity_mask(g, gap=gap, width=width, nonocc=nonocc)}


def edge_metrics(disparity, ground_truth, *, band=None, gap: float = 2.0, width: int = 9, tol: float = 1.0) -> dict:
    """Boundary metrics that see what effects suffer from: edge bleeding and soft-edge error.

    Parameters
    ----------
    disparity, ground_truth : array_like ``(M, N)``, px, NaN invalid/unknown.
    band : array_like of bool, optional
        Pixels to score; default :func:`discontinuity_mask` of the ground truth.
    gap, width : float, int
        Step threshold and window width (px) for the local foreground/background.
    tol : float
        Tolerance in pixels: a value within ``tol`` of the truth, or of either side, is
        not bleeding.

    Returns
    -------
    dict
        ``edge_n`` (band pixels with a local step > gap), ``edge_bleed`` (fraction of the
        valid estimates there that lie between background and foreground and are wrong),
        ``soft_edge`` (mean normalised step error, invalid = 1).
    """
    g = as_disparity(ground_truth, "ground_truth")
    d = as_disparity(disparity, "disparity", shape=g.shape)
    if band is None:
        band = discontinuity_mask(g, gap=gap, width=width)
    band = _region(band, g.shape, "band") & np.isfinite(g)
    gmax, gmin = _box_max_min(g, width)
    step = gmax - gmin
    sel = band & (step > gap)
    n = int(sel.sum())
    out = {"edge_n": n}
    if n == 0:
        out["edge_bleed"] = out["soft_edge"] = float("nan")
        return out
    dv, gv, hi, lo, st = d[sel].astype(np.float64), g[sel], gmax[sel], gmin[sel], step[sel]
    valid = np.isfinite(dv)
    err = np.abs(dv - gv)
    with np.errstate(invalid="ignore"):
        between = valid & (dv > lo + tol) & (dv < hi - tol) & (err > tol)
    out["edge_bleed"] = float(between.sum() / valid.sum()) if valid.any() else float("nan")
    soft = np.where(valid, np.minimum(np.where(valid, err, 0.0) / st, 1.0), 1.0)
    out["soft_edge"] = float(soft.mean())
    return out
