"""Full-size photos: peak memory and whole-process time of every command at 1, 4 and 12 MP.

Run as ``.venv/bin/python benchmarks/scale.py`` (``--sizes 1 4`` for fewer sizes,
``--timeout`` per process). The pair is the real Middlebury Motorcycle pair
(``skimage.data.stereo_motorcycle()``, 741×500) upscaled (bicubic, in its 8-bit sRGB
encoding) to about 1, 4 and 12 megapixels, searched over disparities ``0 … 10 %`` of the
width. Each command runs as its own process, one at a time, as a user would run it:
peak RSS is the child's ``ru_maxrss`` (``os.wait4``), time is the wall time from start to
exit (interpreter start, imports, JIT cache loading, reading and writing files included).
A process running OpenCV's SGBM_3WAY on the same files (read, match, write a PFM) is
measured in the same run and every time is also given as a ratio to it.

- ``depth``: ``stereofx depth`` with the default matcher, and with ``--scale 0.5``;
  bad-2.0 after scaling the disparity back to 741×500 (nearest sampling, values ÷ the
  upscale factor), over all pixels with ground truth after the same scanline hole fill
  as benchmarks/stereo.py; "kernel" = the in-process :func:`reference.stereo.match` call
  (same pair, same range) for the default matcher and SGBM_3WAY.
- ``refine``: ``stereofx refine`` of the default matcher's disparity, every strategy
  (matting with strokes drawn from the ground truth: a line every 1/16 of the height).
- ``fog``, ``bokeh`` (circle, CoC up to 1 % of the width), ``star``: with the disparity
  given (``--disparity`` = the scanline-filled matcher output, ``--refine none``).

A process is stopped past ``--timeout`` seconds or ``--rss-cap`` (the machine is shared);
such rows say so. Writes ``benchmarks/results/scale.md`` and prints it.

``--only KEY ...`` runs a subset beside the SGBM_3WAY process (keys: ``depth``, ``half``
(``--scale 0.5``), ``fog``, ``bokeh``, ``star`` and refinement names); without ``depth`` an
existing ``raw.pfm`` in the ``--work`` folder is reused. A size is megapixels or ``WxH``
(e.g. ``671x555``, Reindeer's size).
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import threading
import time
from datetime import datetime, timezone
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
os.environ.setdefault("STEREOFX_QUIET", "1")

PY = sys.executable

SGBM_SCRIPT = r"""
import sys, cv2, numpy as np
left, right, out, nd = sys.argv[1], sys.argv[2], sys.argv[3], int(sys.argv[4])
a, b = cv2.imread(left), cv2.imread(right)
num = int(np.ceil((nd + 1) / 16.0) * 16)
m = cv2.StereoSGBM_create(minDisparity=0, numDisparities=num, blockSize=5, P1=8 * 3 * 25, P2=32 * 3 * 25,
                          disp12MaxDiff=1, preFilterCap=63, uniquenessRatio=10, speckleWindowSize=100,
                          speckleRange=2, mode=cv2.STEREO_SGBM_MODE_SGBM_3WAY)
d = m.compute(a, b).astype(np.float32) / 16.0
d[d < 0] = np.inf
with open(out, "wb") as f:
    f.write(b"Pf\n%d %d\n-1\n" % (d.shape[1], d.shape[0]))
    f.write(np.ascontiguousarray(d[::-1]).astype("<f4").tobytes())
