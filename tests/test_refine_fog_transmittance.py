"""The physical fog's default refinement (issue 23): mean transmittance of like-coloured neighbours."""

import numpy as np
import pytest

from reference.camera import StereoCamera
from reference.errors import StereofxError
from reference.pipeline import fog_refine_options
from reference.refine import refine
from reference.refine.fog_transmittance import far_sky, sky_zeros
from reference.refine.rules import sky_mask

K = 20.0  # extinction_px: optical depth 10 at d = 2 px, 2 at d = 10 px


def _textured(h, w, colour, seed=0):
    rng = np.random.default_rng(seed)
    return (np.asarray(colour, np.float32) + 0.02 * rng.random((h, w, 3))).astype(np.float32)


def test_a_clean_plane_is_left_alone():
    img = _textured(30, 40, [0.3, 0.3, 0.3])
    flat = np.full((30, 40), 5.0, np.float32)
    out = refine(flat, img, method="fog-transmittance", extinction_px=K)
    np.testing.assert_array_equal(out, flat)  # a window that agrees keeps its value exactly
    tilted = np.tile(np.linspace(4.0, 6.0, 40, dtype=np.float32), (30, 1))
    out = refine(tilted, img, method="fog-transmittance", extinction_px=K)
    assert np.abs(out - tilted).max() < 0.02 * 6.0  # a tilted plane moves by < 2 %


def _fattened_band(scale=1):
    """A grey backdrop (d = 2) with a red subject (d = 10) on its right quarter, 40×160 (× ``scale``,
    disparities too); the matched disparity fattens the subject 3 px (× scale) over the backdrop, as
    window matching does at a depth edge. Returns (image, true disparity, matched disparity)."""
    h, w, edge, band = 40 * scale, 160 * scale, 120 * scale, 3 * scale
    img = _textured(h, w, [0.4, 0.4, 0.4])
    img[:, edge:] = _textured(h, w - edge, [0.8, 0.1, 0.1], seed=1)
    truth = np.full((h, w), 2.0 * scale, np.float32)
    truth[:, edge:] = 10.0 * scale
    raw = truth.copy()
    raw[:, edge - band:edge] = 10.0 * scale
    return img, truth, raw


def test_a_fattened_band_takes_the_background_fog():
    img, truth, raw = _fattened_band()  # the window: 8 px (5 % of the width)
    out = refine(raw, img, method="fog-transmittance", extinction_px=K)
    t_true, t_raw, t_out = (np.exp(-K / d[:, 117:120]) for d in (truth, raw, out))
    # the band's transmittance error (what the fog image shows) drops by ~half: its like-coloured
    # window holds 8 px of true backdrop beside the 3 px band (the rest is the mean's prior)
    assert np.abs(t_out - t_true).mean() < 0.6 * np.abs(t_raw - t_true).mean()
    # the subject keeps its own distance: its colour differs from the band's
    assert np.abs(out[:, 124:] - 10.0).max() < 0.5


def test_a_sky_sliver_is_a_failed_match_and_real_sky_stays_sky():
    h, w = 40, 60
    img = _textured(h, w, [0.35, 0.3, 0.25])
    d = np.full((h, w), 6.0, np.float32)
    d[:, :3] = 0.0  # the left band: zeros down the frame's height (no counterpart in the right image)
    d[20:24, 30:34] = 0.0  # a textureless spot matched at the search's floor
    out = refine(d, img, method="fog-transmittance", extinction_px=K)
    assert (out > 5.0).all()  # no pixel became infinitely far
    sky = d.copy()
    sky[:12] = 0.0  # a real sky over the frame's top, pale (not the thesis' blue sky rule)
    img[:12] = _textured(12, w, [0.5, 0.6, 0.7], seed=2)
    mask = sky_zeros(sky, img)
    assert mask[:12, 3:].all() and not mask[12:].any()
    out = refine(sky, img, method="fog-transmittance", extinction_px=K)
    # sky beyond the window (3 px) from the wall stays infinitely far; the wall keeps its distance
    assert (out[:8] == 0).all() and (out[12:] > 5.0).all()


def _right_of(left, disparity):
    """The right view of ``left`` for an integer disparity per pixel: R(x − d) = L(x)."""
    h, w = disparity.shape
    right = np.empty_like(left)
    cols = np.arange(w)
    for y in range(h):
        right[y] = left[y, np.clip(cols + int(disparity[y, 0]), 0, w - 1)]
    return right


