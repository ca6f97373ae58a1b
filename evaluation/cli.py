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

QUICK_SYNTH = {"count": 6, "size": "160x120", "spp": 16}
#: night streets are rendered larger: star's size rule (thesis 5.27: highlight radius > 2 px)
#: and a star that changes displayed pixels need lamps a few pixels across
QUICK_NIGHT = {"count": 2, "size": "320x240", "spp": 16}
#: effects each quick scene family is scored on — only those that change it: a landscape has
#: no near subject (at 160 px and f/2.8 its bokeh blurs nothing) and Motorcycle no lamps
QUICK_SCORED = {"landscape": ("fog",), "middlebury (real)": ("fog", "bokeh")}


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
    * ``synth/``: 6 daylight scenes at 160×120 (planes, landscape, portrait) and 2 night
      streets at 320×240, 16 spp (:func:`synth.dataset.generate`; :data:`QUICK_SYNTH`,
      :data:`QUICK_NIGHT`), when the synth package is available; otherwise a note says why
      they are missing. Each scene is scored only on the effects that change it
      (:data:`QUICK_SCORED`, applied by :func:`quick_scenes`).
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
    night = {**QUICK_NIGHT, **((synth or {}).get("night") or {})}
    groups = []  # (families, count, size, spp, first seed)
    day = [f for f in families if f != "night_street"]
    if day:
        groups.append((day, int(cfg["count"]), cfg["size"], int(cfg["spp"]), 0))
    if "night_street" in families:
        groups.append((["night_street"], int(night["count"]), night["size"], int(night["spp"]), int(cfg["count"])))
    stamp = " ; ".join(f"families={','.join(f)} count={c} size={sz} spp={sp} seed={s0}" for f, c, sz, sp, s0 in groups)
    if not done.exists() or done.read_text().splitlines()[:1] != [stamp]:
        import shutil

        from synth.dataset import generate, plan, scene_name

        wanted = {scene_name(f, s) for fams, c, _, _, s0 in groups for f, s in plan(fams, c, s0)}
        if sdir.exists():  # scenes of an older quick configuration are dropped
            for old in sdir.iterdir():
                if old.is_dir() and old.name not in wanted:
                    shutil.rmtree(old)
        t0 = time.perf_counter()
        try:
            for fams, count, size, spp, seed0 in groups:
                w, h = (int(v) for v in size.lower().split("x"))
                print(f"bench: rendering {count} quick synthetic scenes ({', '.join(fams)}; {w}×{h}, {spp} spp) "
                      f"into {sdir}", file=sys.stderr)
                generate(sdir, families=fams, count=count, width=w, height=h, spp=spp, seed=seed0,
                         workers=int(cfg.get("workers", 1)))
        except Exception as exc:  # a renderer failure leaves the real scene to benchmark
            notes.append(f"synthetic scenes incomplete: synth failed ({type(exc).__name__}: {exc})")
            if not any(sdir.glob("*/meta.json")):
                return dirs, notes
        else:
            done.write_text(f"{stamp}\n{time.perf_counter() - t0:.1f} s\n")
    dirs.append(sdir)
    return dirs, notes


def quick_scenes(dirs, *, scale: float = 1.0) -> list:
    """The quick set's scenes with the effects each is scored on (:data:`QUICK_SCORED`)."""
    import dataclasses

    from .answer import family_of
    from .benchmark import discover_scenes

    return [dataclasses.replace(r, effects=tuple(QUICK_SCORED.get(family_of(r.dataset, r.name), ())))
            for r in discover_scenes(dirs, scale=scale)]


def _synth_families() -> list[str]:
    """The synth scene families whose module is present (families land one by one)."""
    import importlib.util

    from synth.scenes import FAMILIES

    return [f for f, mod in FAMILIES.items() if importlib.util.find_spec(mod) is not None]


def _minutes(seconds: float) -> str:
    return f"{seconds:.0f} s" if seconds < 120 else f"{seconds / 60:.1f} min"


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
    from .benchmark import describe_layouts, discover_scenes, estimate_seconds, plan_names

    scenes = quick_scenes(data, scale=scale) if args.quick else discover_scenes(data, scale=scale)
    for line in describe_layouts(scenes):
        print(f"bench: recognised {line}", file=sys.stderr)
    mnames, rnames, enames = plan_names(args.matchers, args.methods, args.effects)
    est = estimate_seconds(scenes, mnames, rnames, enames, workers=args.workers or 1,
                           cache=None if args.fresh else out / "cache")
    print(f"bench: estimate: {est['tasks']} tasks ({est['cached']} cached) on {args.workers or 1} worker(s): "
          f"about {_minutes(est['seconds'])} ({est['source']})", file=sys.stderr)
    t_run = time.perf_counter()
    df = run_benchmark(scenes, out=out, matchers=args.matchers, refiners=args.methods, effects=args.effects,
                       scheduler=args.scheduler, workers=args.workers, scale=scale, seed=args.seed, fresh=args.fresh)
    took = time.perf_counter() - t_run
    print(f"bench: the benchmark took {_minutes(took)} (estimate {_minutes(est['seconds'])}, ratio "
          f"{took / max(est['seconds'], 1e-9):.2f})", file=sys.stderr)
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
