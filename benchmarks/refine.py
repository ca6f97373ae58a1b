"""Refinement strategies: accuracy on real and synthetic scenes, and speed against peers.

Run: ``.venv/bin/python benchmarks/refine.py [--synth N] [--quick]`` — prints and writes
``benchmarks/results/refine.md``.

Accuracy: every registered method refines the same raw disparity (the project's default
matcher, SGM with census, left–right checked: NaN where invalid) of the Motorcycle pair
(Middlebury 2014, quarter size, bundled) and of synthetic scenes (``synth``, rendered on
first use into ``cache/refine-synth``). Scores (``evaluation.disparity_metrics``) over
all known pixels, non-occluded pixels and pixels near depth discontinuities, plus a band
around the main object's silhouette (the region the bokeh refinement is designed for).

Speed: the issue's three goals (segment-median at 2400×1600, matting-layered incl.
matting at 1200×800, joint bilateral with the thesis' window at 1200×800) and each
baseline next to its OpenCV ``ximgproc`` equivalent (and pymatting for the matting),
all measured in this run on this machine.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from datetime import datetime, timezone
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
os.environ.setdefault("STEREOFX_QUIET", "1")


def machine() -> str:
    """The machine, described as every benchmark describes it (:mod:`evaluation.machine`)."""
    from evaluation.machine import machine_text

    return machine_text() + " (at the start)"


LAST_CPU = [0.0]


def timed(fn, *args, repeat: int = 1, **kw):
    """Best wall time of ``repeat`` calls; the CPU time (all threads) of that call goes to LAST_CPU."""
    best, out = np.inf, None
    for _ in range(repeat):
        t, c = time.perf_counter(), time.process_time()
        out = fn(*args, **kw)
        wall, cpu = time.perf_counter() - t, time.process_time() - c
        if wall < best:
            best, LAST_CPU[0] = wall, cpu
    return out, best


# ----------------------------------------------------------------------------- inputs
def occlusion_from_left_gt(gt):
    """Left pixels hidden in the right view, by forward-warping the left ground truth (z-buffer per row)."""
    m, n = gt.shape
    occ = np.zeros(gt.shape, bool)
    for y in range(m):
        row = gt[y]
        xs = np.flatnonzero(np.isfinite(row))
        if xs.size == 0:
            continue
        xr = np.rint(xs - row[xs]).astype(int)
        best = np.full(n, -np.inf)
        inside = (xr >= 0) & (xr < n)
        np.maximum.at(best, xr[inside], row[xs[inside]])
        seen = np.zeros(xs.size, bool)
        seen[inside] = row[xs[inside]] >= best[xr[inside]] - 1.0
        occ[y, xs[~seen]] = True
    return occ


def simulated_scribbles(gt, width):
    """User-style strokes for the main (nearest) object: Otsu split of the known ground truth,
    both sides eroded by 2 % of the width (a stand-in for a user, not part of any method)."""
    import cv2
    from skimage.filters import threshold_otsu

    ok = np.isfinite(gt)
    t = threshold_otsu(gt[ok])
    near = (ok & (gt > t)).astype(np.uint8)
    far = (ok & (gt <= t)).astype(np.uint8)
    r = max(2, int(0.02 * width))
    k = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1))
    s = np.full(gt.shape, 128, np.uint8)
    s[cv2.erode(near, k) > 0] = 255
    s[cv2.erode(far, k) > 0] = 0
    return s


def raw_disparity(left, right, max_disparity):
    from reference.stereo import match

    dl = match(left, right, max_disparity=max_disparity)
    dr = match(right[:, ::-1].copy(), left[:, ::-1].copy(), max_disparity=max_disparity)[:, ::-1].copy()
    return dl, dr


def cases(n_synth: int):
    from reference.data import motorcycle

    s = motorcycle()
    dl, dr = raw_disparity(s.left, s.right, s.max_disparity())
    occ = occlusion_from_left_gt(s.disparity)
    nocc = np.where(np.isfinite(s.disparity), np.where(occ, 128, 255), 0).astype(np.uint8)
    yield dict(name="Motorcycle (741×500)", left=s.left, gt=s.disparity, raw=dl, raw_right=dr, nocc=nocc,
               scribbles=simulated_scribbles(s.disparity, s.left.shape[1]), alpha=None,
               note="occlusion from forward-warped left GT; scribbles simulated from the GT (Otsu, eroded)")
    if n_synth <= 0:
        return
    from synth.dataset import generate_scene
    from reference.io import read_scene

    fams = ["planes", "landscape", "portrait", "night_street"]
    base = ROOT / "cache" / "refine-synth"
    for i in range(n_synth):
        fam = fams[i % len(fams)]
        folder = base / f"{fam}-{i // len(fams)}"
        if not (folder / "disp0GT.pfm").exists():
            generate_scene(folder, family=fam, seed=i // len(fams), width=320, height=240, spp=16, references=[])
        sc = read_scene(folder)
        dl, dr = raw_disparity(sc.left, sc.right, sc.max_disparity())
        yield dict(name=f"synth {fam} #{i // len(fams)} (320×240)", left=sc.left, gt=sc.disparity, raw=dl, raw_right=dr,
                   nocc=sc.mask_nocc, scribbles=sc.scribbles, alpha=sc.alpha, note="synthetic: exact GT, matte, scribbles")


def object_band(alpha_or_scribbles_matte, width):
    """Pixels within ``width`` px of the main object's silhouette (α = 0.5 contour)."""
    from scipy import ndimage

    inside = alpha_or_scribbles_matte > 0.5
    if not inside.any() or inside.all():
        return np.zeros(inside.shape, bool)
    d_in = ndimage.distance_transform_edt(inside)
    d_out = ndimage.distance_transform_edt(~inside)
    return np.where(inside, d_in, d_out) <= width


