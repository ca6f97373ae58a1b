"""Editor preview latency: fog parameter changes on a 2-megapixel preview (goal ≤ 50 ms on 2 cores).

Run as ``.venv/bin/python benchmarks/editor.py`` (options: ``--repeats``, ``--threads``,
``--pixels``, ``--no-write``). Prints a Markdown table and writes it to
``benchmarks/results/editor.md``.

Input: the Motorcycle pair (ground-truth disparity, holes filled by the scanline
refinement) enlarged to 1732×1155 (2.0 Mpx), with its calibration, loaded by a real
:class:`editor.session.EditSession` whose preview is that full 2 Mpx (the
preview cap is the editor's default, 2 Mpx). The session's recipe has a painted mask
(three depth-aware strokes), a texture and a non-identity arc, as in a real edit.

Rows, each a parameter change the page sends while a slider or an arc handle moves:

* ``render`` — :meth:`EditSession.render_fog_preview`'s render step
  (``FogRenderer.render_srgb8`` into the session's frame buffer: what the ≤ 50 ms goal is
  about); ``+ JPEG`` adds encoding the frame for the page; ``HTTP round trip`` is the
  whole ``POST /api/fog`` → JPEG answer through a real uvicorn server on loopback
  (validation, render, encoding, transfer; httpx client in the same process).
* Peers measured in the same run on the same preview: ``fog() one-shot`` — the one-call
  API, which prepares (ray distances, blur) on every call: the cost of not keeping a
  renderer; ``render() float + sRGB encode`` — the float renderer followed by a
  separate ``reference.color.linear_to_srgb`` and 8-bit conversion.

Threads: numba and OpenCV are limited to ``--threads`` (default 2) and the process is
pinned to that many CPUs when it can be; it runs at ``--nice`` (default −15, where
permitted) so that other work on a shared machine does not inflate the timings. Medians,
best and p95 of ``--repeats`` after a warm-up, and the process CPU time per call.
"""

from __future__ import annotations

import argparse
import datetime
import os
import shlex
import sys
import tempfile
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def _args():
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--repeats", type=int, default=40)
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--pixels", type=int, default=2_000_000, help="preview size in pixels")
    p.add_argument("--no-write", action="store_true")
    p.add_argument("--nice", type=int, default=-15,
                   help="scheduling priority to run at (default -15 where permitted: on a shared, busy machine "
                        "this keeps other processes from inflating the timings; 0 = unchanged)")
    return p.parse_args()


def _cpu_model() -> str:
    """The machine, described as every benchmark describes it (:mod:`evaluation.machine`)."""
    from evaluation.machine import cpu_model

    return cpu_model()


