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

``effect_rmse`` on the pair as rendered still carries the inputs' difference wherever the
effect is not additive: fog gives ``E − I = (C − I)(1 − τ)``, so two views with the same
transmittance differ by ``(I_R − I_L)(1 − τ)`` — path-tracing noise, view-dependent shading
and the warp's resampling, which no effect controls (on the 128-spp synthetic landscapes
it is the whole of the number, the same in any rendering mode). :func:`consistent_right`
builds a right input that *is* the left one seen from the right camera; applying each
view's effect operator (its own depth, mask, focus, highlights — all decided on the real
pair) to ``(I_L, consistent_right(...))`` leaves in ``effect_rmse`` only what the two
views' effects decided differently.
"""

from __future__ import annotations

import numpy as np

from reference.errors import StereofxError

__all__ = ["consistency", "consistent_right", "round_trip", "valid_pixels", "star_consistency"]


def _display(a):
    from reference.color import linear_to_srgb

    return np.clip(linear_to_srgb(np.clip(np.asarray(a, np.float32), 0.0, 1.0)), 0.0, 1.0) * 255.0


def valid_pixels(disparity, mask_nocc=None, *, edge_px: int = 1) -> np.ndarray:
    """Left pixels with a correspondence in the right view: finite disparity, inside the right
    frame, (with a Middlebury ``mask_nocc``) marked 255 (non-occluded), not covered in the
    right view by a nearer surface of the same disparity map (its z-buffered forward warp),
    and more than ``edge_px`` from a disparity jump of more than 1 px *in either view* — a
    pixel on a silhouette mixes two surfaces whose mix differs between the views, so no warp
    can match it. The right view's silhouettes matter as much as the left's: a sky pixel
    beside a branch in the left image lands on the branch's anti-aliased rim in the right
    one (a mask made from centre rays calls it visible)."""
    import cv2

    from reference.views import _fill_background, forward_warp_disparity

    d = np.asarray(disparity, np.float32)
    h, w = d.shape
    xr = np.arange(w)[None, :] - d
    ok = np.isfinite(d) & (xr >= 0) & (xr <= w - 1)
    xi = np.clip(np.rint(np.nan_to_num(xr, nan=0.0)), 0, w - 1).astype(np.int64)
    rows = np.arange(h)[:, None]
    fw = forward_warp_disparity(d)  # the right view as this disparity map says
    seen = fw[rows, xi]
    ok &= ~(np.isfinite(seen) & (seen > d + 1.0))
    if edge_px > 0:
        k = np.ones((3, 3), np.uint8)
        grow = np.ones((2 * edge_px + 1,) * 2, np.uint8)
        for f, at in ((np.nan_to_num(d, nan=0.0), None), (np.nan_to_num(_fill_background(fw), nan=0.0), xi)):
            f = np.ascontiguousarray(f, np.float32)
            jump = cv2.dilate((cv2.dilate(f, k) - cv2.erode(f, k) > 1.0).astype(np.uint8), grow) > 0
            ok &= ~(jump if at is None else jump[rows, at])
    if mask_nocc is not None:
        m = np.asarray(mask_nocc)
        if m.shape != d.shape:
            raise StereofxError(f"mask_nocc is {m.shape[1]}×{m.shape[0]} but the disparity is {w}×{h}")
        ok &= m == 255
    return ok


def consistent_right(left, right, disparity_right, *, visible=None) -> np.ndarray:
    """The left image seen from the right camera: a right input with the left one's content.

    Right pixel ``x`` takes the left image at ``x + d_right`` (bilinear) where it is
    ``visible`` to the left camera; elsewhere (occluded in the left view, or a NaN / an
    out-of-frame correspondence) it keeps ``right``'s own pixel. Fed to both views' effects
    (``apply_to=(left, consistent_right(...))`` of :mod:`reference.views`), the inputs agree
    through the ground-truth warp up to the resampling, so :func:`consistency` measures the
    effects' disagreement, not the renderer's.

    Parameters
    ----------
    left, right : (M, N, 3) linear float
    disparity_right : (M, N) float
        Right disparity (px, ground truth; ``x_left = x_right + d``), NaN unknown.
    visible : (M, N) bool or uint8, optional
        Right pixels the left camera sees (e.g. ``mask1nocc == 255``); default every pixel
        with a finite disparity whose correspondent lies in the left frame.
    """
    from reference.views import _remap

    a = np.asarray(left, np.float32)
    b = np.asarray(right, np.float32)
    d = np.asarray(disparity_right, np.float32)
    if a.shape != b.shape or a.ndim != 3 or d.shape != a.shape[:2]:
        raise StereofxError(f"left, right (M, N, 3) and disparity_right (M, N) must be of one size, got "
                            f"{a.shape}, {b.shape} and {d.shape}")
    h, w = d.shape
    xl = np.arange(w, dtype=np.float32)[None, :] + np.nan_to_num(d, nan=-1e6)
    ok = np.isfinite(d) & (xl >= 0) & (xl <= w - 1)
    if visible is not None:
        v = np.asarray(visible)
        if v.shape != d.shape:
            raise StereofxError(f"visible is {v.shape[1]}×{v.shape[0]} but the disparity is {w}×{h}")
        ok &= (v == 255) if v.dtype == np.uint8 else v.astype(bool)
    seen = _remap(a, np.where(ok, xl, 0.0))
    return np.where(ok[..., None], seen, b).astype(np.float32)


def round_trip(image_left, disparity, disparity_right, *, fill_right, visible=None) -> np.ndarray:
    """A left-view image taken to the right view and back, resampled as :func:`consistent_right`
    and the comparison's warp resample a right input made from it.

    ``warp_to_left(consistent_right(image_left, fill_right, disparity_right, visible), disparity)``:
    compare a left result after this round trip with the right result warped into the left
    view, and both sides have been through the same two bilinear resamplings — the inputs
    agree exactly where the right camera sees the left one's pixels, and an effect that did
    the same on both views scores 0 there whatever texture the two resamplings blur.
    ``fill_right`` supplies the right pixels the left camera does not see (e.g. the right
    result itself).
    """
    from reference.views import warp_to_left

    return warp_to_left(consistent_right(image_left, fill_right, disparity_right, visible=visible), disparity)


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
