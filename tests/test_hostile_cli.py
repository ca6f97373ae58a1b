"""Hostile and careless input on the command line (issue 19): each case is refused with exit
status 2, one line on stderr, no output file, and a bounded peak memory (measured per child
process with ``os.wait4`` in a small launcher process; generous bounds, time is not asserted).

The inputs are real: a crop of the Middlebury Motorcycle pair (scikit-image), a PNG "bomb"
built here (a 60 kB file declaring 20000×20000 pixels), a corrupt PNG, calib.txt files with
impossible values, a strokes file with points 10⁷ px apart.
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
import pytest

from reference import io
from reference.hostile import png_bomb

ROOT = Path(__file__).resolve().parents[1]
PEAK_MB = 900  # generous: a refused case never gets near decoding the 400 Mpx image (~5 GB)


# Linux starts a forked child's peak RSS at its parent's RSS (the copied address space), so the
# child's ``ru_maxrss`` seen from a grown pytest process is pytest's own size. A small launcher
# process forks the command instead and reports the child's own peak.
_LAUNCHER = """
import os, sys
pid = os.fork()
if pid == 0:
    os.execv(sys.executable, [sys.executable, "-m", "stereofx", *sys.argv[2:]])
_, status, usage = os.wait4(pid, 0)
with open(sys.argv[1], "w") as fh:
    fh.write(str(usage.ru_maxrss))
