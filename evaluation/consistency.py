"""Stereo consistency of an effect rendered on both views (issue 22).

The right result is warped into the left view with the (ground-truth or matched) left
disparity — left pixel ``x`` takes the right result at ``x − d`` — and compared with the
left result on the pixels both cameras see (``mask0nocc == 255``). Both are compared as
displayed (clipped, sRGB-encoded, like :mod:`evaluation.image_metrics`); errors are RMSE in
8-bit display levels (0–255).

Two numbers, because the two input images already differ a little (render noise,
view-dependent shading, the warp's resampling):

* ``rmse`` — the results themselves;
* ``effect_rmse`` — what the *effect* changed, ``(E − I)``, compared across the views:
  ``(warp(E_R) − warp(I_R)) − (E_L − I_L)``. This is zero when the two views got the same
  edit on the same surfaces, whatever the inputs' own differences; the issue's criterion
  (``--views both`` at most half the error of rendering each view on its own) is judged on it.
* ``input_rmse`` — the inputs' own difference ``warp(I_R) − I_L``, the floor of ``rmse``.

All three after a Gaussian of ``sigma_px`` (1.5 px) over the compared pixels (see
:func:`consistency`): the per-pixel noise of two independent renders is not the effect's.
"""

from __future__ import annotations

import numpy as np

from reference.errors import StereofxError

__all__ = ["consistency", "valid_pixels", "star_consistency"]


def _display(a):
    from reference.color import linear_to_srgb

    return np.clip(linear_to_srgb(np.clip(np.asarray(a, np.float32), 0.0, 1.0)), 0.0, 1.0) * 255.0


def valid_pixels(disparity, mask_nocc=None, *, edge_px: int = 1) -> np.ndarray:
    """Left pixels with a correspondence in the right view: finite disparity, inside the right
    frame, (with a Middlebury ``mask_nocc``) marked 255 (non-occluded), and more than
    ``edge_px`` from a disparity jump of more than 1 px — a pixel on a silhouette mixes two
    surfaces whose mix differs between the views, so no warp can match it."""
    import cv2

    d = np.asarray(disparity, np.float32)
    h, w = d.shape
    xr = np.arange(w)[None, :] - d
    ok = np.isfinite(d) & (xr >= 0) & (xr <= w - 1)
    if edge_px > 0:
        f = np.nan_to_num(d, nan=0.0)
        k = np.ones((3, 3), np.uint8)
        jump = (cv2.dilate(f, k) - cv2.erode(f, k)) > 1.0
        ok &= ~(cv2.dilate(jump.astype(np.uint8), np.ones((2 * edge_px + 1,) * 2, np.uint8)) > 0)
    if mask_nocc is not None:
        m = np.asarray(mask_nocc)
        if m.shape != d.shape:
            raise StereofxError(f"mask_nocc is {m.shape[1]}×{m.shape[0]} but the disparity is {w}×{h}")
        ok &= m == 255
    return ok


def _lowpass(img, ok, sigma_px):
    """Gaussian of ``sigma_px`` over the compared pixels only (normalised convolution): pixels
    outside them (occluded, out of frame) do not leak in."""
    import cv2

    if not sigma_px:
        return img
    m = ok.astype(np.float32)
    num = cv2.GaussianBlur(np.ascontiguousarray(img * m[..., None], np.float32), (0, 0), float(sigma_px))
    den = cv2.GaussianBlur(m, (0, 0), float(sigma_px))
    return num / np.maximum(den, 1e-6)[..., None]


