"""The README gallery: one before/after strip per effect (fog, bokeh, star), one command.

    .venv/bin/python benchmarks/gallery.py [--out docs/img/gallery] [--width 480]

Everything comes from the public API on the Middlebury Motorcycle pair (real data,
``reference.data.motorcycle()``), with its ground-truth disparity (holes filled by the
``scanline`` refinement) and its calibration, so the strips show the effects rather than a
matcher's errors; ``--matched`` uses the default matcher + the thesis' refinement of each
effect instead (segment-median for fog, joint-bilateral for bokeh and stars). Writes
``fog.png``, ``bokeh.png``, ``star.png`` (input | effect, side by side) and
``gallery.json`` (parameters, date, timings) into the output folder. About 15 s on 2 cores.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
# benchmarks/evaluation.py would shadow the evaluation package: import from the repository root
sys.path[:] = [str(ROOT)] + [p for p in sys.path if Path(p or ".").resolve() != ROOT / "benchmarks"]


def strip(images, *, width: int, gap: int = 6) -> np.ndarray:
    """Images side by side, each resized to ``width`` pixels, white gaps (linear RGB)."""
    import cv2

    h0, w0 = images[0].shape[:2]
    height = round(h0 * width / w0)
    cells = [cv2.resize(np.clip(im, 0, 1).astype(np.float32), (width, height), interpolation=cv2.INTER_AREA)
             for im in images]
    white = np.ones((height, gap, 3), np.float32)
    out = [cells[0]]
    for c in cells[1:]:
        out += [white, c]
    return np.concatenate(out, axis=1)


def night_version(image: np.ndarray) -> np.ndarray:
    """Spots that clip when the exposure is doubled set to 1.0, the rest darkened ×0.08."""
    return np.where((2 * image >= 1).all(axis=2, keepdims=True), 1.0, 0.08 * image).astype(np.float32)


def render(matched: bool = False) -> tuple[dict, dict]:
    """``{name: (before, after)}`` and the parameters used."""
    from evaluation.effects import default_params
    from reference.bokeh import render_bokeh
    from reference.data import motorcycle
    from reference.fog import fog
    from reference.refine import refine
    from reference.star import star
    from reference.stereo import match

    scene = motorcycle()
    left, cam = scene.left, scene.camera
    if matched:
        raw = match(left, scene.right, max_disparity=scene.max_disparity())
        disp = {e: refine(raw, left, method=m) for e, m in
                (("fog", "segment-median"), ("bokeh", "joint-bilateral"), ("star", "joint-bilateral"))}
        star_disp = disp["star"]
    else:
        dense = refine(scene.disparity, left, method="scanline")
        disp = {"fog": dense, "bokeh": dense}
        star_disp = scene.disparity  # holes stay invalid: highlights there use the neighbourhood fallback
    params: dict = {"depth": "matched (default SGM) + refinement" if matched else "ground truth, scanline-filled"}
    out: dict = {}
    timings: dict = {}

    t = time.perf_counter()
    fog_params = dict(default_params("fog", scene), air=(0.8, 0.82, 0.85), omega=0.3)
    fog_params["density_per_m"] *= 1.5
    out["fog"] = (left, fog(left, cam.depth(disp["fog"]), camera=cam, **fog_params))
    params["fog"] = {k: (list(v) if isinstance(v, tuple) else v) for k, v in fog_params.items()}
    timings["fog"] = time.perf_counter() - t

    t = time.perf_counter()
    bokeh_params = dict(f_number=1.0, sensor_width_mm=54.0, focus_point=(330, 250), seed=0)  # same view, 1.5× the blur of 36 mm
    res = render_bokeh(left, cam.depth(disp["bokeh"]), camera=cam, **bokeh_params)
    out["bokeh"] = (left, res.image)
    params["bokeh"] = dict(bokeh_params, focus_point=list(bokeh_params["focus_point"]),
                           focus_depth_m=float(res.focus_depth_m), max_coc_px=float(res.coc_px.max()))
    timings["bokeh"] = time.perf_counter() - t

    t = time.perf_counter()
    night = night_version(left)
    star_params = dict(texture="blades:6", strength=2.0, seed=0)
    stars, hs = star(night, star_disp, return_highlights=True, **star_params)
    out["star"] = (night, stars)
    params["star"] = dict(star_params, input="night version (clipped spots at 1, rest ×0.08)", highlights=len(hs))
    timings["star"] = time.perf_counter() - t
    params["timings_s"] = {k: round(v, 2) for k, v in timings.items()}
    return out, params


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", type=Path, default=ROOT / "docs" / "img" / "gallery", help="output folder")
    ap.add_argument("--width", type=int, default=400, help="width of each image in a strip (px)")
    ap.add_argument("--matched", action="store_true", help="depth from matching + refinement instead of ground truth")
    args = ap.parse_args(argv)
    os.environ.setdefault("STEREOFX_QUIET", "1")
    from reference.io import write_image, write_json

    t0 = time.perf_counter()
    images, params = render(args.matched)
    args.out.mkdir(parents=True, exist_ok=True)
    for name, (before, after) in images.items():
        path = write_image(args.out / f"{name}.png", strip([before, after], width=args.width))
        print(path)
    params.update(date=datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%d %H:%M UTC"),
                  command="python benchmarks/gallery.py" + (" --matched" if args.matched else ""),
                  total_s=round(time.perf_counter() - t0, 1))
    write_json(args.out / "gallery.json", params)
    print(f"gallery written to {args.out} in {params['total_s']} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
