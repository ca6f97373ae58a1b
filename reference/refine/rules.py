"""The thesis' depth pre-processing rules, each a small function tested on hand cases.

* :func:`sky_rule` — (4.1) sky pixels get infinite depth (disparity 0).
* :func:`row_means` — the row statistic ``d̄(y)`` of (4.2)–(4.3).
* :func:`left_band_mask`, :func:`remove_left_band_outliers` — (4.2)–(4.3).
* :func:`layer_row_stats` — ``µ_s(y)``, ``σ_s(y)`` of (5.10)–(5.12).
* :func:`fringe_masks`, :func:`remove_fringe_outliers` — (5.5)–(5.12).

All take disparity in pixels with NaN for missing values and return new arrays.
"""

from __future__ import annotations

import numpy as np

from ..errors import StereofxError
from ..validation import as_disparity, as_image, as_mask, check_same_size

__all__ = [
    "sky_mask",
    "sky_rule",
    "row_means",
    "left_band_mask",
    "remove_left_band_outliers",
    "layer_row_stats",
    "fringe_masks",
    "remove_fringe_outliers",
    "C_RELAX",
    "T_OUTLIER",
    "T_SKY",
]

#: (4.1) blue channel above ``T_SKY·Gmax`` in the upper half is sky (Gmax = 1 for encoded [0, 1] values).
T_SKY = 0.9
#: (4.2) ``C_relax = 0.02·Ncols``.
C_RELAX = 0.02
#: (4.3) ``T_outlier = 0.3·dmax``.
T_OUTLIER = 0.3


