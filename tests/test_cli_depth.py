"""`stereofx depth`: real files in, PFM out; bad input → one line on stderr, exit 2, no output file."""

from __future__ import annotations

import os
import subprocess
import sys

import numpy as np
import pytest

from reference import io
from stereofx.cli import main
from conftest import make_planes_pair


@pytest.fixture(scope="module")
def pair_dir(tmp_path_factory):
    d = tmp_path_factory.mktemp("pair")
    left, right, disp, occ = make_planes_pair(width=120, height=80)
    io.write_image(d / "left.png", left)
    io.write_image(d / "right.png", right)
    np.save(d / "gt.npy", np.where(occ, np.nan, disp))
    return d


def _run(argv, capsys):
    code = main(["depth", *argv])
    err = capsys.readouterr().err
    return code, err


def test_depth_writes_pfm_and_preview(pair_dir, tmp_path, capsys):
    out, prev = tmp_path / "d.pfm", tmp_path / "d.png"
    code, err = _run([str(pair_dir / "left.png"), str(pair_dir / "right.png"), "-o", str(out), "--max-disparity", "16",
                      "--preview", str(prev), "--quiet"], capsys)
    assert code == 0, err
    d = io.read_disparity(out)
    gt = np.load(pair_dir / "gt.npy")
    good = np.isfinite(d) & np.isfinite(gt)
    assert good.mean() > 0.5 and np.mean(np.abs(d[good] - gt[good]) <= 1) > 0.95
    img = io.read_image(prev)
    assert img.shape == (80, 120, 3)
    assert "wrote" in err and "% valid" in err


@pytest.mark.parametrize("matcher,cost", [("opencv-sgbm-3way", None), ("sgm", "zncc"), ("isgm", None)])
def test_depth_matchers_and_costs(pair_dir, tmp_path, capsys, matcher, cost):
    out = tmp_path / "d.exr"
    argv = [str(pair_dir / "left.png"), str(pair_dir / "right.png"), "-o", str(out), "--max-disparity", "16",
            "--matcher", matcher, "--quiet"]
    if cost:
        argv += ["--cost", cost]
    code, err = _run(argv, capsys)
    assert code == 0, err
    assert np.isfinite(io.read_disparity(out)).mean() > 0.4


def test_depth_uses_calib_beside_left(tmp_path, motorcycle_half, capsys):
    from reference.io import calib_from_camera

    s = motorcycle_half
    io.write_image(tmp_path / "im0.png", s.left)
    io.write_image(tmp_path / "im1.png", s.right)
    io.write_calib(tmp_path / "calib.txt", calib_from_camera(s.camera, ndisp=32))
    out = tmp_path / "d.pfm"
    code, err = _run([str(tmp_path / "im0.png"), str(tmp_path / "im1.png"), "-o", str(out), "--quiet",
                      "--set", "paths=4"], capsys)
    assert code == 0, err
    assert "disparities 0…32" in err
    d = io.read_disparity(out)
    assert np.nanmax(d) <= 32


def test_depth_uncalibrated(tmp_path, motorcycle_half, capsys):
    s = motorcycle_half
    io.write_image(tmp_path / "a.png", s.left)
    io.write_image(tmp_path / "b.png", s.right)
    out = tmp_path / "d.pfm"
    code, err = _run([str(tmp_path / "a.png"), str(tmp_path / "b.png"), "-o", str(out), "--uncalibrated", "--quiet"],
                     capsys)
    assert code == 0, err
    assert "inlier pairs" in err and "vertical error" in err
    assert io.read_disparity(out).shape == (250, 370)


def _bad_inputs(tmp_path, pair_dir):
    left, right = str(pair_dir / "left.png"), str(pair_dir / "right.png")
    small = tmp_path / "small.png"
    io.write_image(small, np.zeros((80, 100, 3), np.float32))
    tiny = tmp_path / "tiny.png"
    io.write_image(tiny, np.zeros((1, 1, 3), np.float32))
    text = tmp_path / "notes.png"
    text.write_text("not an image")
    nan = tmp_path / "nan.exr"
    img = io.read_image(left)
    img[3, 4, 1] = np.nan
    io.write_exr(nan, img)
    return {
        "different sizes": ([left, str(small)], "RIGHT is 100×80 but LEFT is 120×80"),
        "missing file": ([left, str(tmp_path / "none.png")], "not found"),
        "non-image file": ([left, str(text)], "notes.png"),
        "max disparity ≥ width": ([left, right, "--max-disparity", "120"], "--max-disparity must be between 1"),
        "1×1 images": ([str(tiny), str(tiny)], "at least 2×2"),
        "NaN in input": ([str(nan), right], "NaN"),
        "unknown matcher": ([left, right, "--matcher", "bm"], "unknown matcher 'bm'; choose from"),
        "unknown cost": ([left, right, "--cost", "sad"], "unknown cost 'sad'"),
        "bad output suffix": ([left, right, "--output-override", "x.png"], "must end in .pfm or .exr"),
    }


@pytest.mark.parametrize("case", ["different sizes", "missing file", "non-image file", "max disparity ≥ width",
                                  "1×1 images", "NaN in input", "unknown matcher", "unknown cost",
                                  "bad output suffix"])
def test_bad_input_one_line_exit_2_no_output(pair_dir, tmp_path, case):
    argv, message = _bad_inputs(tmp_path, pair_dir)[case]
    out = tmp_path / "out.pfm"
    if "--output-override" in argv:
        i = argv.index("--output-override")
        out = tmp_path / argv[i + 1]
        argv = argv[:i] + argv[i + 2:]
    env = dict(os.environ, STEREOFX_QUIET="1")
    p = subprocess.run([sys.executable, "-m", "stereofx", "depth", *argv, "-o", str(out)], capture_output=True,
                       text=True, env=env, timeout=120)
    assert p.returncode == 2, p.stderr
    lines = [ln for ln in p.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1, p.stderr
    assert lines[0].startswith("stereofx depth: error:") and message in lines[0], lines[0]
    assert "Traceback" not in p.stderr
    assert not out.exists()
    assert not [f for f in os.listdir(tmp_path) if f.startswith(".out")]  # no temporary left behind


def test_help_lists_matchers(capsys):
    with pytest.raises(SystemExit):
        main(["depth", "--help"])
    text = capsys.readouterr().out
    assert "opencv-sgbm-3way" in text and "--uncalibrated" in text and "census" in text
