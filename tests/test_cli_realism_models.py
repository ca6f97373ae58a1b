"""The issue-11 realism models through the real command line: `stereofx fog --model physical`,
`stereofx bokeh --partial-occlusion` and `stereofx bokeh --highlights {thesis,energy,none}`.

Tiny calibrated scenes with exact disparity (so no matching runs): each new switch must change
the output in the physically expected direction, and every bad input must be one line on
stderr, exit status 2 and no file.
"""

from __future__ import annotations

import shutil

import numpy as np
import pytest
from scipy import ndimage

from reference import io
from reference.camera import StereoCamera
from stereofx.cli import main

LUMA = np.array([0.2126, 0.7152, 0.0722])


# ----------------------------------------------------------------------------- scenes
@pytest.fixture(scope="module")
def fog_scene(tmp_path_factory):
    """36×48: sky above, a colourful checker wall at 40 m with a lamp, a ground plane 1.6 m below the camera."""
    d = tmp_path_factory.mktemp("fog_scene")
    h, w = 36, 48
    cam = StereoCamera(focal_px=45.0, baseline_m=0.3, cx=w / 2 - 0.5, cy=h / 2 - 0.5, width=w, height=h)
    rows = np.arange(h)[:, None] - cam.cy
    with np.errstate(divide="ignore"):
        zg = np.where(rows > 0, 1.6 * cam.focal_px / np.where(rows > 0, rows, 1), np.inf)
    z = np.broadcast_to(zg, (h, w)).copy()
    z[(np.arange(h)[:, None] >= 10) & (z > 40)] = 40.0
    yy, xx = np.mgrid[0:h, 0:w]
    img = np.empty((h, w, 3), np.float32)
    img[:] = (0.12, 0.15, 0.22)  # a dull sky: the lamp is > 4x brighter (glow)
    wall = np.isfinite(z) & (z >= 40)
    ground = np.isfinite(z) & (z < 40)
    near = ground & (z < 6)
    chk = ((xx // 4 + yy // 4) % 2).astype(bool)
    img[wall & chk] = (0.6, 0.05, 0.05)
    img[wall & ~chk] = (0.05, 0.1, 0.5)
    img[ground] = (0.2, 0.25, 0.1)
    img[near & chk] = (0.35, 0.3, 0.15)
    lamp = np.zeros((h, w), bool)
    lamp[20:22, 30:32] = True
    img[lamp] = 1.0
    io.write_image(d / "im0.png", img)
    io.write_image(d / "im1.png", img)
    io.write_disparity(d / "d.pfm", cam.disparity(z.astype(np.float32)))
    io.write_calib(d / "calib.txt", io.calib_from_camera(cam, ndisp=16))
    ring = ndimage.binary_dilation(lamp, iterations=3) & ~lamp
    return {"dir": d, "wall": wall & ~ndimage.binary_dilation(lamp, iterations=4), "ground": ground, "near": near,
            "sky": ~np.isfinite(z), "ring": ring,
            "far_from_lamp": ~ndimage.binary_dilation(lamp, np.ones((3, 3), bool), iterations=10)}


@pytest.fixture(scope="module")
def bokeh_scene(tmp_path_factory):
    """90×120: a subject at 2 m (its matte and scribbles) before a textured background at 5 m, a clipped lamp at 3 m."""
    d = tmp_path_factory.mktemp("bokeh_scene")
    h, w = 90, 120
    cam = StereoCamera(focal_px=150.0, baseline_m=0.1, cx=w / 2 - 0.5, cy=h / 2 - 0.5, width=w, height=h)
    yy, xx = np.mgrid[0:h, 0:w]
    rng = np.random.default_rng(3)
    img = (0.03 + 0.05 * rng.random((h, w, 3))).astype(np.float32)
    img[(xx // 6 + yy // 6) % 2 == 0] *= 3
    subj = (np.abs(xx - 40) < 14) & (np.abs(yy - 50) < 22)
    img[subj] = (0.5, 0.35, 0.25)
    lamp = np.zeros((h, w), bool)
    lamp[20:24, 90:94] = True
    img[lamp] = 1.0
    z = np.where(subj, 2.0, 5.0).astype(np.float32)
    z[lamp] = 3.0  # the lamp's globe hangs in front of the background (an emitter, not a lit patch of it)
    io.write_image(d / "im0.png", img)
    io.write_image(d / "im1.png", img)
    io.write_disparity(d / "d.pfm", cam.disparity(z))
    io.write_calib(d / "calib.txt", io.calib_from_camera(cam, ndisp=16))
    io.write_mask(d / "alpha.png", subj.astype(np.uint8) * 255)
    scr = np.full((h, w), 128, np.uint8)
    scr[40:60, 32:48] = 255
    scr[2:8, :] = 0
    scr[:, 110:] = 0
    io.write_mask(d / "scribbles.png", scr)
    edge = np.where(subj, ndimage.distance_transform_edt(subj), ndimage.distance_transform_edt(~subj))
    return {"dir": d, "cam": cam, "depth": z, "subj": subj, "edge_px": edge, "lamp": lamp,
            "lamp_window": (slice(5, 40), slice(75, 110))}


def _fog(scene, out, *extra):
    d = scene["dir"]
    return main(["fog", str(d / "im0.png"), str(d / "im1.png"), "-o", str(out), "--disparity", str(d / "d.pfm"),
                 "--refine", "none", "--quiet", *extra])


def _bokeh(scene, out, *extra):
    d = scene["dir"]
    return main(["bokeh", str(d / "im0.png"), str(d / "im1.png"), "-o", str(out), "--disparity", str(d / "d.pfm"),
                 "--refine", "none", "--quiet", "--f-number", "1.4", "--equivalent-focal-length-mm", "100", *extra])


def _lum(img):
    return np.asarray(img, np.float64) @ LUMA


def _contrast(img, mask):
    y = _lum(img)[mask]
    return float(y.std() / y.mean())


def _chroma(img, mask):
    a = np.asarray(img, np.float64)[mask]
    return float((a.max(axis=1) - a.min(axis=1)).mean() / _lum(img)[mask].mean())


def _one_line_error(capsys, code, out):
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and not out.exists()
    assert len(err) == 1 and "error:" in err[0], err
    return err[0]


# ----------------------------------------------------------------------------- fog --model physical
def test_fog_physical_shorter_visibility_is_darker_and_greyer_far_away(fog_scene, tmp_path):
    thesis, short, long_ = tmp_path / "thesis.exr", tmp_path / "v80.exr", tmp_path / "v800.exr"
    assert _fog(fog_scene, thesis) == 0
    # sun, sun irradiance and sky radiance all "auto" (estimated from the image and its depth)
    # at the clear photo's exposure (--exposure keep): the physical brightness
    assert _fog(fog_scene, short, "--model", "physical", "--visibility-m", "80", "--exposure", "keep") == 0
    assert _fog(fog_scene, long_, "--model", "physical", "--visibility-m", "800", "--exposure", "keep") == 0
    t, s, lg = (io.read_image(p) for p in (thesis, short, long_))
    assert np.isfinite(s).all() and np.isfinite(lg).all() and s.min() >= 0
    assert np.abs(s - t).mean() > 0.02 and np.abs(lg - t).mean() > 0.02  # not the thesis model
    wall, near = fog_scene["wall"], fog_scene["near"]
    # far away: a thick fog veils the wall (less contrast, less colour) and takes its light (darker)
    assert _contrast(s, wall) < 0.8 * _contrast(lg, wall)
    assert _chroma(s, wall) < 0.5 * _chroma(lg, wall)
    assert _lum(s)[wall].mean() < _lum(lg)[wall].mean()
    # Koschmieder: the far wall loses more of its contrast than the ground near the camera
    assert _contrast(s, wall) / _contrast(lg, wall) < _contrast(s, near) / _contrast(lg, near)


def test_fog_physical_is_re_exposed_like_a_camera_by_default(fog_scene, tmp_path):
    """--exposure auto (the default): the physical brightness times one number, so that the fogged photo's
    median luminance is the clear photo's; --exposure keep leaves it at the clear photo's exposure."""
    opts = ["--model", "physical", "--visibility-m", "40", "--sun", "40,30", "--sun-irradiance", "3,3,3",
            "--sky-radiance", "0.12,0.15,0.22"]
    auto, keep = tmp_path / "auto.exr", tmp_path / "keep.exr"
    assert _fog(fog_scene, auto, *opts) == 0
    assert _fog(fog_scene, keep, *opts, "--exposure", "keep") == 0
    a, k = io.read_image(auto), io.read_image(keep)
    clear = io.read_image(fog_scene["dir"] / "im0.png")
    assert np.median(_lum(k)) < 0.8 * np.median(_lum(clear))  # a 40 m fog under a 60 m layer: darker
    assert np.median(_lum(a)) == pytest.approx(np.median(_lum(clear)), rel=0.02)
    ratio = a[k > 1e-3] / k[k > 1e-3]
    assert ratio.std() < 0.01 * ratio.mean()  # one scale for every pixel and channel
    assert _fog(fog_scene, tmp_path / "t.exr", "--exposure", "auto") == 2  # the thesis model has no such option


def test_fog_physical_switches_change_the_light_as_physics_says(fog_scene, tmp_path):
    base = ["--model", "physical", "--visibility-m", "200", "--sun", "40,30", "--sun-irradiance", "3,3,3",
            "--sky-radiance", "0.12,0.15,0.22", "--exposure", "keep"]
    runs = {"base": [], "no_glow": ["--no-glow"], "single": ["--no-multiple-scattering"], "low_sun": ["--sun", "10,30"],
            "thin": ["--layer-top-m", "5"], "falloff": ["--height-falloff", "0.3"], "absorbing": ["--albedo", "0.5"]}
    out = {}
    for name, extra in runs.items():
        path = tmp_path / f"{name}.exr"
        assert _fog(fog_scene, path, *base, *extra) == 0, name
        out[name] = _lum(io.read_image(path))
    b = out["base"]
    wall, ground, ring = fog_scene["wall"], fog_scene["ground"], fog_scene["ring"]
    # glow: the lamp (4.5x the sky) lights the fog around it; far from it nothing changes
    assert b[ring].mean() > 1.02 * out["no_glow"][ring].mean()
    far = fog_scene["far_from_lamp"]
    np.testing.assert_allclose(b[far], out["no_glow"][far], rtol=1e-3, atol=1e-5)
    # light scattered more than once is extra light in the veil
    assert b[wall].mean() > out["single"][wall].mean()
    # a low sun's light crosses more fog before it scatters: a dimmer veil
    assert out["low_sun"][wall].mean() < b[wall].mean()
    # a thinner layer (or one thinning upwards) takes less light from the ground
    assert out["thin"][ground].mean() > b[ground].mean()
    assert out["falloff"][ground].mean() > b[ground].mean()
    # droplets that absorb scatter less light towards the camera
    assert out["absorbing"][wall].mean() < b[wall].mean()


def test_fog_physical_refines_the_depth_for_its_fog_by_default(fog_scene, tmp_path, capsys):
    """Issue 23: --model physical refines with fog-transmittance unless --refine says otherwise;
    the thesis model keeps segment-median."""
    d = fog_scene["dir"]

    def run(out, *extra):
        return main(["fog", str(d / "im0.png"), str(d / "im1.png"), "-o", str(out), "--disparity", str(d / "d.pfm"),
                     "--quiet", "--visibility-m", "150", "--sun", "40,30", "--model", "physical", *extra])

    paths = {k: tmp_path / f"{k}.exr" for k in ("default", "ft", "sm")}
    assert run(paths["default"]) == 0
    assert run(paths["ft"], "--refine", "fog-transmittance") == 0
    assert run(paths["sm"], "--refine", "segment-median") == 0
    img = {k: io.read_image(p) for k, p in paths.items()}
    np.testing.assert_array_equal(img["default"], img["ft"])
    assert np.abs(img["default"] - img["sm"]).max() > 1e-3  # the refinement is not the thesis model's
    with pytest.raises(SystemExit):
        main(["fog", "--help"])
    said = " ".join(capsys.readouterr().out.split())
    assert "segment-median with --model thesis, fog-transmittance with --model physical" in said


def test_fog_thesis_default_unchanged_by_the_new_switch(fog_scene, tmp_path):
    a, b = tmp_path / "a.exr", tmp_path / "b.exr"
    assert _fog(fog_scene, a, "--density", "0.05") == 0
    assert _fog(fog_scene, b, "--density", "0.05", "--model", "thesis") == 0
    np.testing.assert_array_equal(io.read_image(a), io.read_image(b))


@pytest.mark.parametrize("extra, says", [
    (["--model", "physical", "--omega", "0.5"], "--omega"),
    (["--model", "physical", "--density", "0.02"], "--visibility-m 195.6"),
    (["--model", "physical", "--gamma-space"], "thesis model"),
    (["--model", "physical", "--arc", "0,0,0.3,0.3,0.6,0.6,1,1"], "--arc"),
    (["--model", "physical", "--baseline", "uniform"], "--baseline"),
    (["--visibility-m", "100"], "--model physical"),
    (["--no-glow"], "--model physical"),
    (["--sun", "auto"], "--sun"),
    (["--model", "physical", "--sun", "up"], "--sun"),
    (["--model", "physical", "--sun", "95,0"], "elevation"),
    (["--model", "physical", "--sun", "30"], "--sun"),
    (["--model", "physical", "--sun-irradiance", "1,2"], "--sun-irradiance"),
    (["--model", "physical", "--sky-radiance=-1,0,0"], "≥ 0"),
    (["--model", "physical", "--albedo", "1.5"], "--albedo"),
    (["--model", "physical", "--visibility-m", "-3"], "--visibility-m"),
    (["--model", "physical", "--visibility-m", "0"], "--visibility-m"),
    (["--model", "physical", "--layer-top-m", "0"], "--layer-top-m"),
    (["--model", "physical", "--height-falloff", "-1"], "--height-falloff"),
    (["--model", "physical", "--camera-height-m", "-2"], "--camera-height-m"),
    (["--model", "physical", "--pitch-deg", "120"], "--pitch-deg"),
    (["--model", "physical", "--uncalibrated"], "calibration"),
])
def test_fog_bad_options_one_line_no_file(fog_scene, tmp_path, capsys, extra, says):
    out = tmp_path / "bad.png"
    line = _one_line_error(capsys, _fog(fog_scene, out, *extra), out)
    assert says in line


def test_fog_physical_needs_calibration_and_dense_depth(fog_scene, tmp_path, capsys):
    src = fog_scene["dir"]
    for name in ("im0.png", "im1.png", "d.pfm"):
        shutil.copy(src / name, tmp_path / name)
    scene = {"dir": tmp_path}
    out = tmp_path / "out.png"
    assert "calibration" in _one_line_error(capsys, _fog(scene, out, "--model", "physical"), out)
    shutil.copy(src / "calib.txt", tmp_path / "calib.txt")
    d = io.read_disparity(tmp_path / "d.pfm")
    d[20:24, 5:9] = np.nan
    io.write_disparity(tmp_path / "d.pfm", d)
    assert "NaN" in _one_line_error(capsys, _fog(scene, out, "--model", "physical"), out)
    # no sky in the picture: "auto" reads the sky's light off the brightest surfaces (an indoor photo
    # renders instead of failing); a given sky radiance still rules
    d[np.isnan(d) | (d <= 0)] = 0.4
    io.write_disparity(tmp_path / "d.pfm", d)
    auto, given_sky = tmp_path / "auto.exr", tmp_path / "given.exr"
    assert _fog(scene, auto, "--model", "physical") == 0 and auto.exists()
    assert _fog(scene, given_sky, "--model", "physical", "--sky-radiance", "0.01,0.012,0.02") == 0
    a, g = io.read_image(auto), io.read_image(given_sky)
    assert np.isfinite(a).all() and a.min() >= 0 and np.abs(a - g).mean() > 1e-3  # the sky's light came from the image


# ----------------------------------------------------------------------------- bokeh
def test_bokeh_partial_occlusion_differs_only_near_the_matte_edge(bokeh_scene, tmp_path):
    from reference.bokeh import render_bokeh

    d = bokeh_scene["dir"]
    single, layered, scrib = tmp_path / "single.exr", tmp_path / "layered.exr", tmp_path / "scrib.exr"
    assert _bokeh(bokeh_scene, single, "--alpha", str(d / "alpha.png"), "--highlights", "none") == 0
    assert _bokeh(bokeh_scene, layered, "--alpha", str(d / "alpha.png"), "--highlights", "none",
                  "--partial-occlusion") == 0
    s, lay = io.read_image(single), io.read_image(layered)
    left = io.read_image(d / "im0.png")
    coc = render_bokeh(left, bokeh_scene["depth"], f_number=1.4, camera=bokeh_scene["cam"],
                       alpha=io.read_mask(d / "alpha.png") / 255.0, equivalent_focal_length_mm=100,
                       highlights=False).coc_px
    reach = float(np.nanmax(np.abs(coc))) / 2 + 2  # a blur disc's radius, and a margin
    assert reach < 15  # the scene leaves room away from the edge
    diff = np.abs(lay - s).max(axis=2)
    band = bokeh_scene["edge_px"] <= reach
    assert diff[band].max() > 0.01  # the layers see behind the silhouette
    assert diff[~band].max() < 1e-3  # ... and change nothing else
    # the matte may come from scribbles (closed-form matting) too
    assert _bokeh(bokeh_scene, scrib, "--scribbles", str(d / "scribbles.png"), "--highlights", "none",
                  "--partial-occlusion") == 0
    assert np.abs(io.read_image(scrib) - s)[band].max() > 0.01


def test_bokeh_energy_highlights_give_brighter_discs(bokeh_scene, tmp_path):
    d = bokeh_scene["dir"]
    out = {}
    for name, extra in {"thesis": ["--highlights", "thesis"], "energy": ["--highlights", "energy"],
                        "none": ["--highlights", "none"],
                        "alias": ["--no-highlights"],
                        "layered_energy": ["--highlights", "energy", "--partial-occlusion"]}.items():
        path = tmp_path / f"{name}.exr"
        assert _bokeh(bokeh_scene, path, "--alpha", str(d / "alpha.png"), *extra) == 0, name
        out[name] = io.read_image(path)
    win = bokeh_scene["lamp_window"]
    disc = {k: float(_lum(v)[win].sum()) for k, v in out.items()}
    # a clipped lamp holds far more light than its clipped pixels: its disc is brighter than the
    # thesis' recovery (5.32) and than keeping it clipped
    assert disc["energy"] > 5 * disc["thesis"] and disc["energy"] > 5 * disc["none"]
    assert disc["layered_energy"] > 5 * disc["thesis"]
    np.testing.assert_array_equal(out["alias"], out["none"])  # --no-highlights = --highlights none
    # only the lamp's neighbourhood changes: the in-focus subject is the same
    subj = ndimage.binary_erosion(bokeh_scene["subj"], iterations=3)
    np.testing.assert_allclose(out["energy"][subj], out["none"][subj], atol=1e-4)
    # PNG output clips the HDR result; the lamp's disc saturates
    png = tmp_path / "energy.png"
    assert _bokeh(bokeh_scene, png, "--alpha", str(d / "alpha.png"), "--highlights", "energy") == 0
    assert io.read_image(png)[bokeh_scene["lamp"]].min() > 0.99


@pytest.mark.parametrize("extra, says", [
    (["--partial-occlusion"], "--alpha"),
    (["--partial-occlusion", "--alpha", "{alpha}", "--baseline", "depth-free"], "--baseline"),
    (["--no-highlights", "--highlights", "energy"], "--no-highlights"),
    (["--highlights", "energy", "--highlight-strength", "2"], "--highlight-strength"),
    (["--highlights", "none", "--highlight-strength", "1"], "--highlight-strength"),
    (["--highlights", "energy", "--alpha", "{alpha}", "--baseline", "depth-free"], "baseline"),
    (["--highlight-strength", "-1"], "--highlight-strength"),
    (["--recipe", "{alpha}", "--partial-occlusion"], "--recipe"),
])
def test_bokeh_bad_options_one_line_no_file(bokeh_scene, tmp_path, capsys, extra, says):
    out = tmp_path / "bad.png"
    extra = [e.replace("{alpha}", str(bokeh_scene["dir"] / "alpha.png")) for e in extra]
    line = _one_line_error(capsys, _bokeh(bokeh_scene, out, *extra), out)
    assert says in line


def test_help_names_the_models(capsys):
    for cmd, words in (("fog", ("--model", "thesis", "physical", "visibility", "--sun")),
                       ("bokeh", ("--partial-occlusion", "--highlights", "(5.32)", "energy"))):
        with pytest.raises(SystemExit) as exc:
            main([cmd, "--help"])
        assert exc.value.code == 0
        text = capsys.readouterr().out
        assert all(w in text for w in words), (cmd, [w for w in words if w not in text])
