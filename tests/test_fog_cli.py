"""`stereofx fog` and the depth-free fog baselines."""

from __future__ import annotations

import json

import numpy as np
import pytest

from reference import io
from reference.baselines.fog import BASELINES, baseline, gradient, uniform
from reference.camera import StereoCamera
from reference.errors import StereofxError
from reference.fog import fog
from stereofx.cli import main


@pytest.fixture
def pair_files(tmp_path, planes_pair):
    left, right, disp, _ = planes_pair
    io.write_image(tmp_path / "im0.png", left)
    io.write_image(tmp_path / "im1.png", right)
    io.write_disparity(tmp_path / "disp.pfm", disp)
    return tmp_path, disp


def _calibrate(folder, shape):
    cam = StereoCamera(focal_px=80.0, baseline_m=0.2, cx=shape[1] / 2, cy=shape[0] / 2, width=shape[1],
                       height=shape[0])
    io.write_calib(folder / "calib.txt", io.calib_from_camera(cam, ndisp=16))
    return cam


def test_cli_fog_matches_api_uncalibrated(pair_files):
    folder, disp = pair_files
    out = folder / "fog.png"
    code = main(["fog", str(folder / "im0.png"), str(folder / "im1.png"), "-o", str(out), "--disparity",
                 str(folder / "disp.pfm"), "--refine", "none", "--density", "0.8", "--air", "0.9,0.9,1",
                 "--omega", "0", "--quiet"])
    assert code == 0 and out.exists()
    left = io.read_image(folder / "im0.png")
    cam = StereoCamera.relative(left.shape[1], left.shape[0])
    expected = fog(left, cam.depth(disp), density_per_m=0.8, air=(0.9, 0.9, 1), omega=0)
    got = io.read_image(out)
    assert np.abs(got - np.clip(expected, 0, 1)).max() < 0.01  # 8-bit rounding


def test_cli_fog_calibrated_with_everything(pair_files, tmp_path):
    folder, disp = pair_files
    left = io.read_image(folder / "im0.png")
    cam = _calibrate(folder, left.shape)
    io.write_image(tmp_path / "tex.png", np.tile(np.linspace(0, 1, 32, dtype=np.float32), (16, 1)), encoded=True)
    io.write_mask(tmp_path / "mask.png", np.full(left.shape[:2], 200, np.uint8))
    (tmp_path / "strokes.json").write_text(json.dumps({"strokes": [{"points": [[40, 30]], "radius_px": 10}]}))
    out = folder / "fog.exr"
    code = main(["fog", str(folder / "im0.png"), str(folder / "im1.png"), "-o", str(out), "--disparity",
                 str(folder / "disp.pfm"), "--refine", "none", "--density", "0.3", "--texture",
                 str(tmp_path / "tex.png"), "--mask", str(tmp_path / "mask.png"), "--strokes",
                 str(tmp_path / "strokes.json"), "--arc", "0,0.1,0.3,0.1,0.6,1,0.9,1", "--height-fog",
                 "falloff=0.5,camera_height=1.2,pitch=3", "--sigma", "2", "--quiet"])
    assert code == 0
    got = io.read_image(out)
    assert got.shape == left.shape and np.isfinite(got).all()
    plain = folder / "plain.exr"
    assert main(["fog", str(folder / "im0.png"), str(folder / "im1.png"), "-o", str(plain), "--disparity",
                 str(folder / "disp.pfm"), "--refine", "none", "--density", "0.3", "--quiet"]) == 0
    expected = fog(left, cam.depth(disp), camera=cam, density_per_m=0.3)
    np.testing.assert_allclose(io.read_image(plain), expected, atol=1e-3)  # EXR half precision
    assert np.abs(got - expected).max() > 0.01