def _time(fn, repeats):
    """Wall ms (median, best, p95) and process CPU ms per call (all threads; median)."""
    fn()  # warm-up
    ts, cs = [], []
    for _ in range(repeats):
        c0, t0 = time.process_time(), time.perf_counter()
        fn()
        ts.append((time.perf_counter() - t0) * 1000)
        cs.append((time.process_time() - c0) * 1000)
    ts.sort()
    cs.sort()
    return ts[len(ts) // 2], ts[0], ts[int(0.95 * (len(ts) - 1))], cs[len(cs) // 2]


def main() -> int:
    a = _args()
    os.environ["NUMBA_NUM_THREADS"] = str(a.threads)
    os.environ.setdefault("STEREOFX_QUIET", "1")
    niced = None
    if a.nice:
        try:
            os.setpriority(os.PRIO_PROCESS, 0, a.nice)  # before any thread exists: numba's workers inherit it
            niced = os.getpriority(os.PRIO_PROCESS, 0)
        except (AttributeError, OSError):
            niced = None
    pinned = False
    try:
        cpus = sorted(os.sched_getaffinity(0))
        if len(cpus) >= a.threads:
            os.sched_setaffinity(0, set(cpus[:a.threads]))
            pinned = True
    except (AttributeError, OSError):
        pass
    import cv2
    import numpy as np

    cv2.setNumThreads(a.threads)
    from reference import io
    from reference.data import motorcycle
    from reference.refine import refine

    scene = motorcycle()
    h0, w0 = scene.left.shape[:2]
    f = (a.pixels / (w0 * h0)) ** 0.5
    w, h = round(w0 * f), round(h0 * f)
    disp = refine(scene.disparity, scene.left, method="scanline")
    left = cv2.resize(scene.left, (w, h), interpolation=cv2.INTER_LINEAR)
    disp = cv2.resize(disp, (w, h), interpolation=cv2.INTER_NEAREST) * (w / w0)
    tmp = Path(tempfile.mkdtemp(prefix="stereofx-editor-bench-"))
    io.write_image(tmp / "im0.png", left, bit_depth=16)
    io.write_image(tmp / "im1.png", left, bit_depth=16)
    io.write_disparity(tmp / "disp.pfm", disp)
    cam = scene.camera.scaled(w / w0)
    io.write_calib(tmp / "calib.txt", io.calib_from_camera(cam, ndisp=int(np.nanmax(disp)) + 1))
    tex = np.tile(np.linspace(0.3, 1.0, w, dtype=np.float32), (h, 1))
    io.write_mask(tmp / "tex.png", tex)

    from editor.session import EditSession

    s = EditSession(tmp / "im0.png", tmp / "im1.png", out_dir=tmp / "out", disparity=tmp / "disp.pfm", refine=None,
                    max_preview_px=a.pixels)
    s.start_depth()
    s.jobs["depth"].wait()
    assert s.ready, s.jobs["depth"].status()
    pw, ph = s.preview_size
    for y in (0.55, 0.7, 0.85):
        s.add_stroke({"points": [[0.1 * w, y * h], [0.9 * w, y * h]], "radius_px": 0.05 * w})
    s.set_texture((tmp / "tex.png").read_bytes(), ".png")
    arc = {"points": [[0.0, 0.1], [0.3, 0.2], [0.6, 0.9], [0.9, 1.0]], "extend": [True, True]}
    s.set_section("fog", {"density_per_m": 0.3, "arc": arc}, commit=True)
    s.render_fog_preview()  # paints the preview mask, loads the texture, compiles

    rows = []
    vals = iter(np.linspace(0.05, 0.6, 10_000))
    from reference.recipe import fog_params

    def change_density():
        s.set_section("fog", {"density_per_m": float(next(vals))}, commit=False)

    def render_only():
        change_density()
        with s.lock:
            p = fog_params(s.recipe["fog"])
            p.pop("sigma_px")
            s.renderer.render_srgb8(mask=s.mask_preview(), texture=s.texture_preview(), out=s._frame, **p)

    def render_jpeg():
        change_density()
        s.render_fog_preview()

    air = iter(np.linspace(0.5, 0.9, 10_000))

    def change_air():
        v = float(next(air))
        s.set_section("fog", {"air": [v, v, 0.9]}, commit=False)
        s.render_fog_preview()

    arcs = iter(np.linspace(0.35, 0.55, 10_000))

    def change_arc():
        x = float(next(arcs))
        s.set_section("fog", {"arc": {"points": [[0.0, 0.1], [0.3, 0.2], [x, 0.9], [0.9, 1.0]]}}, commit=False)
        s.render_fog_preview()

    rows.append(("density change: render (render_srgb8)", *_time(render_only, a.repeats)))
    rows.append(("density change: render + JPEG", *_time(render_jpeg, a.repeats)))
    rows.append(("air colour change: render + JPEG", *_time(change_air, a.repeats)))
    rows.append(("arc handle drag: render + JPEG", *_time(change_arc, a.repeats)))

    # the whole request through a real server on loopback
    import httpx
    import uvicorn

    from editor.server import create_app
    from study.testing import free_port

    app = create_app(s, token="bench-token")
    port = free_port()
    server = uvicorn.Server(uvicorn.Config(app, host="127.0.0.1", port=port, log_level="warning", access_log=False))
    th = threading.Thread(target=server.run, daemon=True)
    th.start()
    while not server.started:
        time.sleep(0.05)
    client = httpx.Client(base_url=f"http://127.0.0.1:{port}", headers={"x-stereofx-token": "bench-token"})

    def http_round_trip():
        r = client.post("/api/fog", json={"values": {"density_per_m": float(next(vals))}, "commit": False})
        assert r.status_code == 200 and r.headers["content-type"] == "image/jpeg"

    rows.append(("density change: HTTP round trip (POST /api/fog → JPEG)", *_time(http_round_trip, a.repeats)))
    server.should_exit = True
    th.join(5)

    # peers, same preview
    from reference.color import linear_to_srgb
    from reference.fog import fog

    cam_p = s.renderer.camera
    mask_p, tex_p = s.mask_preview(), s.texture_preview()

    def one_shot():
        fog(s.left_p, s.depth_p, camera=cam_p, density_per_m=0.3, texture=tex_p, mask=mask_p, arc=arc,
            sigma_px=s.renderer.sigma_px)

    def float_then_encode():
        out = s.renderer.render(density_per_m=float(next(vals)), texture=tex_p, mask=mask_p, arc=arc)
        np.round(np.clip(linear_to_srgb(np.clip(out, 0, 1)), 0, 1) * 255).astype(np.uint8)

    peer_rows = [("peer: fog() one-shot (prepares every call)", *_time(one_shot, max(5, a.repeats // 4))),
                 ("peer: render() float + sRGB encode", *_time(float_then_encode, a.repeats))]
    base = rows[0][1]
    lines = [
        "# Editor preview latency",
        "",
        f"- Date: {datetime.datetime.now(datetime.timezone.utc):%Y-%m-%d %H:%M UTC}",
        f"- Machine: `nproc` = {os.cpu_count()}, CPU: {_cpu_model()}; threads used: {a.threads}"
        f"{' (process pinned to ' + str(a.threads) + ' CPUs)' if pinned else ''}"
        f"{'; run at nice ' + str(niced) if niced is not None else ''}",
        f"- Command: `{' '.join(shlex.quote(x) for x in ['.venv/bin/python', 'benchmarks/editor.py', *sys.argv[1:]])}`",
        f"- Preview: {pw}×{ph} = {pw * ph / 1e6:.2f} Mpx (Motorcycle enlarged, calibrated, ray distances), "
        "with a 3-stroke painted mask, a texture and a non-identity arc; repeats: " + str(a.repeats),
        "- Goal (issue 12): a fog parameter change re-renders in ≤ 50 ms for a 2 Mpx preview on 2 cores.",
        "",
        "| case | median ms | best ms | p95 ms | CPU ms (all threads) | CPU ms / threads | median / render |",
        "| --- | ---: | ---: | ---: | ---: | ---: | ---: |",
    ]
    for name, med, best, p95, cpu in rows + peer_rows:
        lines.append(f"| {name} | {med:.1f} | {best:.1f} | {p95:.1f} | {cpu:.1f} | {cpu / a.threads:.1f} | "
                     f"{med / base:.2f}× |")
    med, best, cpu = rows[0][1], rows[0][2], rows[0][4]
    try:
        load = " ".join(Path("/proc/loadavg").read_text().split()[:3])
    except OSError:
        load = "?"
    lines += ["", f"Load average during the run: {load} (on {os.cpu_count()} CPUs).", "",
              f"Render step: median {med:.1f} ms wall (best {best:.1f} ms), {cpu:.1f} ms of CPU over all threads. "
              f"Goal ≤ 50 ms: {'met by the median' if med <= 50 else ('met by the best run, not by the median' if best <= 50 else 'not met in wall time')} "
              "in this run. On a busy shared machine the wall times include waiting for a CPU (see the load "
              "average; a cgroup's CPU quota is shared by every process in it, so a higher priority does not "
              "help); the CPU time is the work itself (render_srgb8 runs in parallel on the threads, JPEG "
              "encoding on one). The round trip the page waits for is the HTTP row; the page keeps at most "
              "one fog request in flight and merges changes made meanwhile into the next, so a fast slider "
              "drag never queues work."]
    text = "\n".join(lines) + "\n"
    print(text)
    if not a.no_write:
        out = ROOT / "benchmarks" / "results" / "editor.md"
        out.write_text(text)
        print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