# ----------------------------------------------------------------------------- accuracy
def accuracy(n_synth):
    from evaluation.disparity_metrics import disparity_metrics, region_masks
    from reference.refine import REFINERS, refine
    from reference.refine.matting import closed_form_matte
    from reference.validation import as_mask

    rows, notes = [], []
    for case in cases(n_synth):
        gt = case["gt"]
        regions = region_masks(gt, mask_nocc=case["nocc"])
        if case["alpha"] is not None:
            a = as_mask(case["alpha"], "alpha")
        else:
            a = closed_form_matte(case["left"], case["scribbles"])
        regions["object band"] = object_band(a, max(3, int(0.02 * gt.shape[1]))) & np.isfinite(gt)
        notes.append(f"- {case['name']}: {case['note']}; raw SGM invalid {np.isnan(case['raw']).mean():.1%}")
        opts = dict(scribbles=case["scribbles"], disparity_right=case["raw_right"])
        # the raw matcher output itself (invalid pixels counted by total bad)
        entries = [("raw SGM (with holes)", case["raw"], 0.0)]
        for name in sorted(REFINERS):
            out, t = timed(refine, case["raw"], case["left"], method=name, **opts)
            entries.append((name, out, t))
        if case["alpha"] is not None:  # the bokeh refinement with a perfect matte: its ceiling
            out, t = timed(refine, case["raw"], case["left"], method="matting-layered", alpha=a)
            entries.append(("matting-layered, ground-truth matte", out, t))
        for name, out, t in entries:
            row = {"scene": case["name"], "method": name, "time_s": t}
            for rname, mask in regions.items():
                m = disparity_metrics(out, gt, mask=mask, d1=False)
                for k in (1, 2, 4):
                    row[f"{rname} bad-{k}"] = m[f"total_bad-{k:g}"] if f"total_bad-{k:g}" in m else m[f"total_bad-{k}"]
                row[f"{rname} avgerr"] = m["avgerr"]
            rows.append(row)
    return rows, notes


def accuracy_tables(rows):
    out = []
    regions = ["all", "nonocc", "disc", "object band"]
    for scene in dict.fromkeys(r["scene"] for r in rows):
        out.append(f"\n### {scene}\n")
        out.append("bad-k = % of evaluated pixels with |d − g| > k px (invalid counted as bad); avgerr in px over valid pixels.\n")
        head = "| method | " + " | ".join(f"{r} bad-1 | {r} bad-2 | {r} bad-4 | {r} avgerr" for r in regions) + " | time s |"
        out.append(head)
        out.append("| --- " + "| ---: " * (4 * len(regions) + 1) + "|")
        for r in rows:
            if r["scene"] != scene:
                continue
            cells = []
            for reg in regions:
                cells += [f"{100 * r[f'{reg} bad-{k}']:.2f}" for k in (1, 2, 4)] + [f"{r[f'{reg} avgerr']:.2f}"]
            out.append(f"| {r['method']} | " + " | ".join(cells) + f" | {r['time_s']:.2f} |")
    return out


