"""The photo path: each effect from the 8-bit image as rendered, beside the same from the exact HDR (issue 17).

Every other study scores the models on the **exact** input (the exposed HDR radiance, exact
depth). A user brings the 8-bit image: tone-mapped (synth's exposure + sRGB), clipped at 255,
often JPEG-compressed, and depth matched from the pair. Here, per scene and reference:

* ``input`` — ``HDR`` (exposed ``hdr0.exr``: the upper bound), ``8-bit`` (``im0.png`` decoded to
  linear, what :mod:`reference.io` gives), ``JPEG q90`` (that 8-bit image through a JPEG encoder
  at quality 90, decoded);
* ``recovery`` of the clipped highlights before the effect — ``none``, ``thesis`` (5.32,
  :func:`reference.highlights.restore_highlights` on the disparity of the depth used), ``energy``
  (:func:`reference.highlights_energy.recover_energy`, layers with depth), ``energy (footprint)``,
  ``energy (footprint, lamp-shaped)`` (what ``recover_highlights`` does with
  ``method="footprint"``) and ``auto`` (:func:`reference.highlights_energy.recover_highlights`
  with the depth: the bokeh CLI default with a calibration; without one it recovers nothing);
* ``depth`` — ``exact`` (ground truth) or ``matched`` (the library's default matcher on the 8-bit
  pair with its calibration, holes filled: :meth:`RealismContext.estimated_depth`; the
  self-calibrated path of ``--uncalibrated`` is not scored here);
* rows carry ``psnr_db`` against the reference and, in ``value`` with ``metric="gap_to_hdr_db"``,
  the PSNR of the same model from the HDR input with the same depth minus this one.

Effects: bokeh (the library default single-layer renderer, every bokeh reference of the scene),
fog (the thesis model with the reference's recorded density and airlight: the photo path's loss,
not the model's), star (night streets: thesis star, ``luminance="energy"`` star, physical star;
plus ``lamps_with_star`` — the share of the visible in-frame lamps of ``lights.json`` whose
surroundings get visible star light — and the Spearman rank correlation of star flux with lamp
flux). Every effect runs through :func:`reference.effects.render`; the recoveries are called
as the preprocessing stage they are (the bokeh's own ``highlights="none"``).
"""

from __future__ import annotations

import numpy as np

from reference.color import LUMINANCE_WEIGHTS

from . import Row, corrected_psnr, psnr_8bit, register

FAMILIES = ("portrait", "night_street", "landscape")
#: JPEG quality of the compressed input
JPEG_QUALITY = 90
_W = np.array(LUMINANCE_WEIGHTS)


