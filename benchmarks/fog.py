"""Fog speed at 2400×1600: prepare once, re-render on every parameter change (goal ≤ 50 ms on 2 cores).

``--models`` (issue 23): the physical model beside the thesis model at 0.3, 2 and 12 Mpx, each
in its own process (whole-process time, first render, re-render after a density / colour / sun
change, peak memory); written as its own section of ``benchmarks/results/fog.md``.

Run as ``.venv/bin/python benchmarks/fog.py`` (options: ``--repeats``, ``--threads``,
``--size WxH``, ``--no-write``). Prints a Markdown table and writes it to
``benchmarks/results/fog.md``.

Input: the Motorcycle pair (ground-truth disparity, holes filled by the scanline
refinement) resized to the thesis' 2400×1600 with its calibration scaled accordingly.
Peers, measured in the same run on the same input:

* ``numpy (direct)`` — the equations (4.6)–(4.11) written directly in numpy with the
  blurred image already prepared (what a straightforward implementation re-renders per
  change; arcs through ``np.interp`` on the arc's LUT);
* ``fog() one-shot`` — our own one-call API, which prepares (ray distances, blur) every
  time: the cost of not keeping a renderer;
* the thesis' ~1 s per re-render at 2400×1600 (3.3 GHz PC; reported, not measured here).

Each case is timed ``--repeats`` times after a warm-up (numba compilation excluded);
the table shows the median and the best. Other processes on a shared machine inflate
the medians; the best is the closest to the machine's real speed.
"""

from __future__ import annotations

import argparse
import datetime
import os
import shlex
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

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
    c = s.camera
    cam = StereoCamera(focal_px=c.focal_px * sx, baseline_m=c.baseline_m, cx=(c.cx + 0.5) * sx - 0.5,
                       cy=(c.cy + 0.5) * sy - 0.5, width=width, height=height, doffs=c.doffs * sx)
    return np.ascontiguousarray(img, np.float32), np.ascontiguousarray(depth, np.float32), cam


def numpy_direct(image, blur, length, *, rho, air, omega, texture=None, mask=None, lut=None):
    """Thesis (4.6)–(4.11) written directly in numpy (the peer)."""
    k = rho
    if texture is not None:
        k = k * texture
    if mask is not None:
        k = k * mask
    with np.errstate(invalid="ignore"):
        tau = np.exp(-k * length)
    tau = np.where(np.isnan(tau), 1.0, tau).astype(np.float32)
    if lut is not None:
        tau = np.interp(tau, np.linspace(0, 1, lut.size), lut).astype(np.float32)
    c_fog = (np.asarray(air, np.float32) + omega * blur) / (1 + omega)
    t = tau[..., None]
    return t * image + (1 - t) * c_fog


CPU: dict = {}


def timeit(fn, repeats: int) -> tuple[float, float]:
    """Median and best wall time (ms); the median CPU time of all threads goes to ``CPU[fn]``."""
    fn()  # warm-up (compilation, caches, first-touch)
    ts, cs = [], []
    for i in range(repeats):
        c0 = time.process_time()
        t0 = time.perf_counter()
        fn(i)
        ts.append(time.perf_counter() - t0)
        cs.append(time.process_time() - c0)
    CPU[fn] = float(np.median(cs)) * 1000
    return float(np.median(ts)) * 1000, float(np.min(ts)) * 1000


# ----------------------------------------------------------------------------- physical vs thesis model (issue 23)
MODELS_BEGIN, MODELS_END = "<!-- models: benchmarks/fog.py --models -->", "<!-- /models -->"
#: the physical model's benchmark settings: a 100 m visibility layer, the sun given, the sky colour given
#: (the Motorcycle scene is indoors: no sky pixels for "auto")
PHYS = dict(visibility_m=100.0, sun=(35.0, 30.0), sky_radiance=(0.5, 0.6, 0.8))