def findings(rows):
    """The thesis' claims, read off the table (not forced)."""
    lines = []
    for scene in dict.fromkeys(r["scene"] for r in rows):
        by = {r["method"]: r for r in rows if r["scene"] == scene}
        sm, g, jb, ml = by["segment-median"], by["gaussian"], by["joint-bilateral"], by["matting-layered"]
        c1 = sm["disc bad-2"] < g["disc bad-2"] and sm["disc bad-2"] < jb["disc bad-2"]
        c2 = ml["object band bad-2"] < jb["object band bad-2"]
        lines.append(f"- {scene}: segment-median beats Gaussian and joint bilateral at edges (disc bad-2 "
                     f"{100 * sm['disc bad-2']:.1f} vs {100 * g['disc bad-2']:.1f} / {100 * jb['disc bad-2']:.1f} %): "
                     f"**{'holds' if c1 else 'does not hold'}**; matting-layered beats joint bilateral around the "
                     f"main object (object-band bad-2 {100 * ml['object band bad-2']:.1f} vs "
                     f"{100 * jb['object band bad-2']:.1f} %): **{'holds' if c2 else 'does not hold'}**.")
        best = min((r for r in by.values() if r["method"] != "raw SGM (with holes)"), key=lambda r: r["disc bad-2"])
        lines.append(f"  Best at edges (disc bad-2): {best['method']} ({100 * best['disc bad-2']:.1f} %).")
    return lines


# ----------------------------------------------------------------------------- speed
def scaled_case(width, height):
    import cv2
    from reference.data import motorcycle

    s = motorcycle()
    img = cv2.resize(s.left, (width, height), interpolation=cv2.INTER_CUBIC).clip(0, None)
    f = width / s.left.shape[1]
    d = cv2.resize(np.nan_to_num(s.disparity, nan=-1.0), (width, height), interpolation=cv2.INTER_NEAREST)
    d = np.where(d < 0, np.nan, d * f).astype(np.float32)
    # holes as a matcher leaves them: the GT's unknown pixels plus a left band of width d̄
    d[:, : int(np.nanmean(d))] = np.nan
    return img, d, simulated_scribbles(d, width)


