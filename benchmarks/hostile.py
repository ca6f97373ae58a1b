"""Probe of hostile and careless input (issue 19): the command line, the study server and the editor.

Every case is run for real — ``python -m stereofx`` subprocesses (peak memory per child from
``os.wait4``), a ``stereofx study serve`` process and a ``stereofx edit`` process on loopback
(peak memory from ``/proc/PID/status``) — and judged *clean* when it is refused the way the
project promises: exit status 2, one line on stderr, no traceback, no output (or temporary)
file; for HTTP, the expected 4xx status with a one-line JSON error, and the server still
answering afterwards. The lost-reply case SIGKILLs the study server right after it stored a
start and retries from the same browser (attempt id): clean when the retry resumes.

Run: ``.venv/bin/python benchmarks/hostile.py`` (a few minutes; writes
``benchmarks/results/hostile.md``; ``--quick`` runs a subset).
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import signal
import socket
import sqlite3
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from reference import io  # noqa: E402
from reference.hostile import jpeg_claiming, png_bomb  # noqa: E402


# ----------------------------------------------------------------------------- hostile files
def make_files(d: Path) -> dict:
    from reference.camera import StereoCamera
    from reference.data import motorcycle

    s = motorcycle()
    y, x, h, w = 200, 300, 80, 120
    cam = s.camera
    crop = StereoCamera(focal_px=cam.focal_px, baseline_m=cam.baseline_m, cx=cam.cx - x, cy=cam.cy - y, width=w,
                        height=h, doffs=cam.doffs)
    disp = s.disparity[y:y + h, x:x + w]
    scene = d / "scene"
    io.write_scene(scene, left=s.left[y:y + h, x:x + w], right=s.right[y:y + h, x:x + w], camera=crop, ndisp=48,
                   disparity=disp)
    f = {"im0": scene / "im0.png", "im1": scene / "im1.png", "scene": scene}
    io.write_disparity(d / "disp.pfm", np.where(np.isfinite(disp), disp, np.nanmedian(disp)))
    f["disp"] = d / "disp.pfm"
    (d / "bomb.png").write_bytes(png_bomb(20000, 20000))
    f["bomb"] = d / "bomb.png"
    io.write_image(d / "small.jpg", s.left[:40, :60])
    (d / "bomb.jpg").write_bytes(jpeg_claiming((d / "small.jpg").read_bytes(), 60000, 60000))
    f["bomb_jpg"] = d / "bomb.jpg"
    data = bytearray(f["im0"].read_bytes())
    k = data.find(b"IDAT")
    data[k + 8:k + 40] = bytes(32)
    (d / "corrupt.png").write_bytes(bytes(data))
    f["corrupt"] = d / "corrupt.png"
    (d / "trunc.png").write_bytes(f["im0"].read_bytes()[:20])
    f["trunc"] = d / "trunc.png"
    (d / "empty.png").write_bytes(b"")
    f["empty"] = d / "empty.png"
    (d / "text.png").write_text("this is not an image\n")
    f["text"] = d / "text.png"
    f["missing"] = d / "missing.png"
    (d / "folder.png").mkdir()
    f["folder"] = d / "folder.png"
    io.write_image(d / "other.png", s.left[:50, :70])
    f["other"] = d / "other.png"
    io.write_pfm(d / "rgb.pfm", np.ones((h, w, 3), np.float32))
    f["rgb_pfm"] = d / "rgb.pfm"
    io.write_disparity(d / "nan.pfm", np.full((h, w), np.nan, np.float32))
    f["nan_pfm"] = d / "nan.pfm"
    (d / "bomb.pfm").write_bytes(b"Pf\n100000 100000\n-1\n" + bytes(64))
    f["bomb_pfm"] = d / "bomb.pfm"
    (d / "trunc.pfm").write_bytes(f["disp"].read_bytes()[:100])
    f["trunc_pfm"] = d / "trunc.pfm"
    strokes = {
        "far": '[{"points": [[0, 0], [10000000, 0]], "radius_px": 5}]',
        "heavy": json.dumps([{"points": [[float(x), 40 + 30 * float(np.sin(x / 2))] for x in np.linspace(-100, 220, 20000)],
                              "radius_px": 60}]),
        "many": "[" + ",".join(['{"points": [[1, 1]], "radius_px": 2}'] * 10001) + "]",
        "radius": '[{"points": [[10, 10]], "radius_px": 1e9}]',
        "nanpoint": '[{"points": [[10, NaN]], "radius_px": 3}]',
        "notlist": '{"strokes": 5}',
        "badjson": '[{"points": [[1, 2]], ',
        "points": json.dumps([{"points": [[1, 1]] * 20001, "radius_px": 2}]),
    }
    for k2, v in strokes.items():
        (d / f"strokes_{k2}.json").write_text(v)
        f[f"strokes_{k2}"] = d / f"strokes_{k2}.json"
    calib = (scene / "calib.txt").read_text().splitlines()
    for name, line in {"ndisp_huge": "ndisp=100000000", "ndisp_neg": "ndisp=-5", "baseline0": "baseline=0",
                       "baseline_nan": "baseline=nan", "width_neg": "width=-3", "garbage": "this is not key value",
                       "fx0": "cam0=[0 0 10; 0 0 10; 0 0 1]"}.items():
        key = line.split("=")[0]
        folder = d / f"calib_{name}"
        folder.mkdir()
        for im in ("im0.png", "im1.png"):
            (folder / im).write_bytes((scene / im).read_bytes())
        (folder / "calib.txt").write_text("\n".join([ln for ln in calib if not ln.startswith(key + "=")] + [line]))
        f[f"calib_{name}"] = folder
    return f


# ----------------------------------------------------------------------------- command line
def run_cli(args, *, timeout=600):
    with tempfile.TemporaryFile() as out, tempfile.TemporaryFile() as err:
        env = {**os.environ, "STEREOFX_QUIET": ""}
        t0 = time.perf_counter()
        p = subprocess.Popen([sys.executable, "-m", "stereofx", *map(str, args)], stdout=out, stderr=err, cwd=ROOT,
                             env=env)
        _, status, usage = os.wait4(p.pid, 0)
        wall = time.perf_counter() - t0
        err.seek(0)
        cpu = usage.ru_utime + usage.ru_stime  # the child's own CPU time: what it costs, whatever the load
        return (os.waitstatus_to_exitcode(status), err.read().decode(errors="replace"), usage.ru_maxrss / 1024.0,
                wall, cpu)


def cli_cases(f: dict, out: Path, quick: bool) -> list[tuple[str, list, Path | None]]:
    im0, im1, disp = f["im0"], f["im1"], f["disp"]
    o = lambda n: out / n  # noqa: E731
    effects = {
        "depth": lambda a, b: ["depth", a, b, "-o", o("d.pfm")],
        "fog": lambda a, b: ["fog", a, b, "-o", o("f.png")],
        "bokeh": lambda a, b: ["bokeh", a, b, "-o", o("b.png"), "--f-number", "2"],
        "star": lambda a, b: ["star", a, b, "-o", o("s.png")],
    }
    inputs = {"PNG bomb 20000×20000 (LEFT and RIGHT)": (f["bomb"], f["bomb"]),
              "PNG bomb as RIGHT": (im0, f["bomb"]), "JPEG declaring 60000×60000": (f["bomb_jpg"], f["bomb_jpg"]),
              "truncated PNG": (f["trunc"], im1), "corrupt PNG data": (f["corrupt"], im1),
              "empty file": (f["empty"], im1), "text file named .png": (f["text"], im1),
              "missing file": (f["missing"], im1), "a folder": (f["folder"], im1),
              "different sizes": (im0, f["other"])}
    if quick:
        inputs = dict(list(inputs.items())[:3])
    cases = []
    for cmd, make in effects.items():
        for what, (a, b) in inputs.items():
            argv = make(a, b)
            cases.append((f"{cmd}: {what}", argv, argv[argv.index("-o") + 1]))
    for what, (d_, im) in {"PNG bomb as IMAGE": (disp, f["bomb"]), "corrupt IMAGE": (disp, f["corrupt"]),
                           "3-channel PFM as DISP": (f["rgb_pfm"], im0), "all-NaN DISP": (f["nan_pfm"], im0),
                           "PFM declaring 100000×100000": (f["bomb_pfm"], im0), "truncated PFM": (f["trunc_pfm"], im0),
                           "DISP of another size": (f["rgb_pfm"], f["other"])}.items():
        cases.append((f"refine: {what}", ["refine", d_, im, "-o", o("r.pfm"), "--method", "gaussian"], o("r.pfm")))
    for name in ("ndisp_huge", "ndisp_neg", "baseline0", "baseline_nan", "width_neg", "garbage", "fx0"):
        folder = f[f"calib_{name}"]
        for cmd in ("depth", "fog"):
            argv = effects[cmd](folder / "im0.png", folder / "im1.png")
            cases.append((f"{cmd}: calib.txt {name}", argv, argv[argv.index("-o") + 1]))
    fog = ["fog", im0, im1, "-o", o("f.png")]
    fogd = fog + ["--disparity", disp, "--refine", "none"]
    for extra in (["--sigma", "1e9"], ["--sigma", "nan"], ["--sigma", "-1"], ["--sigma", "0"], ["--sigma", "inf"],
                  ["--density", "-1"], ["--density", "nan"], ["--density", "inf"], ["--omega", "-1"],
                  ["--omega", "nan"], ["--sky-distance", "-1"], ["--refine", "nonsense"], ["--matcher", "nonsense"],
                  ["--arc", "1,2,3"], ["--height-fog", "bogus=1"], ["--air", "1,2"], ["--texture", f["bomb"]],
                  ["--mask", f["bomb"]], ["--texture", f["corrupt"]]):
        cases.append(("fog: " + " ".join(map(str, extra)).replace(str(out), "…"), fog + extra, o("f.png")))
    for k in ("far", "heavy", "many", "radius", "nanpoint", "notlist", "badjson", "points"):
        cases.append((f"fog: --strokes {k}", fogd + ["--strokes", f[f"strokes_{k}"]], o("f.png")))
    for name in ("f.gif", "f", "nofolder/f.png", "folder.png"):
        target = f["folder"] if name == "folder.png" else o(name)
        cases.append((f"fog: output {name}", ["fog", im0, im1, "-o", target], None if name == "folder.png" else target))
    bokeh = ["bokeh", im0, im1, "-o", o("b.png")]
    for extra in (["--f-number", "2", "--focus-point", "500,10"], ["--f-number", "2", "--focus-point", "-1,5"],
                  ["--f-number", "2", "--focus-point", "10,80"], ["--f-number", "0"], ["--f-number", "1e-9"],
                  ["--f-number", "nan"], ["--f-number", "-2"], ["--f-number", "2", "--aperture", "blades:1"],
                  ["--f-number", "2", "--swirl", "-1"], ["--f-number", "2", "--refine", "nonsense"],
                  ["--f-number", "2", "--alpha", f["bomb"]], ["--f-number", "2", "--scribbles", f["bomb"]],
                  ["--f-number", "2", "--aperture", str(f["bomb"])]):
        cases.append(("bokeh: " + " ".join(map(str, extra)).replace(str(f["bomb"]), "bomb.png"), bokeh + extra,
                      o("b.png")))
    cases.append(("bokeh: output .webm", ["bokeh", im0, im1, "-o", o("b.webm"), "--f-number", "2"], o("b.webm")))
    star = ["star", im0, im1, "-o", o("s.png")]
    for extra in (["--variations", "1000000000"], ["--variations", "-1"], ["--baseline", "uniform", "--star-size", "1e12"],
                  ["--model", "physical", "--psf-size", "1000000000", "--pixel-pitch-um", "4"], ["--strength", "-1"],
                  ["--strength", "nan"], ["--blades", "2"], ["--texture", "nonsense"]):
        cases.append(("star: " + " ".join(extra), star + extra, o("s.png")))
    for cmd in ("depth", "refine", "fog", "bokeh", "star"):
        for what, extra in (("no arguments", []), ("unknown option", ["a", "b", "-o", "x.png", "--bogus"]),
                            ("bad --max-pixels", ["a", "b", "-o", "x.png", "--max-pixels", "zero"])):
            cases.append((f"{cmd}: argparse {what}", [cmd, *extra], None))
    cases.append(("fog: argparse bad float", ["fog", "a", "b", "-o", "x.png", "--density", "abc"], None))
    cases.append(("fog: argparse bad choice", ["fog", "a", "b", "-o", "x.png", "--model", "magic"], None))
    cases.append(("bokeh: argparse exclusive options", ["bokeh", "a", "b", "-o", "x.png", "--alpha", "a",
                                                        "--scribbles", "b"], None))
    cases.append(("root: unknown command", ["nonsense"], None))
    if quick:
        cases = cases[::4]
    return cases


def probe_cli(f, tmp: Path, quick: bool) -> dict:
    out = tmp / "out"
    out.mkdir()
    rows = []
    for name, argv, target in cli_cases(f, out, quick):
        code, err, peak, wall, cpu = run_cli(argv)
        lines = err.strip().splitlines()
        left = target is not None and (Path(target).exists() or bool(list(Path(target).parent.glob(
            f".{Path(target).stem}.*")) if Path(target).parent.exists() else False))
        clean = code == 2 and len(lines) == 1 and "Traceback" not in err and not left
        rows.append({"case": name, "clean": clean, "exit": code, "lines": len(lines), "file_left": left,
                     "peak_mb": peak, "wall_s": wall, "cpu_s": cpu, "message": lines[0][:160] if lines else ""})
        for p in out.iterdir():  # a leftover must not hide the next case's
            if p.is_file():
                p.unlink()
    # the peer: the same crop through a normal, accepted fog run
    code, err, peak, wall, cpu = run_cli(["fog", f["im0"], f["im1"], "-o", out / "peer.png", "--quiet"])
    peer = {"case": "fog on the 120×80 crop (matching + segment-median), accepted", "exit": code, "peak_mb": peak,
            "wall_s": wall, "cpu_s": cpu}
    code, err, peak, wall, cpu = run_cli(["--version"])
    start = {"case": "stereofx --version (Python start-up)", "exit": code, "peak_mb": peak, "wall_s": wall, "cpu_s": cpu}
    return {"rows": rows, "peer": peer, "start": start}


# ----------------------------------------------------------------------------- study server
def _raw_http(port, head: bytes, body: bytes = b"") -> int:
    with socket.create_connection(("127.0.0.1", port), timeout=15) as s:
        s.sendall(head + body)
        reply = s.recv(4096)
    try:
        return int(reply.split(b" ", 2)[1])
    except (IndexError, ValueError):
        return -1


def probe_study(tmp: Path, quick: bool) -> dict:
    import httpx

    from study.stimuli import make_demo_study
    from study.testing import ServerProcess

    study = make_demo_study(tmp / "study", items=2, width=32, catch_trials=1, repeats=1)
    db = tmp / "study.sqlite"
    rows = []
    with ServerProcess(study, db_url=f"sqlite:///{db}") as s:
        sid = httpx.post(s.base + "/api/sessions", json={"token": "probe-session-0"}, timeout=10).json()["session"]
        resp = f"/api/sessions/{sid}/responses"
        bodies = {
            "nested 2000 deep": (b"[" * 2000 + b"]" * 2000, 400),
            "object nested 1900 deep": (b'{"index": ' + b"[" * 1900 + b"]" * 1900 + b"}", 400),
            "4000-digit rt_ms": (b'{"index": 0, "side": "left", "rt_ms": ' + b"9" * 4000 + b"}", 400),
            "4000-digit index": (b'{"index": ' + b"1" * 4000 + b', "side": "left", "rt_ms": 5}', 400),
            "rt_ms 1e999": (b'{"index": 0, "side": "left", "rt_ms": 1e999}', 400),
            "rt_ms NaN": (b'{"index": 0, "side": "left", "rt_ms": NaN}', 400),
            "rt_ms Infinity": (b'{"index": 0, "side": "left", "rt_ms": Infinity}', 400),
            "rt_ms -1": (b'{"index": 0, "side": "left", "rt_ms": -1}', 400),
            "rt_ms a string": (b'{"index": 0, "side": "left", "rt_ms": "5"}', 400),
            "rt_ms true": (b'{"index": 0, "side": "left", "rt_ms": true}', 400),
            "index 1e20": (b'{"index": 1e20, "side": "left", "rt_ms": 5}', 400),
            "index -1": (b'{"index": -1, "side": "left", "rt_ms": 5}', 400),
            "index 1.5": (b'{"index": 1.5, "side": "left", "rt_ms": 5}', 400),
            "side up": (b'{"index": 0, "side": "up", "rt_ms": 5}', 400),
            "extra key": (b'{"index": 0, "side": "left", "rt_ms": 5, "x": 1}', 400),
            "not UTF-8": (b'{"index": 0, "side": "\xff\xfe", "rt_ms": 5}', 400),
            "a JSON array": (b"[1, 2]", 400),
            "a JSON string": (b'"hello"', 400),
            "null": (b"null", 400),
            "truncated": (b'{"index": 0, "side": "le', 400),
            "empty": (b"", 400),
            "10 kB body": (b'{"index": "' + b"x" * 10_000 + b'"}', 413),
        }
        for name, (body, want) in bodies.items():
            for path in (resp, "/api/sessions"):
                r = httpx.post(s.base + path, content=body, headers={"content-type": "application/json"}, timeout=15)
                ok = r.status_code == want or (path == "/api/sessions" and r.status_code == 400 and want == 400)
                one = r.headers.get("content-type", "").startswith("application/json") and "\n" not in r.json()["error"]
                rows.append({"case": f"{path.split('/')[-1] or 'sessions'}: {name}", "clean": ok and one,
                             "status": r.status_code, "want": want})
        for name, ctype, want in (("text/plain", "text/plain", 415), ("form", "application/x-www-form-urlencoded", 415),
                                  ("no content-type", None, 415), ("multipart", "multipart/form-data; boundary=x", 415)):
            headers = {} if ctype is None else {"content-type": ctype}
            r = httpx.post(s.base + "/api/sessions", content=b'{"token": "abcdefgh"}', headers=headers, timeout=15)
            rows.append({"case": f"sessions: content-type {name}", "clean": r.status_code == want,
                         "status": r.status_code, "want": want})
        st = _raw_http(s.port, b"POST /api/sessions HTTP/1.1\r\nHost: x\r\nContent-Type: application/json\r\n"
                               b"Content-Length: abc\r\nConnection: close\r\n\r\n{}")
        rows.append({"case": "sessions: Content-Length abc", "clean": st == 400, "status": st, "want": 400})
        chunks = b"".join(b"%x\r\n%s\r\n" % (4096, b"a" * 4096) for _ in range(64)) + b"0\r\n\r\n"
        st = _raw_http(s.port, b"POST /api/sessions HTTP/1.1\r\nHost: x\r\nContent-Type: application/json\r\n"
                               b"Transfer-Encoding: chunked\r\nConnection: close\r\n\r\n", chunks)
        rows.append({"case": "sessions: 256 kB chunked body", "clean": st == 413, "status": st, "want": 413})
        for name, path, body, want in (
                ("unknown session", "/api/sessions/" + "A" * 30 + "/responses", {"index": 0, "side": "left", "rt_ms": 1}, 404),
                ("session id with dots", "/api/sessions/../../etc/responses", {"index": 0, "side": "left", "rt_ms": 1}, 404),
                ("resume of nothing", "/api/sessions", {"resume": "B" * 30}, 404),
                ("resume not an id", "/api/sessions", {"resume": "x"}, 400),
                ("attempt too short", "/api/sessions", {"token": "abcdefgh", "attempt": "x"}, 400),
                ("attempt a number", "/api/sessions", {"token": "abcdefgh", "attempt": 5}, 400),
                ("token with spaces", "/api/sessions", {"token": "a b c d e f"}, 400),
                ("token 100 chars", "/api/sessions", {"token": "a" * 100}, 400)):
            r = httpx.post(s.base + path, json=body, timeout=15)
            rows.append({"case": f"{name}", "clean": r.status_code == want, "status": r.status_code, "want": want})
        alive = httpx.get(s.base + "/healthz", timeout=10).status_code == 200
        with open(f"/proc/{s.proc.pid}/status") as fh:
            peak = next(int(ln.split()[1]) for ln in fh if ln.startswith("VmHWM:")) / 1024.0
    kills = []
    for k in range(2 if quick else 5):
        kills.append(_lost_reply(study, tmp / f"kill{k}.sqlite", f"probe-kill-{k:04d}"))
    return {"rows": rows, "alive": alive, "peak_mb": peak, "kills": kills}


def _lost_reply(study, db: Path, link: str) -> dict:
    import httpx

    from study.testing import ServerProcess

    attempt = "probe-attempt-" + link.replace("-", "")[-10:] + "x" * 8
    body = json.dumps({"token": link, "attempt": attempt}).encode()
    s = ServerProcess(study, db_url=f"sqlite:///{db}")
    try:
        sock = socket.create_connection(("127.0.0.1", s.port), timeout=10)
        sock.sendall(b"POST /api/sessions HTTP/1.1\r\nHost: x\r\nContent-Type: application/json\r\nContent-Length: %d"
                     b"\r\nConnection: close\r\n\r\n" % len(body) + body)
        con = sqlite3.connect(f"file:{db}?mode=ro", uri=True, timeout=5)
        row, t0 = None, time.monotonic()
        while row is None and time.monotonic() - t0 < 20:
            try:
                row = con.execute("SELECT id FROM participants WHERE access_key = ?", ("l:" + link,)).fetchone()
            except sqlite3.OperationalError:
                pass
        os.killpg(s.proc.pid, signal.SIGSTOP)
        sock.setblocking(False)
        try:
            reply_sent = bool(sock.recv(1))
        except (BlockingIOError, OSError):
            reply_sent = False
        s.kill()
        sock.close()
        con.close()
        s2 = ServerProcess(study, db_url=f"sqlite:///{db}", port=s.port)
        try:
            r = httpx.post(s2.base + "/api/sessions", content=body, headers={"content-type": "application/json"},
                           timeout=10)
            other = httpx.post(s2.base + "/api/sessions", json={"token": link, "attempt": "Q" * 24}, timeout=10)
            return {"stored": row is not None, "reply_reached_socket_before_kill": reply_sent,
                    "retry_status": r.status_code, "resumed": r.status_code == 200 and row is not None
                    and r.json()["session"] == row[0], "other_browser": other.status_code}
        finally:
            s2.stop()
    finally:
        s.stop()


# ----------------------------------------------------------------------------- editor
def probe_editor(f, tmp: Path, quick: bool) -> dict:
    import httpx

    from study.testing import free_port

    d = tmp / "edit"
    d.mkdir()
    port = free_port()
    token = "probe-editor-token-0123456789"
    proc = subprocess.Popen([sys.executable, "-m", "stereofx", "edit", f["im0"], f["im1"], "--disparity", f["disp"],
                             "--refine", "none", "--port", str(port), "--out", str(d / "out"), "--token", token],
                            env={**os.environ, "STEREOFX_QUIET": "1"}, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)
    rows = []
    try:
        proc.stdout.readline()
        c = httpx.Client(base_url=f"http://127.0.0.1:{port}", headers={"x-stereofx-token": token}, timeout=120)
        for _ in range(600):
            try:
                if c.get("/api/state").json()["ready"]:
                    break
            except httpx.TransportError:
                pass
            time.sleep(0.1)
        pts = [[float(x), 40 + 20 * float(np.sin(x / 7))] for x in np.linspace(0, 119, 2000)]
        zig = [[float(x), 40 + 38 * float(np.sin(x))] for x in np.linspace(-100, 220, 19000)]
        small_jpg = (tmp / "small.jpg").read_bytes() if (tmp / "small.jpg").exists() else None
        cases = [
            ("texture: PNG declaring 40000×26000", "/api/texture", png_bomb(40000, 26000), "image/png", 422),
            ("texture: JPEG declaring 60000×60000", "/api/texture", f["bomb_jpg"].read_bytes(), "image/jpeg", 422),
            ("texture: corrupt PNG", "/api/texture", f["corrupt"].read_bytes(), "image/png", 422),
            ("texture: text", "/api/texture", b"not an image", "image/png", 422),
            ("texture: empty", "/api/texture", b"", "image/png", 422),
            ("texture: wrong type", "/api/texture", b"x", "text/plain", 415),
            ("texture: 60 MB body", "/api/texture", b"\x89PNG" + bytes(60_000_000), "image/png", 413),
            ("fog: sigma 1e9", "/api/fog", {"values": {"sigma_px": 1e9}, "commit": True}, None, 422),
            ("fog: sigma -1", "/api/fog", {"values": {"sigma_px": -1}, "commit": True}, None, 422),
            ("fog: density NaN", "/api/fog", b'{"values": {"density_per_m": NaN}}', "application/json", 400),
            ("fog: nested 2000 deep", "/api/fog", b"[" * 2000 + b"]" * 2000, "application/json", 400),
            ("fog: 4000 digits", "/api/fog", b'{"values": {"density_per_m": ' + b"9" * 4000 + b"}}",
             "application/json", 400),
            ("stroke: 2000 points, radius 1e6", "/api/strokes", {"stroke": {"points": pts, "radius_px": 1e6}}, None, 422),
            ("stroke: points 1e7 px apart", "/api/strokes", {"stroke": {"points": [[0, 0], [1e7, 0]], "radius_px": 5}},
             None, 422),
            ("stroke: 20001 points", "/api/strokes", {"stroke": {"points": [[1, 1]] * 20001, "radius_px": 3}}, None, 422),
            ("stroke: 19000-point zig-zag, radius 40", "/api/strokes", {"stroke": {"points": zig, "radius_px": 40}},
             None, 422),
            ("stroke: no radius", "/api/strokes", {"stroke": {"points": [[1, 1]]}}, None, 422),
            ("scribble: points 1e7 px apart", "/api/scribbles",
             {"scribble": {"points": [[0, 0], [1e7, 0]], "radius_px": 3, "label": "fg"}}, None, 422),
            ("scribble: radius 1e9", "/api/scribbles",
             {"scribble": {"points": [[5, 5]], "radius_px": 1e9, "label": "bg"}}, None, 422),
            ("refine: unknown", "/api/refine", {"method": "magic"}, None, 422),
            ("export: unknown effect", "/api/export", {"effect": "glow"}, None, 422),
        ]
        if small_jpg is None:
            pass
        for name, path, body, ctype, want in (cases[::3] if quick else cases):
            t0 = time.perf_counter()
            if isinstance(body, dict):
                r = c.post(path, json=body)
            else:
                r = c.post(path, content=body, headers={"content-type": ctype})
            wall = time.perf_counter() - t0
            try:
                one = "\n" not in r.json()["error"]
            except (ValueError, KeyError):
                one = False
            rows.append({"case": name, "clean": r.status_code == want and one, "status": r.status_code, "want": want,
                         "wall_s": wall})
        # a failed refinement choice is not kept; with scribbles matting-layered works
        c.post("/api/refine", json={"method": "matting-layered"})
        j = _job(c, "refine")
        kept = c.get("/api/state").json()["recipe"]["depth"]["refine"]
        rows.append({"case": "matting-layered without scribbles: job fails, recipe keeps the previous choice",
                     "clean": j["state"] == "error" and kept is None, "status": j["state"], "want": "error"})
        for s in ({"points": [[50, 40], [80, 45]], "radius_px": 5, "label": "fg"},
                  {"points": [[3, 3], [115, 5]], "radius_px": 3, "label": "bg"}):
            c.post("/api/scribbles", json={"scribble": s})
        _job(c, "matte")
        idle = []
        for _ in range(5):
            t0 = time.perf_counter()
            c.get("/api/state")
            idle.append(time.perf_counter() - t0)
        c.post("/api/refine", json={"method": "matting-layered"})
        busy = []
        while c.get("/api/jobs/refine").json()["state"] == "running" and len(busy) < 50:
            t0 = time.perf_counter()
            c.get("/api/state")
            busy.append(time.perf_counter() - t0)
        j = _job(c, "refine")
        rows.append({"case": "matting-layered with fg/bg scribbles", "clean": j["state"] == "done",
                     "status": j["state"], "want": "done", "wall_s": j.get("elapsed_s")})
        alive = c.get("/api/state").status_code == 200
        with open(f"/proc/{proc.pid}/status") as fh:
            peak = next(int(ln.split()[1]) for ln in fh if ln.startswith("VmHWM:")) / 1024.0
        return {"rows": rows, "alive": alive, "peak_mb": peak,
                "state_ms_idle": 1000 * float(np.median(idle)),
                "state_ms_during_refine": 1000 * float(np.median(busy)) if busy else None, "polls_during": len(busy)}
    finally:
        proc.terminate()
        try:
            proc.wait(10)
        except subprocess.TimeoutExpired:
            proc.kill()


def _job(c, name):
    for _ in range(2400):
        j = c.get(f"/api/jobs/{name}").json()
        if j["state"] != "running":
            return j
        time.sleep(0.05)
    return j


# ----------------------------------------------------------------------------- report
def report(cli, study, editor, *, started, load, command) -> str:
    def count(rows):
        return len(rows), sum(r["clean"] for r in rows)

    refused = [r for r in cli["rows"] if r["clean"]]
    worst = max(refused, key=lambda r: r["peak_mb"]) if refused else None
    n_cli, ok_cli = count(cli["rows"])
    n_st, ok_st = count(study["rows"])
    n_ed, ok_ed = count(editor["rows"])
    kills = study["kills"]
    peer = cli["peer"]
    out = ["# Hostile and careless input (issue 19)", "",
           f"- Date: {started} UTC; command: `{command}`",
           f"- Machine: {os.cpu_count()} CPUs, {platform.platform()}, Python {platform.python_version()}; "
           f"load average at start {load}",
           "- What is clean: exit status 2, one line on stderr, no traceback, no output or temporary file (CLI); "
           "the expected 4xx status with a one-line JSON error and the server still answering (HTTP). "
           "Peak memory: the child's `ru_maxrss` (CLI), the server's `VmHWM` (HTTP).", "",
           "| surface | cases tried | refused cleanly | peak memory |", "| --- | ---: | ---: | --- |",
           f"| command line | {n_cli} | {ok_cli} | worst refused case {worst['peak_mb']:.0f} MB "
           f"({worst['case']}); peer {peer['peak_mb']:.0f} MB |" if worst else f"| command line | {n_cli} | {ok_cli} | |",
           f"| study server | {n_st} | {ok_st} | server peak {study['peak_mb']:.0f} MB after all cases; "
           f"alive afterwards: {study['alive']} |",
           f"| editor | {n_ed} | {ok_ed} | server peak {editor['peak_mb']:.0f} MB after all cases; "
           f"alive afterwards: {editor['alive']} |",
           f"| lost start reply (real SIGKILL after the row is stored, retry from the same browser) | {len(kills)} | "
           f"{sum(k['resumed'] for k in kills)} resumed | another browser with the same link: "
           f"{sorted({k['other_browser'] for k in kills})} |", ""]
    slow = max(refused, key=lambda r: r["cpu_s"]) if refused else None
    st = cli["start"]
    out += [f"Command line, CPU time of each child (user + system; the machine was shared, so wall times are "
            f"mostly waiting for a core and are listed only for reference): the peer, an accepted `fog` run on the "
            f"same 120×80 crop (matching and refinement), took {peer['cpu_s']:.1f} s CPU "
            f"({peer['wall_s']:.1f} s wall) and {peer['peak_mb']:.0f} MB; `stereofx --version` alone "
            f"{st['cpu_s']:.1f} s CPU. The costliest refused case took {slow['cpu_s']:.1f} s CPU "
            f"({slow['cpu_s'] / peer['cpu_s']:.2f}× the peer; {slow['case']}) and the worst refused case's peak "
            f"memory is {worst['peak_mb'] / peer['peak_mb']:.2f}× the peer's. Before the fixes a 20000×20000 PNG "
            "bomb took ~7 GB and 36–90 s (issue 19).", ""]
    if editor.get("state_ms_during_refine") is not None:
        out += [f"Editor: `/api/state` answered in {editor['state_ms_idle']:.1f} ms (median) when idle and "
                f"{editor['state_ms_during_refine']:.1f} ms while the matting-layered refinement ran "
                f"({editor['polls_during']} polls; ratio {editor['state_ms_during_refine'] / editor['state_ms_idle']:.1f}×).",
                ""]
    for title, rows, cols in (("Command line", cli["rows"], ("exit", "lines", "file_left", "peak_mb", "cpu_s", "wall_s",
                                                             "message")),
                              ("Study server", study["rows"], ("status", "want")),
                              ("Editor", editor["rows"], ("status", "want", "wall_s"))):
        out += [f"## {title}", "", "| case | clean | " + " | ".join(cols) + " |",
                "| --- | --- | " + " | ".join("---" for _ in cols) + " |"]
        for r in rows:
            vals = []
            for k in cols:
                v = r.get(k)
                vals.append(f"{v:.2f}" if isinstance(v, float) else str(v).replace("|", "\\|"))
            out.append(f"| {r['case']} | {'yes' if r['clean'] else '**no**'} | " + " | ".join(vals) + " |")
        out.append("")
    out += ["## Lost start replies", "",
            "The probe sends the start on a raw socket, polls the SQLite file until the participant row is "
            "there, then SIGSTOPs and SIGKILLs the server and closes the socket unread: the browser never sees the "
            "reply. (Whether the server had already written the reply into the socket is shown; the window "
            "between the commit and the write is too short to hit from outside, so the browser's side of the loss "
            "is what is reproduced. `tests/test_hostile_study.py` does the same, and once more in Chromium with "
            "the real front end, where the reply is dropped by the page's network layer after the server stored "
            "the start and the server is SIGKILLed and restarted.) The retry carries the same attempt id and must "
            "resume the stored session (200); another browser with the same one-use link is still refused (409).",
            "", "| stored | reply had reached the socket before the kill | retry | resumed | another browser |",
            "| --- | --- | --- | --- | --- |"]
    for k in kills:
        out.append(f"| {k['stored']} | {k['reply_reached_socket_before_kill']} | {k['retry_status']} | {k['resumed']} "
                   f"| {k['other_browser']} |")
    out += ["", "## Limits (each refusal names the limit and, where one exists, the option that raises it)", "",
            "- images: width × height ≤ 64 Mpx by default, read from the file's header (PNG, JPEG, TIFF, BMP, PNM, "
            "PFM, EXR) before decoding; `--max-pixels N` on depth, refine, fog, bokeh, star and edit; the editor's "
            "texture upload the same, from its header;",
            "- fog σ ≤ 4× the image's longer side (CLI, library and editor); bokeh f-number ≥ 0.5; star "
            "`--variations` ≤ 64, `--star-size` ≤ 4× and `--psf-size` ≤ 2× the longer side;",
            "- strokes: ≤ 10000 strokes of ≤ 20000 points, every point within one image size of the image, radius ≤ "
            "10× the diagonal, ≤ 200000 samples and ≤ 256 image-sized passes of painting per stroke (points closer "
            "than radius/8 are thinned first, so a big brush's dense drag stays cheap);",
            "- calib.txt: focal lengths and baseline > 0, finite values, 1 ≤ width, height ≤ 10⁶, 0 ≤ ndisp ≤ width;",
            "- HTTP bodies: the size limit (413), JSON only (415), nesting and integers of more than 20 digits "
            "refused (400); the editor runs request work on ≤ 4 threads and ≤ 2 background jobs at once."]
    return "\n".join(out) + "\n"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="a subset of the cases")
    ap.add_argument("--out", default=str(ROOT / "benchmarks/results/hostile.md"))
    args = ap.parse_args(argv)
    started = datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%d %H:%M")
    load = " ".join(f"{v:.2f}" for v in os.getloadavg())
    with tempfile.TemporaryDirectory(prefix="stereofx-hostile-") as t:
        tmp = Path(t)
        f = make_files(tmp)
        cli = probe_cli(f, tmp, args.quick)
        print(f"command line: {sum(r['clean'] for r in cli['rows'])}/{len(cli['rows'])} clean", flush=True)
        study = probe_study(tmp, args.quick)
        print(f"study server: {sum(r['clean'] for r in study['rows'])}/{len(study['rows'])} clean", flush=True)
        editor = probe_editor(f, tmp, args.quick)
        print(f"editor: {sum(r['clean'] for r in editor['rows'])}/{len(editor['rows'])} clean", flush=True)
    text = report(cli, study, editor, started=started, load=load,
                  command=".venv/bin/python benchmarks/hostile.py" + (" --quick" if args.quick else ""))
    Path(args.out).write_text(text)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