def test_a_bright_region_the_pair_places_far_is_sky():
    h, w = 40, 60
    img = _textured(h, w, [0.35, 0.3, 0.25])
    truth = np.full((h, w), 6.0, np.float32)
    img[:12] = np.array([0.5, 0.8, 1.0], np.float32)  # a clear, textureless sky (rule 4.1: blue > 0.9)
    truth[:12] = 0.0
    right = _right_of(img, truth)
    matched = truth.copy()
    matched[:12] = 4.0  # the matcher's smoothness gave the sky the horizon's disparity
    mask = far_sky(matched, img, right)
    assert mask[:12].all() and not mask[12:].any()
    out = refine(matched, img, method="fog-transmittance", extinction_px=K, right=right)
    assert (out[:8] == 0).all() and (out[14:] > 5.0).all()
    # without the right image only zero disparities can be sky: the sky keeps the matcher's 4 px
    assert (refine(matched, img, method="fog-transmittance", extinction_px=K)[:8] > 3.0).all()
    # a pale, textured wall at 3 px passes the sky rule but matches only at its own disparity
    wall = img.copy()
    rng = np.random.default_rng(4)
    wall[:12] = np.float32([0.45, 0.75, 0.85]) + np.float32(0.15) * rng.random((12, w, 3), np.float32)
    d_wall = truth.copy()
    d_wall[:12] = 3.0
    assert sky_mask(wall)[:6].mean() > 0.9  # the thesis rule alone would call it sky
    assert not far_sky(d_wall, wall, _right_of(wall, d_wall)).any()
    # a region clipped in every channel (a lamp, a lit wall at night) has no colour to match
    lit = img.copy()
    lit[:12] = 1.0
    assert sky_mask(lit)[:6].all()
    assert not far_sky(matched, lit, _right_of(lit, truth)).any()


def test_the_pipeline_gives_the_strategy_its_right_image():
    from reference.pipeline import depth_from_pair

    h, w = 40, 60
    img = _textured(h, w, [0.35, 0.3, 0.25])
    truth = np.full((h, w), 6.0, np.float32)
    img[:12] = np.array([0.5, 0.8, 1.0], np.float32)
    truth[:12] = 0.0
    matched = truth.copy()
    matched[:12] = 4.0
    cam = StereoCamera(focal_px=60.0, baseline_m=0.2, cx=w / 2 - 0.5, cy=h / 2 - 0.5, width=w, height=h)
    res = depth_from_pair(img, _right_of(img, truth), camera=cam, disparity=matched, refine="fog-transmittance",
                          refine_options={"extinction_px": K})
    assert (res.disparity[:8] == 0).all() and np.isinf(res.depth[:8]).all()
    assert (res.disparity[14:] > 5.0).all()


def test_bad_input_is_refused():
    img = _textured(8, 10, [0.3, 0.3, 0.3])
    d = np.full((8, 10), 3.0, np.float32)
    with pytest.raises(StereofxError, match="extinction_px"):
        refine(d, img, method="fog-transmittance", extinction_px=-1.0)
    with pytest.raises(StereofxError, match="sigma_color"):
        refine(d, img, method="fog-transmittance", extinction_px=K, sigma_color=0.0)
    with pytest.raises(StereofxError):
        refine(d, img[:4], method="fog-transmittance", extinction_px=K)
    with pytest.raises(StereofxError, match="no option"):
        refine(d, img, method="fog-transmittance", extinction=K)
    bright = img.copy()
    bright[:2] = 1.0  # a sky rule region at the top, so the right image is read
    with pytest.raises(StereofxError):
        refine(d, bright, method="fog-transmittance", extinction_px=K, right=bright[:, :5])
    with pytest.raises(StereofxError, match="extinction"):
        fog_refine_options(StereoCamera(focal_px=100.0, baseline_m=0.1, cx=5.0, cy=4.0, width=10, height=8), 0.0)


def test_the_fog_options_read_the_fog_and_the_camera():
    cam = StereoCamera(focal_px=200.0, baseline_m=0.1, cx=5.0, cy=4.0, width=10, height=8, doffs=1.5)
    opts = fog_refine_options(cam, 0.05)
    assert opts == pytest.approx({"extinction_px": 0.05 * 200.0 * 0.1, "doffs_px": 1.5})
    # with doffs the far plane is d = −doffs: a clean map stays as it is
    d = np.full((8, 10), 4.0, np.float32)
    out = refine(d, _textured(8, 10, [0.3, 0.3, 0.3]), method="fog-transmittance", **opts)
    np.testing.assert_array_equal(out, d)