def test_cli_thesis_switches(pair_files):
    folder, disp = pair_files
    left = io.read_image(folder / "im0.png")
    cam = _calibrate(folder, left.shape)
    sky = disp.copy()
    sky[:6] = 0.0  # disparity 0: infinitely far
    io.write_disparity(folder / "sky.pfm", sky)
    out = folder / "thesis.exr"
    assert main(["fog", str(folder / "im0.png"), str(folder / "im1.png"), "-o", str(out), "--disparity",
                 str(folder / "sky.pfm"), "--refine", "none", "--density", "0.4", "--gamma-space", "--distance", "z",
                 "--sky-distance", "50", "--sigma", "1.5", "--quiet"]) == 0
    expected = fog(left, cam.depth(sky), camera=cam, density_per_m=0.4, gamma_space=True, distance="z",
                   sky_distance_m=50.0, sigma_px=1.5)
    np.testing.assert_allclose(io.read_image(out), expected, atol=2e-3)


def test_cli_fog_matches_and_refines_without_disparity(pair_files):
    folder, _ = pair_files
    out = folder / "fog.png"
    code = main(["fog", str(folder / "im0.png"), str(folder / "im1.png"), "-o", str(out), "--refine", "scanline",
                 "--max-disparity", "16", "--matcher", "opencv-sgbm", "--quiet"])
    assert code == 0 and io.read_image(out).shape[:2] == (64, 96)


def test_cli_height_fog_with_fitted_ground(tmp_path):
    from reference.fog import FogRenderer, HeightFog

    # A floor seen by a level camera 1.2 m up: depth from the ray/plane intersection, a wall at 6 m.
    h, w = 60, 80
    cam = StereoCamera(focal_px=70.0, baseline_m=0.2, cx=39.5, cy=29.5, width=w, height=h)
    rows = np.arange(h)[:, None] - cam.cy
    with np.errstate(divide="ignore"):
        z = np.where(rows > 0, 1.2 * cam.focal_px / np.where(rows > 0, rows, 1), np.inf)
    z = np.minimum(np.broadcast_to(z, (h, w)), 6.0).astype(np.float32)
    disp = cam.disparity(z)
    rng = np.random.default_rng(1)
    left = rng.random((h, w, 3), dtype=np.float32)
    io.write_image(tmp_path / "im0.png", left)
    io.write_image(tmp_path / "im1.png", left)
    io.write_disparity(tmp_path / "d.pfm", disp)
    io.write_calib(tmp_path / "calib.txt", io.calib_from_camera(cam, ndisp=16))
    out = tmp_path / "hf.exr"
    assert main(["fog", str(tmp_path / "im0.png"), str(tmp_path / "im1.png"), "-o", str(out), "--disparity",
                 str(tmp_path / "d.pfm"), "--refine", "none", "--density", "0.5", "--height-fog",
                 "falloff=2,ground=fit", "--omega", "0", "--quiet"]) == 0
    depth = cam.depth(io.read_disparity(tmp_path / "d.pfm"))
    hf = HeightFog.from_ground(depth, cam, falloff_per_m=2.0)
    assert hf.camera_height_m == pytest.approx(1.2, rel=0.02) and abs(hf.pitch_deg) < 0.5
    expected = FogRenderer(io.read_image(tmp_path / "im0.png"), depth, camera=cam).render(
        density_per_m=0.5, omega=0, height_fog=hf)
    np.testing.assert_allclose(io.read_image(out), expected, atol=2e-3)
    assert main(["fog", str(tmp_path / "im0.png"), str(tmp_path / "im1.png"), "-o", str(out), "--disparity",
                 str(tmp_path / "d.pfm"), "--height-fog", "pitch=3,ground=fit", "--quiet"]) == 2


