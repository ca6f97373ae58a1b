"""Both views (issue 22): per-view error against each camera's own physical reference, and stereo consistency.

Renders small synthetic scenes with right-view references (``synth.dataset.generate_scene(...,
right_view=True)``): landscapes for fog (participating medium), portraits for bokeh (thin lens),
night streets for stars (HDR ⊛ Fraunhofer PSF). Depth is estimated from the pair (census SGM +
the effect command's default refinement), as ``stereofx fog|bokeh|star --views both`` does. Each
effect is rendered on both views two ways:

* ``both`` — :mod:`reference.views`: the right view's depth from the left one (forward warp +
  left-right check with a right disparity matched on its own), highlights matched, focus shared;
* ``independent`` — each view on its own: the right view matched by itself (mirrored pair),
  refined, its own highlights, the same options.

Scored: PSNR of each view against its own reference (display space, as the benchmark does), and
the consistency of :mod:`evaluation.consistency` (right warped into the left view with the
ground-truth disparity, pixels both cameras see): ``effect`` RMSE (what the effect changed,
compared across views) with each mode's decisions applied to one scene content (the left image
and ``consistent_right``, the left result through ``round_trip``) so that the renders' own
left/right difference is not counted, the same on the rendered pair ("full results"), and the
raw RMSE of the results, in 8-bit levels.

Usage::

    .venv/bin/python benchmarks/views.py                       # 2 seeds × 3 families, 200×150
    .venv/bin/python benchmarks/views.py --seeds 2 --size 160x120 --spp 32 --out out/views
"""

from __future__ import annotations

import argparse
import datetime as _dt
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

#: family -> (effect, reference spec) rendered for it
PLAN = {
    "landscape": ("fog", {"id": "fog_0", "effect": "fog", "params": {}}),
    "portrait": ("bokeh", {"id": "bokeh_0", "effect": "bokeh", "params": {"f_number": 2.0, "aperture": "circle"}}),
    "night_street": ("star", {"id": "star_0", "effect": "star",
                              "params": {"blades": 6, "f_number": 22.0, "rotation_deg": 0.0}}),
}
#: night streets at a larger size: their lamps must span a few pixels to pass the highlight shape filter
FAMILY_SCALE = {"night_street": 1.6}
#: the refinement each effect command uses by default without a matte
REFINE = {"fog": "segment-median", "bokeh": "joint-bilateral", "star": "joint-bilateral"}
#: the largest star's edge as a share of the longer side (`stereofx star`'s default without --strength)
STAR_FRACTION = 0.08


def _scene(out: Path, family: str, seed: int, width: int, height: int, spp: int):
    from synth.dataset import generate_scene, is_complete, scene_name

    folder = out / f"{width}x{height}" / scene_name(family, seed)
    if not is_complete(folder):
        generate_scene(folder, family=family, seed=seed, width=width, height=height, spp=spp,
                       references=[PLAN[family][1]], right_view=True)
    return folder


def _params(effect: str, ref: dict, camera, shape, alpha) -> dict:
    p = ref["params"]
    if effect == "fog":
        return {"density_per_m": p["density_per_m"], "air": tuple(p["air"]), "omega": p["omega"],
                "distance": p["distance"], "camera": camera}
    if effect == "bokeh":
        # focused as the thesis does, on the main object's matte (the scene's alpha0, made for the left image)
        return {"f_number": p["f_number"], "alpha": alpha, "aperture": p["aperture"],
                "focal_length_mm": p["focal_length_mm"], "sensor_width_mm": p["sensor_width_mm"], "camera": camera}
    rot = float(p.get("rotation_deg", 0.0))
    # `stereofx star`'s default: C_intensity chosen so that the largest star is 8 % of the longer side
    # (per view when each view is rendered on its own, as running the command on it would)
    return {"texture": f"blades:{int(p['blades'])}:{rot:g}" if rot else f"blades:{int(p['blades'])}",
            "tone": "none", "largest_star_px": STAR_FRACTION * max(shape[:2])}


def _centroids(image):
    import cv2

    clipped = (image >= 1.0).all(axis=-1).astype(np.uint8)
    n, labels, stats, cents = cv2.connectedComponentsWithStats(clipped, connectivity=4)
    return cents[1:], stats[1:, 4]


