"""Highlight-energy realism study: clipped lamps against the true lamp radiance (issue 11).

Night scenes are exposed for the street, so every lamp clips in the 8-bit image and loses
almost all of its energy. Scored here, per scene of a family with lamps (``lights.json``):

**Per-lamp energy** (``metric`` rows). The clipped regions of ``im0.png`` (every channel at
255) are matched to the visible in-frame lamps of ``lights.json`` (the region under the
lamp's projected centre; lamps sharing a region are summed). The truth of a region is the
lamps' flux ``Σ exposure · Y(radiance) · π r_px²`` (luminance × px², exposed units, 1 =
clip). Each model's flux is measured the same way on its restored HDR image: the
luminance summed over the region grown by 3 px, minus the local background. Metrics:
``spearman`` (rank correlation over all matched regions of the scene) and
``log10_ratio_mae`` (mean ``|log10(model / truth)|``, 0 = exact, 1 = a factor of 10).
For the new estimator its per-region ``radiance`` is scored against the lamps' true
(flux-weighted) radiance as well.

* ``clipped`` — the 8-bit image as is;
* ``thesis (5.32)`` — :func:`reference.highlights.restore_highlights` with the
  ground-truth disparity (``V = C·C_color·d²``);
* ``energy`` — :func:`reference.highlights_energy.recover_energy` with the exact depth,
  ``method="layers"`` (its default with depth): per-pixel source / lit-surface classes from
  the depth layers of each clipped region, the source's light on the source's pixels
  (constants fitted on dev seeds 500–503, never on these scenes);
* ``energy (footprint)`` — the first model, ``method="footprint"`` (region size, a
  source-size bound from depth, light cast around; fitted on seeds 500–501, 35 mm);
* ``true HDR`` — the measurement applied to the exposed HDR image (checks the measure).

**Bokeh from the clipped image** (PSNR rows, reference ``bokeh_k``): the layered
partial-occlusion bokeh (and the thesis bokeh), through :func:`reference.effects.render`
with ``highlights="none"`` (the recovery is the stage compared), from the 8-bit image with no recovery, the
thesis recovery and the energy recovery, beside the same from the true HDR input — the
gap HDR − clipped is what clipping costs, the rows in between how much of it each
recovery wins back.
"""

from __future__ import annotations

import json

import numpy as np

from reference.color import LUMINANCE_WEIGHTS

from . import Row, corrected_psnr, psnr_8bit, register

FAMILIES = ("night_street",)
_W = np.array(LUMINANCE_WEIGHTS)


def lamp_truth(ctx, labels) -> dict:
    """``{region label: (true flux, true radiance)}`` from ``lights.json`` (exposed units)."""
    path = ctx.folder / "lights.json"
    if not path.exists():
        return {}
    lights = json.loads(path.read_text())
    h, w = labels.shape
    flux, wrad = {}, {}
    for L in lights:
        if not (L.get("visible") and L.get("in_frame")):
            continue
        x, y = L["centroid_px"]
        xi, yi = int(round(x)), int(round(y))
        if not (0 <= xi < w and 0 <= yi < h):
            continue
        lab = int(labels[yi, xi])
        if lab == 0:
            continue
        rad = ctx.exposure * float(_W @ np.asarray(L["radiance"], np.float64))
        f = rad * np.pi * float(L["radius_px"]) ** 2
        flux[lab] = flux.get(lab, 0.0) + f
        wrad[lab] = wrad.get(lab, 0.0) + f * rad
    return {k: (flux[k], wrad[k] / flux[k]) for k in flux if flux[k] > 0}


def region_flux(image, labels, regions, *, grow_px: int = 3) -> dict:
    """Luminance summed over each region grown by ``grow_px``, minus the local background."""
    from scipy import ndimage

    y = np.asarray(image, np.float64) @ _W
    out = {}
    for lab in regions:
        m = labels == lab
        ys, xs = np.nonzero(m)
        y0, y1 = max(0, ys.min() - grow_px - 3), min(m.shape[0], ys.max() + grow_px + 4)
        x0, x1 = max(0, xs.min() - grow_px - 3), min(m.shape[1], xs.max() + grow_px + 4)
        sub = m[y0:y1, x0:x1]
        grown = ndimage.binary_dilation(sub, iterations=grow_px)
        ring = ndimage.binary_dilation(grown, iterations=2) & ~grown
        yy = y[y0:y1, x0:x1]
        bg = float(np.median(yy[ring])) if ring.any() else 0.0
        out[lab] = float((yy[grown] - bg).sum())
    return out


def _scores(truth: dict, est: dict) -> tuple[float, float, int]:
    from scipy.stats import spearmanr

    keys = [k for k in truth if k in est]
    t = np.array([truth[k] for k in keys])
    e = np.maximum(np.array([est[k] for k in keys]), 1e-6)
    if len(keys) < 3:
        return float("nan"), float("nan"), len(keys)
    # a constant side (e.g. one radiance per image) has no rank correlation
    rho = float("nan") if np.ptp(t) == 0 or np.ptp(e) == 0 else float(spearmanr(t, e)[0])
    return rho, float(np.mean(np.abs(np.log10(e / t)))), len(keys)