def jpeg_roundtrip(image, quality: int = JPEG_QUALITY) -> np.ndarray:
    """Linear image → 8-bit sRGB → JPEG (``quality``) → decoded linear float32."""
    import cv2

    from reference.color import linear_to_srgb, srgb_to_linear

    q8 = np.round(linear_to_srgb(np.clip(np.asarray(image, np.float64), 0, 1)) * 255).astype(np.uint8)
    ok, buf = cv2.imencode(".jpg", q8[..., ::-1], [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
    dec = cv2.imdecode(buf, cv2.IMREAD_COLOR)[..., ::-1]
    return srgb_to_linear(dec.astype(np.float32) / 255.0).astype(np.float32)


def recoveries(im8, z, camera, valid=None) -> dict:
    """``{recovery: HDR image}`` from one 8-bit input and one depth (``valid``: where a matched depth was
    matched, not hole-filled, as ``stereofx bokeh`` passes it to the default recovery)."""
    from reference.highlights import restore_highlights
    from reference.highlights_energy import recover_energy, recover_highlights

    from reference.highlights_energy import region_labels

    names = ("none", "thesis", "energy", "energy (footprint)", "energy (footprint, lamp-shaped)", "auto")
    if region_labels(im8)[0] == 0:  # nothing clipped: every recovery is the image itself (rows kept, so
        return dict.fromkeys(names, im8)  # each row's mean is over the same scenes)
    zz = np.where(np.isfinite(z), z, np.inf).astype(np.float32)
    disp = camera.disparity(zz).astype(np.float32)
    f = camera.focal_px
    return {"none": im8, "thesis": restore_highlights(im8, disp, seed=0)[0],
            "energy": recover_energy(im8, depth=zz, focal_px=f, method="layers"),
            "energy (footprint)": recover_energy(im8, depth=zz, focal_px=f, method="footprint"),
            "energy (footprint, lamp-shaped)": recover_highlights(im8, method="footprint"),
            "auto": recover_highlights(im8, depth=zz, focal_px=f, valid=valid)}


def _row(ctx, scene, effect, ref, model, *, psnr, floor, gap, default=False, note="") -> list:
    base = dict(effect=f"photo:{effect}", family=ctx.family, scene=scene.name, reference=ref)
    return [Row(**base, model=model, part="overall", split="photo", psnr_db=psnr[0], noise_floor_db=floor,
                psnr_vs_clean_db=psnr[1], default=default, note=note).as_dict(),
            Row(**base, model=model, part="overall", split="photo", metric="gap_to_hdr_db", value=gap,
                default=default, note=note).as_dict()]


@register("photo", families=FAMILIES, order=60)
def photo_study(scene, ctx) -> list:
    """Effects from the 8-bit (and JPEG) image and matched depth, with the gap to the exact-HDR result."""
    from reference.effects import render
    from reference.errors import StereofxError
    from reference.params import FogParams, params_from_dict

    from ..effects import translate_params
    from .bokeh import lens_note, lens_params, render_bokeh_model

    hdr = ctx.clear_hdr()
    im8 = np.asarray(scene.left, np.float32)
    inputs = {"8-bit": im8, "JPEG q90": jpeg_roundtrip(im8)}
    # JPEG ringing keeps a lamp's core below 255, so no pixel is exactly clipped: the recoveries see
    # nothing and give the image back (rows kept: that is what the photo path does today)
    depths = {"exact": ctx.gt_depth()}
    if scene.right is not None:
        depths["matched"] = ctx.estimated_depth(dense=True)
    cam = scene.camera
    valid = {"matched": ~np.isnan(ctx.estimated_depth(dense=False))} if "matched" in depths else {}
    rec = {(i, d): recoveries(img, z, cam, valid.get(d)) for i, img in inputs.items() for d, z in depths.items()}
    rows = []
    for ref in ctx.references("bokeh"):
        R = ctx.reference(ref["id"])
        floor = float(ref.get("noise_floor_db") or float("nan"))
        lp = lens_params(ref["params"], scene)  # highlights="none": the recovery is the stage compared
        lens = lens_note(lp)
        for dname, z in depths.items():
            top = render_bokeh_model("thesis", hdr, z, lp, scene)
            p_top = psnr_8bit(R, top)
            rows += _row(ctx, scene, "bokeh", ref["id"], f"HDR, {dname} depth",
                         psnr=(p_top, corrected_psnr(R, top, floor)), floor=floor, gap=0.0, note=lens)
            for iname in inputs:
                plain = None
                for rname, img in rec[(iname, dname)].items():
                    same = img is inputs[iname] or np.array_equal(img, inputs[iname])
                    if same and plain is not None:  # nothing recovered: the plain image's render
                        out = plain
                    else:
                        out = render_bokeh_model("thesis", img, z, lp, scene)
                        plain = out if same else plain
                    p = psnr_8bit(R, out)
                    rows += _row(ctx, scene, "bokeh", ref["id"], f"{iname}, {rname}, {dname} depth",
                                 psnr=(p, corrected_psnr(R, out, floor)), floor=floor, gap=p_top - p,
                                 default=(rname == "auto"), note=lens)
    for ref in ctx.references("fog")[:1]:
        R = ctx.reference(ref["id"])
        floor = float(ref.get("noise_floor_db") or float("nan"))
        kw, _ = translate_params("fog", ref["params"], scene)
        fp, dropped = params_from_dict(FogParams, kw)
        if dropped:  # a recorded parameter the thesis fog cannot take would make these rows another model's
            raise StereofxError(f"fog reference {ref['id']}: parameters {dropped} are not FogParams fields")
        for dname, z in depths.items():
            top = render("fog", hdr, z, camera=cam, params=fp).image
            p_top = psnr_8bit(R, top)
            rows += _row(ctx, scene, "fog", ref["id"], f"HDR, {dname} depth", psnr=(p_top, corrected_psnr(R, top, floor)),
                         floor=floor, gap=0.0, note="thesis fog, recorded density and airlight")
            for iname, img in inputs.items():
                out = render("fog", img, z, camera=cam, params=fp).image
                p = psnr_8bit(R, out)
                rows += _row(ctx, scene, "fog", ref["id"], f"{iname}, {dname} depth",
                             psnr=(p, corrected_psnr(R, out, floor)), floor=floor, gap=p_top - p,
                             note="thesis fog, recorded density and airlight")
    rows += _star_rows(scene, ctx, hdr, inputs, depths)
    return rows


def lamps_with_star(base, out, lights, *, inner_px: float = 1.5, outer_px: float = 6.0,
                    level: float = 0.01) -> tuple[int, int]:
    """``(lamps with a star, visible in-frame lamps)``: a lamp has a star when the light added in a
    ring ``inner_px``–``outer_px`` around its centre has a mean luminance above ``level`` (linear,
    ≈ 25 sRGB code values on black)."""
    added = np.maximum((np.asarray(out, np.float64) - np.asarray(base, np.float64)) @ _W, 0.0)
    h, w = added.shape
    n = hit = 0
    for L in lights:
        if not (L.get("visible") and L.get("in_frame")):
            continue
        x, y = L["centroid_px"]
        if not (0 <= x < w and 0 <= y < h):
            continue
        n += 1
        r = int(np.ceil(outer_px))
        y0, y1 = max(0, int(y) - r), min(h, int(y) + r + 2)
        x0, x1 = max(0, int(x) - r), min(w, int(x) + r + 2)
        yy, xx = np.mgrid[y0:y1, x0:x1]
        d2 = (xx - x) ** 2 + (yy - y) ** 2
        ring = (d2 > inner_px ** 2) & (d2 <= outer_px ** 2)
        if ring.any() and float(added[y0:y1, x0:x1][ring].mean()) > level:
            hit += 1
    return hit, n


def _default_star(im, disp, tex):
    """What ``stereofx star`` does without options: the default star, its strength set so the
    largest star is ``AUTO_STAR_FRACTION`` of the longer side."""
    from reference.star import auto_strength

    from .star import thesis_star

    out, hs = thesis_star(im, disp, tex, luminance="depth")
    c = auto_strength(hs, im.shape)  # the CLI's rule, applied to the highlights the registry reports
    return out if c is None else thesis_star(im, disp, tex, luminance="depth", strength=c)[0]


def _star_rows(scene, ctx, hdr, inputs, depths) -> list:
    import json

    from reference.highlights_energy import region_labels

    from .highlights import _scores, lamp_truth, region_flux
    from .star import physical_star_model, star_params, thesis_star

    refs = ctx.references("star")
    path = ctx.folder / "lights.json"
    if not refs or not path.exists():
        return []
    lights = json.loads(path.read_text())
    cam = scene.camera
    rows = []
    for ref in refs:
        R = ctx.reference(ref["id"])
        params = ref["params"]
        tex = f"blades:{int(params.get('blades', 6))}"
        sp = star_params(params, ctx.meta, hdr.shape[1], recovery="layers")
        for iname, im in inputs.items():
            n, labels = region_labels(im)
            truth = {k: v[0] for k, v in lamp_truth(ctx, labels).items()}
            for dname, z in depths.items():
                zz = np.where(np.isfinite(z), z, np.inf).astype(np.float32)
                disp = cam.disparity(zz).astype(np.float32)
                models = {"thesis": thesis_star(im, disp, tex)[0],
                          "default (luminance=depth, auto strength)": _default_star(im, disp, tex),
                          "thesis, luminance=energy": thesis_star(im, None, tex, luminance="energy")[0]}
                if n > 0:
                    models["physical"] = physical_star_model(im, zz, cam, sp, True)
                for model, out in models.items():
                    hit, tot = lamps_with_star(im, out, lights)
                    rho, lr, k = _scores(truth, region_flux(out, labels, list(truth), grow_px=3))
                    base = dict(effect="photo:star", family=ctx.family, scene=scene.name, reference=ref["id"],
                                part="overall", split="photo", note=f"{k} lamp regions; {tot} visible lamps")
                    name = f"{iname}, {model}, {dname} depth"
                    rows.append(Row(**base, model=name, psnr_db=psnr_8bit(R, out), psnr_vs_clean_db=psnr_8bit(R, out)
                                    ).as_dict())
                    rows.append(Row(**base, model=name, metric="lamps_with_star",
                                    value=hit / tot if tot else float("nan")).as_dict())
                    rows.append(Row(**base, model=name, metric="flux_spearman", value=rho).as_dict())
    return rows
