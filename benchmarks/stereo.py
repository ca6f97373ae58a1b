"""Stereo matching benchmark: our matchers against OpenCV SGBM (all modes) and CNES Pandora census-SGM.

Run as ``.venv/bin/python benchmarks/stereo.py`` (``--quick`` for fewer repeats). Every
method runs in the same process on the same pairs, interleaved round by round; the time
reported is the best of the rounds (the machine is shared, so the minimum is the most
repeatable figure), quality is bad-2.0: the share of pixels with ground truth whose
disparity is off by more than 2 px, over *all* pixels with ground truth, after the same
simple hole fill (:func:`reference.refine.scanline.scanline_fill`) for every method.

Pairs: the real Middlebury 2014 Motorcycle pair at 741×500 (ground truth from
scikit-image), and two synthetic 450×375 pairs made here with numpy: textured layers
(a slanted background plane, rectangles, a disc, thin bars) rendered into both views with
exact disparity, a 3 % gain difference and noise between the views.

Writes ``benchmarks/results/stereo.md`` (a Markdown table with machine, date, command
and the ratios against the peers measured in this run) and prints it.
"""

from __future__ import annotations

import argparse
import os
import shutil
import sys
import tempfile
import time
from datetime import datetime, timezone
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
os.environ.setdefault("STEREOFX_QUIET", "1")

from reference import io  # noqa: E402
from reference.refine.scanline import scanline_fill  # noqa: E402
from reference.stereo import match  # noqa: E402

MAX_DISPARITY = 63  # labels 0…63: 64 levels for everyone (OpenCV numDisparities = 64)


# ----------------------------------------------------------------------------- synthetic pairs
def _texture(rng, h, w):
    """Multi-scale noise texture in [0.05, 0.95] (linear light)."""
    import cv2

    t = np.zeros((h, w, 3), np.float32)
    for sigma, amp in ((0.0, 0.35), (1.5, 0.5), (4.0, 0.6), (12.0, 0.5)):
        n = rng.standard_normal((h, w, 3)).astype(np.float32)
        if sigma:
            n = cv2.GaussianBlur(n, (0, 0), sigma)
            n /= n.std() + 1e-6
        t += amp * n
    t = (t - t.min()) / (t.max() - t.min())
    return (0.05 + 0.9 * t).astype(np.float32)


