"""Benchmark of synth: seconds per scene with all ground truth and references, samples per second,
next to a plain Mitsuba path-traced render of the same scenes in the same run.

Run: ``.venv/bin/python benchmarks/synth.py [--count 8] [--size 320x240] [--spp 32] [--out DIR]``.
Prints a Markdown table and writes it to ``benchmarks/results/synth.md``.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def machine() -> str:
    """The machine, described as every benchmark describes it (:mod:`evaluation.machine`)."""
    from evaluation.machine import machine_text

    return machine_text()


def plain_vs_ours(folder_desc, spp: int) -> dict:
    """Time our camera-ray render and a plain mitsuba.render of the same left view (after a warm-up)."""
    from synth.render import load_scene, render_plain, render_view

    ms = load_scene(folder_desc)
    w, h = ms.rig.width, ms.rig.height
    out = {}
    for name, fn in (("ours", lambda s: render_view(ms, 0, spp=spp, seed=s)),
                     ("plain", lambda s: render_plain(ms, spp=spp, seed=s))):
        fn(0)  # compile
        t0 = time.perf_counter()
        fn(1)
        dt = time.perf_counter() - t0
        out[name] = {"s": dt, "samples_per_s": w * h * spp / dt}
    return out


SCALAR_SNIPPET = r"""
import json, sys, time
sys.path.insert(0, {root!r})
from synth.variants import choose_variant
v = choose_variant(("scalar_rgb",))
from synth.scenes import build_scene
from synth.render import load_scene, render_plain
ms = load_scene(build_scene("planes", seed=0, width={w}, height={h}))
t0 = time.perf_counter(); render_plain(ms, spp={spp}, seed=0); dt = time.perf_counter() - t0
print(json.dumps({{"variant": v, "s": dt, "samples_per_s": {w} * {h} * {spp} / dt}}))
"""


def scalar_plain(w: int, h: int, spp: int) -> dict | None:
    code = SCALAR_SNIPPET.format(root=str(ROOT), w=w, h=h, spp=spp)
    try:
        r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=600)
        return json.loads(r.stdout.strip().splitlines()[-1])
    except Exception:  # noqa: BLE001 - reported as n/a
        return None


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--count", type=int, default=8)
    ap.add_argument("--size", default="320x240")
    ap.add_argument("--spp", type=int, default=32)
    ap.add_argument("--out", default=None, help="scene folder (default: a temporary folder)")
    ap.add_argument("--results", default=str(ROOT / "benchmarks" / "results" / "synth.md"))
    args = ap.parse_args(argv)
    os.environ.setdefault("STEREOFX_QUIET", "1")
    w, h = (int(v) for v in args.size.split("x"))
    from synth.dataset import generate, plan, scene_name
    from synth.scenes import FAMILIES, build_scene
    from synth.variants import choose_variant

    variant = choose_variant()
    families = list(FAMILIES)
    tmp = None
    out = Path(args.out) if args.out else Path(tmp := tempfile.mkdtemp(prefix="synth-bench-"))
    load0 = os.getloadavg()[0]
    t0 = time.perf_counter()
    generate(out, families=families, count=args.count, width=w, height=h, spp=args.spp, workers=1)
    wall = time.perf_counter() - t0
    rows = []
    for fam, seed in plan(families, args.count):
        folder = out / scene_name(fam, seed)
        t = json.loads((folder / "timings.json").read_text())
        meta = json.loads((folder / "meta.json").read_text())
        rows.append({"family": fam, "seed": seed, "total": t["timings_s"]["total"], "samples": t["samples"],
                     "refs": len(meta["references"]), "timings": t["timings_s"]})
    per_family = {}
    for r in rows:
        per_family.setdefault(r["family"], []).append(r)
    cmp = {fam: plain_vs_ours(build_scene(fam, seed=next(s for f, s in plan(families, args.count) if f == fam),
                                          width=w, height=h), args.spp) for fam in per_family}
    scal = scalar_plain(w, h, 4)
    lines = [
        "# synth benchmark",
        "",
        f"- date: {datetime.datetime.now(datetime.timezone.utc).strftime('%Y-%m-%d %H:%M UTC')}",
        f"- machine: {machine()}",
        f"- command: `.venv/bin/python benchmarks/synth.py --count {args.count} --size {args.size} --spp {args.spp}`",
        f"- Mitsuba variant used: `{variant}` (cuda_ad_rgb unavailable: no GPU)",
        f"- 1-minute load average at start / end: {load0:.1f} / {os.getloadavg()[0]:.1f} "
        f"(other jobs share the cores; timings on a busy machine are pessimistic)",
        f"- quick set: {args.count} scenes ({', '.join(families)} cycled), {w}×{h}, {args.spp} spp, "
        f"all ground truth and references, one local Dask worker: **{wall:.0f} s wall** "
        f"({'within' if wall <= 600 else 'over'} the 10-minute goal)",
        "",
        "## Seconds per scene with all ground truth and references",
        "",
        "| family | scenes | references/scene | s/scene | M samples/scene | M samples/s (all passes) | "
        "hdr pair s | fog s | bokeh s | star s | GT rays+matte s |",
        "| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |",
    ]
    for fam, rs in per_family.items():
        n = len(rs)
        mean = lambda key: sum(r["timings"].get(key, 0.0) for r in rs) / n  # noqa: E731
        tot = sum(r["total"] for r in rs) / n
        smp = sum(r["samples"] for r in rs) / n
        lines.append(f"| {fam} | {n} | {rs[0]['refs']} | {tot:.1f} | {smp / 1e6:.2f} | {smp / tot / 1e6:.2f} | "
                     f"{mean('hdr'):.1f} | {mean('fog'):.1f} | {mean('bokeh'):.1f} | {mean('star'):.1f} | "
                     f"{mean('gt_rays') + mean('gt_coverage'):.1f} |")
    lines += [
        "",
        f"## One {w}×{h} left view at {args.spp} spp: our camera rays vs a plain `mitsuba.render` (same run, warm)",
        "",
        "| family | ours s | ours M samples/s | plain mitsuba.render s | plain M samples/s | ours / plain time |",
        "| --- | ---: | ---: | ---: | ---: | ---: |",
    ]
    for fam, c in cmp.items():
        lines.append(f"| {fam} | {c['ours']['s']:.2f} | {c['ours']['samples_per_s'] / 1e6:.2f} | {c['plain']['s']:.2f} | "
                     f"{c['plain']['samples_per_s'] / 1e6:.2f} | {c['ours']['s'] / c['plain']['s']:.2f} |")
    if scal:
        lines += ["", f"Fallback variant `{scal['variant']}` (plain `mitsuba.render`, planes, {w}×{h}, 4 spp): "
                      f"{scal['s']:.1f} s, {scal['samples_per_s'] / 1e6:.3f} M samples/s."]
    else:
        lines += ["", "Fallback variant `scalar_rgb`: not measured (failed to run)."]
    lines += ["", "Samples counted: every radiance sample of the HDR pair and of the fog/bokeh references "
                  "(ground-truth rays, mattes and the star convolution are extra work not counted as samples).", ""]
    text = "\n".join(lines)
    print(text)
    Path(args.results).parent.mkdir(parents=True, exist_ok=True)
    Path(args.results).write_text(text)
    if tmp:
        import shutil

        shutil.rmtree(tmp, ignore_errors=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