def test_cli_baselines(pair_files):
    folder, _ = pair_files
    left = io.read_image(folder / "im0.png")
    out = folder / "haze.exr"
    assert main(["fog", str(folder / "im0.png"), str(folder / "im1.png"), "-o", str(out), "--baseline", "gradient",
                 "--set", "top=0.7", "--set", "bottom=0.1", "--quiet"]) == 0
    np.testing.assert_allclose(io.read_image(out), gradient(left, top=0.7, bottom=0.1), atol=1e-3)
    assert main(["fog", str(folder / "im0.png"), str(folder / "im1.png"), "-o", str(out), "--baseline", "uniform",
                 "--set", "amount=0.25", "--air", "1,1,1", "--quiet"]) == 0
    np.testing.assert_allclose(io.read_image(out), uniform(left, amount=0.25, air=(1, 1, 1)), atol=1e-3)


@pytest.mark.parametrize("extra, match", [
    (["--density", "-1"], "--density"),  # named by its option, checked before any matching (issue 19)
    (["--air", "1,2"], "--air"),
    (["--arc", "0,0,1,1"], "--arc"),
    (["--arc", "0.3,0,1,0.2,0,0.9,0.7,1"], "not a function of tau"),
    (["--height-fog", "falloff=-1"], "falloff_per_m"),
    (["--height-fog", "bogus=1"], "no key"),
    (["--mask", "MISSING.png"], "MISSING"),
    (["--baseline", "uniform", "--set", "amount=3"], "amount"),
    (["--baseline", "gradient", "--set", "speed=3"], "no option"),
    (["--set", "amount=3"], "--set is for --baseline"),
    (["--disparity", "HOLES"], "NaN"),
])
def test_cli_bad_input_one_line_exit_2_no_file(pair_files, capsys, extra, match):
    folder, disp = pair_files
    if "HOLES" in extra:
        holes = disp.copy()
        holes[5:9, 5:9] = np.nan
        io.write_disparity(folder / "holes.pfm", holes)
        extra = ["--disparity", str(folder / "holes.pfm")]
    else:
        extra = [str(folder / e) if e == "MISSING.png" else e for e in extra]
        extra = ["--disparity", str(folder / "disp.pfm")] + extra
    out = folder / "bad.png"
    capsys.readouterr()
    code = main(["fog", str(folder / "im0.png"), str(folder / "im1.png"), "-o", str(out), "--refine", "none",
                 "--quiet"] + extra)
    err = capsys.readouterr().err
    assert code == 2
    assert err.count("\n") == 1 and err.startswith("stereofx fog: error:") and match in err
    assert not out.exists()


def test_baseline_closed_forms():
    rng = np.random.default_rng(0)
    img = rng.random((10, 8, 3), dtype=np.float32)
    air = np.array([0.9, 0.8, 0.7], np.float32)
    np.testing.assert_allclose(uniform(img, amount=0.3, air=air), 0.7 * img + 0.3 * air, rtol=1e-6)
    np.testing.assert_array_equal(uniform(img, amount=0.0), img)
    g = gradient(img, top=1.0, bottom=0.0, air=air)
    frac = ((np.arange(10) + 0.5) / 10)[:, None, None]
    np.testing.assert_allclose(g, img + (1 - frac) * (air - img), rtol=1e-5, atol=1e-6)
    # Constant outside [start, end].
    g = gradient(img, top=0.6, bottom=0.2, start=0.3, end=0.6, air=air)
    np.testing.assert_allclose(g[0], img[0] + 0.6 * (air - img[0]), rtol=1e-5)
    np.testing.assert_allclose(g[-1], img[-1] + 0.2 * (air - img[-1]), rtol=1e-5)
    # The baselines take no depth: same result for every depth, unlike fog.
    assert set(BASELINES) == {"uniform", "gradient"}
    np.testing.assert_array_equal(baseline(img, method="uniform", amount=0.3, air=air), uniform(img, amount=0.3,
                                                                                                 air=air))
    with pytest.raises(StereofxError, match="choose from uniform, gradient"):
        baseline(img, method="fancy")
    with pytest.raises(StereofxError, match="start < end"):
        gradient(img, start=0.5, end=0.5)