def synthetic_pair(seed: int, width: int = 450, height: int = 375):
    """``(left, right, disparity, thin)``: layered scene, exact disparity (x_right = x_left − d),
    ``thin`` the mask of the 3–5 px wide bars as seen in the left image."""
    import cv2

    rng = np.random.default_rng(seed)
    h, w = height, width
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    # Layers in left-image coordinates: (support mask, (a, b, c) with d = a + b·x + c·y, texture).
    layers = [(np.ones((h, w), bool), (6.0 + 4 * rng.random(), 0.01 * rng.random(), 0.02 * rng.random()),
               _texture(rng, h, w))]
    for _ in range(3):
        x0, y0 = rng.integers(20, w - 160), rng.integers(20, h - 140)
        rw, rh = rng.integers(60, 150), rng.integers(50, 120)
        mask = (xx >= x0) & (xx < x0 + rw) & (yy >= y0) & (yy < y0 + rh)
        layers.append((mask, (float(rng.uniform(16, 40)), 0.0, 0.0), _texture(rng, h, w)))
    cx, cy, r = rng.uniform(100, w - 100), rng.uniform(80, h - 80), rng.uniform(30, 60)
    layers.append(((xx - cx) ** 2 + (yy - cy) ** 2 < r * r, (float(rng.uniform(40, 52)), 0.0, 0.0),
                   _texture(rng, h, w)))
    bars = []
    for _ in range(2):  # thin bars, 3–5 px wide: the structures SGM tends to lose
        x0, bw = rng.integers(40, w - 40), int(rng.integers(3, 6))
        mask = (xx >= x0) & (xx < x0 + bw) & (yy >= rng.integers(0, h // 3))
        layers.append((mask, (float(rng.uniform(50, 58)), 0.0, 0.0), _texture(rng, h, w)))
        bars.append(mask)
    left = np.zeros((h, w, 3), np.float32)
    disp = np.zeros((h, w), np.float32)
    for mask, (a, b, c), tex in layers:  # nearer layers are listed later and have larger d
        dl = a + b * xx + c * yy
        left[mask], disp[mask] = tex[mask], dl[mask]
    right = np.zeros((h, w, 3), np.float32)
    best_r = np.full((h, w), -np.inf, np.float32)
    for k, (mask, (a, b, c), tex) in enumerate(layers):
        xl = ((xx + a + c * yy) / (1.0 - b)).astype(np.float32)  # solves x_l = x_r + d(x_l, y)
        dl = a + b * xl + c * yy
        xi = np.round(xl).astype(int)
        inside = (xi >= 0) & (xi < w)
        cover = np.zeros((h, w), bool)
        cover[inside] = mask[yy.astype(int)[inside], xi[inside]]
        if k == 0:
            cover[:] = True  # the background plane extends past the left image's border
        take = cover & (dl > best_r)
        samp = cv2.remap(tex, xl, yy, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)
        right[take], best_r[take] = samp[take], dl[take]
    right = 0.97 * right + 0.01
    left += rng.normal(0, 0.004, left.shape).astype(np.float32)
    right += rng.normal(0, 0.004, right.shape).astype(np.float32)
    thin = np.logical_or.reduce(bars) & (disp >= 50)
    return np.clip(left, 0, 1), np.clip(right, 0, 1), disp, thin


# ----------------------------------------------------------------------------- peers
class PandoraPeer:
    """CNES Pandora with its documented census-SGM pipeline (census 5×5, libSGM P1=8/P2=32,
    WTA, V-fit sub-pixel, 3×3 median, accurate cross-check). Pandora reads images from
    files, so the grey inputs are written once as TIFF before timing (reading them back is
    inside the timed call, a few ms)."""

    def __init__(self, tmp: Path):
        import logging

        import pandora

        logging.getLogger("transitions").setLevel(logging.ERROR)
        logging.getLogger("transitions.core").setLevel(logging.ERROR)
        pandora.import_plugin()
        self.tmp = tmp

    def prepare(self, name, left, right):
        import cv2

        from reference.stereo.opencv import _to_u8

        for side, img in (("l", left), ("r", right)):
            cv2.imwrite(str(self.tmp / f"{name}_{side}.tif"), cv2.cvtColor(_to_u8(img), cv2.COLOR_BGR2GRAY))

    def __call__(self, name, max_disparity):
        import pandora
        from pandora.check_configuration import check_conf
        from pandora.constants import Criteria
        from pandora.img_tools import create_dataset_from_inputs
        from pandora.state_machine import PandoraMachine

        cfg_user = {
            "input": {"left": {"img": str(self.tmp / f"{name}_l.tif"), "disp": [-max_disparity, 0], "nodata": -9999},
                      "right": {"img": str(self.tmp / f"{name}_r.tif"), "nodata": -9999}},
            "pipeline": {
                "matching_cost": {"matching_cost_method": "census", "window_size": 5, "subpix": 1},
                "optimization": {"optimization_method": "sgm", "overcounting": False,
                                 "penalty": {"P1": 8, "P2": 32, "p2_method": "constant",
                                             "penalty_method": "sgm_penalty"}},
                "disparity": {"disparity_method": "wta", "invalid_disparity": "NaN"},
                "refinement": {"refinement_method": "vfit"},
                "filter": {"filter_method": "median", "filter_size": 3},
                "validation": {"validation_method": "cross_checking_accurate"},
            },
        }
        machine = PandoraMachine()
        cfg = check_conf(cfg_user, machine)
        left = create_dataset_from_inputs(cfg["input"]["left"])
        right = create_dataset_from_inputs(cfg["input"]["right"])
        out, _ = pandora.run(machine, left, right, cfg)
        d = -out["disparity_map"].values.astype(np.float32)  # Pandora: x_right = x_left + d
        d[(out["validity_mask"].values & int(Criteria.PANDORA_MSK_PIXEL_INVALID)) > 0] = np.nan
        return d


# ----------------------------------------------------------------------------- run
OURS = ["default", "sgm4", "isgm"]
OPENCV = ["opencv-sgbm-3way", "opencv-sgbm", "opencv-hh", "opencv-hh4"]


def bad2(d, gt) -> float:
    known = np.isfinite(gt)
    return 100.0 * float(np.mean(np.abs(scanline_fill(d)[known] - gt[known]) > 2.0))


def machine_text() -> str:
    """The machine, described as every benchmark describes it (:mod:`evaluation.machine`)."""
    from evaluation.machine import machine_text

    return machine_text()


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="fewer repeats (2 rounds, Pandora once)")
    ap.add_argument("--rounds", type=int, default=7, help="timing rounds for our and OpenCV's matchers")
    ap.add_argument("--pandora-rounds", type=int, default=2, help="timing rounds for Pandora (slow)")
    ap.add_argument("--no-pandora", action="store_true", help="skip the Pandora peer")
    ap.add_argument("--output", default=str(ROOT / "benchmarks" / "results" / "stereo.md"))
    args = ap.parse_args(argv)
    rounds = 2 if args.quick else args.rounds
    prounds = 1 if args.quick else args.pandora_rounds

    from reference.data import motorcycle

    s = motorcycle()
    pairs = {"Motorcycle 741×500": (s.left, s.right, s.disparity, None)}
    for seed in (1, 2):
        pairs[f"synthetic #{seed} 450×375"] = synthetic_pair(seed)
    tmp = Path(tempfile.mkdtemp(prefix="stereofx-bench-"))
    methods = OURS + OPENCV
    pandora = None
    if not args.no_pandora:
        try:
            pandora = PandoraPeer(tmp)
        except ImportError as exc:
            print(f"Pandora peer unavailable ({exc}); install the 'evaluation' extra", file=sys.stderr)
    times: dict = {}
    cpu: dict = {}
    quality: dict = {}
    invalid: dict = {}
    thin_q: dict = {}
    try:
        for pname, (left, right, gt, thin) in pairs.items():
            print(f"{pname}: warming up", file=sys.stderr)
            for m in methods:  # warm-up: JIT caches, OpenCV threads
                match(left[:64, :128], right[:64, :128], method=m, max_disparity=32)
            for r in range(rounds):
                for m in methods:
                    t0, c0 = time.perf_counter(), time.process_time()
                    d = match(left, right, method=m, max_disparity=MAX_DISPARITY)
                    dt, dc = time.perf_counter() - t0, time.process_time() - c0
                    times[(pname, m)] = min(dt, times.get((pname, m), np.inf))
                    cpu[(pname, m)] = min(dc, cpu.get((pname, m), np.inf))
                    if r == 0:
                        quality[(pname, m)] = bad2(d, gt)
                        invalid[(pname, m)] = 100.0 * float(np.isnan(d).mean())
                        if thin is not None:
                            thin_q[(pname, m)] = bad2(d, np.where(thin, gt, np.nan))
            if pandora is not None:
                key = pname.split()[0] + pname.split()[1]
                pandora.prepare(key, left, right)
                for r in range(prounds):
                    t0, c0 = time.perf_counter(), time.process_time()
                    d = pandora(key, MAX_DISPARITY)
                    dt, dc = time.perf_counter() - t0, time.process_time() - c0
                    times[(pname, "pandora")] = min(dt, times.get((pname, "pandora"), np.inf))
                    cpu[(pname, "pandora")] = min(dc, cpu.get((pname, "pandora"), np.inf))
                    if r == 0:
                        quality[(pname, "pandora")] = bad2(d, gt)
                        invalid[(pname, "pandora")] = 100.0 * float(np.isnan(d).mean())
                        if thin is not None:
                            thin_q[(pname, "pandora")] = bad2(d, np.where(thin, gt, np.nan))
            print(f"{pname}: done", file=sys.stderr)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    all_methods = methods + (["pandora"] if pandora is not None else [])
    text = report(pairs, all_methods, times, cpu, quality, invalid, thin_q, rounds, prounds, argv)
    io.write_text(args.output, text, parents=True)
    print(text)
    return 0


NAMES = {"default": "ours: default (SGM 8 paths, census 5×5)", "sgm4": "ours: SGM 4 paths", "isgm": "ours: iSGM",
         "opencv-sgbm-3way": "OpenCV SGBM_3WAY", "opencv-sgbm": "OpenCV SGBM", "opencv-hh": "OpenCV HH (8 paths)",
         "opencv-hh4": "OpenCV HH4", "pandora": "CNES Pandora census-SGM"}


def report(pairs, methods, times, cpu, quality, invalid, thin_q, rounds, prounds, argv) -> str:
    lines = ["# Stereo matching benchmark", "",
             f"- date: {datetime.now(timezone.utc).strftime('%Y-%m-%d %H:%M UTC')}",
             f"- machine: {machine_text()}",
             f"- command: `{' '.join(['.venv/bin/python', 'benchmarks/stereo.py', *(argv or sys.argv[1:])])}`",
             f"- disparities 0…{MAX_DISPARITY} (64 levels) for every method; time = best of {rounds} interleaved "
             f"rounds ({prounds} for Pandora); bad-2.0 over all pixels with ground truth after the same scanline "
             f"hole fill; 'invalid' = share of NaN before filling.",
             "- ratios: time ÷ OpenCV SGBM_3WAY's time and bad-2 ÷ Pandora's bad-2 on the same pair in this run.",
             "- 'CPU (s)': processor time of the call summed over its threads (best round): less sensitive to "
             "other jobs on a shared machine than the wall time.",
             "- 'thin bars': bad-2.0 on the pixels of the 3–5 px wide bars only (synthetic pairs), where a "
             "coarse-to-fine search (iSGM) is meant to help.",
             ""]
    for pname in pairs:
        base_t = times.get((pname, "opencv-sgbm-3way"))
        base_q = quality.get((pname, "pandora"))
        has_thin = any(k[0] == pname for k in thin_q)
        base_c = cpu.get((pname, "opencv-sgbm-3way"))
        lines += [f"## {pname}", "", "| method | bad-2.0 (%) | invalid (%) | time (s) | time ÷ SGBM_3WAY | CPU (s) | "
                  "CPU ÷ SGBM_3WAY | bad-2 ÷ Pandora |" + (" thin bars bad-2.0 (%) |" if has_thin else ""),
                  "| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: |" + (" ---: |" if has_thin else "")]
        for m in methods:
            if (pname, m) not in times:
                continue
            t, q = times[(pname, m)], quality[(pname, m)]
            rq = f"{q / base_q:.2f}" if base_q else "–"
            c = cpu[(pname, m)]
            row = (f"| {NAMES.get(m, m)} | {q:.2f} | {invalid[(pname, m)]:.1f} | {t:.3f} | {t / base_t:.1f}× | "
                   f"{c:.3f} | {c / base_c:.1f}× | {rq} |")
            if has_thin:
                row += f" {thin_q[(pname, m)]:.1f} |"
            lines.append(row)
        lines.append("")
    # Verdict on the goal.
    lines += ["## Goal: Pandora's quality at ≤ 3× SGBM_3WAY's time", ""]
    for pname in pairs:
        t = times[(pname, "default")] / times[(pname, "opencv-sgbm-3way")]
        tc = cpu[(pname, "default")] / cpu[(pname, "opencv-sgbm-3way")]
        q = quality[(pname, "default")]
        qp = quality.get((pname, "pandora"))
        qs = quality[(pname, "opencv-sgbm-3way")]
        speed = "met" if t <= 3.0 else "not met"
        if qp is None:
            qual = "Pandora not measured"
        else:
            qual = "met" if q <= qp * 1.05 else "not met"
            qual += f" (ours {q:.2f} % vs Pandora {qp:.2f} %)"
        lines.append(f"- {pname}: time {t:.1f}× SGBM_3WAY (CPU {tc:.1f}×) — {speed}; quality {qual}; "
                     f"vs SGBM_3WAY {q:.2f} % vs {qs:.2f} %.")
    lines.append("")
    return "\n".join(lines)


if __name__ == "__main__":
    raise SystemExit(main())