def test_the_physical_fog_command_passes_its_fog_to_it(tmp_path):
    from reference import io
    from reference.effects import render
    from reference.params import PhysicalFogParams
    from stereofx.cli import main

    h, w = 30, 40
    cam = StereoCamera(focal_px=40.0, baseline_m=0.3, cx=w / 2 - 0.5, cy=h / 2 - 0.5, width=w, height=h)
    img = _textured(h, w, [0.3, 0.25, 0.2])
    img[:, 25:] = _textured(h, 15, [0.6, 0.1, 0.1], seed=3)
    d = np.full((h, w), 1.2, np.float32)  # a wall at 10 m …
    d[:, 25:] = 6.0  # … and a near subject at 2 m
    d[:, :2] = 0.0  # the left band, matched at the search's floor: not sky
    io.write_image(tmp_path / "im0.png", img)
    io.write_image(tmp_path / "im1.png", img)
    io.write_disparity(tmp_path / "d.pfm", d)
    io.write_calib(tmp_path / "calib.txt", io.calib_from_camera(cam, ndisp=16))
    opts = ["--model", "physical", "--visibility-m", "30", "--sun", "40,30", "--sun-irradiance", "3,3,3",
            "--sky-radiance", "0.5,0.5,0.6", "--exposure", "keep", "--quiet", "--disparity", str(tmp_path / "d.pfm")]
    own, raw = tmp_path / "own.exr", tmp_path / "raw.exr"
    assert main(["fog", str(tmp_path / "im0.png"), str(tmp_path / "im1.png"), "-o", str(own), *opts,
                 "--refine", "fog-transmittance"]) == 0
    assert main(["fog", str(tmp_path / "im0.png"), str(tmp_path / "im1.png"), "-o", str(raw), *opts,
                 "--refine", "none"]) == 0
    left = io.read_image(tmp_path / "im0.png")
    cam_read = io.camera_from_calib(io.read_calib(tmp_path / "calib.txt"), width=w, height=h)
    refined = refine(d, left, method="fog-transmittance", **fog_refine_options(cam_read, 3.912 / 30))
    params = PhysicalFogParams(visibility_m=30, sun=(40.0, 30.0), sun_irradiance=(3.0, 3.0, 3.0),
                               sky_radiance=(0.5, 0.5, 0.6))
    expect = render("fog", left, cam_read.depth(refined), model="physical", camera=cam_read, params=params).image
    got = io.read_image(own)
    np.testing.assert_allclose(got, expect, rtol=1e-3, atol=1e-4)
    # the raw map's left band is "sky" (+inf): full fog there; the refined one sees the wall
    assert np.abs(refined[:, :2] - 1.2).max() < 0.1
    band_raw = io.read_image(raw)[:, :2]
    assert np.abs(band_raw - got[:, :2]).mean() > 0.1 * band_raw.mean()


def test_a_large_map_is_refined_on_a_stride_and_brought_back_to_full_size():
    """``work_pixels``: the fattened band of the test above, four times the size, refined on every
    2nd pixel (the disparity, k and window scaled with it) comes out as at full size."""
    img, truth, raw = _fattened_band(scale=2)
    h, w = raw.shape
    raw[10:14, 100:104] = np.nan  # a hole
    k = 2 * K
    full = refine(raw, img, method="fog-transmittance", extinction_px=k, work_pixels=None)
    strided = refine(raw, img, method="fog-transmittance", extinction_px=k, work_pixels=h * w // 4)
    assert strided.shape == full.shape and np.isfinite(strided).all()
    t_full, t_str, t_true, t_raw = (np.exp(-k / d) for d in (full, strided, truth, raw))
    assert np.abs(t_str - t_full).mean() < 0.01
    band = (slice(None), slice(234, 240))
    assert np.abs(t_str - t_true)[band].mean() < 0.6 * np.abs(t_raw - t_true)[band].mean()
    assert np.abs(strided[:, :200] - 4.0).max() < 0.05 and np.abs(strided[:, 250:] - 20.0).max() < 0.5
    flat = np.full((h, w), 5.0, np.float32)  # a clean plane is still a clean plane
    np.testing.assert_allclose(refine(flat, img, method="fog-transmittance", extinction_px=k, work_pixels=1000),
                               flat, rtol=1e-5)
    with pytest.raises(StereofxError, match="work_pixels"):
        refine(raw, img, method="fog-transmittance", extinction_px=k, work_pixels=0)
    with pytest.raises(StereofxError, match="right"):  # a wrong-sized right image is refused, not resized
        refine(raw, img, method="fog-transmittance", extinction_px=k, right=img[:, :100], work_pixels=1000)