def sky_mask(image, *, threshold: float = T_SKY, encoded: bool = True) -> np.ndarray:
    """Boolean ``(M, N)`` mask of sky pixels by (4.1): upper half and blue > ``threshold·Gmax``.

    Parameters
    ----------
    image : array_like, shape (M, N, 3)
        Linear RGB base image ≥ 0.
    threshold : float
        ``T_sky / Gmax``; 0.9 in the thesis.
    encoded : bool
        Compare the sRGB-encoded blue value (what the thesis' 8-bit photos store; default)
        rather than the linear one.

    Notes
    -----
    "Upper half" is rows ``y < M/2`` (``M // 2`` rows; the middle row of an odd height is
    not upper). HDR values above 1 count as brighter than any threshold ≤ 1.
    """
    img = as_image(image)
    blue = img[..., 2]
    if encoded:
        from ..color import linear_to_srgb

        blue = linear_to_srgb(blue)
    mask = blue > float(threshold)
    mask[img.shape[0] // 2:] = False
    return mask


def sky_rule(disparity, image, *, threshold: float = T_SKY, encoded: bool = True) -> np.ndarray:
    """(4.1) Set disparity 0 (infinite depth) on :func:`sky_mask` pixels; returns a new map."""
    d = as_disparity(disparity)
    img = as_image(image)
    check_same_size(img, d, "image", "disparity")
    d[sky_mask(img, threshold=threshold, encoded=encoded)] = 0.0
    return d


def row_means(disparity) -> np.ndarray:
    """Mean of the valid disparities of every row, shape ``(M,)``; NaN for a row without any.

    This is ``d̄(y)`` of (4.2)–(4.3). The thesis divides by ``Ncols`` (all pixels); with
    missing values as NaN the mean over the valid ones is the meaningful reading.
    """
    d = as_disparity(disparity)
    valid = np.isfinite(d)
    count = valid.sum(axis=1)
    total = np.where(valid, d, 0.0).sum(axis=1, dtype=np.float64)
    out = np.full(d.shape[0], np.nan, np.float64)
    np.divide(total, count, out=out, where=count > 0)
    return out


def left_band_mask(disparity, *, relax: float = C_RELAX) -> np.ndarray:
    """(4.2) Ω_left: pixel ``(x, y)`` with ``x < d̄(y) + relax·Ncols`` (x counted from 0).

    Rows without valid disparity have no left band.
    """
    d = as_disparity(disparity)
    n = d.shape[1]
    limit = row_means(d) + float(relax) * n
    limit = np.where(np.isfinite(limit), limit, -1.0)
    return np.arange(n)[None, :] < limit[:, None]


def remove_left_band_outliers(disparity, *, relax: float = C_RELAX, outlier: float = T_OUTLIER) -> np.ndarray:
    """(4.3) Mark missing the Ω_left pixels with ``|d(p) − d̄(y)| > outlier·dmax``.

    ``dmax`` is the largest valid disparity of the map. Returns a new map; an all-NaN map
    comes back unchanged.
    """
    d = as_disparity(disparity)
    valid = np.isfinite(d)
    if not valid.any():
        return d
    dmax = float(d[valid].max())
    mean = row_means(d)
    band = left_band_mask(d, relax=relax)
    with np.errstate(invalid="ignore"):
        dev = np.abs(d - mean[:, None].astype(np.float32))
    bad = band & valid & (dev > float(outlier) * dmax)
    d[bad] = np.nan
    return d


def layer_row_stats(disparity, layer) -> tuple[np.ndarray, np.ndarray]:
    """Per-row mean and (population) standard deviation of the valid disparities inside ``layer``.

    Returns ``(mu, sigma)``, each ``(M,)``, NaN for rows with no valid pixel in the layer.
    These are ``µ_s(y)`` and ``σ_s(y)`` of (5.10)–(5.12).
    """
    d = as_disparity(disparity)
    layer = np.asarray(layer, bool)
    if layer.shape != d.shape:
        raise StereofxError(f"layer mask has shape {layer.shape} but disparity has {d.shape}")
    use = layer & np.isfinite(d)
    count = use.sum(axis=1)
    x = np.where(use, d, 0.0).astype(np.float64)
    s1 = x.sum(axis=1)
    s2 = (x * x).sum(axis=1)
    mu = np.full(d.shape[0], np.nan)
    var = np.full(d.shape[0], np.nan)
    np.divide(s1, count, out=mu, where=count > 0)
    np.divide(s2, count, out=var, where=count > 0)
    var = np.where(count > 0, np.maximum(var - np.where(count > 0, mu, 0) ** 2, 0.0), np.nan)
    return mu, np.sqrt(var)


def fringe_masks(alpha, width: float) -> tuple[np.ndarray, np.ndarray]:
    """(5.6)–(5.7) Fringes: pixels of Ω_o within ``width`` px of Ω_s, and of Ω_s within ``width`` of Ω_o.

    Ω_o = {α > 0} (5.1), Ω_s = {α < 1} (5.2). Distance is Euclidean between pixel centres;
    a pixel in both layers (0 < α < 1) is at distance 0 of the other layer and so in both
    fringes. Returns ``(object_fringe, surroundings_fringe)`` boolean ``(M, N)``.
    """
    from scipy import ndimage

    a = as_mask(alpha, "alpha")
    obj, sur = a > 0, a < 1
    width = float(width)

    def near(target):
        if not target.any():
            return np.zeros(target.shape, bool)
        return ndimage.distance_transform_edt(~target) <= width

    return obj & near(sur), sur & near(obj)


def remove_fringe_outliers(disparity, alpha, *, fringe_factor: float = 1.1, n_sigma: float = 3.0):
    """(5.5)–(5.12) Drop unreliable disparities in both fringes of the object silhouette.

    With Ω_o = {α>0}, Ω_s = {α<1}, ``d̄_o``/``σ_o`` mean and standard deviation of the valid
    disparities over Ω_o, and ``T_fringe = fringe_factor · d̄_o`` (5.5):

    * object fringe: drop ``d`` with ``|d − d̄_o| > n_sigma·σ_o`` (5.8–5.9);
    * surroundings fringe: drop ``d`` with ``|d − d̄_o| < n_sigma·σ_o`` **and**
      ``|d − µ_s(y)| > σ_s(y)`` (5.10–5.12).

    Parameters
    ----------
    disparity : array_like, (M, N)
        Pre-filtered disparity ``d¹`` in pixels, NaN missing.
    alpha : array_like, (M, N)
        Matte of the main object in ``[0, 1]``.

    Returns
    -------
    d_object, d_surroundings : ndarray, float32 (M, N)
        ``d¹_o`` and ``d¹_s`` (5.3–5.4): the disparity restricted to Ω_o and Ω_s (NaN
        elsewhere) with the fringe outliers removed.
    info : dict
        ``mean_object``, ``sigma_object``, ``fringe_width`` and the two fringe masks.
    """
    d = as_disparity(disparity)
    a = as_mask(alpha, "alpha", shape=d.shape)
    obj, sur = a > 0, a < 1
    d_o = np.where(obj, d, np.nan).astype(np.float32)
    d_s = np.where(sur, d, np.nan).astype(np.float32)
    vo = np.isfinite(d_o)
    info = {"mean_object": np.nan, "sigma_object": np.nan, "fringe_width": 0.0,
            "object_fringe": np.zeros(d.shape, bool), "surroundings_fringe": np.zeros(d.shape, bool)}
    if not vo.any():
        return d_o, d_s, info
    mean_o = float(d_o[vo].mean(dtype=np.float64))
    sigma_o = float(d_o[vo].std(dtype=np.float64))
    width = float(fringe_factor) * max(mean_o, 0.0)
    f_o, f_s = fringe_masks(a, width)
    with np.errstate(invalid="ignore"):
        drop_o = f_o & vo & (np.abs(d_o - mean_o) > n_sigma * sigma_o)
        mu_s, sd_s = layer_row_stats(d_s, sur)
        like_object = np.abs(d_s - mean_o) < n_sigma * sigma_o
        off_row = np.abs(d_s - mu_s[:, None]) > sd_s[:, None]
        drop_s = f_s & np.isfinite(d_s) & like_object & off_row
    d_o[drop_o] = np.nan
    d_s[drop_s] = np.nan
    info.update(mean_object=mean_o, sigma_object=sigma_o, fringe_width=width, object_fringe=f_o,
                surroundings_fringe=f_s)
    return d_o, d_s, info