def _lamps(sc) -> list:
    """Visible lamps of ``lights.json`` in both views: the centroid of the clipped region each image
    shows within 2 px of the lamp's projected centre (left from ``lights.json``, right by its
    disparity) — where each camera recorded it, the same for every mode; lamps without one skipped."""
    out = []
    found = [_centroids(sc.left), _centroids(sc.right)]
    for lamp in sc.lights or []:
        if not (lamp.get("visible") and lamp.get("depth_m", 0) > 0):
            continue
        x, y = lamp["centroid_px"]
        d = float(sc.camera.disparity(np.float32(lamp["depth_m"])))
        pos = []
        for (cents, _), px in zip(found, (x, x - d)):
            if not len(cents):
                break
            k = int(np.argmin(np.hypot(cents[:, 0] - px, cents[:, 1] - y)))
            if np.hypot(cents[k, 0] - px, cents[k, 1] - y) > 2.0:
                break
            pos.append((float(cents[k, 0]), float(cents[k, 1])))
        if len(pos) == 2:
            out.append(tuple(pos))
    return out


def evaluate(folder: Path) -> list[dict]:
    from evaluation.consistency import consistency, consistent_right, round_trip, star_consistency
    from evaluation.effects import gt_disparity
    from evaluation.image_metrics import psnr
    from reference import io, views
    from reference.pipeline import depth_from_pair
    from reference.refine import refine
    from reference.views import warp_to_left

    sc = io.read_scene(folder)
    effect, spec = PLAN[sc.meta["family"]]
    ref = next(r for r in sc.meta["references"] if r["id"] == spec["id"])
    ref_l = io.read_exr(folder / ref["file"])
    ref_r = io.read_exr(folder / ref["right"]["file"])
    method = REFINE[effect]
    t0 = time.perf_counter()
    res = depth_from_pair(sc.left, sc.right, camera=sc.camera, max_disparity=sc.max_disparity(), refine=method)
    raw_r = views.match_right(sc.left, sc.right, max_disparity=sc.max_disparity())
    dense_r = refine(raw_r, sc.right, method=method)
    t_depth = time.perf_counter() - t0
    gt = gt_disparity(sc)
    # the left image seen from the right camera (ground-truth right disparity, pixels the left camera
    # sees): both modes' operators are also applied to (left, this), so their consistency is the effects'
    vis_r = io.read_mask(folder / "mask1nocc.png") if (folder / "mask1nocc.png").exists() else None
    same_r = consistent_right(sc.left, sc.right, sc.disparity_right, visible=vis_r)
    fn = {"fog": views.fog_views, "bokeh": views.bokeh_views, "star": views.star_views}[effect]
    alpha = None if sc.alpha is None else sc.alpha.astype(np.float32) / float(np.iinfo(sc.alpha.dtype).max)
    kw = _params(effect, ref, sc.camera, sc.left.shape, alpha)
    variants = [(effect, kw)]
    if effect == "fog":
        # the thesis' density brush (4.11): full fog, one depth-aware eraser stroke across the middle of the
        # frame clears it from the surface under the stroke's start (placed by a fixed rule, not per scene),
        # painted on the left view; the mask goes to both views as a mask file would (--mask)
        from reference.fog import paint_mask

        h, w = sc.left.shape[:2]
        stroke = {"points": [[0.3 * w, 0.6 * h], [0.7 * w, 0.6 * h]], "radius_px": 0.08 * min(h, w),
                  "erase": True, "depth_tolerance": 0.1}
        mask = paint_mask(np.ones((h, w), np.float32), sc.camera.depth(np.maximum(res.disparity, 0)), [stroke])
        variants.append(("fog + painted mask", {**kw, "mask": mask}))
        # a rectified pair without calib.txt: relative depth, density per median depth of the view; the
        # recorded density in those units (the left view's median depth), the same option for both views
        z = sc.camera.depth(np.maximum(res.disparity, 0))
        rel = float(kw["density_per_m"]) * float(np.median(z[np.isfinite(z)]))
        variants.append(("fog, no calibration", {**kw, "camera": None, "density_per_m": rel, "distance": "z"}))
    rows = []
    for name, opts in variants:
        for mode, d_right in (("both", raw_r), ("independent", dense_r)):
            t0 = time.perf_counter()
            v = fn(sc.left, sc.right, res.disparity, disparity_right=d_right, mode=mode, **opts)
            secs = time.perf_counter() - t0
            c = consistency(v.left, v.right, gt, mask_nocc=sc.mask_nocc, left_input=sc.left, right_input=sc.right)
            full = c["effect_rmse"]
            if effect == "star":  # stars are compared around each lamp (evaluation.consistency.star_consistency):
                # the light a star adds does not depend on the image under it, so the rendered pair serves
                sc_ = star_consistency(v.left, v.right, sc.left, sc.right, _lamps(sc),
                                       half_px=int(opts["largest_star_px"] // 2))
                eff = full = sc_["rmse"]
            else:  # the same decisions (made on the real pair) applied to one scene content in both views
                v2 = fn(sc.left, sc.right, res.disparity, disparity_right=d_right, mode=mode,
                        apply_to=(sc.left, same_r), **opts)
                # the left result through the same two resamplings as the right input made from it
                # (evaluation.consistency.round_trip): the inputs then agree exactly on the compared pixels
                rt = round_trip(v2.left, gt, sc.disparity_right, fill_right=v2.right, visible=vis_r)
                eff = consistency(rt, v2.right, gt, mask_nocc=sc.mask_nocc, left_input=warp_to_left(same_r, gt),
                                  right_input=same_r)["effect_rmse"]
            pl, pr = psnr(ref_l, v.left), psnr(ref_r, v.right)
            in_l, in_r = psnr(ref_l, sc.left), psnr(ref_r, sc.right)
            rows.append({"scene": sc.name, "effect": name, "mode": mode, "psnr_left": pl, "psnr_right": pr,
                         "gap_db": abs(pl - pr), "gap_inputs_db": abs(in_l - in_r),
                         # what the effect adds to the scenes' own left/right difference
                         "gap_effect_db": abs((pl - pr) - (in_l - in_r)),
                         "effect_rmse": eff, "effect_rmse_full": full, "rmse": c["rmse"],
                         "input_rmse": c["input_rmse"], "render_s": secs, "depth_s": t_depth,
                         "floor_left": ref.get("noise_floor_db"), "floor_right": ref["right"].get("noise_floor_db")})
    return rows


def _table(rows: list[dict]) -> list[str]:
    lines = ["| scene | effect | mode | PSNR left (dB) | PSNR right (dB) | gap (dB) | gap of the inputs (dB) | "
             "gap of the effect (dB) | consistency: effect RMSE | effect RMSE, full results | results RMSE | "
             "inputs RMSE |",
             "| --- | --- | --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |"]
    for r in rows:
        lines.append(f"| {r['scene']} | {r['effect']} | {r['mode']} | {r['psnr_left']:.2f} | {r['psnr_right']:.2f} | "
                     f"{r['gap_db']:.2f} | {r['gap_inputs_db']:.2f} | {r['gap_effect_db']:.2f} | "
                     f"{r['effect_rmse']:.2f} | {r['effect_rmse_full']:.2f} | {r['rmse']:.2f} | {r['input_rmse']:.2f} |")
    return lines


def _summary(rows: list[dict]) -> list[str]:
    lines = ["| effect | scenes | max per-view gap, both (dB) | max gap of the effect, both (dB) | "
             "mean PSNR left / right, both (dB) | effect RMSE both / independent (mean) | ratio | "
             "full results: effect RMSE both / independent, ratio | gap of the effect ≤ 1 dB | ratio ≤ 0.5 |",
             "| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | --- | --- |"]
    # per-view gap: max over scenes; ratio: of the mean effect RMSEs over the scenes
    for effect in ("fog", "fog + painted mask", "fog, no calibration", "bokeh", "star"):
        b = [r for r in rows if r["effect"] == effect and r["mode"] == "both"]
        i = [r for r in rows if r["effect"] == effect and r["mode"] == "independent"]
        if not b:
            continue
        gap = max(r["gap_db"] for r in b)
        gap_e = max(r["gap_effect_db"] for r in b)
        eb, ei = np.mean([r["effect_rmse"] for r in b]), np.mean([r["effect_rmse"] for r in i])
        ratio = eb / ei if ei > 0 else float("nan")
        fb, fi = np.mean([r["effect_rmse_full"] for r in b]), np.mean([r["effect_rmse_full"] for r in i])
        lines.append(f"| {effect} | {len(b)} | {gap:.2f} | {gap_e:.2f} | {np.mean([r['psnr_left'] for r in b]):.2f} / "
                     f"{np.mean([r['psnr_right'] for r in b]):.2f} | {eb:.2f} / {ei:.2f} | {ratio:.2f} | "
                     f"{fb:.2f} / {fi:.2f}, {fb / fi if fi > 0 else float('nan'):.2f} | "
                     f"{'yes' if gap_e <= 1.0 else 'no'} | {'yes' if ratio <= 0.5 else 'no'} |")
    return lines


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=2, help="scenes per family (seeds 0, 1, …)")
    ap.add_argument("--size", default="200x150", help="WxH")
    ap.add_argument("--spp", type=int, default=128)
    ap.add_argument("--out", default="out/views", help="scene folder (reused when complete)")
    ap.add_argument("--results", default=str(ROOT / "benchmarks" / "results" / "views.md"))
    args = ap.parse_args(argv)
    os.environ.setdefault("STEREOFX_QUIET", "1")
    w, h = (int(v) for v in args.size.lower().split("x"))
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    t_all = time.perf_counter()
    rows = []
    t_synth = 0.0
    for family in PLAN:
        for seed in range(args.seeds):
            t0 = time.perf_counter()
            scale = FAMILY_SCALE.get(family, 1.0)
            folder = _scene(out, family, seed, int(round(w * scale)), int(round(h * scale)), args.spp)
            t_synth += time.perf_counter() - t0
            rows += evaluate(folder)
            print(f"{folder.name}: done", flush=True)
    total = time.perf_counter() - t_all
    load = os.getloadavg()
    now = _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    cmd = "python benchmarks/views.py " + " ".join(argv if argv is not None else sys.argv[1:])
    text = ["# Both views: per-view error and stereo consistency (issue 22)", "",
            f"Command: `{cmd.strip()}` — {now}, {platform.node()} ({os.cpu_count()} cores, {platform.machine()}), "
            f"load average {load[0]:.1f} / {load[1]:.1f} / {load[2]:.1f} (1/5/15 min). "
            f"{args.seeds} scene(s) per family at {w}×{h} (night streets ×{FAMILY_SCALE['night_street']:g}), "
            f"{args.spp} spp (references as the mean of two "
            f"half-spp renders per view); total {total:.0f} s, of which rendering {t_synth:.0f} s.", "",
            "Depth estimated from the pair (census SGM + the command's default refinement: fog segment-median, "
            "bokeh and star joint-bilateral). **both** = `reference.views` (`--views both`): right depth from the "
            "left one (forward warp, left-right check, the left decision at distinct window-match and "
            "colour-consistent matched correspondences), masks and matte carried, highlights matched, one focus "
            "and one star scale; **independent** = the same options on each view on its own (right view matched "
            "from the mirrored pair and refined, its own fog colour blur, the left-made mask/matte at the same "
            "pixels, its own highlights and star scale). Effects: fog with the reference's density and airlight; "
            "the same with a mask painted on the left view (full fog, one depth-aware eraser stroke across the "
            "frame at 60 % height) and without a calibration (relative depth); bokeh with the reference's "
            "f-number and aperture, focused on the scene's matte of the left image (the thesis' default); thesis "
            "stars with the reference's blade count, `stereofx star`'s default scale (largest star 8 % of the "
            "longer side). PSNR: each view against its own camera's physical reference (display space); *gap of "
            "the inputs*: the same for the unprocessed images (the scenes' own left/right difference); *gap of "
            "the effect*: |(PSNR left − PSNR right) − (the same for the inputs)|, what the effect adds to it. "
            "Consistency (`evaluation.consistency`), RMSE in 8-bit display levels after a 1.5 px Gaussian, on "
            "the left pixels both cameras see (mask0nocc, not covered in the right view by the z-buffered "
            "ground-truth warp, more than 1 px from a disparity jump in either view): **effect RMSE** — each "
            "mode's decisions (depth, masks, focus, highlights: all made on the real pair) applied to one scene "
            "content, the left image and `consistent_right` (the left image seen from the right camera through "
            "the ground-truth right disparity, the right render where the left camera is blind); the left "
            "result taken through the same two resamplings (`round_trip`), the right result warped into the "
            "left view by the ground-truth disparity, and what the effect changed (result − input) compared; "
            "the inputs then agree exactly and the number is the effects' disagreement alone. For stars it is "
            "`star_consistency` on the rendered pair (the added light in a window around each visible lamp of "
            "`lights.json`, linear × 255, 1 px Gaussian: a star's light does not depend on the image under "
            "it). *full results* — the same effect RMSE on the pair as rendered (result − input of each "
            "128-spp render; carries the renders' own difference through `(1 − τ)` and the blur); *results "
            "RMSE* compares the rendered results, *inputs RMSE* the two input images.", "",
            "## Summary", ""] + _summary(rows) + ["", "## Per scene", ""] + _table(rows) + [""]
    Path(args.results).write_text("\n".join(text))
    print("\n".join(_summary(rows)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
