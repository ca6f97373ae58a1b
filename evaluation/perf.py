"""Speed of every stage next to its peers, measured in the same run, and the thesis' times.

Peers (what a user would otherwise reach for):

* matching — OpenCV ``StereoSGBM`` (Hirschmüller 2008) called directly, same range;
* refinement — OpenCV ximgproc: ``jointBilateralFilter`` (for joint-bilateral),
  ``guidedFilter`` (He et al. 2013, for guided), ``DisparityWLSFilter`` (Min et al. 2014,
  for wls), ``weightedMedianFilter`` (Zhang et al. 2014, for weighted-median),
  ``FastBilateralSolverFilter`` (Barron & Poole 2016, for bilateral-solver), a
  normalised ``GaussianBlur`` (for gaussian); all fed the same hole-filled input;
* bokeh — a straightforward 2-D scatter (every pixel splats its circle of confusion,
  no occlusion handling), written here in numpy;
* the thesis' published times (segment-median ~10 min at 2400×1600, fog ~1 s at
  2400×1600, bokeh 2–3 min at 1200×800 (2.5 used), star ~3 s at 3000×2000), scaled
  linearly to the measured pixel count — a different machine from 2015, so only
  the order of magnitude means anything.

Every timing is the best of ``repeat`` runs after one warm-up run (numba compilation and
first-touch costs are excluded and reported apart as ``first``).
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

__all__ = ["run_perf", "scatter_bokeh", "THESIS_TIMES"]

#: stage -> (seconds, width, height) from the thesis.
THESIS_TIMES = {
    "segment-median": (600.0, 2400, 1600),
    "fog": (1.0, 2400, 1600),
    "bokeh": (150.0, 1200, 800),
    "star": (3.0, 3000, 2000),
}


def _best(fn, repeat: int):
    t0 = time.perf_counter()
    out = fn()
    first = time.perf_counter() - t0
    best = first
    for _ in range(max(repeat, 1)):
        t0 = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t0)
    return best, first, out


def scatter_bokeh(image, coc_px, *, max_radius: int = 24) -> np.ndarray:
    """Naive 2-D scatter bokeh: each pixel spreads its light uniformly over a disc of
    diameter ``coc_px`` (no occlusion ordering; normalised by the splatted weight).

    Peer for timing only (and a sanity reference: it bleeds background over foreground).
    """
    img = np.asarray(image, dtype=np.float32)
    h, w = img.shape[:2]
    r = np.clip(np.rint(np.asarray(coc_px, np.float32) / 2.0), 0, max_radius).astype(int)
    acc = np.zeros((h, w, 3), np.float64)
    wsum = np.zeros((h, w), np.float64)
    for rad in np.unique(r):
        sel = r == rad
        ys, xs = np.mgrid[-rad:rad + 1, -rad:rad + 1]
        disc = (ys * ys + xs * xs) <= rad * rad + 0.25
        wgt = 1.0 / disc.sum()
        src = np.where(sel[..., None], img, 0.0) * wgt
        srcw = sel.astype(np.float64) * wgt
        for dy, dx in zip(ys[disc], xs[disc]):
            y0, y1 = max(0, dy), min(h, h + dy)
            x0, x1 = max(0, dx), min(w, w + dx)
            acc[y0:y1, x0:x1] += src[y0 - dy:y1 - dy, x0 - dx:x1 - dx]
            wsum[y0:y1, x0:x1] += srcw[y0 - dy:y1 - dy, x0 - dx:x1 - dx]
    return (acc / np.maximum(wsum, 1e-12)[..., None]).astype(np.float32)


def _u8(img):
    from reference.color import linear_to_srgb

    return (np.clip(linear_to_srgb(np.clip(img, 0, 1)), 0, 1) * 255 + 0.5).astype(np.uint8)


def _peers(left_u8, right_u8, dense, ndisp):
    """name -> zero-argument callable for the OpenCV peers."""
    import cv2

    gl, gr = cv2.cvtColor(left_u8, cv2.COLOR_RGB2GRAY), cv2.cvtColor(right_u8, cv2.COLOR_RGB2GRAY)
    nd = int(np.ceil(ndisp / 16) * 16)
    peers = {}

    def sgbm():
        m = cv2.StereoSGBM_create(0, nd, 5, P1=8 * 25, P2=32 * 25, uniquenessRatio=10, disp12MaxDiff=1)
        return m.compute(gl, gr)

    peers["match"] = ("OpenCV StereoSGBM", sgbm)
    guide = np.ascontiguousarray(left_u8[..., ::-1])
    src = dense.astype(np.float32)
    xi = getattr(cv2, "ximgproc", None)
    if xi is not None:
        peers["joint-bilateral"] = ("ximgproc.jointBilateralFilter",
                                    lambda: xi.jointBilateralFilter(guide.astype(np.float32), src, 9, 25.0, 4.0))
        peers["guided"] = ("ximgproc.guidedFilter", lambda: xi.guidedFilter(guide, src, 8, 1e-2 * 255 ** 2))
        peers["weighted-median"] = ("ximgproc.weightedMedianFilter",
                                    lambda: xi.weightedMedianFilter(guide, src, 7))

        def wls():
            f = xi.createDisparityWLSFilterGeneric(False)
            f.setLambda(8000.0)
            f.setSigmaColor(1.5)
            d16 = (np.nan_to_num(src) * 16).astype(np.int16)
            return f.filter(d16, guide)

        peers["wls"] = ("ximgproc.DisparityWLSFilter", wls)
        conf = np.full(src.shape, 255, np.uint8)
        peers["bilateral-solver"] = ("ximgproc.fastBilateralSolverFilter",
                                     lambda: xi.fastBilateralSolverFilter(guide, src, conf))
    peers["gaussian"] = ("normalised cv2.GaussianBlur",
                         lambda: cv2.GaussianBlur(src, (0, 0), 3.0) / np.maximum(
                             cv2.GaussianBlur(np.ones_like(src), (0, 0), 3.0), 1e-6))
    return peers


def run_perf(*, out=None, quick: bool = True, repeat: int = 2, write_repo_copy: bool = False) -> str:
    """Time every registered stage and its peer on the Motorcycle pair; return a Markdown table.

    ``quick`` uses the half-size pair (370×250), otherwise the bundled 741×500. Writes
    ``OUT/perf.md`` when ``out`` is given (and ``benchmarks/results/perf.md`` with
    ``write_repo_copy``).
    """
    import platform
    import subprocess

    import cv2

    from reference.data import motorcycle
    from reference.progress import progress

    from .disparity_metrics import interpolate_background
    from .report import machine_text

    s = motorcycle()
    left, right, gt = s.left, s.right, s.disparity
    cam = s.camera
    ndisp = 64
    if quick:
        h, w = left.shape[0] // 2, left.shape[1] // 2
        left = cv2.resize(left, (w, h), interpolation=cv2.INTER_AREA)
        right = cv2.resize(right, (w, h), interpolation=cv2.INTER_AREA)
        gt = gt[::2, ::2][:h, :w] / 2.0
        cam = cam.scaled(0.5)
        ndisp = 32
    h, w = left.shape[:2]
    mp = h * w
    try:
        load = " / ".join(Path("/proc/loadavg").read_text().split()[:3])
    except OSError:
        load = "?"
    rows = []
    lu8, ru8 = _u8(left), _u8(right)
    dense_gt = interpolate_background(gt)
    try:
        from reference.stereo import MATCHERS, match
    except ImportError:
        MATCHERS, match = {}, None
    try:
        from reference.refine import REFINERS, refine
    except ImportError:
        REFINERS, refine = {}, None
    # a raw disparity to refine: the default matcher's output, or GT with holes punched
    raw = None
    if match is not None:
        try:
            raw = match(left, right, method="default", max_disparity=ndisp)
        except Exception:
            raw = None
    if raw is None:
        raw = gt.copy()
        raw[np.random.default_rng(0).random(gt.shape) < 0.2] = np.nan
    filled = interpolate_background(raw)
    # user-style strokes for the matting-guided strategy: eroded near (object) and far
    # (background) thirds of the ground truth; 128 = unmarked
    from scipy import ndimage

    q1, q2 = np.nanpercentile(dense_gt, [35, 75])
    scribbles = np.full(gt.shape, 128, np.uint8)
    scribbles[ndimage.binary_erosion(dense_gt > q2, iterations=6)] = 255
    scribbles[ndimage.binary_erosion(dense_gt < q1, iterations=6)] = 0
    peers = _peers(lu8, ru8, filled, ndisp)
    stages = [("match", n) for n in MATCHERS if n != "default"] + [("refine", n) for n in REFINERS]
    stages += [("effect", e) for e in ("fog", "bokeh", "star")]
    from .benchmark import quiet_inner

    with progress(len(stages) + 2, "perf") as bar, quiet_inner():
        peer_time = {}
        for key, (pname, fn) in peers.items():
            try:
                peer_time[key] = (pname, _best(fn, repeat)[0])
            except Exception as exc:  # a peer missing from this OpenCV build
                why = "not built into this OpenCV (needs Eigen)" if "EIGEN" in str(exc) else type(exc).__name__
                peer_time[key] = (f"{pname} ({why})", float("nan"))
        bar.update(note="peers")
        for kind, name in stages:
            try:
                if kind == "match":
                    fn = lambda n=name: match(left, right, method=n, max_disparity=ndisp)  # noqa: E731
                    peer = peer_time["match"]
                elif kind == "refine":
                    fn = lambda n=name: refine(raw, left, method=n, scribbles=scribbles)  # noqa: E731
                    peer = peer_time.get(name, ("", float("nan")))
                else:
                    from .effects import default_params, run_effect

                    class _S:  # the minimum of a Scene that run_effect reads
                        pass

                    sc = _S()
                    sc.left, sc.camera, sc.alpha, sc.depth, sc.disparity = left, cam, None, None, gt
                    params = default_params(name, sc)
                    fn = lambda n=name, p=params: run_effect(n, sc, dense_gt, p)  # noqa: E731
                    peer = ("", float("nan"))
                    if name == "bokeh":
                        z = cam.depth(dense_gt)
                        zf = float(np.percentile(z[np.isfinite(z)], 25))
                        coc = np.clip(np.abs(1 - zf / z) * 12, 0, 24)
                        peer = ("2-D scatter (numpy)", _best(lambda: scatter_bokeh(left, coc), 1)[0])
                best, first, _ = _best(fn, repeat)
            except Exception as exc:
                rows.append({"stage": kind, "ours": name, "ours_s": float("nan"), "first_s": float("nan"),
                             "peer": f"(ours failed: {type(exc).__name__}: {str(exc)[:60]})", "peer_s": float("nan")})
                bar.update(note=name)
                continue
            row = {"stage": kind, "ours": name, "ours_s": best, "first_s": first, "peer": peer[0], "peer_s": peer[1]}
            if name in THESIS_TIMES:
                t, tw, th = THESIS_TIMES[name]
                row["thesis_s"] = t * mp / (tw * th)
            rows.append(row)
            bar.update(note=name)
    try:
        cpu = subprocess.run(["nproc"], capture_output=True, text=True).stdout.strip()
    except OSError:
        cpu = "?"
    lines = [f"# Speed of every stage against its peers ({w}×{h}, Motorcycle)", "",
             f"- machine: {machine_text()} (nproc {cpu}), Python {platform.python_version()}",
             f"- date: {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}",
             f"- command: `stereofx bench --perf{' --quick' if quick else ''}` "
             f"(or `.venv/bin/python benchmarks/evaluation.py`)",
             f"- timing: best of {repeat} after one warm-up; `first` includes compilation; load average at "
             f"start {load} (other work on the machine slows every column alike; compare ratios)",
             "- refinement input: the default matcher's raw disparity; peers get it background-filled; "
             "matting gets strokes from the eroded near/far thirds of the ground truth",
             "- thesis times scaled linearly to this pixel count (2015 hardware: order of magnitude only)", "",
             "| stage | ours | ours s | first s | peer | peer s | ours/peer | thesis s (scaled) | ours/thesis |",
             "|---|---|---:|---:|---|---:|---:|---:|---:|"]

    def f(v):
        return "–" if v is None or not np.isfinite(v) else (f"{v:.3g}" if v < 100 else f"{v:.0f}")

    for r in rows:
        ratio = r["ours_s"] / r["peer_s"] if np.isfinite(r.get("peer_s", np.nan)) and r["peer_s"] > 0 else np.nan
        th = r.get("thesis_s", np.nan)
        tr = r["ours_s"] / th if np.isfinite(th) else np.nan
        lines.append(f"| {r['stage']} | {r['ours']} | {f(r['ours_s'])} | {f(r['first_s'])} | {r['peer'] or '–'} | "
                     f"{f(r['peer_s'])} | {f(ratio)} | {f(th)} | {f(tr)} |")
    md = "\n".join(lines) + "\n"
    targets = []
    if out is not None:
        targets.append(Path(out) / "perf.md")
    if write_repo_copy:
        targets.append(Path(__file__).resolve().parents[1] / "benchmarks" / "results" / "perf.md")
    from reference.io import atomic_path

    for t in targets:
        t.parent.mkdir(parents=True, exist_ok=True)
        with atomic_path(t) as tmp:
            tmp.write_text(md, encoding="utf-8")
    return md
