"""Bokeh speed at 1200×800 with CoC up to 40 px, next to a straightforward 2-D scatter; and the
fast path's distance from the exact occlusion rule. Writes ``benchmarks/results/bokeh.md``.

Run as ``.venv/bin/python benchmarks/bokeh.py`` (``--repeats N``, ``--size WxH``,
``--max-coc PX``, ``--scenes N`` for the tolerance study, ``--no-write``).

Input: the Motorcycle pair (ground-truth disparity, holes filled by the scanline
refinement) resized to 1200×800, its calibration scaled; focus on the engine (image
centre); the f-number is solved so that the largest CoC is ``--max-coc`` px. Peers,
measured in the same run on the same input and the same quantised kernels:

* ``2-D scatter`` — every pixel adds its whole k×k kernel to the output (no occlusion
  rule: what BokehMe-style scatters do), numba, one thread;
* ``2-D scatter + occlusion`` — the same with our depth bins and occlusion rule, i.e.
  our algorithm without the sparse row-derivative trick;
* the thesis' 2–3 minutes at 1200×800 (reported, not measured here).

Each case is timed after a warm-up (numba compilation excluded); best and median of
``--repeats`` runs are shown (a shared machine inflates medians).
"""

from __future__ import annotations

import argparse
import datetime
import math
import os
import shlex
import sys
import time
from pathlib import Path

import numpy as np
from numba import njit

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def machine() -> dict:
    """The machine, described as every benchmark describes it (:mod:`evaluation.machine`)."""
    from evaluation.machine import machine_info

    return machine_info()


def prepare_input(width: int, height: int):
    import cv2

    from reference.camera import StereoCamera
    from reference.data import motorcycle
    from reference.refine import refine

    s = motorcycle()
    disp = refine(s.disparity, s.left, method="scanline")
    depth = s.camera.depth(disp)
    sx, sy = width / s.left.shape[1], height / s.left.shape[0]
    img = cv2.resize(s.left, (width, height), interpolation=cv2.INTER_LINEAR)
    depth = cv2.resize(depth, (width, height), interpolation=cv2.INTER_NEAREST)
    d = cv2.resize(disp, (width, height), interpolation=cv2.INTER_NEAREST) * sx
    c = s.camera
    cam = StereoCamera(focal_px=c.focal_px * sx, baseline_m=c.baseline_m, cx=(c.cx + 0.5) * sx - 0.5,
                       cy=(c.cy + 0.5) * sy - 0.5, width=width, height=height, doffs=c.doffs * sx)
    return (np.ascontiguousarray(img, np.float32), np.ascontiguousarray(depth, np.float32),
            np.ascontiguousarray(d, np.float32), cam)


# ----------------------------------------------------------------------------- peers
@njit(cache=True)
def _scatter2d(h, w, ys, xs, rgb, kidx, kstart, ksize, kflat, pad, bin_starts, occlusion):
    hp, wp = h + 2 * pad, w + 2 * pad
    acc = np.zeros((h, w, 4))
    buf = np.zeros((hp, wp, 4))
    nb = bin_starts.size - 1
    for b in range(nb):
        s0, s1 = bin_starts[b], bin_starts[b + 1]
        for s in range(s0, s1):
            k = kidx[s]
            n = ksize[k]
            half = n // 2
            base = kstart[k]
            for i in range(n):
                yy = ys[s] + pad + i - half
                for j in range(n):
                    v = kflat[base + i * n + j]
                    if v != 0.0:
                        xx = xs[s] + pad + j - half
                        buf[yy, xx, 0] += v * rgb[s, 0]
                        buf[yy, xx, 1] += v * rgb[s, 1]
                        buf[yy, xx, 2] += v * rgb[s, 2]
                        buf[yy, xx, 3] += v
        if occlusion or b == nb - 1:
            for y in range(h):
                for x in range(w):
                    c3 = buf[y + pad, x + pad, 3]
                    if c3 > 1e-9 and (acc[y, x, 3] < 1.0 or not occlusion):
                        f = 1.0
                        if occlusion and acc[y, x, 3] + c3 > 1.0:
                            f = (1.0 - acc[y, x, 3]) / c3
                        for c in range(4):
                            acc[y, x, c] += f * buf[y + pad, x + pad, c]
            buf[:] = 0.0
    return acc


