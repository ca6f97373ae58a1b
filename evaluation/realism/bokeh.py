"""Bokeh realism study: thesis occlusion rule vs the library default vs layered partial occlusion.

For every bokeh reference of a scene (``gt/bokeh_k.exr``: Mitsuba path tracing through a
thin lens focused at the reference's ``focus_depth_m``), each model runs on the **exact**
input — the exposed HDR left image (unclipped), the ground-truth depth and, for the layered
model, synth's exact matte — with the reference's lens (f-number, focal length, sensor,
aperture; the cat's-eye stop where the reference has one), and is scored by PSNR on the
8-bit sRGB output, ``overall`` and in a ``band`` around the subject's silhouette:

* ``thesis`` — the registry's ``("bokeh", "thesis")`` with ``occlusion="thesis", hidden=False``
  (5.21–5.25, linear light);
* ``saturate+hidden`` — the library's single-layer default (Porter–Duff *saturate* and
  the morphological hidden-surface push of :mod:`reference.bokeh.hidden`);
* ``layered`` — ``("bokeh", "layered")`` (:func:`reference.bokeh.partial_occlusion.layered_bokeh`):
  matte-separated foreground over a pull–push-inpainted background.

All through :func:`reference.effects.render` with :func:`lens_params`.

Nothing is fitted. The band is every pixel within ``max(3, 2 % of the width)`` px of a
fractional (0.02 < α < 0.98) or edge matte pixel.

Error split (``split`` column): ``model`` = each model on the exact depth vs the reference;
with ``ESTIMATED_DEPTH`` the same models also run on the depth estimated from the 8-bit
pair (the library's default matcher, no refinement, holes filled by the renderer) and give
``depth`` (PSNR of E(estimated) against E(exact depth)) and ``total`` (E(estimated) vs the
reference) rows, ``overall`` only.
"""

from __future__ import annotations

import numpy as np

from . import Row, corrected_psnr, psnr_8bit, register

FAMILIES = ("portrait", "night_street", "landscape", "planes")
#: also score on depth estimated from the pair (the depth/total split)
ESTIMATED_DEPTH = True


def estimated_depth(scene) -> np.ndarray:
    """Depth from the 8-bit pair with the default matcher (NaN holes kept)."""
    from reference.pipeline import depth_from_pair

    res = depth_from_pair(np.asarray(scene.left, np.float32), np.asarray(scene.right, np.float32),
                          camera=scene.camera)
    z = np.asarray(res.depth, np.float32)
    return np.where(np.isfinite(z) | np.isinf(z), z, np.nan).astype(np.float32)


def scene_matte(scene):
    """The scene's matte as float in [0, 1], or None."""
    if scene.alpha is None:
        return None
    a = np.asarray(scene.alpha)
    if a.ndim == 3:
        a = a[..., 0]
    return (a.astype(np.float32) / float(np.iinfo(a.dtype).max)) if a.dtype.kind == "u" else a.astype(np.float32)


def silhouette_band(alpha, *, width_px=None) -> np.ndarray:
    """Pixels within ``width_px`` (default ``max(3, 0.02·width)``) of the matte's edge."""
    from scipy import ndimage

    a = np.asarray(alpha, np.float64)
    w = max(3, int(round(0.02 * a.shape[1]))) if width_px is None else int(width_px)
    solid = a >= 0.5
    edge = ((a > 0.02) & (a < 0.98)) | (solid ^ ndimage.binary_erosion(solid))
    if not edge.any():
        return np.zeros(a.shape, bool)
    return ndimage.binary_dilation(edge, structure=np.ones((3, 3), bool), iterations=w)


def lens_kwargs(params: dict, scene) -> dict:
    """Keywords of :func:`reference.bokeh.bokeh` for a synth bokeh reference."""
    kw = {"f_number": float(params["f_number"]), "focus_depth_m": float(params["focus_depth_m"]),
          "camera": scene.camera, "seed": 0, "aperture": params.get("aperture", "circle")}
    if params.get("focal_length_mm"):
        kw["focal_length_mm"] = float(params["focal_length_mm"])
    if params.get("sensor_width_mm"):
        kw["sensor_width_mm"] = float(params["sensor_width_mm"])
    ce = params.get("cat_eye")
    if ce and "offset_per_tan_theta" in ce:
        kw["cat_eye"] = {"offset_per_tan_theta": float(ce["offset_per_tan_theta"]),
                         "secondary_scale": float(ce.get("secondary_scale", 1.25))}
    return kw


