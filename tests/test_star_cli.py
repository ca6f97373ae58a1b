"""`stereofx star`: options, the highlight report, baselines, bad input (exit 2, one line, no file)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from reference import io
from stereofx.cli import main

W, H = 240, 120


@pytest.fixture()
def night_pair(tmp_path):
    """A dark pair with two clipped lamps, and a disparity with an occluded band over the first."""
    img = np.full((H, W, 3), 0.01, np.float32)
    yy, xx = np.mgrid[:H, :W]
    for x, y, fringe in ((60, 60, (1.0, 0.5, 0.05)), (180, 60, (0.05, 1.0, 0.1))):
        d2 = (xx - x) ** 2 + (yy - y) ** 2
        img[(d2 > 16) & (d2 <= 30)] = fringe
        img[d2 <= 16] = 1.0
    left, right = tmp_path / "im0.png", tmp_path / "im1.png"
    io.write_image(left, img)
    io.write_image(right, img)
    disp = np.full((H, W), 20.0, np.float32)
    disp[:, 40:80] = np.nan
    pfm = tmp_path / "disp.pfm"
    io.write_disparity(pfm, disp)
    return tmp_path, str(left), str(right), str(pfm), img


def test_star_with_disparity_reports_the_fallback_and_writes_the_table(night_pair, capsys):
    tmp, left, right, pfm, img = night_pair
    out, table = tmp / "stars.png", tmp / "stars.json"
    rc = main(["star", left, right, "-o", str(out), "--disparity", pfm, "--blades", "7", "--strength", "4",
               "--variations", "2", "--seed", "3", "--table", str(table), "--refine", "none", "--quiet"])
    assert rc == 0
    text = capsys.readouterr().out
    assert "2 highlights, 2 stars; 1 used the surrounding depth" in text
    assert "fallback depth: highlight 0 at (60.0, 60.0)" in text
    res = io.read_image(out)
    assert res.shape == img.shape and np.abs(res - io.read_image(left)).max() > 0.1
    data = json.loads(table.read_text())
    assert data["texture"] == "blades:7:0:0"
    assert [h["depth_source"] for h in data["highlights"]] == ["fallback", "region"]
    assert data["highlights"][1]["color_class"] == "green"


@pytest.mark.parametrize("extra", [["--texture", "filter:4", "--tone", "reinhard"], ["--baseline", "uniform"],
                                   ["--baseline", "random", "--seed", "1"], ["--fallback", "none", "--gamma-space", "--refine", "none"], []])
def test_star_options(night_pair, extra, capsys):
    tmp, left, right, pfm, img = night_pair
    out = tmp / "o.png"
    assert main(["star", left, right, "-o", str(out), "--disparity", pfm, "--quiet", *extra]) == 0
    assert out.exists()
    text = capsys.readouterr().out
    if "--fallback" in extra:
        assert "no depth, no star: highlight 0" in text
    if not extra:  # default joint-bilateral refinement fills the hole, and says so
        assert "no raw disparity, depth from the joint-bilateral refinement: highlight 0" in text


def test_star_same_seed_same_file(night_pair):
    tmp, left, right, pfm, _ = night_pair
    a, b = tmp / "a.png", tmp / "b.png"
    for p in (a, b):
        assert main(["star", left, right, "-o", str(p), "--disparity", pfm, "--variations", "3", "--seed", "5",
                     "--quiet"]) == 0
    assert a.read_bytes() == b.read_bytes()


def test_star_hdr_output(night_pair):
    tmp, left, right, pfm, _ = night_pair
    out = tmp / "o.exr"
    assert main(["star", left, right, "-o", str(out), "--disparity", pfm, "--tone", "none", "--strength", "9",
                 "--quiet"]) == 0
    assert io.read_image(out).max() > 1.0


def test_star_with_matching_on_a_real_pair(tmp_path, motorcycle_half, capsys):
    s = motorcycle_half
    clipped = (s.left * 3.0 >= 1.0).all(axis=2)
    left = np.where(clipped[..., None], 1.0, s.left * 0.2).astype(np.float32)
    right = np.minimum(s.right * 0.2, 1.0).astype(np.float32)
    io.write_image(tmp_path / "im0.png", left)
    io.write_image(tmp_path / "im1.png", right)
    out = tmp_path / "o.png"
    rc = main(["star", str(tmp_path / "im0.png"), str(tmp_path / "im1.png"), "-o", str(out), "--max-disparity", "48",
               "--quiet"])
    assert rc == 0 and out.exists()
    assert "highlights" in capsys.readouterr().out


@pytest.mark.parametrize("args, message", [
    (["--texture", "comet"], "valid textures"),
    (["--blades", "2"], "--blades"),
    (["--curvature", "2", "--blades", "6"], "--curvature"),
    (["--strength", "-1"], "--strength"),
    (["--variations", "-2"], "--variations"),
    (["--curvature", "0.3"], "go with --blades"),
])
def test_star_bad_input(night_pair, capsys, args, message):
    tmp, left, right, pfm, _ = night_pair
    out = tmp / "bad.png"
    rc = main(["star", left, right, "-o", str(out), "--disparity", pfm, "--quiet", *args])
    err = capsys.readouterr().err
    assert rc == 2 and message in err and err.count("\n") == 1
    assert not out.exists()


def test_star_bad_files(night_pair, capsys, tmp_path):
    tmp, left, right, pfm, _ = night_pair
    small = tmp / "small.pfm"
    io.write_disparity(small, np.ones((10, 10), np.float32))
    for args in (["star", left, str(tmp / "nope.png"), "-o", str(tmp / "x.png")],
                 ["star", left, right, "-o", str(tmp / "x.png"), "--disparity", str(small)],
                 ["star", left, right, "-o", str(tmp / "no_dir" / "x.png"), "--disparity", pfm]):
        rc = main(args + ["--quiet"])
        err = capsys.readouterr().err
        assert rc == 2 and err.count("\n") == 1 and "Traceback" not in err
    assert not (tmp / "x.png").exists()


# reference/stereo/selfcalib.py (not ours) calls np.cross on 2-D vectors, deprecated in NumPy 2.
@pytest.mark.filterwarnings("ignore:Arrays of 2-dimensional vectors are deprecated:DeprecationWarning")
def test_star_uncalibrated_pair(tmp_path, motorcycle_half, capsys):
    """Self-calibration (§6.3) on the pair as two hand-held shots: relative disparity is enough."""
    s = motorcycle_half
    clipped = (s.left * 3.0 >= 1.0).all(axis=2)
    left = np.where(clipped[..., None], 1.0, s.left * 0.3).astype(np.float32)
    right = np.minimum(s.right * 0.3, 1.0).astype(np.float32)
    io.write_image(tmp_path / "a.png", left)
    io.write_image(tmp_path / "b.png", right)
    out = tmp_path / "o.png"
    rc = main(["star", str(tmp_path / "a.png"), str(tmp_path / "b.png"), "-o", str(out), "--uncalibrated",
               "--max-disparity", "48", "--strength", "2", "--quiet"])
    assert rc == 0 and out.exists()
    text = capsys.readouterr().out
    n_hl, n_stars = int(text.split()[0]), int(text.split()[2])  # "N highlights, K stars; ..."
    assert n_hl >= 3 and n_stars >= 1
    assert np.abs(io.read_image(out) - io.read_image(tmp_path / "a.png")).max() > 0.05