def consistency(left_result, right_result, disparity, *, mask_nocc=None, left_input=None, right_input=None,
                sigma_px: float = 1.5) -> dict:
    """Consistency errors of a left/right result pair (see the module docstring).

    Parameters
    ----------
    left_result, right_result : (M, N, 3) linear float
    disparity : (M, N) float
        Left disparity (px), ground truth where known.
    mask_nocc : (M, N) uint8, optional
        Middlebury non-occlusion mask of the left view (255 = seen by both cameras).
    left_input, right_input : (M, N, 3) linear float, optional
        The images the effect was applied to; give both for ``effect_rmse`` and ``input_rmse``.
    sigma_px : float
        Both views are compared after a Gaussian of this σ (px) over the compared pixels: it
        removes what differs pixel by pixel between two renders or photos for reasons no
        effect controls (Monte Carlo or sensor noise, independent in the two views; the
        warp's resampling), and keeps what an effect decides (a fog band, a blur, a star of
        several pixels). 0 compares raw pixels.

    Returns
    -------
    dict
        ``rmse``, ``effect_rmse``, ``input_rmse`` (8-bit display levels; the last two only
        with the inputs) and ``pixels`` (how many were compared).
    """
    from reference.views import warp_to_left

    a = np.asarray(left_result, np.float32)
    b = np.asarray(right_result, np.float32)
    if a.shape != b.shape or a.ndim != 3:
        raise StereofxError(f"left and right results must be (M, N, 3) of one size, got {a.shape} and {b.shape}")
    ok = valid_pixels(disparity, mask_nocc)
    if not ok.any():
        raise StereofxError("no pixel is seen by both views (check the disparity and mask_nocc)")
    def prep(img):
        return _lowpass(_display(img), ok, sigma_px)

    el = prep(a)
    er = prep(warp_to_left(b, disparity))
    out = {"rmse": float(np.sqrt(np.mean((er - el)[ok] ** 2))), "pixels": int(ok.sum()), "sigma_px": float(sigma_px)}
    if left_input is not None and right_input is not None:
        il = prep(left_input)
        ir = prep(warp_to_left(np.asarray(right_input, np.float32), disparity))
        out["effect_rmse"] = float(np.sqrt(np.mean(((er - ir) - (el - il))[ok] ** 2)))
        out["input_rmse"] = float(np.sqrt(np.mean((ir - il)[ok] ** 2)))
    return out


def star_consistency(left_result, right_result, left_input, right_input, lamps, *, half_px: int,
                     sigma_px: float = 1.0) -> dict:
    """Per-lamp consistency of stars: the light a star adds, compared between the views *around the lamp*.

    A star is drawn in image space, centred on its lamp; its rays cross surfaces at other
    depths, so the per-pixel warp of :func:`consistency` (each pixel by its own surface's
    disparity) cannot line them up. Here each lamp's ``(2·half_px + 1)²`` window of added light
    ``E − I`` (linear light × 255, so 1 = one 8-bit level at white; give unclipped results,
    ``tone="none"``) is taken around its position in each view and the two windows are compared.

    Parameters
    ----------
    lamps : list of ((x_left, y_left), (x_right, y_right))
        Lamp centres in both views (px), e.g. from ``lights.json`` and the lamp's disparity.
    half_px : int
        Half the window edge (px): half the largest star.
    sigma_px : float
        Gaussian applied to the added light first (0: none).

    Returns
    -------
    dict
        ``rmse`` over the windows of all lamps inside both frames, ``lamps`` (how many).
    """
    import cv2

    diffs = []
    # the added light in linear units (× 255): what the star adds, independent of the surface it
    # falls on (display encoding would make the same star look different over a different wall)
    el = (np.asarray(left_result, np.float32) - np.asarray(left_input, np.float32)) * 255.0
    er = (np.asarray(right_result, np.float32) - np.asarray(right_input, np.float32)) * 255.0
    if sigma_px:  # a thin ray drawn at two sub-pixel phases differs pixel by pixel, not in pattern
        el = cv2.GaussianBlur(el, (0, 0), float(sigma_px))
        er = cv2.GaussianBlur(er, (0, 0), float(sigma_px))
    n = 2 * int(half_px) + 1
    for (xl, yl), (xr, yr) in lamps:
        wins = []
        for img, x, y in ((el, xl, yl), (er, xr, yr)):
            if not (half_px <= x < img.shape[1] - half_px - 1 and half_px <= y < img.shape[0] - half_px - 1):
                break
            wins.append(cv2.getRectSubPix(np.ascontiguousarray(img, np.float32), (n, n), (float(x), float(y))))
        if len(wins) == 2:
            diffs.append(wins[0] - wins[1])
    if not diffs:
        return {"rmse": float("nan"), "lamps": 0}
    d = np.stack(diffs)
    return {"rmse": float(np.sqrt(np.mean(d ** 2))), "lamps": len(diffs)}