def restored_images(ctx, scene, depth) -> dict:
    """``{model: HDR image}`` restored from the 8-bit left image (module doc)."""
    from reference.highlights import restore_highlights
    from reference.highlights_energy import recover_energy

    from ..effects import gt_disparity

    im8 = np.asarray(scene.left, np.float32)
    thesis, _ = restore_highlights(im8, gt_disparity(scene), seed=0)
    energy = recover_energy(im8, depth=depth, focal_px=scene.camera.focal_px, method="layers")
    footprint = recover_energy(im8, depth=depth, focal_px=scene.camera.focal_px, method="footprint")
    return {"clipped": im8, "thesis (5.32)": thesis, "energy": energy, "energy (footprint)": footprint}


@register("highlights", families=FAMILIES, order=30)
def highlights_study(scene, ctx) -> list:
    """Per-lamp energy of clipped highlights vs lights.json, and bokeh from the clipped image."""
    from reference.highlights_energy import estimate_energy, region_labels

    from .bokeh import lens_params, render_bokeh_model, scene_matte

    im8 = np.asarray(scene.left, np.float32)
    n, labels = region_labels(im8)
    truth = lamp_truth(ctx, labels)
    rows = []
    depth = ctx.gt_depth()
    hdr = ctx.clear_hdr()
    images = restored_images(ctx, scene, depth)
    images_all = {**images, "true HDR": hdr}
    t_flux = {k: v[0] for k, v in truth.items()}
    note = f"{len(truth)} clipped regions with a visible lamp"
    for model, img in images_all.items():
        rho, lr, k = _scores(t_flux, region_flux(img, labels, list(truth)))
        for metric, val in (("spearman", rho), ("log10_ratio_mae", lr)):
            rows.append(Row("highlights", ctx.family, scene.name, "lights.json", model, part="flux", metric=metric,
                            value=val, default=(model == "thesis (5.32)"), note=note).as_dict())
    t_rad = {k: v[1] for k, v in truth.items()}
    for model, method, how in (("energy", "layers", "one radiance per image (key × ratio)"),
                               ("energy (footprint)", "footprint", "key × ratio × glow")):
        est = {e.label: e for e in estimate_energy(im8, labels=(n, labels), depth=depth, method=method,
                                                   focal_px=scene.camera.focal_px)}
        rho, lr, k = _scores(t_rad, {k: e.radiance for k, e in est.items()})
        for metric, val in (("spearman", rho), ("log10_ratio_mae", lr)):
            rows.append(Row("highlights", ctx.family, scene.name, "lights.json", model, part="radiance",
                            metric=metric, value=val, note=f"{note}; {how}").as_dict())
    # bokeh from the clipped image: the registry's thesis-occlusion and layered models, no recovery of their own
    alpha = scene_matte(scene)
    exact = {}
    for ref in ctx.references("bokeh"):
        R = ctx.reference(ref["id"])
        floor = ref.get("noise_floor_db")
        floor = float(floor) if floor is not None else float("nan")
        lens = lens_params(ref["params"], scene)
        thesis = lens_params(ref["params"], scene, occlusion="thesis", hidden=False)
        for src, img in {"true HDR": hdr, **images}.items():
            outs = {f"thesis bokeh, {src}": render_bokeh_model("thesis", img, depth, thesis, scene)}
            if alpha is not None:
                outs[f"layered bokeh, {src}"] = render_bokeh_model("layered", img, depth, lens, scene, alpha)
            for model, out in outs.items():
                rows.append(Row("highlights", ctx.family, scene.name, ref["id"], model, part="overall",
                                split="model", psnr_db=psnr_8bit(R, out), noise_floor_db=floor,
                                psnr_vs_clean_db=corrected_psnr(R, out, floor),
                                note=f"f/{lens.f_number:g} {lens.aperture}; input: {src}").as_dict())
                exact[(ref["id"], model)] = out
        if ESTIMATED_DEPTH and scene.right is not None:
            rows += _depth_split(ctx, scene, R, ref["id"], floor, thesis, exact)
    return rows


#: also run recovery + thesis bokeh on depth estimated from the pair (depth/total split)
ESTIMATED_DEPTH = True


def _depth_split(ctx, scene, R, rid, floor, thesis, exact) -> list:
    """The thesis bokeh (lens ``thesis``) from the clipped, thesis-restored and energy-recovered image,
    all on the default matcher's depth: ``depth`` (vs the same on exact depth) and ``total`` (vs the reference)."""
    from reference.highlights import restore_highlights

    from .bokeh import render_bokeh_model
    from reference.highlights_energy import recover_energy

    z = ctx.estimated_depth(dense=True)
    im8 = np.asarray(scene.left, np.float32)
    disp = scene.camera.disparity(np.where(np.isfinite(z), z, np.inf)).astype(np.float32)
    inputs = {"clipped": im8, "thesis (5.32)": restore_highlights(im8, disp, seed=0)[0],
              "energy": recover_energy(im8, depth=z, focal_px=scene.camera.focal_px, method="layers")}
    rows = []
    note = "default matcher on the 8-bit pair, holes filled"
    for src, img in inputs.items():
        model = f"thesis bokeh, {src}"
        out = render_bokeh_model("thesis", img, z, thesis, scene)
        rows.append(Row("highlights", ctx.family, scene.name, rid, model, part="overall", split="depth",
                        psnr_db=psnr_8bit(exact[(rid, model)], out), noise_floor_db=float("nan"),
                        note=f"E(estimated depth) vs E(exact depth); {note}").as_dict())
        rows.append(Row("highlights", ctx.family, scene.name, rid, model, part="overall", split="total",
                        psnr_db=psnr_8bit(R, out), noise_floor_db=floor, psnr_vs_clean_db=corrected_psnr(R, out, floor),
                        note=f"estimated depth vs the reference; {note}").as_dict())
    return rows
