"""Star realism study: the star effect against the HDR ⊗ Fraunhofer reference (issue 11).

synth's star reference is ``(hdr − emitted) + emitted ⊛ PSF``: every lamp's *true* energy
spread by the physical diffraction pattern of the aperture
(:func:`reference.diffraction.star_psf` at the camera's real pixel pitch and f-number). So
physics says: every star has the **same size and shape** (the PSF does not depend on the
lamp), and its **energy is the lamp's flux**. The thesis (6.6) instead sizes a star by
``sqrt(V_S)`` with ``V_S ∝ d²`` (5.32) and adds a peak-1 texture.

Models, from the clipped 8-bit image with the ground-truth disparity:

* ``thesis`` — the registry's ``("star", "thesis")`` (:func:`reference.star.star`) with the
  reference's blade count (its physical Fraunhofer texture), thesis sizes and luminances,
  ``tone="none"``;
* ``physical`` — ``("star", "physical")`` (:func:`reference.star_physical.physical_star`): the
  recovered *source* light of :func:`reference.highlights_energy.recover_energy`
  (``recovery="layers"`` with the exact depth: the pixels classed as source carry it, lit
  surface is no emitter), convolved with the reference's PSF (:func:`star_params`: the same
  f-number, blades, pixel pitch and window; size and energy per lamp as the physics says);
* ``physical (footprint)`` — the same with the first energy model (``recovery="footprint"``);
* ``physical, true HDR`` — the same registry entry given the true emitter energy as its
  ``emitters`` input (the exposed HDR values on the clipped regions: what a perfect recovery
  would give) — an oracle input no photo has.

Rows: PSNR on the 8-bit output (``overall``), and per-lamp flux (``metric`` rows): the
reference's and each model's luminance summed over each clipped region that holds a visible
lamp of ``lights.json``, grown by 3 px (at the cameras' real pixel pitch nearly all
of a star's energy lands there; wider windows overlap neighbouring lamps) minus the local
background, ranked against the reference's (``spearman``, goal
≥ 0.9) and ``log10_ratio_mae``; ``size`` rows compare the star's second-moment radius
(px) per lamp with the reference's (``size_ratio_median``).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from reference.color import LUMINANCE_WEIGHTS
from reference.star_physical import default_psf_size

from . import Row, psnr_8bit, register

FAMILIES = ("night_street",)


def star_params(params: dict, meta: dict, width: int, **options):
    """The :class:`reference.params.PhysicalStarParams` of a synth star reference: its f-number,
    blades, rotation, the camera's pixel pitch and the reference's PSF window; ``options``
    (e.g. ``recovery="layers"``) added."""
    from reference.params import PhysicalStarParams

    pitch = float(params.get("pixel_pitch_um") or meta["camera"].get("pixel_pitch_um"))
    size = int(params.get("psf_size") or default_psf_size(width)) | 1
    return PhysicalStarParams(f_number=float(params.get("f_number", 22.0)), blades=int(params.get("blades", 6)),
                              rotation_deg=float(params.get("rotation_deg", 0.0)), pixel_pitch_um=pitch,
                              psf_size=size, **options)


def thesis_star(image, disparity, texture: str, *, depth=None, luminance: str = "thesis", strength: float = 1.0):
    """The registry's thesis star (``luminance="energy"``: the energy model, no disparity needed),
    ``tone="none"``, seed 0 — returns ``(image, highlights)``."""
    from reference.effects import render
    from reference.params import StarParams

    model = "energy" if luminance == "energy" else "thesis"
    z = np.zeros(np.shape(image)[:2], np.float32) if depth is None else depth  # only its shape is read
    res = render("star", image, z, model=model, params=StarParams(texture=texture, tone="none", luminance=luminance,
                                                                  strength=strength), rng=0, disparity=disparity)
    return res.image, res.info["highlights"]


def physical_star_model(image, depth, camera, p, has_lamps: bool) -> np.ndarray:
    """The registry's physical star with params ``p``; without a clipped lamp there is no light to
    spread (the model refuses such an image): the image as it is."""
    from reference.effects import render

    if not has_lamps:
        return np.asarray(image, np.float32).copy()
    return render("star", image, depth, model="physical", camera=camera, params=p).image


def _second_moment_radius(image, base, labels, lab, half) -> float:
    y = np.maximum((np.asarray(image, np.float64) - base) @ np.array(LUMINANCE_WEIGHTS), 0.0)
    ys, xs = np.nonzero(labels == lab)
    cy, cx = ys.mean(), xs.mean()
    y0, y1 = max(0, int(cy) - half), min(y.shape[0], int(cy) + half + 1)
    x0, x1 = max(0, int(cx) - half), min(y.shape[1], int(cx) + half + 1)
    sub = y[y0:y1, x0:x1]
    if sub.sum() <= 0:
        return float("nan")
    yy, xx = np.mgrid[y0:y1, x0:x1]
    return float(np.sqrt((sub * ((yy - cy) ** 2 + (xx - cx) ** 2)).sum() / sub.sum()))


#: also score the thesis and physical stars on depth estimated from the pair (depth/total split)
ESTIMATED_DEPTH = True


def _depth_split(ctx, scene, im8, R, rid, sp, params, models, has_lamps) -> list:
    """``depth`` (E(estimated) vs E(exact depth)) and ``total`` (E(estimated) vs the reference) rows."""
    z = ctx.estimated_depth(dense=True)
    disp = scene.camera.disparity(np.where(np.isfinite(z), z, np.inf)).astype(np.float32)
    est = {"thesis": thesis_star(im8, disp, f"blades:{int(params.get('blades', 6))}", depth=z)[0],
           "physical": physical_star_model(im8, z, scene.camera, replace(sp, recovery="layers"), has_lamps)}
    rows = []
    for model, img in est.items():
        note = "default matcher on the 8-bit pair, holes filled"
        rows.append(Row("star", ctx.family, scene.name, rid, model, part="overall", split="depth",
                        psnr_db=psnr_8bit(models[model][0], img), noise_floor_db=float("nan"),
                        default=models[model][2], note="E(estimated depth) vs E(exact depth); " + note).as_dict())
        rows.append(Row("star", ctx.family, scene.name, rid, model, part="overall", split="total",
                        psnr_db=psnr_8bit(R, img), noise_floor_db=float("nan"), psnr_vs_clean_db=psnr_8bit(R, img),
                        default=models[model][2], note="estimated depth vs the reference; " + note).as_dict())
    return rows


@register("star", families=FAMILIES, order=40)
def star_study(scene, ctx) -> list:
    """Thesis star vs physical (energy ⊛ Fraunhofer) star against the HDR ⊗ Fraunhofer reference."""
    from reference.effects import render
    from reference.highlights_energy import region_labels

    from ..effects import gt_disparity
    from .highlights import _scores, lamp_truth, region_flux

    refs = ctx.references("star")
    if not refs:
        return []
    im8 = np.asarray(scene.left, np.float32)
    _, labels = region_labels(im8)
    depth = ctx.gt_depth()
    disp = gt_disparity(scene)
    hdr = ctx.clear_hdr()
    w = im8.shape[1]
    has_lamps = bool(labels.max() > 0)
    cam = scene.camera
    rows = []
    for ref in refs:
        R = ctx.reference(ref["id"])
        params = ref["params"]
        sp = star_params(params, ctx.meta, w)
        half = sp.psf_size // 2
        models = {
            "thesis": (thesis_star(im8, disp, f"blades:{int(params.get('blades', 6))}", depth=depth)[0],
                       "thesis sizes sqrt(V), V = C·C_color·d² (5.32, 6.6)", True),
            "physical": (physical_star_model(im8, depth, cam, replace(sp, recovery="layers"), has_lamps),
                         "energy recovery (layers) ⊛ the reference's Fraunhofer PSF", False),
            "physical (footprint)": (physical_star_model(im8, depth, cam, replace(sp, recovery="footprint"),
                                                         has_lamps),
                                     "energy recovery (footprint) ⊛ the reference's Fraunhofer PSF", False),
            # the oracle: the true emitted light, an input no photo has (no params field carries an image)
            "physical, true HDR": (render("star", im8, depth, model="physical", camera=cam, params=sp,
                                          emitters=hdr).image if has_lamps else im8.copy(),
                                   "true HDR on the clipped regions ⊛ PSF (perfect recovery)", False),
        }
        regions = sorted(lamp_truth(ctx, labels))  # clipped regions holding a visible lamp
        ref_flux = region_flux(R, labels, regions, grow_px=3)
        ref_flux = {k: v for k, v in ref_flux.items() if v > 0}
        if ESTIMATED_DEPTH and scene.right is not None:
            rows += _depth_split(ctx, scene, im8, R, ref["id"], sp, params, models, has_lamps)
        for model, (img, note, default) in models.items():
            rows.append(Row("star", ctx.family, scene.name, ref["id"], model, part="overall", split="model",
                            psnr_db=psnr_8bit(R, img), noise_floor_db=float("nan"),
                            psnr_vs_clean_db=psnr_8bit(R, img), default=default, note=note).as_dict())
            rho, lr, k = _scores(ref_flux, region_flux(img, labels, list(ref_flux), grow_px=3))
            for metric, val in (("spearman", rho), ("log10_ratio_mae", lr)):
                rows.append(Row("star", ctx.family, scene.name, ref["id"], model, part="lamp flux", metric=metric,
                                value=val, default=default, note=f"{note}; {k} lamp regions").as_dict())
            ratios = []
            for lab in list(ref_flux)[:40]:
                rr = _second_moment_radius(R, np.where((labels > 0)[..., None], 0, hdr), labels, lab, half)
                rm = _second_moment_radius(img, np.where((labels > 0)[..., None], 0, im8), labels, lab, half)
                if np.isfinite(rr) and np.isfinite(rm) and rr > 0:
                    ratios.append(rm / rr)
            rows.append(Row("star", ctx.family, scene.name, ref["id"], model, part="star size",
                            metric="size_ratio_median",
                            value=float(np.median(ratios)) if ratios else float("nan"), default=default,
                            note="second-moment radius of the added light, model / reference").as_dict())
    return rows
