"""Benchmark of the render sampler: noise of ``ldsampler`` (default) against ``independent``.

For each synth family: the left view, pinhole and through the family's first bokeh lens, rendered
twice with different seeds per sampler; the noise floor is the PSNR between the two 8-bit sRGB
outputs at the scene's automatic exposure (higher = cleaner), beside the wall time of one render.
Both samplers are unbiased (tests/test_synth.py), so a cleaner render at the same time is a win.

Run: ``.venv/bin/python benchmarks/sampler.py [--size 160x120] [--spp 64]``; writes
``benchmarks/results/sampler.md``.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def measure(family: str, w: int, h: int, spp: int, options: dict) -> list[dict]:
    import numpy as np

    from synth.dataset import _exposure
    from synth.ground_truth import coverage_passes
    from synth.references import bokeh_lens, psnr_8bit
    from synth.render import SAMPLERS, load_scene, render_view
    from synth.scenes import build_scene

    desc = build_scene(family, seed=7, width=w, height=h, **options)
    ms = load_scene(desc)
    z = np.asarray(coverage_passes(ms, 0, ss=1)["emitter_coverage"])
    params = next(r["params"] for r in desc["references"] if r["effect"] == "bokeh")
    lens = bokeh_lens({"focus_depth_m": 6.0, **params}, ms.rig)
    rows = []
    for name, L in (("pinhole", None), ("lens", lens)):
        exposure = None
        for sampler in SAMPLERS:
            render_view(ms, 0, spp=4, seed=0, lens=L, sampler=sampler)  # compile
            t0 = time.perf_counter()
            a = render_view(ms, 0, spp=spp, seed=1, lens=L, sampler=sampler)
            dt = time.perf_counter() - t0
            b = render_view(ms, 0, spp=spp, seed=2, lens=L, sampler=sampler)
            exposure = exposure or _exposure(a, z, desc.get("exposure"))
            rows.append({"family": family + "".join(f" ({k}={v})" for k, v in options.items()), "camera": name,
                         "sampler": sampler, "floor": psnr_8bit(exposure * a, exposure * b), "s": dt})
    return rows


def main(argv=None) -> int:
    from evaluation.report import machine_text

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--size", default="160x120")
    ap.add_argument("--spp", type=int, default=64)
    args = ap.parse_args(argv)
    w, h = (int(v) for v in args.size.split("x"))
    rows = []
    for fam, opts in (("planes", {}), ("landscape", {}), ("portrait", {}), ("night_street", {}),
                      ("night_street", {"lens": "tele"})):
        rows += measure(fam, w, h, args.spp, opts)
    lines = ["# Render sampler: ldsampler (default) vs independent", "",
             f"Command: `.venv/bin/python benchmarks/sampler.py --size {args.size} --spp {args.spp}`  ",
             f"Machine: {machine_text()}  ", f"Date: {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}", "",
             "Noise floor = PSNR (dB) between two renders with different seeds, 8-bit sRGB at the scene's exposure; "
             "gain = ldsampler − independent; time ratio = ldsampler / independent wall time of one render "
             "(same run). At 1/N convergence, +3 dB is worth twice the samples.", "",
             "| family | camera | independent dB | ldsampler dB | gain dB | time ratio |", "|---|---|---:|---:|---:|---:|"]
    for i in range(0, len(rows), 2):
        a, b = rows[i], rows[i + 1]
        ind, lds = (a, b) if a["sampler"] == "independent" else (b, a)
        lines.append(f"| {ind['family']} | {ind['camera']} | {ind['floor']:.2f} | {lds['floor']:.2f} | "
                     f"{lds['floor'] - ind['floor']:+.2f} | {lds['s'] / ind['s']:.2f} |")
    text = "\n".join(lines) + "\n"
    print(text)
    out = ROOT / "benchmarks" / "results" / "sampler.md"
    out.write_text(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
