"""The realism benchmark's photo path (issue 17): effects from the 8-bit / JPEG image and matched depth vs from HDR.

    .venv/bin/python benchmarks/realism_photo.py --scenes out/realism_photo/scenes \\
        --out benchmarks/results/realism_photo.md

Runs the ``photo`` study of :mod:`evaluation.realism.photo` (``stereofx bench --realism --effects photo``
runs the same rows) on already rendered held-out scenes and writes a side-by-side table: per family
and effect, each input × recovery × depth with its PSNR against the physical reference and its gap
to the same effect from the exact HDR radiance; the standard per-row table follows.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def _fmt(v):
    if isinstance(v, float):
        return "–" if math.isnan(v) else ("∞" if math.isinf(v) else f"{v:.2f}")
    return str(v)


def side_by_side(rows) -> str:
    import pandas as pd

    df = pd.DataFrame([r for r in rows if r.get("status") == "ok"])
    if df.empty:
        return "(no rows)\n"
    out = []
    for (eff, fam), g in df.groupby(["effect", "family"], sort=False):
        psnr = g[g["metric"] == ""].groupby("model", sort=False)[["psnr_db", "psnr_vs_clean_db"]].mean()
        other = g[g["metric"] != ""].pivot_table(index="model", columns="metric", values="value", aggfunc="mean")
        t = psnr.join(other, how="left")
        n = g[g["metric"] == ""].groupby("model", sort=False).size()
        cols = [c for c in ("gap_to_hdr_db", "lamps_with_star", "flux_spearman") if c in t.columns]
        out.append(f"\n### {eff.split(':', 1)[-1]} — {fam}\n")
        out.append("| input, recovery, depth | PSNR dB | vs clean ref | " + " | ".join(cols) + " | rows |")
        out.append("|---|---|---|" + "---|" * len(cols) + "---|")
        for model, r in t.iterrows():
            out.append(f"| {model} | {_fmt(float(r['psnr_db']))} | {_fmt(float(r['psnr_vs_clean_db']))} | "
                       + " | ".join(_fmt(float(r[c])) for c in cols) + f" | {int(n[model])} |")
    return "\n".join(out) + "\n"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--scenes", nargs="*", default=[])
    ap.add_argument("--out", default="benchmarks/results/realism_photo.md")
    ap.add_argument("--note", default="", help="extra header text (the render configuration)")
    ap.add_argument("--rows", nargs="*", default=[], help="also merge the rows of earlier runs (their _rows.csv)")
    a = ap.parse_args(argv)
    from evaluation.realism import run_realism, write_tables
    from evaluation.report import machine_text

    t0 = time.time()
    dirs = [Path(d) for d in a.scenes]
    rows, notes = run_realism(dirs, effects=["photo"]) if dirs else ([], [])
    import pandas as pd

    for csv in a.rows:  # earlier runs on other scenes (the same study)
        old = pd.read_csv(csv, keep_default_na=False, na_values=[""]).to_dict("records")
        for r in old:
            r["metric"] = "" if r.get("metric") in (None, "") or (isinstance(r.get("metric"), float)
                                                                   and math.isnan(r["metric"])) else r["metric"]
            r["default"] = str(r.get("default")) == "True"
        rows += old
    names = sorted({r["scene"] for r in rows if r.get("scene")})
    load = os.getloadavg()
    header = ("# Realism: the photo path beside the exact HDR input (issue 17)\n\n"
              f"Command: `.venv/bin/python benchmarks/realism_photo.py {' '.join(argv or sys.argv[1:])}`  \n"
              f"Machine: {machine_text()}; load average {load[0]:.1f} / {load[1]:.1f} / {load[2]:.1f}  \n"
              f"Date: {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}; {time.time() - t0:.0f} s  \n"
              f"Scenes: {len(names)} held-out synthetic scenes (seeds ≥ 1000, nothing fitted or "
              f"tuned on them): {', '.join(names)}. {a.note}\n\n"
              "Each row: the effect's library default model from one input (`HDR` = exposed hdr0.exr, the exact "
              "radiance; `8-bit` = im0.png as rendered: exposed, sRGB-encoded, clipped; `JPEG q90` = that through "
              "a JPEG encoder), one highlight recovery and one depth (`exact` ground truth or `matched` = the "
              "default matcher on the 8-bit pair with its calib.txt, holes filled), scored against the physically "
              "rendered reference (PSNR on the 8-bit sRGB output, mean over scenes and references). "
              "`gap_to_hdr_db` = PSNR from HDR with the same depth minus this row's. `auto` is the bokeh CLI "
              "default (reference.highlights_energy.recover_highlights). Module doc: evaluation/realism/photo.py.\n")
    bad = [r for r in rows if r.get("status") == "error"]
    text = header + "\n## Side by side (mean over scenes and references)\n" + side_by_side(rows)
    if bad:
        text += "\n## Errors\n\n" + "\n".join(f"- {r['scene']}: {r['note']}" for r in bad) + "\n"
    out = Path(a.out)
    full = write_tables(rows, out.with_name(out.stem + "_rows.md"), header=header, notes=notes)
    out.write_text(text + f"\nEvery row: [{full.name}]({full.name}) (+ .csv).\n")
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