def lens_params(params: dict, scene, **options):
    """The :class:`reference.params.BokehParams` of a synth bokeh reference's lens
    (:func:`lens_kwargs`), no highlight recovery (the studies give the input they score),
    ``options`` overriding (e.g. ``occlusion="thesis", hidden=False``)."""
    from reference.params import BokehParams

    kw = lens_kwargs(params, scene)
    for k in ("camera", "seed"):  # the render's inputs, not the lens
        kw.pop(k)
    return BokehParams(highlights="none", **{**kw, **options})


def lens_note(p) -> str:
    """``"f/1.4 circle"`` (``" cat-eye"`` with a physical stop) of a :class:`BokehParams`."""
    return f"f/{p.f_number:g} {p.aperture}" + (" cat-eye" if p.cat_eye else "")


def render_bokeh_model(model: str, image, depth, p, scene, alpha=None) -> np.ndarray:
    """One bokeh model of the registry (``"thesis"`` single layer or ``"layered"``) on the
    scene's camera, seed 0: the linear image."""
    from reference.effects import render

    return render("bokeh", image, depth, model=model, camera=scene.camera, params=p, rng=0, alpha=alpha).image


def bokeh_models(image, depth, alpha, p, scene) -> dict:
    """``{model: (image, note, is_library_default)}`` for one input image and lens ``p``."""
    from dataclasses import replace

    thesis = replace(p, occlusion="thesis", hidden=False)
    out = {"thesis": (render_bokeh_model("thesis", image, depth, thesis, scene),
                      "occlusion rule (5.25), no hidden surfaces", False),
           "saturate+hidden": (render_bokeh_model("thesis", image, depth, p, scene),
                               "single layer: saturate rule + hidden-surface push", True)}
    if alpha is not None:
        out["layered"] = (render_bokeh_model("layered", image, depth, p, scene, alpha),
                          "matte layers, pull-push background (partial occlusion)", False)
    return out


@register("bokeh", families=FAMILIES, order=20)
def bokeh_study(scene, ctx) -> list:
    """Thesis occlusion vs single-layer default vs layered partial occlusion, exact HDR input."""
    refs = ctx.references("bokeh")
    if not refs:
        return []
    hdr = ctx.clear_hdr()
    depth = ctx.gt_depth()
    alpha = scene_matte(scene)
    band = silhouette_band(alpha) if alpha is not None else None
    rows = []
    z_est = None
    if ESTIMATED_DEPTH and scene.right is not None:
        try:
            z_est = estimated_depth(scene)
        except Exception as exc:  # a failing matcher must not hide the model rows
            rows.append(Row("bokeh", ctx.family, scene.name, "", "", split="total", status="error",
                            note=f"depth estimation failed: {exc}").as_dict())
    for ref in refs:
        R = ctx.reference(ref["id"])
        floor = ref.get("noise_floor_db")
        floor = float(floor) if floor is not None else float("nan")
        lens = lens_params(ref["params"], scene)
        note_lens = lens_note(lens)
        exact = bokeh_models(hdr, depth, alpha, lens, scene)
        if z_est is not None:
            for model, (img, note, default) in bokeh_models(hdr, z_est, alpha, lens, scene).items():
                base = exact[model][0]
                rows.append(Row("bokeh", ctx.family, scene.name, ref["id"], model, part="overall", split="depth",
                                psnr_db=psnr_8bit(base, img), default=default,
                                note=f"E(estimated depth) vs E(exact depth); {note_lens}").as_dict())
                rows.append(Row("bokeh", ctx.family, scene.name, ref["id"], model, part="overall", split="total",
                                psnr_db=psnr_8bit(R, img), noise_floor_db=floor,
                                psnr_vs_clean_db=corrected_psnr(R, img, floor), default=default,
                                note=f"estimated depth (default matcher); {note_lens}").as_dict())
        for model, (img, note, default) in exact.items():
            for part, mask in (("overall", None), ("band", band)):
                if part == "band" and (mask is None or not mask.any()):
                    continue
                rows.append(Row("bokeh", ctx.family, scene.name, ref["id"], model, part=part, split="model",
                                psnr_db=psnr_8bit(R, img, mask), noise_floor_db=floor,
                                psnr_vs_clean_db=corrected_psnr(R, img, floor, mask), default=default,
                                note=f"{note}; {note_lens}; true HDR input").as_dict())
    return rows