def _case(model: str, npz: str, repeats: int) -> dict:
    """One model at one size in this (fresh) process: first render and re-renders, ms; peak RSS, MB."""
    import resource

    from reference.camera import StereoCamera

    t_start = time.perf_counter()
    d = np.load(npz)
    img, depth = d["img"], d["depth"]
    cam = StereoCamera(**{k: float(d[k]) for k in ("focal_px", "baseline_m", "cx", "cy", "doffs")},
                       width=img.shape[1], height=img.shape[0])
    res = {}
    if model == "thesis":
        from reference.fog import FogRenderer, fog

        t0 = time.perf_counter()
        fog(img, depth, camera=cam, density_per_m=0.1)
        res["first_ms"] = (time.perf_counter() - t0) * 1000
        r = FogRenderer(img, depth, camera=cam)
        out = np.empty_like(img)
        r.render(density_per_m=0.1, out=out)
        changes = {"density": lambda i: r.render(density_per_m=0.11 + 0.01 * i, out=out),
                   "colour": lambda i: r.render(air=(0.7, 0.8, 0.9 - 0.01 * i), out=out)}
    else:
        from reference.fog import physical_fog, prepare_physical_fog

        # load the numba kernels' on-disk cache (the first call of a process) on a tiny crop
        t0 = time.perf_counter()
        physical_fog(img[:16, :16], depth[:16, :16], camera=cam, **PHYS)
        res["kernel_load_ms"] = (time.perf_counter() - t0) * 1000
        # "physical-preview": every frame with preview=True (the editor's live preview: the light of every
        # k-th pixel, upsampled), the first one included
        pv = model == "physical-preview"
        t0 = time.perf_counter()
        p = prepare_physical_fog(img, depth, camera=cam)
        p.render(**PHYS, preview=pv)
        res["first_ms"] = (time.perf_counter() - t0) * 1000
        res["stride_px"] = p.stride if not pv else f"{p.cache['preview'][0]}·{p.cache['preview'][1].stride}"
        changes = {"density": lambda i: p.render(**dict(PHYS, visibility_m=110.0 + 10 * i), preview=pv),
                   "colour": lambda i: p.render(**dict(PHYS, sky_radiance=(0.5, 0.6, 0.8 - 0.02 * (i + 1))),
                                                preview=pv),
                   "sun": lambda i: p.render(**dict(PHYS, sun=(35.0 + 5 * (i + 1), 30.0 - 10 * (i + 1))), preview=pv)}
    for name, fn in changes.items():
        if model != "thesis":  # each timed frame then differs from the one before in this one parameter
            p.render(**PHYS, preview=pv)
        ts = []
        for i in range(repeats):
            t0 = time.perf_counter()
            fn(i)
            ts.append((time.perf_counter() - t0) * 1000)
        res[name + "_ms"] = float(np.median(ts))
        res[name + "_best_ms"] = float(np.min(ts))
    res["peak_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    res["in_process_s"] = time.perf_counter() - t_start
    return res


def preview_ab_main(args) -> int:
    """``--preview-ab``: exact and preview re-renders of the physical model in one process, alternated frame by
    frame on two prepared scenes (the same change series as ``--models``): median (best) wall ms and CPU ms.
    With ``--depth-precision PX``: exact re-renders of the depth taken as exact and of the same depth marked
    as estimated with that precision (its normals a distribution), and each one's prepare + first render."""
    from reference.fog import physical_fog, prepare_physical_fog

    for size in args.sizes.split(","):
        w, h = (int(v) for v in size.lower().split("x"))
        img, depth, cam = prepare_input(w, h)
        physical_fog(img[:16, :16], depth[:16, :16], camera=cam, **PHYS)
        if args.depth_precision is None:
            scenes = {m: prepare_physical_fog(img, depth, camera=cam) for m in ("exact", "preview")}
        else:
            scenes = {}
            for m, prec in (("exact depth", None), (f"precision {args.depth_precision:g} px", args.depth_precision)):
                t0 = time.perf_counter()
                scenes[m] = prepare_physical_fog(img, depth, camera=cam, depth_precision_px=prec)
                scenes[m].render(**PHYS)
                print(f"{w}x{h} {m}: prepare + first render {(time.perf_counter() - t0) * 1000:.0f} ms")
        changes = {"density": lambda i: dict(PHYS, visibility_m=110.0 + 10 * i),
                   "colour": lambda i: dict(PHYS, sky_radiance=(0.5, 0.6, 0.8 - 0.02 * (i + 1))),
                   "sun": lambda i: dict(PHYS, sun=(35.0 + 5 * (i + 1), 30.0 - 10 * (i + 1)))}
        print(f"{w}x{h}: load {os.getloadavg()[0]:.2f}")
        for name, fn in changes.items():
            times = {m: ([], []) for m in scenes}
            for m, p in scenes.items():  # the series starts from the base frame
                p.render(**PHYS, preview=m == "preview")
            for i in range(args.repeats):
                for m, p in scenes.items():
                    t0, c0 = time.perf_counter(), time.process_time()
                    p.render(**fn(i), preview=m == "preview")
                    times[m][0].append((time.perf_counter() - t0) * 1000)
                    times[m][1].append((time.process_time() - c0) * 1000)
            print(f"  {name}: " + " | ".join(f"{m} {np.median(t):.0f} ({np.min(t):.0f}) ms, CPU {np.median(c):.0f} ms"
                                             for m, (t, c) in times.items()))
        print(f"  load {os.getloadavg()[0]:.2f}")
    return 0


def models_main(args) -> int:
    """``--models``: each model at each size in its own process (whole-process wall time, peak RSS)."""
    import json
    import tempfile

    info = machine()
    sizes = [tuple(int(v) for v in s.lower().split("x")) for s in args.sizes.split(",")]
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for w, h in sizes:
            img, depth, cam = prepare_input(w, h)
            npz = str(Path(tmp) / f"in_{w}x{h}.npz")
            np.savez(npz, img=img, depth=depth, focal_px=cam.focal_px, baseline_m=cam.baseline_m, cx=cam.cx,
                     cy=cam.cy, doffs=cam.doffs)
            del img, depth
            for model in ("thesis", "physical", "physical-preview"):
                load0 = os.getloadavg()[0]
                t0 = time.perf_counter()
                env = dict(os.environ, NUMBA_NUM_THREADS=str(args.threads), STEREOFX_QUIET="1")
                pr = subprocess.run([sys.executable, str(Path(__file__).resolve()), "--_case", model, npz,
                                     "--repeats", str(args.repeats if w * h < 6e6 else max(2, args.repeats // 2))],
                                    capture_output=True, text=True, env=env)
                wall = time.perf_counter() - t0
                if pr.returncode != 0:
                    raise SystemExit(f"{model} {w}x{h} failed:\n{pr.stderr[-3000:]}")
                res = json.loads(pr.stdout.strip().splitlines()[-1])
                res.update(model=model, w=w, h=h, process_s=wall, load=load0)
                rows.append(res)
                print(f"{model} {w}x{h}: {res}", file=sys.stderr)
    date = datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    try:
        commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True,
                                text=True).stdout.strip()
    except OSError:
        commit = "?"
    lines = [MODELS_BEGIN, "", "## Physical model beside the thesis model (issue 23)", "",
             f"- machine: {info['nproc']} CPUs, {info['cpu']}; load average at start {info['load']:.2f}, before each "
             "case in the table (other engineers' jobs share these cores: wall times scale with it)",
             f"- date: {date}; commit {commit}; command: `python benchmarks/fog.py --models --sizes {args.sizes} "
             f"--repeats {args.repeats}`; {args.threads} numba threads",
             "- input: Motorcycle resized (ground-truth depth, holes scanline-filled); thesis: `fog()` one-shot, then "
             "`FogRenderer.render`; physical: `prepare_physical_fog(...).render(visibility_m=100, sun=(35, 30), "
             "sky_radiance=(0.5, 0.6, 0.8))` (transfer solver, all defaults: occlusion, light shafts, "
             "multiple scattering), then `render` again with one parameter changed; physical-preview: every "
             "frame `render(..., preview=True)` (the light of every k-th pixel upsampled; stride column: "
             "k · the preview scene's view-ray stride)",
             "- each model and size in a fresh process: **process** = its whole wall time (Python start, imports, "
             "the numba kernels' disk cache, reading the input, first render, the re-renders, exit); "
             "**first render** = the call itself in that process; re-render = median (best) of the repeats; "
             "**peak** = the process's peak RSS",
             "",
             "| Mpx | model | load | process s | first render s | re-render: density ms | colour ms | sun ms | "
             "peak MB | view-ray stride px |",
             "| ---: | --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |"]
    for r in rows:
        def cell(k):
            return f"{r[k + '_ms']:.0f} ({r[k + '_best_ms']:.0f})" if k + "_ms" in r else "–"
        lines.append(f"| {r['w'] * r['h'] / 1e6:.2f} ({r['w']}×{r['h']}) | {r['model']} | {r['load']:.1f} | "
                     f"{r['process_s']:.1f} | {r['first_ms'] / 1000:.2f} | {cell('density')} | {cell('colour')} | "
                     f"{cell('sun')} | {r['peak_mb']:.0f} | {r.get('stride_px', '–')} |")
    lines += ["", "Goals (issue 23, a quiet 2-core machine): physical at 2 Mpx ≤ 2 s first render and ≤ 100 ms "
              "re-render; 12 Mpx ≤ 20 s and ≤ 2 GB. Ratio physical / thesis per row pair (same run, same load) is "
              "the steadier comparison on a shared machine.", "", MODELS_END, ""]
    text = "\n".join(lines)
    print(text)
    if not args.no_write:
        path = ROOT / "benchmarks" / "results" / "fog.md"
        _write_section(path, text)
    return 0


def _write_section(path: Path, section: str) -> None:
    """Put ``section`` (between the models markers) into ``path``, keeping the rest of the file."""
    old = path.read_text() if path.exists() else ""
    if MODELS_BEGIN in old and MODELS_END in old:
        a, b = old.index(MODELS_BEGIN), old.index(MODELS_END) + len(MODELS_END)
        new = old[:a] + section.rstrip("\n") + old[b:]
    else:
        new = old.rstrip("\n") + "\n\n" + section
    path.write_text(new)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeats", type=int, default=30)
    ap.add_argument("--threads", type=int, default=2, help="numba/OpenCV threads (default 2, the target)")
    ap.add_argument("--size", default="2400x1600", help="WxH (default 2400x1600, the thesis' size)")
    ap.add_argument("--no-write", action="store_true", help="print only")
    ap.add_argument("--models", action="store_true",
                    help="physical vs thesis model at --sizes, each in its own process (issue 23)")
    ap.add_argument("--preview-ab", action="store_true",
                    help="the physical model's exact and preview re-renders alternated in one process, at --sizes")
    ap.add_argument("--sizes", default="672x448,1732x1155,4243x2828", help="WxH list for --models, --preview-ab")
    ap.add_argument("--depth-precision", type=float, default=None, metavar="PX",
                    help="with --preview-ab: exact depth against the same depth marked with this precision")
    ap.add_argument("--_case", nargs=2, metavar=("MODEL", "NPZ"), help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args._case:
        import json

        print(json.dumps(_case(args._case[0], args._case[1], args.repeats)))
        return 0
    if args.preview_ab:
        return preview_ab_main(args)
    if args.models:
        return models_main(args)
    os.environ.setdefault("STEREOFX_QUIET", "1")
    import cv2
    import numba

    numba.set_num_threads(min(args.threads, numba.config.NUMBA_NUM_THREADS))
    cv2.setNumThreads(args.threads)
    w, h = (int(v) for v in args.size.lower().split("x"))

    from reference.fog import BezierArc, FogRenderer, HeightFog, Stroke, fog, paint_mask

    info = machine()
    img, depth, cam = prepare_input(w, h)
    rng = np.random.default_rng(0)
    t0 = time.perf_counter()
    r = FogRenderer(img, depth, camera=cam)
    r.blurred()
    prep_ms = (time.perf_counter() - t0) * 1000
    out = np.empty_like(img)
    texture = np.ascontiguousarray((0.5 + 0.5 * rng.random((h, w))).astype(np.float32))
    masks = [np.ascontiguousarray(np.clip(rng.random((h, w)) * 1.2, 0, 1).astype(np.float32)) for _ in range(3)]
    arcs = [BezierArc((0.0, 0.1 + 0.01 * i), (0.3, 0.2), (0.6, 0.9), (0.9 - 0.005 * i, 1.0)) for i in range(40)]
    hf = HeightFog(falloff_per_m=0.5, camera_height_m=1.2, pitch_deg=5.0)
    r.length(height_fog=hf)
    blur = r.blurred()
    length = r.length()

    cases = [
        ("density change (homogeneous)", lambda i=0: r.render(density_per_m=0.1 + 0.01 * (i % 10), out=out),
         lambda i=0: numpy_direct(img, blur, length, rho=0.1 + 0.01 * (i % 10), air=(0.8,) * 3, omega=0.3)),
        ("air colour / ω change", lambda i=0: r.render(air=(0.7, 0.8, 0.9 - 0.01 * (i % 10)), omega=0.1 * (i % 5),
                                                       out=out),
         lambda i=0: numpy_direct(img, blur, length, rho=0.1, air=(0.7, 0.8, 0.9 - 0.01 * (i % 10)),
                                  omega=0.1 * (i % 5))),
        ("new arc each frame", lambda i=0: r.render(arc=arcs[i % len(arcs)], out=out),
         lambda i=0: numpy_direct(img, blur, length, rho=0.1, air=(0.8,) * 3, omega=0.3,
                                  lut=arcs[i % len(arcs)].lut())),
        ("new mask each frame (brush)", lambda i=0: r.render(mask=masks[i % 3], out=out),
         lambda i=0: numpy_direct(img, blur, length, rho=0.1, air=(0.8,) * 3, omega=0.3, mask=masks[i % 3])),
        ("texture + mask + arc", lambda i=0: r.render(texture=texture, mask=masks[i % 3], arc=arcs[i % 40], out=out),
         lambda i=0: numpy_direct(img, blur, length, rho=0.1, air=(0.8,) * 3, omega=0.3, texture=texture,
                                  mask=masks[i % 3], lut=arcs[i % 40].lut())),
        ("height fog, density change", lambda i=0: r.render(height_fog=hf, density_per_m=0.1 + 0.01 * (i % 10),
                                                            out=out),
         lambda i=0: numpy_direct(img, blur, r.length(height_fog=hf), rho=0.1 + 0.01 * (i % 10), air=(0.8,) * 3,
                                  omega=0.3)),
    ]
    out8 = np.empty(img.shape, np.uint8)
    display = [
        lambda i=0: r.render_srgb8(density_per_m=0.1 + 0.01 * (i % 10), out=out8),
        lambda i=0: r.render_srgb8(air=(0.7, 0.8, 0.9 - 0.01 * (i % 10)), omega=0.1 * (i % 5), out=out8),
        lambda i=0: r.render_srgb8(arc=arcs[i % len(arcs)], out=out8),
        lambda i=0: r.render_srgb8(mask=masks[i % 3], out=out8),
        lambda i=0: r.render_srgb8(texture=texture, mask=masks[i % 3], arc=arcs[i % 40], out=out8),
        lambda i=0: r.render_srgb8(height_fog=hf, density_per_m=0.1 + 0.01 * (i % 10), out=out8),
    ]
    rows = []
    for (name, ours, peer), disp in zip(cases, display):
        om, ob = timeit(ours, args.repeats)
        dm, db = timeit(disp, args.repeats)
        pm, pb = timeit(peer, max(5, args.repeats // 3))
        rows.append((name, om, ob, dm, db, pm, pb, CPU[ours], CPU[peer]))
        print(f"{name}: ours {om:.1f} ms (best {ob:.1f}), display {dm:.1f} ({db:.1f}), numpy {pm:.1f} ms "
              f"(best {pb:.1f})", file=sys.stderr)
    gm, gb = timeit(lambda i=0: r.render(gamma_space=True, out=out), max(5, args.repeats // 3))
    g8m, g8b = timeit(lambda i=0: r.render_srgb8(gamma_space=True, out=out8), max(5, args.repeats // 3))
    one_m, one_b = timeit(lambda i=0: fog(img, depth, camera=cam, density_per_m=0.1 + 0.01 * (i % 10)), 3)
    stroke = Stroke([(300 + 30 * k, 1000 + 10 * np.sin(k)) for k in range(50)], radius_px=40)
    sm, sb = timeit(lambda i=0: paint_mask((h, w), depth, [stroke]), 5)

    date = datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    cmd = "python " + " ".join(shlex.quote(a) for a in [str(Path(sys.argv[0]).as_posix())] + list(argv or sys.argv[1:]))
    try:
        commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True,
                                text=True).stdout.strip()
    except OSError:
        commit = "?"
    lines = [
        "# Fog benchmark",
        "",
        f"- machine: {info['nproc']} CPUs, {info['cpu']}; Python {info['python']}; load average at start "
        f"{info['load']:.2f} (other engineers' jobs share these cores)",
        f"- threads: {args.threads} (numba, OpenCV); image {w}×{h} ({w * h / 1e6:.2f} Mpx), Motorcycle resized, "
        "ground-truth depth (holes scanline-filled)",
        f"- date: {date}; commit {commit}; command: `{cmd}`",
        f"- repeats: {args.repeats} per case for ours, {max(5, args.repeats // 3)} for the numpy peer; "
        "median (best) in ms",
        "",
        "| re-render after … | `render` (float32 linear) | `render_srgb8` (uint8 display) | numpy (direct) | "
        "speed-up of `render` (median) | `render` ≤ 50 ms? | CPU ms/frame, all threads: `render` / numpy |",
        "| --- | ---: | ---: | ---: | ---: | :---: | ---: |",
    ]
    for name, om, ob, dm, db, pm, pb, oc, pc in rows:
        lines.append(f"| {name} | {om:.1f} ({ob:.1f}) | {dm:.1f} ({db:.1f}) | {pm:.1f} ({pb:.1f}) | {pm / om:.1f}× | "
                     f"{'yes' if om <= 50 else ('best only' if ob <= 50 else 'no')} | {oc:.0f} / {pc:.0f} |")
    lines += [
        "",
        "| other | median (best) ms |",
        "| --- | ---: |",
        f"| preparation (ray distances + blur σ = {r.sigma_px:.0f} px), once | {prep_ms:.0f} |",
        f"| gamma_space=True `render` (thesis maths; numpy decode per frame) | {gm:.1f} ({gb:.1f}) |",
        f"| gamma_space=True `render_srgb8` (no decode needed) | {g8m:.1f} ({g8b:.1f}) |",
        f"| `fog()` one-shot (prepares every call) | {one_m:.0f} ({one_b:.0f}) |",
        f"| depth-aware brush: 50-point stroke, radius 40 px | {sm:.0f} ({sb:.0f}) |",
        "| thesis (reported, 3.3 GHz PC, not measured here) | ~1000 |",
        "",
        f"Ratio thesis / ours (density change, median): {1000 / rows[0][1]:.0f}×; "
        f"one-shot / prepared: {one_m / rows[0][1]:.0f}×.",
        "",
        "CPU time is the process's CPU seconds per frame over all threads (median): unlike wall time it does "
        "not count waiting for a core, so on a shared machine it is the steadier measure of the work; on an "
        "idle 2-core machine the wall time of the parallel passes approaches about half of it.",
        "",
    ]
    text = "\n".join(lines)
    print(text)
    if not args.no_write:
        res = ROOT / "benchmarks" / "results"
        res.mkdir(parents=True, exist_ok=True)
        old = (res / "fog.md").read_text() if (res / "fog.md").exists() else ""
        if MODELS_BEGIN in old and MODELS_END in old:  # keep the --models section
            text = text.rstrip("\n") + "\n\n" + old[old.index(MODELS_BEGIN):old.index(MODELS_END) + len(MODELS_END)] + "\n"
        (res / "fog.md").write_text(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
