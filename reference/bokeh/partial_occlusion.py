"""Partial occlusion by layers: matte-separated foreground over an inpainted background (issue 11).

A real lens at a wide aperture sees *around* a foreground edge: behind a sharp subject's
silhouette (and through every strand of hair) the blurred background is the blur of the
*whole* background, including what the subject hides from the pinhole camera; and a
fractional-alpha pixel of hair is part subject, part background, and only the background
part must blur. A single-layer scatter (thesis §5.4, :func:`reference.bokeh.bokeh`) keeps
mixed pixels whole — sharp background colour rides along with the hair, hidden background
is missing from the blur — which is where it loses most against a thin-lens reference.

Model (two layers, composited with the "over" operator, Porter & Duff 1984):

1. **Layers from the matte** ``α`` of the main object (the matte the thesis already uses for
   focus; synth writes the exact one, :mod:`reference.refine` estimates one). Foreground
   depth ``z_F``: the depth of the opaque core (``α ≥ 0.98``) carried to every pixel by
   nearest-neighbour extension; background depth ``z_B``: the depth of the free pixels
   (``α ≤ 0.02``) inpainted under the subject.
2. **Background inpainted from its own pixels** by pull–push (Gortler et al. 1996, "The
   Lumigraph", §3.2 — normalised box-filter pyramid): colour ``B`` and inverse depth
   ``1/z_B`` from weights ``(1 − α)^p`` so mixed pixels count by their background share
   (``p = 8``: chosen on synth portraits of seeds 500–501 among 1–64, never on scored scenes;
   larger ``p`` trusts mixed pixels less).
3. **Foreground colour** ``F = (I − (1 − α) B) / α`` (the compositing equation solved for
   ``F``), clipped to ``[0, I/α]``, and the nearest opaque colour where ``α`` is tiny.
4. **Render** the background layer ``(B, z_B)`` with :func:`reference.bokeh.render_bokeh`
   (its own occlusion rule inside the layer), and the foreground layer's premultiplied
   colour ``αF`` and its alpha ``α`` at ``z_F`` with the same scatter; their ratio to the
   scatter's own normalisation gives the blurred premultiplied colour ``P`` and blurred
   coverage ``A``; out ``= P + (1 − A) · bokeh(B)``.

Limits: one foreground layer (the matte's object); background surfaces *nearer* than the
subject (ground in front of the feet) are composited under it. Without a matte the
function falls back to the single-layer renderer (``fallback`` in the returned info).
"""

from __future__ import annotations

import numpy as np

from ..errors import StereofxError
from ..validation import as_image, as_mask, size_text

__all__ = ["pull_push", "layers_from_matte", "layered_bokeh"]


def pull_push(values, weights, *, levels: int | None = None) -> np.ndarray:
    """Fill low-weight pixels from their neighbourhood (pull–push, Gortler et al. 1996).

    Parameters
    ----------
    values : (M, N) or (M, N, C) float
    weights : (M, N) float in [0, 1]
        Confidence of each value (0 = unknown).
    levels : int, optional
        Pyramid depth (default: until one pixel).

    Returns
    -------
    Same shape as ``values``, float64: known pixels kept where ``weights == 1``, the rest
    blended towards the coarser levels' normalised averages.
    """
    v = np.asarray(values, np.float64)
    squeeze = v.ndim == 2
    if squeeze:
        v = v[..., None]
    w = np.clip(np.asarray(weights, np.float64), 0.0, 1.0)
    if w.shape != v.shape[:2]:
        raise StereofxError(f"weights are {size_text(w.shape)} but values are {size_text(v.shape)}")
    pyr = [(v * w[..., None], w)]
    while min(pyr[-1][1].shape) > 1 and (levels is None or len(pyr) <= levels):
        pv, pw = pyr[-1]
        h, wd = pw.shape
        hh, ww = (h + 1) // 2, (wd + 1) // 2
        pv = np.pad(pv, ((0, 2 * hh - h), (0, 2 * ww - wd), (0, 0)))
        pw = np.pad(pw, ((0, 2 * hh - h), (0, 2 * ww - wd)))
        sv = pv.reshape(hh, 2, ww, 2, -1).sum(axis=(1, 3))
        sw = pw.reshape(hh, 2, ww, 2).sum(axis=(1, 3))
        # normalise so a fully known block has weight 1 (Gortler's clamp of the pulled weight)
        cw = np.minimum(sw, 1.0)
        sv = np.where(sw[..., None] > 0, sv / np.maximum(sw, 1e-12)[..., None] * cw[..., None], 0.0)
        pyr.append((sv, cw))
    # push: fill each level from the coarser one
    cur_v, cur_w = pyr[-1]
    est = np.where(cur_w[..., None] > 0, cur_v / np.maximum(cur_w, 1e-12)[..., None], 0.0)
    for pv, pw in reversed(pyr[:-1]):
        h, wd = pw.shape
        up = np.repeat(np.repeat(est, 2, axis=0), 2, axis=1)[:h, :wd]
        known = np.where(pw[..., None] > 0, pv / np.maximum(pw, 1e-12)[..., None], 0.0)
        est = pw[..., None] * known + (1.0 - pw[..., None]) * up
    return est[..., 0] if squeeze else est


