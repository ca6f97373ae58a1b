"""`stereofx bokeh`: the command on a tiny pair, the depth-free baseline, and bad input."""

from __future__ import annotations

import numpy as np
import pytest

from reference import io
from reference.bokeh import render_bokeh
from reference.camera import StereoCamera
from stereofx.cli import main


@pytest.fixture
def scene(tmp_path, planes_pair):
    left, right, disp, _ = planes_pair
    h, w = left.shape[:2]
    io.write_image(tmp_path / "im0.png", left)
    io.write_image(tmp_path / "im1.png", right)
    io.write_disparity(tmp_path / "disp.pfm", disp)
    cam = StereoCamera(focal_px=120.0, baseline_m=0.1, cx=w / 2, cy=h / 2, width=w, height=h)
    io.write_calib(tmp_path / "calib.txt", io.calib_from_camera(cam, ndisp=16))
    alpha = (disp > 8).astype(np.uint8) * 255
    io.write_mask(tmp_path / "alpha.png", alpha)
    scr = np.full((h, w), 128, np.uint8)
    scr[28:36, 40:56] = 255  # on the square (foreground)
    scr[2:6, 2:90] = 0  # background strip
    io.write_mask(tmp_path / "scribbles.png", scr)
    return tmp_path, cam, disp


def _args(folder, out, *extra):
    return ["bokeh", str(folder / "im0.png"), str(folder / "im1.png"), "-o", str(out), "--quiet", *extra]


def test_cli_matches_api(scene):
    folder, cam, disp = scene
    out = folder / "out.exr"
    code = main(_args(folder, out, "--f-number", "1.0", "--disparity", str(folder / "disp.pfm"), "--refine", "none",
                      "--alpha", str(folder / "alpha.png"), "--equivalent-focal-length-mm", "150", "--no-highlights"))
    assert code == 0 and out.exists()
    left = io.read_image(folder / "im0.png")
    alpha = io.read_mask(folder / "alpha.png") / 255.0
    expected = render_bokeh(left, cam.depth(io.read_disparity(folder / "disp.pfm")), f_number=1.0, alpha=alpha,
                            camera=cam, equivalent_focal_length_mm=150, highlights=False)
    got = io.read_exr(out)
    assert np.abs(got - expected.image).max() < 1e-3
    assert expected.coc_px.max() > 2  # it blurred something
    # The object (matte) is in focus and stays sharp.
    obj = disp > 8
    assert np.abs(got[obj] - left[obj]).mean() < 1e-3


def test_cli_with_matching_scribbles_and_options(scene):
    folder, _, _ = scene
    out = folder / "out.png"
    code = main(_args(folder, out, "--f-number", "1.4", "--scribbles", str(folder / "scribbles.png"),
                      "--aperture", "blades:6:10:0.2", "--swirl", "0.5", "--focal-length-mm", "120",
                      "--sensor-width-mm", "24"))
    assert code == 0 and out.exists()
    img = io.read_image(out)
    assert img.shape == io.read_image(folder / "im0.png").shape


def test_cli_depth_free_baseline(scene):
    folder, _, _ = scene
    out = folder / "base.png"
    code = main(_args(folder, out, "--f-number", "1.0", "--disparity", str(folder / "disp.pfm"), "--refine", "none",
                      "--alpha", str(folder / "alpha.png"), "--equivalent-focal-length-mm", "150",
                      "--baseline", "depth-free"))
    assert code == 0 and out.exists()
    left = io.read_image(folder / "im0.png")
    got = io.read_image(out)
    assert got[:, 80:].std() < 0.8 * left[:, 80:].std()


@pytest.mark.parametrize("extra, message", [
    (["--f-number", "0"], "f-number"),
    (["--f-number", "2", "--aperture", "hexagon"], "aperture"),
    (["--f-number", "2", "--focus-point", "999,1"], "--focus-point"),  # refused before matching (issue 19)
    (["--f-number", "2", "--focus-point", "3"], "focus-point"),
    (["--f-number", "2", "--baseline", "depth-free"], "alpha"),
    (["--f-number", "2", "--swirl", "-1"], "swirl"),
    (["--f-number", "2", "--alpha", "missing.png"], "missing"),
])
def test_cli_bad_input_one_line_exit_2_no_file(scene, capsys, extra, message):
    folder, _, _ = scene
    out = folder / "bad.png"
    code = main(_args(folder, out, "--disparity", str(folder / "disp.pfm"), "--refine", "none", *extra))
    err = capsys.readouterr().err.strip()
    assert code == 2
    assert len(err.splitlines()) == 1 and message in err
    assert not out.exists()


def test_cli_alpha_of_wrong_size(scene, capsys):
    folder, _, _ = scene
    io.write_mask(folder / "small.png", np.zeros((10, 10), np.uint8))
    out = folder / "bad.png"
    code = main(_args(folder, out, "--f-number", "2", "--alpha", str(folder / "small.png")))
    err = capsys.readouterr().err.strip()
    assert code == 2 and "10×10" in err and len(err.splitlines()) == 1 and not out.exists()


def test_a_lens_that_barely_blurs_says_so(scene, capsys):
    # f/16 on this small calibrated pair blurs well under 2 px: the photo comes back almost
    # unchanged, which is right for that lens, so the command says why and how to get more
    folder, _, _ = scene
    base = ["bokeh", str(folder / "im0.png"), str(folder / "im1.png"), "--disparity", str(folder / "disp.pfm"),
            "--refine", "none", "--no-highlights"]
    assert main([*base, "-o", str(folder / "a.png"), "--f-number", "16"]) == 0
    err = capsys.readouterr().err
    assert "blurs this photo by at most" in err and "--max-blur-px" in err and err.count("\n") == 1
    assert main([*base, "-o", str(folder / "c.png"), "--f-number", "1.0", "--equivalent-focal-length-mm", "150"]) == 0
    assert "blurs this photo" not in capsys.readouterr().err  # a blur that shows needs no note