def make_scatter2d(img, depth, occlusion: bool, **lens):
    """A straightforward 2-D scatter with the same quantised kernels as our fast path."""
    from reference.bokeh import render_bokeh  # noqa: F401  (same kernel model)
    from reference.bokeh.coc import focus_depth, signed_coc_px
    from reference.bokeh.kernels import ApertureModel

    h, w = img.shape[:2]
    zf = focus_depth(depth, focus_point=lens.pop("focus_point"))
    s = signed_coc_px(depth, focus_depth_m=zf, width_px=w, **lens).astype(np.float64).ravel()
    coc = np.abs(s)
    model = ApertureModel("circle", (h, w))
    ys, xs = np.mgrid[0:h, 0:w]
    keys = model.keys(coc, xs.ravel(), ys.ravel())
    uk, inv = np.unique(keys, return_inverse=True)
    kernels = [model.kernel_for_key(int(k)).astype(np.float64) for k in uk]
    ksize = np.array([k.shape[0] for k in kernels], np.int64)
    kstart = np.concatenate([[0], np.cumsum(ksize ** 2)[:-1]]).astype(np.int64)
    kflat = np.concatenate([k.ravel() for k in kernels])
    pad = int(ksize.max()) // 2 + 1
    if occlusion:
        bins = np.floor((s.max() - s) / 1.0).astype(np.int64)
    else:
        bins = np.zeros(s.size, np.int64)
    order = np.argsort(bins, kind="stable")
    starts = np.searchsorted(bins[order], np.arange(int(bins.max()) + 2)).astype(np.int64)
    rgb = img.reshape(-1, 3).astype(np.float64)[order]
    yo, xo, ko = ys.ravel()[order].astype(np.int64), xs.ravel()[order].astype(np.int64), inv.ravel()[order].astype(np.int64)

    def run():
        acc = _scatter2d(h, w, yo, xo, rgb, ko, kstart, ksize, kflat, pad, starts, occlusion)
        return (acc[..., :3] / np.maximum(acc[..., 3:], 1e-9)).astype(np.float32)

    return run


# ----------------------------------------------------------------------------- timing
CPU = {}


def timeit(fn, repeats: int):
    """(best wall, median wall, first-call wall); the best run's CPU time goes to ``CPU[fn]``."""
    t0 = time.perf_counter()
    c0 = time.process_time()
    fn()
    first = time.perf_counter() - t0
    ts, cs = [first], [time.process_time() - c0]
    if repeats > 0:
        ts, cs = [], []
    for _ in range(repeats):
        t0 = time.perf_counter()
        c0 = time.process_time()
        fn()
        ts.append(time.perf_counter() - t0)
        cs.append(time.process_time() - c0)
    i = int(np.argmin(ts))
    CPU["last"] = float(min(cs))
    return float(ts[i]), float(np.median(ts)), first


def tolerance_study(n_scenes: int):
    """Fast path vs exact rule on random small scenes (piecewise planes, some slanted)."""
    from reference.bokeh import render_bokeh, signed_coc_px

    lens = dict(equivalent_focal_length_mm=200.0, sensor_width_mm=36.0)
    rows = []
    for rule in ("saturate", "thesis"):
        for hidden in (True, False):
            for aperture in ("circle", "blades:6", "star"):
                if aperture != "circle" and not hidden:
                    continue
                means, p99s, maxs = [], [], []
                for seed in range(n_scenes):
                    rng = np.random.default_rng(1000 + seed)
                    h, w = 20, 24
                    img = (rng.random((h, w, 3)) ** 2).astype(np.float32)
                    s = np.full((h, w), rng.uniform(-6, 6))
                    for _ in range(int(rng.integers(1, 4))):
                        y0, x0 = int(rng.integers(0, h - 4)), int(rng.integers(0, w - 4))
                        y1, x1 = y0 + int(rng.integers(3, h - y0 + 1)), x0 + int(rng.integers(3, w - x0 + 1))
                        s[y0:y1, x0:x1] = rng.uniform(-7, 7)
                    if seed % 2:
                        s = s + rng.uniform(-0.3, 0.3) * (np.arange(w)[None, :] - w / 2)
                    k = -float(signed_coc_px(np.inf, f_number=1.0, focus_depth_m=2.0, width_px=w, **lens))
                    z = (2.0 / (1.0 + s / k)).astype(np.float32)
                    kw = dict(f_number=1.0, focus_depth_m=2.0, highlights=False, occlusion=rule, hidden=hidden,
                              aperture=aperture, **lens)
                    d = np.abs(render_bokeh(img, z, **kw).image - render_bokeh(img, z, exact=True, **kw).image)
                    means.append(d.mean())
                    p99s.append(np.percentile(d, 99))
                    maxs.append(d.max())
                rows.append((rule, hidden, aperture, float(np.mean(means)), float(np.max(means)), float(np.max(p99s)),
                             float(np.max(maxs))))
    return rows