"""


def machine_text() -> str:
    from evaluation.machine import machine_text as describe

    return describe(load=False)


def load_text() -> str:
    return "/".join(f"{v:.1f}" for v in os.getloadavg())


# A child's ru_maxrss starts at its parent's RSS when it execs (Linux keeps the old mm's high-water
# mark), so the command runs under this small launcher, which reports the grandchild's own peak
# and CPU time on the pipe whose descriptor is its first argument.
LAUNCHER = r"""
import os, subprocess, sys
p = subprocess.Popen(sys.argv[2:])
_, status, u = os.wait4(p.pid, 0)
os.write(int(sys.argv[1]), b"%d %f\n" % (u.ru_maxrss, u.ru_utime + u.ru_stime))
sys.exit(os.waitstatus_to_exitcode(status) % 256)
"""


def run_process(cmd, *, timeout: float, rss_cap: int) -> dict:
    """Run ``cmd``; wall time, peak RSS (``ru_maxrss``), CPU time, exit status, last stderr line."""
    import psutil

    err = tempfile.TemporaryFile()
    env = dict(os.environ, STEREOFX_QUIET="1")
    rfd, wfd = os.pipe()
    t0 = time.perf_counter()
    p = subprocess.Popen([PY, "-c", LAUNCHER, str(wfd), *cmd], stdout=subprocess.DEVNULL, stderr=err, env=env,
                         pass_fds=(wfd,))
    os.close(wfd)
    stopped = []

    def watch():
        try:
            proc = psutil.Process(p.pid)
            while p.returncode is None:
                rss = sum(c.memory_info().rss for c in [proc, *proc.children(recursive=True)])
                if rss > rss_cap or time.perf_counter() - t0 > timeout:
                    stopped.append(f"stopped above {rss_cap / 2**30:.0f} GB" if rss > rss_cap
                                   else f"stopped after {timeout:.0f} s")
                    for c in [*proc.children(recursive=True), proc]:  # the command, then the launcher
                        c.kill()
                    return
                time.sleep(0.1)
        except psutil.NoSuchProcess:
            return

    th = threading.Thread(target=watch, daemon=True)
    th.start()
    _, status, usage = os.wait4(p.pid, 0)
    wall = time.perf_counter() - t0
    p.returncode = os.waitstatus_to_exitcode(status)
    th.join(timeout=1)
    with os.fdopen(rfd, "rb") as f:
        report = f.read().split()
    # a stopped command never reports: its peak until then is the launcher tree's (floor: ours)
    rss_kb, cpu = (int(report[0]), float(report[1])) if len(report) == 2 else (
        usage.ru_maxrss, usage.ru_utime + usage.ru_stime)
    err.seek(0)
    lines = [ln for ln in err.read().decode("utf-8", "replace").splitlines() if ln.strip()]
    return {"time": wall, "rss": rss_kb * 1024, "cpu": cpu, "rc": p.returncode,
            "note": stopped[0] if stopped else "", "err": lines[-1] if lines else ""}


def parse_size(text: str):
    """``"12"`` → 12.0 megapixels; ``"671x555"`` → (671, 555) pixels."""
    if "x" in str(text):
        w, h = str(text).lower().split("x")
        return int(w), int(h)
    return float(text)


def size_name(size) -> str:
    return f"{size[0]}x{size[1]}" if isinstance(size, tuple) else f"{size:g}mp"


def make_pair(folder: Path, megapixels):
    """Motorcycle resized to about ``megapixels`` (or to ``(W, H)``): writes im0.png, im1.png;
    returns (W, H, factor), factor the horizontal scale (disparities scale with it)."""
    import cv2
    import skimage.data

    left, right, _ = skimage.data.stereo_motorcycle()
    h0, w0 = left.shape[:2]
    if isinstance(megapixels, tuple):
        w, h = megapixels
    else:
        f = (megapixels * 1e6 / (w0 * h0)) ** 0.5
        w, h = int(round(w0 * f)), int(round(h0 * f))
    folder.mkdir(parents=True, exist_ok=True)
    for name, img in (("im0.png", left), ("im1.png", right)):
        up = cv2.resize(img, (w, h), interpolation=cv2.INTER_CUBIC)
        cv2.imwrite(str(folder / name), up[..., ::-1])
    # matting strokes from the ground truth (what a user would mark): a line every 1/16 of the
    # height, 255 on the near half of the scene, 0 on the far third, 128 unmarked
    from reference.data import motorcycle

    gt = motorcycle().disparity
    near, far = np.nanpercentile(gt, 50), np.nanpercentile(gt, 33)
    strokes = np.full(gt.shape, 128, np.uint8)
    rows = np.zeros(gt.shape, bool)
    rows[h0 // 32::max(1, h0 // 16)] = True
    strokes[rows & (gt >= near)] = 255
    strokes[rows & (gt <= far)] = 0
    cv2.imwrite(str(folder / "scribbles0.png"), cv2.resize(strokes, (w, h), interpolation=cv2.INTER_NEAREST))
    return w, h, w / w0


def bad2_back(path, factor, gt) -> float:
    """bad-2.0 at 741×500 of a disparity written at the upscaled size."""
    import cv2

    from reference import io
    from reference.refine.scanline import scanline_fill

    d = io.read_disparity(path)
    h0, w0 = gt.shape
    back = cv2.resize(d, (w0, h0), interpolation=cv2.INTER_NEAREST) / np.float32(factor)  # factor: horizontal
    known = np.isfinite(gt)
    return 100.0 * float(np.mean(np.abs(scanline_fill(back)[known] - gt[known]) > 2.0))


def kernel_times(folder: Path, max_disparity: int) -> dict:
    """In-process time of the matching call alone (images already in memory)."""
    from reference import io
    from reference.stereo import match

    left, right = io.read_image(folder / "im0.png"), io.read_image(folder / "im1.png")
    out = {}
    for method in ("opencv-sgbm-3way", "default"):
        t0 = time.perf_counter()
        match(left, right, method=method, max_disparity=max_disparity)
        out[method] = time.perf_counter() - t0
    return out


def bench_size(mp: float, work: Path, args, gt) -> dict:
    from reference import io
    from reference.refine import REFINERS
    from reference.refine.scanline import scanline_fill

    folder = work / size_name(mp)
    w, h, factor = make_pair(folder, mp)
    only = set(args.only) if args.only else None

    def wanted(key):
        return only is None or key in only

    D = int(round(0.1 * w))
    l, r = str(folder / "im0.png"), str(folder / "im1.png")
    sfx = [PY, "-m", "stereofx"]
    rows = []

    def run(label, cmd, group, timeout=None):
        res = run_process(cmd, timeout=timeout or args.timeout, rss_cap=int(args.rss_cap * 2**30))
        res.update(label=label, group=group)
        print(f"{w}×{h}: {label}: {res['time']:.1f} s ({res['cpu']:.1f} CPU-s), {res['rss'] / 2**30:.2f} GB, "
              f"rc {res['rc']} {res['note']} "
              f"{res['err'] if res['rc'] else ''} (load {load_text()})", file=sys.stderr, flush=True)
        rows.append(res)
        return res

    run("OpenCV SGBM_3WAY (process)", [PY, "-c", SGBM_SCRIPT, l, r, str(folder / "sgbm.pfm"), str(D)], "depth",
        timeout=args.depth_timeout or args.timeout)
    raw = folder / "raw.pfm"
    dt = args.depth_timeout or args.timeout
    reused = ""
    if wanted("depth") or not raw.exists():
        res = run("depth (default matcher)", [*sfx, "depth", l, r, "-o", str(raw), "--max-disparity", str(D)],
                  "depth", timeout=dt)
        res["bad2"] = bad2_back(raw, factor, gt) if res["rc"] == 0 else None
    else:
        reused = f"refinements and effects use the existing {raw} (not rerun)"
    if wanted("half"):
        half = folder / "half.pfm"
        res = run("depth --scale 0.5", [*sfx, "depth", l, r, "-o", str(half), "--max-disparity", str(D), "--scale",
                                        "0.5"], "depth", timeout=dt)
        res["bad2"] = bad2_back(half, factor, gt) if res["rc"] == 0 else None
    rows[0]["bad2"] = bad2_back(folder / "sgbm.pfm", factor, gt) if rows[0]["rc"] == 0 else None
    if not raw.exists():
        return {"size": (w, h), "D": D, "rows": rows, "kernel": {}, "note": reused}
    dense = folder / "dense.pfm"
    io.write_disparity(dense, scanline_fill(io.read_disparity(raw)))
    given = ["--disparity", str(dense), "--refine", "none"]
    if wanted("fog"):
        run("fog", [*sfx, "fog", l, r, "-o", str(folder / "fog.png"), *given], "effect")
    fx, fy = int(370 * factor), int(250 * factor)  # the engine
    if wanted("bokeh"):
        run("bokeh (circle, CoC ≤ 1 % of the width)",
            [*sfx, "bokeh", l, r, "-o", str(folder / "bokeh.png"), *given, "--aperture", "circle",
             "--max-blur-px", f"{0.01 * w:.1f}", "--focus-point", f"{fx},{fy}"], "effect")
    if wanted("star"):
        run("star", [*sfx, "star", l, r, "-o", str(folder / "star.png"), *given], "effect")
    for method in sorted(REFINERS):
        if not wanted(method):
            continue
        extra = ["--scribbles", str(folder / "scribbles0.png")] if method.startswith("matting") else []
        run(f"refine {method}", [*sfx, "refine", str(raw), l, "-o", str(folder / f"ref_{method}.pfm"), "--method",
                                 method, *extra], "refine", timeout=args.refine_timeout or args.timeout)
    kernel = kernel_times(folder, D) if args.kernel and wanted("depth") else {}
    return {"size": (w, h), "D": D, "rows": rows, "kernel": kernel, "note": reused}


def report(results, args, argv, started) -> str:
    lines = ["# Full-size photos: memory and whole-process time at 1, 4 and 12 MP", "",
             f"- date: {started} – {datetime.now(timezone.utc).strftime('%H:%M UTC')}",
             f"- machine: {machine_text()}; load average (1/5/15 min) at the start {args.load_start}, "
             f"at the end {load_text()} (a shared machine: other jobs ran beside this one)",
             f"- command: `{' '.join(['.venv/bin/python', 'benchmarks/scale.py', *argv])}`",
             "- pair: Middlebury Motorcycle (scikit-image) upscaled bicubically to each size; disparities "
             "0 … 10 % of the width. Every row is one process, run one at a time: peak RSS = the child's "
             "`ru_maxrss` (through a small launcher, so it is not floored at this script's RSS), time = wall time "
             "from start to exit, CPU = the command's user + system CPU seconds (less sensitive to other jobs on "
             "a shared machine; both cores count). Ratios: ÷ the OpenCV SGBM_3WAY process of the same size in "
             "this run.",
             "- bad-2.0: after scaling the disparity back to 741×500, over all pixels with ground truth after the "
             "same scanline fill (benchmarks/stereo.py). Refinements get the default matcher's disparity; fog, "
             "bokeh and star get it scanline-filled (`--disparity … --refine none`).",
             f"- a process past {args.timeout:.0f} s ({args.depth_timeout or args.timeout:.0f} s for matching, "
             f"{args.refine_timeout or args.timeout:.0f} s for a refinement) or "
             f"{args.rss_cap:g} GB is stopped (shared machine); its peak RSS is the peak until then.", ""]
    for res in results:
        w, h = res["size"]
        base = next((r for r in res["rows"] if r["label"].startswith("OpenCV")), None)
        bt = base["time"] if base and base["rc"] == 0 else None
        bc = base["cpu"] if base and base["rc"] == 0 else None
        lines += [f"## {w}×{h} ({w * h / 1e6:.1f} MP), disparities 0…{res['D']}", "",
                  *([f"({res['note']})", ""] if res.get("note") else []),
                  "| command | peak RSS (GB) | time (s) | time ÷ SGBM_3WAY process | CPU (s) | CPU ÷ SGBM_3WAY "
                  "| bad-2.0 (%) | status |",
                  "| --- | ---: | ---: | ---: | ---: | ---: | ---: | --- |"]
        for r in res["rows"]:
            status = "ok" if r["rc"] == 0 else (r["note"] or f"exit {r['rc']}: {r['err'][:140]}")
            ratio = f"{r['time'] / bt:.1f}×" if bt else "–"
            b2 = f"{r['bad2']:.2f}" if r.get("bad2") is not None else ""
            cratio = f"{r['cpu'] / bc:.1f}×" if bc else "–"
            lines.append(f"| {r['label']} | {r['rss'] / 2**30:.2f} | {r['time']:.1f} | {ratio} | {r['cpu']:.1f} | "
                         f"{cratio} | {b2} | {status} |")
        if res["kernel"]:
            k = res["kernel"]
            lines += ["", f"Kernel only (in-process `match`, images in memory): default {k['default']:.1f} s, "
                      f"SGBM_3WAY {k['opencv-sgbm-3way']:.1f} s "
                      f"({k['default'] / k['opencv-sgbm-3way']:.1f}×)."]
        lines.append("")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--sizes", type=parse_size, nargs="+", default=[1.0, 4.0, 12.0], help="megapixels, or WxH")
    ap.add_argument("--only", nargs="+", default=None,
                    help="run only these rows beside SGBM_3WAY: depth half fog bokeh star <refinement names>")
    ap.add_argument("--timeout", type=float, default=300.0, help="seconds before a process is stopped")
    ap.add_argument("--depth-timeout", type=float, default=None, help="the same for matching (default --timeout)")
    ap.add_argument("--refine-timeout", type=float, default=None, help="the same for the refinements (default --timeout)")
    ap.add_argument("--rss-cap", type=float, default=8.0, help="GB of RSS before a process is stopped")
    ap.add_argument("--no-kernel", dest="kernel", action="store_false", help="skip the in-process kernel timing")
    ap.add_argument("--work", default=None, help="folder for the pairs and outputs (default: a temporary one)")
    ap.add_argument("--output", default=str(ROOT / "benchmarks" / "results" / "scale.md"))
    argv = list(sys.argv[1:] if argv is None else argv)
    args = ap.parse_args(argv)
    args.load_start = load_text()
    started = datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    from reference import io
    from reference.data import motorcycle

    gt = motorcycle().disparity
    with tempfile.TemporaryDirectory(prefix="stereofx-scale-") as tmp:
        work = Path(args.work) if args.work else Path(tmp)
        results = []
        for mp in args.sizes:  # the report is rewritten after each size: a long run keeps what it measured
            results.append(bench_size(mp, work, args, gt))
            text = report(results, args, argv, started)
            io.write_text(args.output, text, parents=True)
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