sys.exit(os.waitstatus_to_exitcode(status))
"""


def run_cli(*args, cwd=None, timeout=300):
    """``python -m stereofx ARGS``: (exit status, stdout, stderr, peak RSS of that child in MB)."""
    with tempfile.TemporaryFile() as out, tempfile.TemporaryFile() as err, \
            tempfile.NamedTemporaryFile("r", suffix=".rss") as rss:
        env = {**os.environ, "STEREOFX_QUIET": ""}  # progress on: a case refused early prints none
        p = subprocess.Popen([sys.executable, "-c", _LAUNCHER, rss.name, *map(str, args)], stdout=out, stderr=err,
                             cwd=cwd or ROOT, env=env)
        try:
            p.wait(timeout=timeout)
        except BaseException:
            p.kill()
            raise
        out.seek(0)
        err.seek(0)
        peak_kb = int(rss.read())  # the launcher always writes it; an empty file fails here, never passes
        assert peak_kb > 10_000, peak_kb  # a Python child is tens of MB: the reading is real
        return p.returncode, out.read().decode(), err.read().decode(), peak_kb / 1024.0


def assert_refused(result, *needles, out_path=None, peak_mb=PEAK_MB):
    code, stdout, stderr, peak = result
    lines = stderr.strip().splitlines()
    assert code == 2, (code, stderr[-2000:])
    assert len(lines) == 1, stderr
    assert "Traceback" not in stderr
    for n in needles:
        assert n in lines[0], (n, lines[0])
    if out_path is not None:
        assert not Path(out_path).exists()
        assert not list(Path(out_path).parent.glob(f".{Path(out_path).stem}.*"))  # no temporary left either
    assert peak < peak_mb, f"peak RSS {peak:.0f} MB"
    return lines[0]


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    """A 120×80 crop of the Motorcycle pair as a scene folder (im0, im1, calib.txt, disparity)."""
    from reference.data import motorcycle

    s = motorcycle()
    y, x, h, w = 200, 300, 80, 120
    folder = tmp_path_factory.mktemp("hostile-scene")
    cam = s.camera
    from reference.camera import StereoCamera

    crop = StereoCamera(focal_px=cam.focal_px, baseline_m=cam.baseline_m, cx=cam.cx - x, cy=cam.cy - y, width=w,
                        height=h, doffs=cam.doffs)
    d = s.disparity[y:y + h, x:x + w]
    io.write_scene(folder, left=s.left[y:y + h, x:x + w], right=s.right[y:y + h, x:x + w], camera=crop, ndisp=48,
                   disparity=d)
    io.write_disparity(folder / "disp.pfm", np.where(np.isfinite(d), d, np.nanmedian(d)))
    return folder


@pytest.fixture(scope="module")
def bomb(tmp_path_factory):
    path = tmp_path_factory.mktemp("bomb") / "bomb.png"
    path.write_bytes(png_bomb(20000, 20000))
    return path


def test_png_bomb_is_refused_from_its_header_by_every_command(bomb, scene, tmp_path):
    assert bomb.stat().st_size < 200_000
    assert io.raster_size(bomb.read_bytes()) == (20000, 20000)
    im0 = scene / "im0.png"
    cases = {
        "depth": ["depth", bomb, bomb, "-o", tmp_path / "d.pfm"],
        "fog": ["fog", bomb, bomb, "-o", tmp_path / "f.png"],
        "bokeh": ["bokeh", bomb, bomb, "-o", tmp_path / "b.png", "--f-number", "2"],
        "star": ["star", bomb, bomb, "-o", tmp_path / "s.png"],
        "refine": ["refine", scene / "disp.pfm", bomb, "-o", tmp_path / "r.pfm", "--method", "gaussian"],
        "fog texture": ["fog", im0, scene / "im1.png", "-o", tmp_path / "t.png", "--disparity", scene / "disp.pfm",
                        "--texture", bomb],
    }
    for name, argv in cases.items():
        out = argv[argv.index("-o") + 1]
        line = assert_refused(run_cli(*argv), "20000×20000", "--max-pixels", out_path=out)
        assert line.startswith("stereofx "), (name, line)


def test_max_pixels_option_sets_the_limit(scene, tmp_path):
    out = tmp_path / "fog.png"
    argv = ["fog", scene / "im0.png", scene / "im1.png", "-o", out, "--disparity", scene / "disp.pfm",
            "--refine", "none"]
    assert_refused(run_cli(*argv, "--max-pixels", "5000"), "120×80", "limit of 0.005 Mpx", out_path=out)
    code, _, err, _ = run_cli(*argv, "--max-pixels", "1e5", "--quiet")
    assert code == 0, err
    assert io.read_image(out).shape == (80, 120, 3)
    assert_refused(run_cli(*argv, "--max-pixels", "zero"), "--max-pixels", "--help", out_path=tmp_path / "x.png")


def test_huge_sigma_and_other_sizes_are_refused_before_work(scene, tmp_path):
    base = ["fog", scene / "im0.png", scene / "im1.png", "-o", tmp_path / "f.png"]
    assert_refused(run_cli(*base, "--sigma", "1e9"), "--sigma", "4×", out_path=tmp_path / "f.png")
    assert_refused(run_cli(*base, "--sigma", "nan"), "--sigma", out_path=tmp_path / "f.png")
    bokeh = ["bokeh", scene / "im0.png", scene / "im1.png", "-o", tmp_path / "b.png"]
    assert_refused(run_cli(*bokeh, "--f-number", "1e-9"), "--f-number", "0.5", out_path=tmp_path / "b.png")
    star = ["star", scene / "im0.png", scene / "im1.png", "-o", tmp_path / "s.png"]
    assert_refused(run_cli(*star, "--variations", "1000000000"), "--variations", out_path=tmp_path / "s.png")
    assert_refused(run_cli(*star, "--baseline", "uniform", "--star-size", "1e12"), "--star-size")
    assert_refused(run_cli(*star, "--model", "physical", "--psf-size", "1000000000", "--pixel-pitch-um", "4"),
                   "--psf-size")


def test_the_fog_library_bounds_sigma_too():
    from reference.errors import StereofxError
    from reference.fog import FogRenderer

    img = np.full((20, 30, 3), 0.5, np.float32)
    r = FogRenderer(img, np.full((20, 30), 3.0, np.float32))
    with pytest.raises(StereofxError, match="4× the image"):
        r.render(sigma_px=1e9)
    assert r.render(sigma_px=100.0).shape == (20, 30, 3)  # wide but allowed: a flat colour


def test_far_and_heavy_strokes_are_refused(scene, tmp_path):
    base = ["fog", scene / "im0.png", scene / "im1.png", "-o", tmp_path / "f.png", "--disparity",
            scene / "disp.pfm", "--refine", "none"]
    far = tmp_path / "far.json"
    far.write_text('[{"points": [[0, 0], [10000000, 0]], "radius_px": 5}]')  # 60 bytes
    assert far.stat().st_size < 80
    assert_refused(run_cli(*base, "--strokes", far), "--strokes", "stroke 0", "outside", out_path=tmp_path / "f.png")
    heavy = tmp_path / "heavy.json"
    pts = [[float(x), 40 + 30 * float(np.sin(x / 2))] for x in np.linspace(-100, 220, 20000)]
    heavy.write_text('{"strokes": [{"points": %s, "radius_px": 60}]}' % pts)
    assert_refused(run_cli(*base, "--strokes", heavy), "image-sized passes", out_path=tmp_path / "f.png")
    many = tmp_path / "many.json"
    many.write_text("[" + ",".join(['{"points": [[1, 1]], "radius_px": 2}'] * 10001) + "]")
    assert_refused(run_cli(*base, "--strokes", many), "at most 10000 strokes", out_path=tmp_path / "f.png")
    ok = tmp_path / "ok.json"
    ok.write_text('[{"points": [[-50, 40], [170, 40]], "radius_px": 500}]')  # past the edges, a big brush: fine
    code, _, err, _ = run_cli(*base, "--strokes", ok, "--quiet")
    assert code == 0, err


@pytest.mark.parametrize("text, needle", [("ndisp=100000000", "ndisp=100000000"), ("ndisp=-5", "ndisp=-5"),
                                           ("baseline=0", "baseline"), ("baseline=nan", "baseline"),
                                           ("width=-3", "width")])
def test_impossible_calibration_is_refused(scene, tmp_path, text, needle):
    calib = (scene / "calib.txt").read_text().splitlines()
    key = text.split("=")[0]
    calib = [ln for ln in calib if not ln.startswith(key + "=")] + [text]
    folder = tmp_path / "scene"
    folder.mkdir()
    for f in ("im0.png", "im1.png"):
        (folder / f).write_bytes((scene / f).read_bytes())
    (folder / "calib.txt").write_text("\n".join(calib) + "\n")
    out = tmp_path / "d.pfm"
    assert_refused(run_cli("depth", folder / "im0.png", folder / "im1.png", "-o", out), "calib.txt", needle,
                   out_path=out)
    assert_refused(run_cli("fog", folder / "im0.png", folder / "im1.png", "-o", tmp_path / "f.png"), needle,
                   out_path=tmp_path / "f.png")


@pytest.mark.parametrize("extra, needle", [
    (["--refine", "nonsense"], "unknown --refine 'nonsense'"),
    (["--matcher", "nonsense"], "unknown matcher 'nonsense'"),
    (["--density", "-1"], "--density"),
    (["--density", "nan"], "--density"),
    (["--omega", "-0.5"], "--omega"),
    (["--sigma", "0"], "--sigma"),
    (["--sky-distance", "-1"], "--sky-distance"),
    (["--output-ext"], "must end in one of"),
])
def test_fog_options_are_checked_before_matching(scene, tmp_path, extra, needle):
    out = tmp_path / "fog.png"
    if extra == ["--output-ext"]:
        out, extra = tmp_path / "fog.gif", []
    # no --disparity: the pair would be matched (seconds, with progress lines) if the check came late
    assert_refused(run_cli("fog", scene / "im0.png", scene / "im1.png", "-o", out, *extra), needle, out_path=out)


def test_bokeh_focus_point_outside_and_bad_output_are_refused_before_matching(scene, tmp_path):
    out = tmp_path / "b.png"
    base = ["bokeh", scene / "im0.png", scene / "im1.png", "--f-number", "2"]
    assert_refused(run_cli(*base, "-o", out, "--focus-point", "500,10"), "--focus-point", "outside the 120×80",
                   out_path=out)
    assert_refused(run_cli(*base, "-o", tmp_path / "b.webm"), "must end in one of", out_path=tmp_path / "b.webm")
    assert_refused(run_cli(*base, "-o", out, "--refine", "bogus"), "unknown --refine", out_path=out)
    assert_refused(run_cli("star", scene / "im0.png", scene / "im1.png", "-o", tmp_path / "s.txt"),
                   "must end in one of", out_path=tmp_path / "s.txt")


@pytest.mark.parametrize("argv, needle", [
    (["fog"], "the following arguments are required"),
    (["fog", "a.png", "b.png", "-o", "x.png", "--density", "abc"], "invalid float value: 'abc'"),
    (["bokeh", "a.png", "b.png", "-o", "x.png", "--alpha", "a", "--scribbles", "b"], "not allowed with"),
    (["depth", "--bogus"], "the following arguments are required"),
    (["fog", "a.png", "b.png", "-o", "x.png", "--model", "magic"], "invalid choice: 'magic'"),
])
def test_argument_errors_are_one_line_with_a_help_hint(argv, needle):
    line = assert_refused(run_cli(*argv), needle)
    cmd = "stereofx " + argv[0]
    assert line.startswith(cmd + ": error: ") and line.endswith(f"(see '{cmd} --help')")


def test_corrupt_png_gives_one_line_with_the_decoders_reason(scene, tmp_path):
    data = bytearray((scene / "im0.png").read_bytes())
    i = data.find(b"IDAT")
    data[i + 8: i + 40] = bytes(32)  # the compressed stream broken, the header intact
    bad = tmp_path / "bad.png"
    bad.write_bytes(bytes(data))
    out = tmp_path / "f.png"
    line = assert_refused(run_cli("fog", bad, scene / "im1.png", "-o", out, "--disparity", scene / "disp.pfm"),
                          "bad.png: not a readable image", out_path=out)
    assert "libpng" in line  # captured into the line, not printed on a line of its own
    # a corrupt texture or mask is found before matching too (no progress lines before the error)
    for flag in ("--texture", "--mask"):
        assert_refused(run_cli("fog", scene / "im0.png", scene / "im1.png", "-o", out, flag, bad), flag, "libpng",
                       out_path=out)
    trunc = tmp_path / "trunc.png"
    trunc.write_bytes(bytes(data[:20]))
    assert_refused(run_cli("depth", trunc, trunc, "-o", tmp_path / "d.pfm"), "trunc.png", "header")


def test_refine_refuses_all_invalid_and_three_channel_disparities(scene, tmp_path):
    nan = tmp_path / "nan.pfm"
    io.write_disparity(nan, np.full((80, 120), np.nan, np.float32))
    out = tmp_path / "r.pfm"
    im0 = scene / "im0.png"
    for method in ("gaussian", "segment-median", "scanline"):
        assert_refused(run_cli("refine", nan, im0, "-o", out, "--method", method), "no valid", out_path=out)
    rgb = tmp_path / "rgb.pfm"
    io.write_pfm(rgb, np.ones((80, 120, 3), np.float32))
    assert_refused(run_cli("refine", rgb, im0, "-o", out, "--method", "gaussian"), "one channel", out_path=out)
    assert_refused(run_cli("fog", im0, scene / "im1.png", "-o", tmp_path / "f.png", "--disparity", rgb),
                   "one channel", out_path=tmp_path / "f.png")
    small = tmp_path / "small.pfm"
    io.write_disparity(small, np.ones((10, 10), np.float32))
    assert_refused(run_cli("refine", small, im0, "-o", out, "--method", "gaussian"), "10×10", "120×80", out_path=out)
    from reference.errors import StereofxError
    from reference.refine import refine

    with pytest.raises(StereofxError, match="no valid"):
        refine(np.full((4, 4), np.nan, np.float32), None, method="scanline")


def test_sourced_setup_leaves_an_interactive_shell_usable(tmp_path):
    script = (f"cd {tmp_path}\n"
              f"source {ROOT}/scripts/setup.sh\n"
              "echo \"status=$? dir=$PWD opts=$-\"\n"
              "set -o | grep -E '^(errexit|nounset|pipefail)' | tr -s ' \\t' ' '\n"
              "false\n"
              "ls /nonexistent-stereofx-dir 2>/dev/null\n"
              "echo \"alive stereofx=$(command -v stereofx)\"\n"
              "exit 7\n")
    r = subprocess.run(["bash", "-i"], input=script, capture_output=True, text=True, timeout=600,
                       env={**os.environ, "PS1": "$ "})
    out = r.stdout
    assert r.returncode == 7, (r.returncode, out, r.stderr[-2000:])  # reached the end: the shell survived
    assert f"status=0 dir={tmp_path} opts=" in out
    opts = out.split("opts=", 1)[1].split("\n", 1)[0]
    assert "e" not in opts and "u" not in opts
    assert "errexit off" in out and "nounset off" in out and "pipefail off" in out
    assert f"alive stereofx={ROOT}/.venv/bin/stereofx" in out
    # still a program too, and the scripts that source it still work
    assert subprocess.run(["bash", str(ROOT / "scripts/setup.sh")], capture_output=True, timeout=600).returncode == 0
    t = subprocess.run(["bash", str(ROOT / "scripts/test.sh"), "--collect-only", "-q", str(ROOT / "tests/test_io.py")],
                       capture_output=True, text=True, timeout=600, cwd=tmp_path)
    assert t.returncode == 0 and "tests collected" in t.stdout, t.stdout[-500:] + t.stderr[-500:]
