"""Edge-band error of fog and bokeh, before / after the edge handling of issue 17.

    .venv/bin/python benchmarks/edge_band.py --scenes out/realism_photo/scenes --out benchmarks/results/edge_band.md

* synthetic scenes (folders written by synth, with gt/fog_k and gt/bokeh_k references): each
  effect from the exact HDR input against the physically rendered reference, on the exact depth
  (model) and on the default matcher's depth from the 8-bit pair (total); the band is 3 px around
  the ground-truth depth discontinuities (evaluation.edge_band);
* Middlebury Motorcycle (741×500, real): no physical reference, so each variant on matched depth
  is scored against the same variant on the ground-truth disparity (how much the effect's edges
  suffer from depth errors), band from the ground truth.

before = ``fog(soft_edges=False)`` / ``bokeh(soft_edges=False)`` (the code before issue 17),
after = the defaults (colour-decided depth / CoC at depth edges); fog also with the
occlusion-aware fog colour (``occlusion_blur=True``, an option). The fog's
thesis parameters are fitted to the reference **with the before model** and reused unchanged for
after (the fit favours before).
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


#: fog variants: (name, occlusion_blur, soft_edges)
FOG_VARIANTS = (("before", False, False), ("after (default: soft edges)", False, True),
                ("soft edges + occlusion-aware blur (option)", True, True))


def fit_fog(clear, depth, camera, reference, params, scene, max_iter=200):
    """ρ, ω, σ, air of the thesis fog (plain blur) minimising the display MSE to the reference."""
    from scipy.optimize import minimize

    from evaluation.realism.fog import _thesis_kwargs
    from reference.color import linear_to_srgb
    from reference.fog import FogRenderer

    kw = _thesis_kwargs(params, scene)
    r = FogRenderer(clear, depth, camera=camera, distance="ray", occlusion_blur=False, soft_edges=False)
    target = linear_to_srgb(np.clip(reference, 0, 1))
    air0 = np.asarray(params.get("air", (0.8, 0.8, 0.8)), np.float64)

    def unpack(x):
        return dict(density_per_m=math.exp(x[0]), omega=math.exp(x[1]), sigma_px=min(max(math.exp(x[2]), 0.5), 200.0),
                    air=tuple(np.maximum(x[3:6], 0.0)), **kw)

    def loss(x):
        return float(np.mean((linear_to_srgb(np.clip(r.render(**unpack(x)), 0, 1)) - target) ** 2))

    x0 = np.array([math.log(float(params["density_per_m"])), math.log(0.3), math.log(max(2.0, 0.02 * max(clear.shape))),
                   *air0])
    res = minimize(loss, x0, method="Nelder-Mead", options={"maxiter": max_iter, "xatol": 1e-3, "fatol": 1e-7})
    return unpack(res.x if res.fun <= loss(x0) else x0)


def synthetic_rows(folder: Path) -> list[dict]:
    import json

    from evaluation.edge_band import band_scores, edge_band
    from evaluation.realism import RealismContext, psnr_8bit
    from evaluation.realism.bokeh import lens_kwargs
    from reference.bokeh import bokeh
    from reference.fog import fog
    from reference.io import read_scene

    meta = json.loads((folder / "meta.json").read_text())
    ctx = RealismContext(folder=folder, meta=meta, family=meta["family"])
    ctx.scene = scene = read_scene(folder)
    hdr, z = ctx.clear_hdr(), ctx.gt_depth()
    band = edge_band(z)
    depths = {"model (exact depth)": z, "total (matched depth)": ctx.estimated_depth(dense=True)}
    rows = []

    def add(effect, ref, split, variant, R, out):
        sc = band_scores(R, out, band)
        rows.append({"source": folder.name, "family": meta["family"], "effect": effect, "reference": ref,
                     "split": split, "variant": variant, "band_psnr_db": sc["band_psnr_db"],
                     "band_mae8": sc["band_mae8"], "overall_psnr_db": psnr_8bit(R, out),
                     "band_share": sc["band_share"]})

    for ref in ctx.references("fog")[:1]:
        R = ctx.reference(ref["id"])
        p = fit_fog(hdr, z, scene.camera, R, ref["params"], scene)
        for split, d in depths.items():
            for variant, occ, soft in FOG_VARIANTS:
                add("fog", ref["id"], split, variant, R, fog(hdr, d, camera=scene.camera, distance="ray",
                                                             occlusion_blur=occ, soft_edges=soft, **p))
    for ref in ctx.references("bokeh"):
        R = ctx.reference(ref["id"])
        kw = lens_kwargs(ref["params"], scene)
        for split, d in depths.items():
            for variant, soft in (("before", False), ("after", True)):
                add("bokeh", ref["id"], split, variant, R, bokeh(hdr, d, highlights=False, soft_edges=soft, **kw))
    return rows


def motorcycle_rows() -> list[dict]:
    from evaluation.edge_band import band_scores, edge_band
    from evaluation.realism import psnr_8bit
    from reference.bokeh import bokeh
    from reference.data import motorcycle
    from reference.fog import fog
    from reference.pipeline import depth_from_pair

    s = motorcycle()
    cam = s.camera
    d_gt = np.where(np.isfinite(s.disparity), s.disparity, np.nan).astype(np.float32)
    band = edge_band(disparity=d_gt)
    from evaluation.disparity_metrics import interpolate_background

    z_gt = cam.depth(np.maximum(interpolate_background(d_gt), 0.0)).astype(np.float32)
    z_gt = np.where(np.isfinite(z_gt), z_gt, np.inf).astype(np.float32)
    res = depth_from_pair(s.left, s.right, camera=cam)
    z_m = np.asarray(res.depth, np.float32)
    if np.isnan(z_m).any():
        d_m = interpolate_background(cam.disparity(z_m).astype(np.float32))
        z_m = np.where(np.isfinite(cam.depth(np.maximum(d_m, 0.0))), cam.depth(np.maximum(d_m, 0.0)), np.inf)
        z_m = z_m.astype(np.float32)
    rows = []
    img = s.left
    fog_kw = dict(camera=cam, density_per_m=0.3)
    bokeh_kw = dict(f_number=1.4, focus_point=(370, 250), camera=cam, aperture="blades:6", highlights=False)
    for effect, run, variants in (
            ("fog", lambda z, v: fog(img, z, occlusion_blur=v[0], soft_edges=v[1], **fog_kw),
             [(name, (occ, soft)) for name, occ, soft in FOG_VARIANTS]),
            ("bokeh", lambda z, v: bokeh(img, z, soft_edges=v, **bokeh_kw), (("before", False), ("after", True)))):
        for variant, v in variants:
            ref = run(z_gt, v)
            out = run(z_m, v)
            sc = band_scores(ref, out, band)
            rows.append({"source": "Motorcycle (741×500)", "family": "middlebury", "effect": effect,
                         "reference": "same variant on GT disparity", "split": "depth (matched vs GT)",
                         "variant": variant, "band_psnr_db": sc["band_psnr_db"], "band_mae8": sc["band_mae8"],
                         "overall_psnr_db": psnr_8bit(ref, out), "band_share": sc["band_share"]})
    return rows


def _fmt(v):
    if isinstance(v, float):
        return "–" if math.isnan(v) else ("∞" if math.isinf(v) else f"{v:.2f}")
    return str(v)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--scenes", nargs="*", default=[], help="synth scene folders or folders of them")
    ap.add_argument("--families", nargs="*", default=["portrait", "landscape"])
    ap.add_argument("--no-motorcycle", action="store_true")
    ap.add_argument("--out", default="benchmarks/results/edge_band.md")
    a = ap.parse_args(argv)
    import json

    import pandas as pd

    from evaluation.report import machine_text

    t0 = time.time()
    folders = []
    for d in a.scenes:
        d = Path(d)
        cand = [d] if (d / "meta.json").exists() else sorted(p.parent for p in d.glob("*/meta.json"))
        folders += [f for f in cand if json.loads((f / "meta.json").read_text())["family"] in a.families]
    rows = []
    for f in folders:
        rows += synthetic_rows(f)
        print(f"{f.name}: {time.time() - t0:.0f} s", file=sys.stderr)
    if not a.no_motorcycle:
        rows += motorcycle_rows()
    df = pd.DataFrame(rows)
    keys = ["family", "effect", "split", "variant"]
    summ = df.groupby(keys, sort=False)[["band_psnr_db", "band_mae8", "overall_psnr_db", "band_share"]].mean()
    summ["n"] = df.groupby(keys, sort=False).size()
    load = os.getloadavg()
    lines = ["# Edge-band error of fog and bokeh: before / after (issue 17)", "",
             f"Command: `.venv/bin/python benchmarks/edge_band.py {' '.join(argv or sys.argv[1:])}`  ",
             f"Machine: {machine_text()}; load average {load[0]:.1f} / {load[1]:.1f} / {load[2]:.1f}  ",
             f"Date: {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}; {time.time() - t0:.0f} s  ",
             "Band: pixels within 3 px of a ground-truth depth discontinuity (inverse-depth jump > 10 % between "
             "4-neighbours; evaluation/edge_band.py). PSNR and mean absolute error (MAE, 8-bit code values) on the "
             "8-bit sRGB output. before = `soft_edges=False`; after = the defaults (`soft_edges=True`); fog also with `occlusion_blur=True` (option). "
             "Synthetic: against the path-traced reference, effect from the exact HDR input; fog parameters fitted "
             "with the before model and reused for after. Motorcycle: matched depth against the same variant on "
             "the ground-truth disparity (no physical reference exists for a real photo).", "",
             "## Summary (mean over scenes / references)", "",
             "| family | effect | split | variant | band PSNR dB | band MAE | overall PSNR dB | band share | n |",
             "|---|---|---|---|---|---|---|---|---|"]
    for k, r in summ.iterrows():
        lines.append("| " + " | ".join(map(_fmt, k)) + " | " + " | ".join(
            _fmt(float(r[c])) for c in ("band_psnr_db", "band_mae8", "overall_psnr_db", "band_share"))
            + f" | {int(r['n'])} |")
    lines += ["", "## Every row", "", "| " + " | ".join(df.columns) + " |", "|" + "---|" * len(df.columns)]
    for _, r in df.iterrows():
        lines.append("| " + " | ".join(_fmt(v) for v in r.values) + " |")
    Path(a.out).parent.mkdir(parents=True, exist_ok=True)
    Path(a.out).write_text("\n".join(lines) + "\n")
    print("\n".join(lines[:len(summ) + 12]))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
