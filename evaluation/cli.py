"""Benchmark refinement strategies and effects against ground truth, and write a report.

``stereofx bench --quick`` builds (once, cached under ``--out``) a small built-in set —
quick synthetic scenes from ``stereofx synth`` plus the real Middlebury Motorcycle pair at
half size — runs every registered matcher, refinement and effect on it, and writes
``OUT/report.html`` (default ``out/quick``). ``stereofx bench --data DIR [DIR …]`` does the
same on folders of scene folders (real Middlebury scenes as distributed, or synthetic
ones). ``--perf`` times every stage next to its peers and writes a ratio table.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from reference.errors import StereofxError

QUICK_SYNTH = {"count": 8, "size": "160x120", "spp": 16}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    what = parser.add_argument_group("what to run")
    what.add_argument("--quick", action="store_true",
                      help="the built-in quick set (synthetic scenes + Motorcycle), everything registered, ≤15 min")
    what.add_argument("--data", nargs="+", metavar="DIR", help="data-set folders (folders of scene folders)")
    what.add_argument("--matchers", nargs="+", metavar="NAME", help="matchers to run (default: all registered)")
    what.add_argument("--methods", nargs="+", metavar="NAME",
                      help="refinement strategies (default: all registered; 'none' = raw disparity, always included)")
    what.add_argument("--effects", nargs="+", metavar="NAME", help="effects to score: fog bokeh star (default: all)")
    what.add_argument("--scale", type=float, default=None,
                      help="resize scenes on load (e.g. 0.25 for full-size Middlebury; --quick: 1)")
    what.add_argument("--perf", action="store_true",
                      help="also time every stage next to its peers (OpenCV SGBM, ximgproc filters, a 2-D scatter "
                           "bokeh, the thesis' times) and write perf.md")
    what.add_argument("--realism", action="store_true",
                      help="before/after table of every effect's models against physical references "
                           "(evaluation.realism; with --count N --size WxH --spp S)")
    what.add_argument("--count", type=int, default=6,
                      help="--realism: held-out synthetic scenes, cycling through the families (default 6)")
    what.add_argument("--size", default="320x240", help="--realism: scene size WxH (default 320x240)")
    what.add_argument("--spp", type=int, default=512,
                      help="--realism: samples per pixel (default 512; night streets twice that)")
    how = parser.add_argument_group("where and how")
    how.add_argument("--out", metavar="DIR", help="output folder (default: out/quick with --quick, out/bench otherwise)")
    how.add_argument("--scheduler", metavar="ADDRESS", help="use this Dask scheduler instead of a local cluster")
    how.add_argument("--workers", type=int, default=2, metavar="N",
                     help="local Dask worker processes (default 2; 0 = run in this process)")
    how.add_argument("--seed", type=int, default=0, help="seed for effects with randomness (default 0)")
    how.add_argument("--fresh", action="store_true", help="ignore cached results and recompute everything")
    how.add_argument("--no-report", action="store_true", help="write the table only")


def quick_dataset(out: Path, *, synth: dict | None = None) -> tuple[list[Path], list[str]]:
    """Build (or reuse) the quick set under ``out/data``: returns (data-set folders, notes).

    * ``middlebury/motorcycle-half``: the real Motorcycle pair at 370×250 (disparities
      halved), written as a Middlebury folder (im0, im1, calib.txt, disp0GT.pfm);
    * ``synth/``: 8 scenes at 160×120 with 16 spp cycling through every synth family
      (:func:`synth.dataset.generate`), when the synth package is available; otherwise a
      note says why they are missing.
    """
    import cv2
    import numpy as np

    from reference.data import motorcycle
    from reference.io import write_scene

    notes: list[str] = []
    data = out / "data"
    mb = data / "middlebury" / "motorcycle-half"
    if not (mb / "disp0GT.pfm").exists():
        s = motorcycle()
        h, w = s.left.shape[0] // 2, s.left.shape[1] // 2
        left = cv2.resize(s.left, (w, h), interpolation=cv2.INTER_AREA)
        right = cv2.resize(s.right, (w, h), interpolation=cv2.INTER_AREA)
        d = (s.disparity[::2, ::2][:h, :w] / 2.0).astype(np.float32)
        write_scene(mb, left=left, right=right, camera=s.camera.scaled(0.5), ndisp=32, disparity=d)
    dirs = [data / "middlebury"]
    cfg = {**QUICK_SYNTH, **(synth or {})}
    sdir = data / "synth"
    done = sdir / ".complete"
    try:
        families = _synth_families()
    except ImportError as exc:
        notes.append(f"synthetic scenes skipped: the synth package is not available ({exc})")
        return dirs, notes
    if not families:
        notes.append("synthetic scenes skipped: no scene family of synth imports")
        return dirs, notes
    w, h = (int(v) for v in cfg["size"].lower().split("x"))
    stamp = f"families={','.join(families)} count={cfg['count']} size={w}x{h} spp={cfg['spp']}"
    if not done.exists() or done.read_text().splitlines()[:1] != [stamp]:
        import shutil

        from synth.dataset import generate, plan, scene_name

        wanted = {scene_name(f, s) for f, s in plan(families, int(cfg["count"]))}
        if sdir.exists():  # scenes of an older quick configuration are dropped
            for old in sdir.iterdir():
                if old.is_dir() and old.name not in wanted:
                    shutil.rmtree(old)
        print(f"bench: rendering {cfg['count']} quick synthetic scenes ({', '.join(families)}; {w}×{h}, "
              f"{cfg['spp']} spp) into {sdir}", file=sys.stderr)
        t0 = time.perf_counter()
        try:
            generate(sdir, families=families, count=int(cfg["count"]), width=w, height=h, spp=int(cfg["spp"]),
                     workers=int(cfg.get("workers", 1)))
        except Exception as exc:  # a renderer failure leaves the real scene to benchmark
            notes.append(f"synthetic scenes incomplete: synth failed ({type(exc).__name__}: {exc})")
            if not any(sdir.glob("*/meta.json")):
                return dirs, notes
        else:
            done.write_text(f"{stamp}\n{time.perf_counter() - t0:.1f} s\n")
    dirs.append(sdir)
    return dirs, notes


def _synth_families() -> list[str]:
    """The synth scene families whose module is present (families land one by one)."""
    import importlib.util

    from synth.scenes import FAMILIES

    return [f for f, mod in FAMILIES.items() if importlib.util.find_spec(mod) is not None]


def run(args) -> int:
    from .benchmark import run_benchmark

    if args.realism:
        from .realism import run_cli

        return run_cli(args)
    if args.quick and args.data:
        raise StereofxError("give either --quick or --data DIR, not both")
    if not args.quick and not args.data and not args.perf:
        raise StereofxError("nothing to do: give --quick, --data DIR … or --perf")
    if args.workers < 0:
        raise StereofxError(f"--workers must be >= 0, got {args.workers}")
    out = Path(args.out or ("out/quick" if args.quick or not args.data else "out/bench"))
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    notes: list[str] = []
    perf_md = None
    if args.perf:
        from .perf import run_perf

        perf_md = run_perf(out=out, quick=args.quick or not args.data)
        print(perf_md)
    if not args.quick and not args.data:
        return 0
    if args.quick:
        data, notes = quick_dataset(out)
        scale = 1.0 if args.scale is None else args.scale
    else:
        data = [Path(d) for d in args.data]
        scale = 1.0 if args.scale is None else args.scale
    if not (scale > 0 and scale <= 4):
        raise StereofxError(f"--scale must be in (0, 4], got {scale}")
    for n in notes:
        print(f"bench: note: {n}", file=sys.stderr)
    df = run_benchmark(data, out=out, matchers=args.matchers, refiners=args.methods, effects=args.effects,
                       scheduler=args.scheduler, workers=args.workers, scale=scale, seed=args.seed, fresh=args.fresh)
    if notes:
        import pandas as pd

        from .benchmark import COLUMNS, write_table

        extra = pd.DataFrame([{**{c: "" for c in COLUMNS}, "kind": "note", "metric": "note", "status": "ok",
                               "value": float("nan"), "noise_floor_db": float("nan"), "note": n} for n in notes])
        df = pd.concat([df, extra], ignore_index=True)
        write_table(df, out)
    ok = int((df["status"] == "ok").sum())
    bad = int((df["status"] == "error").sum())
    skipped = int((df["status"] == "skipped").sum())
    print(f"bench: {len(df)} rows ({ok} ok, {skipped} skipped, {bad} errors) → {out / 'results.csv'}",
          file=sys.stderr)
    if not args.no_report:
        from .report import write_report

        path = write_report(out, table=df, perf_markdown=perf_md)
        print(f"bench: report → {path}", file=sys.stderr)
    print(f"bench: done in {time.perf_counter() - t0:.0f} s", file=sys.stderr)
    return 0