def layers_from_matte(image, depth, alpha, *, core: float = 0.98, free: float = 0.02, power: float = 8.0) -> dict:
    """Foreground colour and depth, inpainted background colour and depth (module doc, steps 1–3).

    Returns a dict with ``F`` (M, N, 3), ``B`` (M, N, 3), ``z_fg``, ``z_bg`` (M, N) and ``alpha``.
    """
    from scipy import ndimage

    img = np.asarray(image, np.float64)
    z = np.asarray(depth, np.float64)
    a = np.clip(np.asarray(alpha, np.float64), 0.0, 1.0)
    if not (a > free).any():
        raise StereofxError(f"the matte alpha is empty (no pixel above {free}): no foreground layer")
    opaque = a >= core
    if not opaque.any():
        opaque = a >= 0.5 * float(a.max())
    idx = ndimage.distance_transform_edt(~opaque, return_distances=False, return_indices=True)
    z_core = np.where(opaque & np.isfinite(z), z, np.nan)
    z_fg = z_core[idx[0], idx[1]]
    if np.isnan(z_fg).any():  # opaque pixels without finite depth: the core's median
        z_fg = np.where(np.isnan(z_fg), np.nanmedian(z_core) if np.isfinite(z_core).any() else 1.0, z_fg)
    wb = np.where(a <= free, 1.0, (1.0 - a) ** power)
    wb[opaque] = 0.0
    B = pull_push(img, wb)
    inv = np.where(np.isfinite(z) & (z > 0), 1.0 / np.where(z > 0, z, 1.0), 0.0)
    inv_bg = pull_push(inv, np.where(a <= free, 1.0, 0.0) if (a <= free).any() else wb)
    # the hidden background is never nearer than the subject's core
    inv_bg = np.minimum(inv_bg, 1.0 / z_fg)
    z_bg = np.where(a <= free, z, np.where(inv_bg > 1e-9, 1.0 / np.maximum(inv_bg, 1e-12), np.inf))
    with np.errstate(divide="ignore", invalid="ignore"):
        F = (img - (1.0 - a[..., None]) * B) / a[..., None]
    F = np.clip(np.nan_to_num(F, nan=0.0, posinf=0.0), 0.0, None)
    F = np.minimum(F, img / np.maximum(a, 1e-6)[..., None])
    thin = a < 0.1
    F[thin] = img[idx[0], idx[1]][thin]
    return {"F": F, "B": B, "z_fg": z_fg, "z_bg": z_bg, "alpha": a}


def layered_bokeh(image, depth, *, alpha, f_number, focus_depth_m=None, focus_point=None, camera=None,
                  return_info: bool = False, **options):
    """Bokeh with partial occlusion from a matte (module doc).

    Parameters
    ----------
    image : (M, N, 3) float
        Linear RGB (HDR or restored highlights: run highlight recovery first, the layers
        are rendered with ``highlights=False``).
    depth : (M, N) float
        z-depth (m), ``+inf`` sky.
    alpha : (M, N) float in [0, 1] or None
        Matte of the main (foreground) object; None → single-layer
        :func:`reference.bokeh.bokeh` with ``options``.
    f_number, focus_depth_m, focus_point, camera
        As :func:`reference.bokeh.bokeh`; the focus (default: the matte's mean depth) is
        fixed once for both layers.
    **options
        Further keywords of :func:`reference.bokeh.render_bokeh` (``aperture``,
        ``focal_length_mm``, ``occlusion``, ``hidden`` …) for both layers.

    Returns
    -------
    (M, N, 3) float32 linear HDR; with ``return_info`` also a dict (``focus_depth_m``,
    ``mode`` = ``"layered"`` or ``"fallback"``).
    """
    from . import render_bokeh
    from .coc import focus_depth

    img = as_image(image, "image")
    z = np.asarray(depth, np.float32)
    if z.shape != img.shape[:2]:
        raise StereofxError(f"depth is {size_text(z.shape)} but the image is {size_text(img.shape)}")
    options = dict(options)
    options["highlights"] = False
    if alpha is None:
        res = render_bokeh(img, z, f_number=f_number, focus_depth_m=focus_depth_m, focus_point=focus_point,
                           camera=camera, **options)
        return (res.image, {"focus_depth_m": res.focus_depth_m, "mode": "fallback"}) if return_info else res.image
    a = as_mask(alpha, "alpha", shape=img.shape).astype(np.float64)
    zf = np.where(np.isfinite(z) & (z > 0), z, np.nan)
    d_focus = focus_depth(np.where(np.isnan(zf), np.inf, zf), focus_depth_m=focus_depth_m, focus_point=focus_point,
                          alpha=a)
    L = layers_from_matte(img, z, a)
    kw = dict(f_number=f_number, focus_depth_m=d_focus, camera=camera, **options)
    back = render_bokeh(L["B"].astype(np.float32), L["z_bg"].astype(np.float32), **kw).image.astype(np.float64)
    # foreground layer: premultiplied colour and alpha, every pixel a source at the subject's depth
    pre = np.concatenate([L["F"] * a[..., None], a[..., None]], axis=2)
    zf32 = L["z_fg"].astype(np.float32)
    kw_fg = {**kw, "hidden": False}
    p_rgb = render_bokeh(pre[..., :3].astype(np.float32), zf32, **kw_fg).image.astype(np.float64)
    p_a = render_bokeh(np.repeat(pre[..., 3:4], 3, axis=2).astype(np.float32), zf32, **kw_fg).image[..., 0]
    cov = np.clip(p_a.astype(np.float64), 0.0, 1.0)
    out = p_rgb + (1.0 - cov)[..., None] * back
    out = np.maximum(out, 0.0).astype(np.float32)
    info = {"focus_depth_m": float(d_focus), "mode": "layered"}
    return (out, info) if return_info else out