def speed(quick):
    import cv2
    from reference.refine import refine
    from reference.refine._common import guide_of
    from reference.refine.joint_bilateral import joint_bilateral_filter, thesis_parameters
    from reference.refine.matting import closed_form_matte
    from reference.refine.scanline import scanline_fill

    xi = cv2.ximgproc
    rows, acc = [], []

    # warm-up (numba caches)
    tiny_img, tiny_d, tiny_s = scaled_case(120, 80)
    for m in ("segment-median", "joint-bilateral", "matting-layered", "weighted-median", "bilateral-solver"):
        refine(tiny_d, tiny_img, method=m, scribbles=tiny_s)

    # 1. segment-median at 2400×1600
    img, d, _ = scaled_case(2400, 1600)
    _, t = timed(refine, d, img, method="segment-median", repeat=2)
    c_sm = LAST_CPU[0]
    filled = scanline_fill(d)
    u8 = (guide_of(img) * 255).astype(np.uint8)
    _, t_wmf = timed(xi.weightedMedianFilter, u8, filled, 5, 25.5)
    _, t_med = timed(cv2.medianBlur, filled, 5)
    rows.append(("segment-median (k = 5, 11×11), incl. segmentation", "2400×1600", t, c_sm, "≤ 3",
                 f"cv2.ximgproc.weightedMedianFilter r=5: {t_wmf:.2f} s; cv2.medianBlur 5×5 (largest float size): {t_med:.2f} s"))

    # 2. matting-layered at 1200×800 (matting included)
    img, d, scr = scaled_case(1200, 800)
    info = {}
    _, t_ml = timed(refine, d, img, method="matting-layered", scribbles=scr)
    c_ml = LAST_CPU[0]
    a, t_m = timed(closed_form_matte, img, scr, info=info)
    peer = "pymatting skipped (--quick)"
    if not quick:
        import cv2 as _cv
        import pymatting

        # pymatting at 600×400 (its ichol-PCG needs minutes at 1200×800 here), ours at the same size
        si = _cv.resize(img, (600, 400), interpolation=_cv.INTER_AREA)
        ss = _cv.resize(scr, (600, 400), interpolation=_cv.INTER_NEAREST)
        a6, t_o6 = timed(closed_form_matte, si, ss)
        tri = np.where(ss == 255, 1.0, np.where(ss == 0, 0.0, 0.5))
        ap, t_p = timed(pymatting.estimate_alpha_cf, guide_of(si).astype(np.float64), tri)
        peer = (f"at 600×400: ours {t_o6:.1f} s vs pymatting.estimate_alpha_cf (ichol-PCG) {t_p:.1f} s, "
                f"mean |α_ours − α_pymatting| = {np.abs(a6 - ap).mean():.4f}")
    rows.append(("matting-layered (closed-form matte + 2 layers × 3 JBF passes)", "1200×800", t_ml, c_ml, "≤ 10",
                 f"of which matting alone {t_m:.2f} s (CG iterations per level {info['iterations']}); {peer}"))

    # 3. joint bilateral, thesis window m = Ncols/30 = 40 (81×81) at 1200×800
    g = guide_of(img)
    p = thesis_parameters(d.shape, g)
    _, t_j = timed(refine, d, img, method="joint-bilateral", repeat=2)
    c_j = LAST_CPU[0]
    _, t_j1 = timed(joint_bilateral_filter, d, g, radius=p["radius"], sigma_spatial=p["sigma_spatial"],
                    sigma_color=p["sigma_color"], repeat=2)
    peer = "skipped (--quick)"
    if not quick:
        _, t_cv = timed(xi.jointBilateralFilter, g, scanline_fill(d), 2 * p["radius"] + 1,
                        p["sigma_color"], p["sigma_spatial"])
        peer = f"cv2.ximgproc.jointBilateralFilter d=81 (exact, on the hole-filled map): {t_cv:.2f} s"
    rows.append((f"joint-bilateral, m = {p['radius']} (81×81), stride {max(1, round(p['radius'] / 10))}", "1200×800",
                 t_j, c_j, "≤ 2", f"one filter pass {t_j1:.2f} s; {peer}"))
    # its approximation error against the exact filter, on a 300×200 crop with the same parameters
    cd, cg = d[300:500, 450:750], g[300:500, 450:750]
    ex, t_ex = timed(joint_bilateral_filter, cd, cg, radius=p["radius"], sigma_spatial=p["sigma_spatial"],
                     sigma_color=p["sigma_color"], stride=1)
    ap_, t_ap = timed(joint_bilateral_filter, cd, cg, radius=p["radius"], sigma_spatial=p["sigma_spatial"],
                      sigma_color=p["sigma_color"])
    ok = np.isfinite(ex) & np.isfinite(ap_)
    e = np.abs(ex - ap_)[ok]
    acc.append(f"- Joint bilateral sub-sampled window (stride 4, 21×21 taps) vs exact (81×81 taps) on a 300×200 crop of "
               f"the 1200×800 case: mean |Δd| = {e.mean():.3f} px, 99th percentile {np.quantile(e, 0.99):.3f} px, "
               f"max {e.max():.3f} px (disparities up to {np.nanmax(cd):.0f} px); exact {t_ex:.2f} s vs "
               f"sub-sampled {t_ap:.3f} s on the crop ({t_ex / max(t_ap, 1e-9):.0f}× faster).")

    # 4. matting accuracy vs the exact sparse solve (small image)
    from reference.refine.matting import _direct

    si, sd, ss = scaled_case(300, 200)
    exact = np.clip(_direct(guide_of(si).astype(np.float64), ss == 255, ss == 0, 1, 1e-7), 0, 1)
    inf2 = {}
    fast, t_f = timed(closed_form_matte, si, ss, info=inf2)
    acc.append(f"- Closed-form matte, coarse-to-fine CG (defaults) vs the exact sparse solve at 300×200: mean |Δα| = "
               f"{np.abs(fast - exact).mean():.4f}, 99th percentile {np.quantile(np.abs(fast - exact), 0.99):.4f}, "
               f"max {np.abs(fast - exact).max():.3f} (CG iterations per level {inf2['iterations']}, {t_f:.2f} s).")

    # 5. baselines vs OpenCV at 1200×800
    filled = scanline_fill(d)
    _, t = timed(refine, d, img, method="guided")
    c = LAST_CPU[0]
    _, t_cv = timed(xi.guidedFilter, g, filled, max(2, round(1200 / 60)), 1e-3)
    rows.append(("guided (r = 20, ε = 1e-3)", "1200×800", t, c, "—", f"cv2.ximgproc.guidedFilter: {t_cv:.2f} s"))
    _, t = timed(refine, d, img, method="weighted-median")
    c = LAST_CPU[0]
    _, t_cv = timed(xi.weightedMedianFilter, (g * 255).astype(np.uint8), filled, 12, 25.5)
    rows.append(("weighted-median (r = 12, exact weighted quickselect)", "1200×800", t, c, "—",
                 f"cv2.ximgproc.weightedMedianFilter r=12 (on the hole-filled map): {t_cv:.2f} s"))
    _, t = timed(refine, d, img, method="wls")
    c = LAST_CPU[0]
    u8 = (g * 255).astype(np.uint8)
    wls = xi.createDisparityWLSFilterGeneric(False)
    d16 = np.nan_to_num(d * 16, nan=0).astype(np.int16)
    _, t_cv = timed(wls.filter, d16, u8)
    _, t_fgs = timed(xi.fastGlobalSmootherFilter, u8, filled, 8000.0, 1.5)
    rows.append(("wls (Farbman energy, exact sparse LU)", "1200×800", t, c, "—",
                 f"cv2.ximgproc DisparityWLSFilter (FGS): {t_cv:.2f} s; fastGlobalSmootherFilter: {t_fgs:.2f} s"))
    _, t = timed(refine, d, img, method="bilateral-solver")
    c = LAST_CPU[0]
    rows.append(("bilateral-solver (own, Barron & Poole 2016)", "1200×800", t, c, "—",
                 "no OpenCV peer: the pip build lacks createFastBilateralSolverFilter"))
    _, t = timed(refine, d, img, method="gaussian")
    c = LAST_CPU[0]
    _, t_cv = timed(cv2.GaussianBlur, filled, (0, 0), 12.0)
    rows.append(("gaussian (normalised, σ = 12)", "1200×800", t, c, "—", f"cv2.GaussianBlur σ=12 (not normalised): {t_cv:.3f} s"))
    _, t = timed(refine, d, img, method="scanline")
    c = LAST_CPU[0]
    rows.append(("scanline", "1200×800", t, c, "—", "—"))
    return rows, acc


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--synth", type=int, default=4, metavar="N", help="synthetic scenes to include (0: none)")
    ap.add_argument("--quick", action="store_true", help="skip the slow peers (pymatting, exact OpenCV JBF)")
    ap.add_argument("--out", default=str(ROOT / "benchmarks" / "results" / "refine.md"))
    args = ap.parse_args(argv)
    head = machine()
    t0 = time.perf_counter()
    srows, sacc = speed(args.quick)
    arows, notes = accuracy(args.synth)
    total = time.perf_counter() - t0
    cmd = "`.venv/bin/python benchmarks/refine.py" + (f" --synth {args.synth}" if args.synth != 4 else "") + \
          (" --quick" if args.quick else "") + "`"
    lines = ["# refine benchmark", "",
             f"- date: {datetime.now(timezone.utc):%Y-%m-%d %H:%M} UTC",
             f"- machine: {head}",
             f"- command: {cmd} ({total:.0f} s in all)",
             "- times are wall-clock seconds of one warm call (best of 2 where marked in the code); other jobs shared "
             "the machine, so treat ratios measured in this run as the result, absolute seconds as upper bounds.",
             "", "## Speed (issue goals) and OpenCV / pymatting peers, same run", "",
             "| method | size | ours wall s | ours CPU s (all threads) | goal s | peers (same run, wall) |",
             "| --- | --- | ---: | ---: | ---: | --- |"]
    for name, size, t, cpu, goal, peer in srows:
        lines.append(f"| {name} | {size} | {t:.2f} | {cpu:.2f} | {goal} | {peer} |")
    lines += ["", "## Accuracy of the approximations", ""] + sacc
    lines += ["", "## Every method on the same raw disparity", "", *notes]
    lines += accuracy_tables(arows)
    lines += ["", "## The thesis' claims (findings, not forced)", ""] + findings(arows)
    text = "\n".join(lines) + "\n"
    print(text)
    Path(args.out).write_text(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