def psnr_srgb(a, b) -> float:
    """PSNR (dB) of two linear images after clipping to [0, 1] and sRGB encoding (unquantised)."""
    from evaluation.image_metrics import psnr

    return psnr(b, a, space="display")


def synth_study(folder: Path):
    """Ours (and variants) against each physically rendered thin-lens reference in scene folders."""
    from reference import io
    from reference.baselines.bokeh import baseline
    from reference.bokeh import render_bokeh

    rows = []
    for meta in sorted(folder.glob("*/meta.json")):
        sc = io.read_scene(meta.parent)
        z = sc.depth if sc.depth is not None else sc.camera.depth(sc.disparity)
        a = None
        if sc.alpha is not None:
            a = sc.alpha.astype(np.float32) / float(np.iinfo(sc.alpha.dtype).max)
        for ref in sc.meta.get("references", []):
            if ref.get("effect") != "bokeh":
                continue
            p = ref["params"]
            stem = Path(ref["file"]).stem
            R = io.read_exr(sc.references[stem])
            kw = dict(f_number=p["f_number"], focus_depth_m=p["focus_depth_m"], focal_length_mm=p["focal_length_mm"],
                      sensor_width_mm=p["sensor_width_mm"], aperture=p.get("aperture", "circle"),
                      cat_eye=p.get("cat_eye"), camera=sc.camera, disparity=sc.disparity, seed=0)
            ours = render_bokeh(sc.left, z, **kw)
            row = {"scene": meta.parent.name, "ref": stem, "aperture": p.get("aperture", "circle"),
                   "cat_eye": bool(p.get("cat_eye")), "max_coc": float(ours.coc_px.max()),
                   "input": psnr_srgb(sc.left, R), "ours": psnr_srgb(ours.image, R),
                   "thesis rule": psnr_srgb(render_bokeh(sc.left, z, occlusion="thesis", hidden=False, **kw).image, R),
                   "no highlights": psnr_srgb(render_bokeh(sc.left, z, highlights=False, **kw).image, R),
                   "gamma space": psnr_srgb(render_bokeh(sc.left, z, gamma_space=True, **kw).image, R)}
            if a is not None and (a < 0.5).any():
                phi = float(np.median(ours.coc_px[a < 0.5]))
                row["depth-free"] = psnr_srgb(baseline(sc.left, alpha=a, coc_px=phi, aperture=kw["aperture"]), R)
            rows.append(row)
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--size", default="1200x800")
    ap.add_argument("--max-coc", type=float, default=40.0)
    ap.add_argument("--scenes", type=int, default=12, help="random scenes for the tolerance study")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--synth", type=Path, default=None, help="folder of synthetic scene folders: score vs references")
    ap.add_argument("--no-write", action="store_true")
    args = ap.parse_args(argv)
    os.environ.setdefault("STEREOFX_QUIET", "1")
    import cv2
    import numba

    numba.set_num_threads(min(args.threads, numba.config.NUMBA_NUM_THREADS))
    cv2.setNumThreads(args.threads)
    from reference.bokeh import render_bokeh
    from reference.bokeh.coc import focus_depth, signed_coc_px
    from reference.bokeh.kernels import ApertureModel

    w, h = (int(v) for v in args.size.lower().split("x"))
    info = machine()
    img, depth, disp, cam = prepare_input(w, h)
    fp = ((w - 1) / 2, (h - 1) / 2)
    zf = focus_depth(depth, focus_point=fp)
    f_mm = cam.focal_px / w * 36.0
    base = dict(focal_length_mm=f_mm, sensor_width_mm=36.0)

    def f_number_for(max_coc):
        c1 = np.nanmax(np.abs(signed_coc_px(depth, f_number=1.0, focus_depth_m=zf, width_px=w, **base)))
        return float(c1 / max_coc)

    F = f_number_for(args.max_coc)
    common = dict(f_number=F, focus_point=fp, camera=cam, disparity=disp, seed=0, **base)
    coc = np.abs(signed_coc_px(depth, f_number=F, focus_depth_m=zf, width_px=w, **base))
    lines = []
    cases = [
        ("ours: circle, saturate + hidden background (default)", dict()),
        ("ours: circle, thesis rule (5.25), no hidden background", dict(occlusion="thesis", hidden=False)),
        ("ours: circle, no highlights", dict(highlights=False)),
        ("ours: blades:6", dict(aperture="blades:6")),
        ("ours: heart", dict(aperture="heart")),
        ("ours: star", dict(aperture="star")),
        ("ours: swirl 0.5 (circle)", dict(swirl=0.5)),
        ("ours: swirl 0.5 + blades:6", dict(swirl=0.5, aperture="blades:6")),
    ]
    rows = []
    for name, kw in cases:
        best, med, first = timeit(lambda kw=kw: render_bokeh(img, depth, **{**common, **kw}), args.repeats)
        rows.append((name, best, med, first, CPU["last"]))
        print(f"{name}: best {best:.3f} s, median {med:.3f} s", flush=True)
    lens = dict(f_number=F, focus_point=fp, **base)
    peers = []
    for name, occl in (("2-D scatter (no occlusion rule)", False), ("2-D scatter + occlusion bins", True)):
        fn = make_scatter2d(img, depth, occl, **dict(lens))
        best, med, first = timeit(fn, 1)
        peers.append((name, best, med, first, CPU["last"]))
        print(f"{name}: best {best:.3f} s", flush=True)
    ours_default = rows[0][1]

    # Scaling with the CoC: ours vs the 2-D scatter (no highlights so only the scatter is timed).
    scaling = []
    for mc in (10.0, 20.0, 40.0, 80.0):
        Fm = f_number_for(mc)
        kw = dict(common, f_number=Fm, highlights=False, hidden=False)
        timeit(lambda kw=kw: render_bokeh(img, depth, **kw), 1)
        oc = CPU["last"]
        fn = make_scatter2d(img, depth, False, **dict(lens, f_number=Fm))
        timeit(fn, 0) if mc > 40 else timeit(fn, 1)
        pc = CPU["last"]
        ob, pb = oc, pc
        scaling.append((mc, ob, pb))
        print(f"max CoC {mc:g}: ours {ob:.3f} s, 2-D scatter {pb:.3f} s", flush=True)

    # Working memory of the fast path from its array sizes, as a multiple of the float32 RGB image.
    mem = []
    for mc in (10.0, 40.0, 160.0):
        R = int(math.ceil(mc / 2 + 0.5)) + 3
        buf = (h + 2 * R) * (w + 2 * R + 2) * 4 * 8
        acc = h * w * 4 * 8
        src = h * w * (8 + 8 + 24 + 8 + 8 + 8)  # ys, xs, rgb, kernel index, bin, order
        mem.append((mc, (buf + acc + src) / (h * w * 3 * 4)))

    tol = tolerance_study(args.scenes)

    cmd = "benchmarks/bokeh.py " + " ".join(shlex.quote(a) for a in (argv if argv is not None else sys.argv[1:]))
    now = datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    out = []
    out.append("# Bokeh benchmark\n")
    out.append(f"- Date: {now}; command: `.venv/bin/python {cmd.strip()}`")
    out.append(f"- Machine: {info['nproc']} CPUs ({info['cpu']}), Python {info['python']}, load {info['load']:.2f} "
               f"at start; numba threads {args.threads} (the scatter itself runs on one thread)")
    out.append(f"- Input: Motorcycle resized to {w}×{h} (GT disparity, holes filled by scanline refinement), "
               f"focus on the image centre at {zf:.2f} m, {f_mm:.1f} mm lens on a 36 mm sensor, f/{F:.2f} so the "
               f"largest CoC is {args.max_coc:g} px (mean CoC {float(np.nanmean(coc)):.1f} px); times include "
               "highlight restoration, hidden-background extension and kernel building unless noted.\n")
    out.append("| case | CPU time of best run (s) | wall, best (s) | wall, median (s) | first call (s) | "
               "circle 2-D scatter CPU / this CPU |")
    out.append("| --- | ---: | ---: | ---: | ---: | ---: |")
    plain = peers[0][4]
    for name, best, med, first, cpu in rows + peers:
        out.append(f"| {name} | {cpu:.3f} | {best:.3f} | {med:.3f} | {first:.3f} | {plain / cpu:.2f}× |")
    out.append(f"| thesis (reported, 2–3 min at 1200×800) | | 150 | | | |")
    out.append("\nGoals at 1200×800, CoC ≤ 40 px, 2 cores: circle with the occlusion rule ≤ 1 s; textured or "
               "swirly ≤ 3 s. The shared machine ran other engineers' jobs (load above), so wall times are "
               "inflated; the CPU time of a run (all threads, `time.process_time`) is what the code costs "
               "and what an idle 2-core machine would show as wall time for this single-threaded scatter "
               f"(ours: {ours_default:.2f} s wall best on this run).\n")
    out.append("## Cost against the CoC (no highlights, no hidden background)\n")
    out.append("| largest CoC (px) | ours, CPU (s) | 2-D scatter, CPU (s) | ratio |")
    out.append("| ---: | ---: | ---: | ---: |")
    for mc, ob, pb in scaling:
        out.append(f"| {mc:g} | {ob:.3f} | {pb:.3f} | {pb / ob:.1f}× |")
    out.append("\nOurs grows about linearly with the CoC diameter (kernel rows), the 2-D scatter with its square.\n")
    out.append("## Working memory of the fast path (from array sizes)\n")
    out.append("| largest CoC (px) | memory / image (float32 RGB) |")
    out.append("| ---: | ---: |")
    for mc, m in mem:
        out.append(f"| {mc:g} | {m:.1f}× |")
    out.append("\n## Fast path vs the exact per-pixel rule\n")
    out.append(f"{args.scenes} random 24×20 scenes per row (1–3 planes at random depths, every other one slanted; "
               "CoC up to 14 px; random linear RGB in [0, 1]); |Δ| per pixel and channel.\n")
    out.append("| rule | hidden background | aperture | mean |Δ| | worst scene mean |Δ| | worst 99th pct |Δ| | max |Δ| |")
    out.append("| --- | --- | --- | ---: | ---: | ---: | ---: |")
    for rule, hidden, aperture, m, wm, p99, mx in tol:
        out.append(f"| {rule} | {'yes' if hidden else 'no'} | {aperture} | {m:.4f} | {wm:.4f} | {p99:.4f} | {mx:.4f} |")
    out.append("\nThe differences come from the depth bins (1 px of signed CoC: discs closer in depth than that are "
               "composited as one layer) and the CoC quantisation (1/16 px below 4 px, 1 % above). The tests "
               "(`tests/test_bokeh.py`) hold the fast path to a worst-scene mean |Δ| < 0.01 and 99th percentile "
               "< 0.08 with the default saturate rule, and < 0.03 / < 0.2 with the thesis rule, whose "
               "all-or-nothing cut turns a bin's small approximation into a whole disc kept or dropped.")
    if args.synth is not None:
        srows = synth_study(args.synth)
        cols = ["input", "ours", "thesis rule", "no highlights", "gamma space", "depth-free"]
        out.append("\n## Against physically rendered thin-lens references (synthetic scenes)\n")
        out.append(f"Scenes in `{args.synth}` from `stereofx synth` (Mitsuba 3 thin lens, same f-number, focus, "
                   "lens, aperture and secondary stop); ground-truth depth; PSNR in dB on clipped sRGB (higher is "
                   "better). `input` is the all-sharp image; `depth-free` the SPEC §7 baseline with the scene's matte.\n")
        out.append("| scene | reference | aperture | cat's eye | largest CoC (px) | " + " | ".join(cols) + " |")
        out.append("| --- | --- | --- | --- | ---: | " + " | ".join("---:" for _ in cols) + " |")
        for r in srows:
            vals = " | ".join(f"{r[c]:.2f}" if c in r else "" for c in cols)
            out.append(f"| {r['scene']} | {r['ref']} | {r['aperture']} | {'yes' if r['cat_eye'] else 'no'} | "
                       f"{r['max_coc']:.1f} | {vals} |")
    text = "\n".join(out) + "\n"
    print(text)
    if not args.no_write:
        p = ROOT / "benchmarks" / "results" / "bokeh.md"
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
