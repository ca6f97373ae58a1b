"""Stars from the recovered lamp energy (issue 17): every clipped lamp from one pixel up gets a star,
its energy follows the lamp's recovered flux; the default highlight recovery ("auto")."""

from __future__ import annotations

import numpy as np
import pytest

from reference import io
from reference.errors import StereofxError
from reference.highlights_energy import estimate_energy, explained_by_surfaces, recover_energy, recover_highlights
from reference.star import energy_highlights, get_texture, star
from stereofx.cli import main

H, W = 96, 160


def _night(rng_seed=0):
    """A dark street-like frame (key ≈ 0.01 of the clip level): textured, no clipping."""
    rng = np.random.default_rng(rng_seed)
    return (0.004 + 0.012 * rng.random((H, W, 3))).astype(np.float32)


def _ring(shape, x, y, r0, r1):
    yy, xx = np.mgrid[:shape[0], :shape[1]]
    d2 = (xx - x) ** 2 + (yy - y) ** 2
    return (d2 > r0 * r0) & (d2 <= r1 * r1)


def test_a_one_pixel_clipped_lamp_gets_a_star():
    img = _night()
    img[40, 70] = 1.0  # a lamp whose clipped core is one pixel
    disp = np.full((H, W), 30.0, np.float32)
    ring = _ring(img.shape, 70, 40, 1.5, 6.0)
    # the default (luminance="depth": V_S from the disparity on every lamp) and the energy star alike
    for kw, source in ((dict(disparity=disp), "region"), (dict(disparity=None, luminance="energy"), "energy")):
        disparity = kw.pop("disparity")
        out, hs = star(img, disparity, texture="blades:6", tone="none", return_highlights=True, **kw)
        assert len(hs) == 1 and hs[0].area_px == 1 and hs[0].depth_source == source
        added = out - img
        # light lands around the pixel, not only on it: a star, not a brighter dot
        assert float(added[ring].sum()) > 0.2, kw
        assert float(added[ring].max()) > 0.01, kw
        assert np.all(added >= -1e-6)
    # the thesis' shape filter (R_S > 2 px, 5.27) drops it: the switch keeps the thesis' behaviour
    thesis, hs_t = star(img, disp, texture="blades:6", tone="none", return_highlights=True, luminance="thesis")
    assert hs_t == [] and np.array_equal(thesis, img)


def test_a_jpeg_lamp_below_255_is_clipped_and_gets_a_star():
    """JPEG q90 rings a clipped one-pixel lamp down to a few codes below 255 (the exact rule sees
    nothing); a bright wall just below the top code is no lamp (it goes on past the level)."""
    import io as pyio

    from PIL import Image

    from reference.color import srgb_to_linear
    from reference.highlights import clipped_regions

    rng = np.random.default_rng(7)
    u8 = (10 + 30 * rng.random((H, W, 3))).astype(np.uint8)
    u8[:, 120:] = np.linspace(200, 251, W - 120).astype(np.uint8)[None, :, None]  # a bright, smooth wall
    lamps = [(40, 30), (60, 80)]
    for y, x in lamps:
        u8[y, x] = 255
    buf = pyio.BytesIO()
    Image.fromarray(u8).save(buf, format="JPEG", quality=90)
    img = srgb_to_linear(np.asarray(Image.open(buf), np.float32) / 255.0)
    assert clipped_regions(img, clip_rule="exact")[0] < len(lamps)  # the thesis' rule misses some
    n, labels = clipped_regions(img)
    assert n == len(lamps) and all(labels[y, x] > 0 for y, x in lamps)
    out, hs = star(img, np.full((H, W), 20.0, np.float32), texture="blades:6", tone="none", return_highlights=True)
    assert len(hs) == len(lamps)
    for y, x in lamps:
        assert float((out - img)[_ring(img.shape, x, y, 1.5, 6.0)].sum()) > 0.2


def test_star_energy_follows_the_recovered_flux():
    rng = np.random.default_rng(1)
    img = (0.004 + 0.012 * rng.random((200, 400, 3))).astype(np.float32)
    lamps = [(50, 100, 0), (150, 100, 1), (250, 100, 2), (350, 100, 3)]  # half-sizes 0..3 → 1, 9, 25, 49 px
    for x, y, r in lamps:
        img[y - r:y + r + 1, x - r:x + r + 1] = 1.0
    tex = get_texture("blades:6")
    out, hs = star(img, None, luminance="energy", texture="blades:6", tone="none", return_highlights=True)
    assert len(hs) == len(lamps)
    added = (out - img) @ np.array([0.2126, 0.7152, 0.0722], np.float32)
    energy = [float(added[y - 49:y + 50, x - 49:x + 50].sum()) for x, y, _ in lamps]
    est = {round(e.x): e.flux for e in estimate_energy(img, method="footprint")}
    flux = [est[x] for x, _, _ in lamps]
    assert np.all(np.diff(energy) > 0) and np.all(np.diff(flux) > 0)
    # energy ∝ flux (the share and the texture's mean fix the constant), to the windows' cropping
    ratio = np.array(energy) / np.array(flux)
    assert ratio.max() / ratio.min() < 1.5
    # a stronger setting scales every star's energy by the same factor (size by its square root)
    hs4 = energy_highlights(img, texture=tex, strength=4.0)
    np.testing.assert_allclose([np.sqrt(h.luminance) for h in hs4], [2 * np.sqrt(h.luminance) for h in hs],
                               rtol=1e-6)


def test_daylight_clipping_is_explained_by_surfaces_and_left_alone():
    rng = np.random.default_rng(2)
    day = (0.1 + 0.3 * rng.random((H, W, 3))).astype(np.float32)
    day[10:20, 10:20] = 1.0  # a white patch: clipped, but a lit surface can be that bright
    assert explained_by_surfaces(day)
    np.testing.assert_array_equal(recover_highlights(day), day)
    night = _night(3)
    night[10:13, 10:13] = 1.0
    assert not explained_by_surfaces(night)
    # without metric depth nothing is recovered by default (the footprint model loses to none at night)
    np.testing.assert_array_equal(recover_highlights(night), night)
    rec = recover_highlights(night, method="footprint")
    np.testing.assert_array_equal(rec, recover_energy(night, method="footprint"))
    z = np.full((H, W), 20.0)
    z[10:13, 10:13] = 8.0  # a lamp before a wall: layers with depth
    np.testing.assert_array_equal(recover_highlights(night, depth=z, focal_px=200.0),
                                  recover_energy(night, depth=z, focal_px=200.0, method="layers"))
    assert float((rec[10:13, 10:13] @ np.array([0.2126, 0.7152, 0.0722], np.float32)).min()) > 10.0  # a lamp: far above its clip
    # in daylight an energy star only carries the clipped pixels' own light
    day[40:43, 40:43] = 1.0  # and a small one, of the night lamp's size
    hs_day = [h for h in energy_highlights(day, texture=get_texture("blades:6")) if h.area_px == 9]
    hs_night = energy_highlights(night, texture=get_texture("blades:6"))
    assert hs_day[0].luminance < hs_night[0].luminance / 5


def test_energy_stars_refuse_thesis_only_options():
    img = _night()
    img[40, 70] = 1.0
    with pytest.raises(StereofxError, match="min_radius_px"):
        star(img, None, luminance="energy", min_radius_px=1.0)
    with pytest.raises(StereofxError, match="luminance"):
        star(img, None, luminance="bright")


def test_cli_star_luminance_energy_puts_a_star_on_a_one_pixel_lamp(tmp_path):
    img = _night(4)
    img[48, 80] = 1.0
    left, right = tmp_path / "im0.png", tmp_path / "im1.png"
    io.write_image(left, img)
    io.write_image(right, img)
    pfm = tmp_path / "d.pfm"
    io.write_disparity(pfm, np.full((H, W), 10.0, np.float32))
    out = tmp_path / "star.exr"
    assert main(["star", str(left), str(right), "-o", str(out), "--disparity", str(pfm), "--refine", "none",
                 "--luminance", "energy", "--tone", "none", "--quiet"]) == 0
    res = io.read_image(out)
    base = io.read_image(left)
    ring = _ring(img.shape, 80, 48, 1.5, 6.0)
    assert float((res - base)[ring].sum()) > 0.2


def _bokeh_pair(tmp_path, img, z):
    from reference.camera import StereoCamera

    h, w = img.shape[:2]
    cam = StereoCamera(focal_px=150.0, baseline_m=0.1, cx=w / 2 - 0.5, cy=h / 2 - 0.5, width=w, height=h)
    io.write_image(tmp_path / "im0.png", img)
    io.write_image(tmp_path / "im1.png", img)
    io.write_disparity(tmp_path / "d.pfm", cam.disparity(z))
    io.write_calib(tmp_path / "calib.txt", io.calib_from_camera(cam, ndisp=16))


def _cli_bokeh(tmp_path, name, *extra):
    out = tmp_path / f"{name}.exr"
    assert main(["bokeh", str(tmp_path / "im0.png"), str(tmp_path / "im1.png"), "-o", str(out), "--disparity",
                 str(tmp_path / "d.pfm"), "--refine", "none", "--quiet", "--f-number", "1.4",
                 "--equivalent-focal-length-mm", "100", "--focus-depth", "2", *extra]) == 0
    return io.read_image(out)


def test_cli_bokeh_default_highlights_auto(tmp_path):
    """Night + calibration: the default recovers the lamp (brighter disc than none); daylight: = none."""
    night = _night(5)
    night[20:24, 60:64] = 1.0
    z = np.full((H, W), 6.0, np.float32)
    z[20:24, 60:64] = 4.0  # the lamp's globe before the background
    _bokeh_pair(tmp_path, night, z)
    auto, none = _cli_bokeh(tmp_path, "auto"), _cli_bokeh(tmp_path, "none", "--highlights", "none")
    win = (slice(5, 40), slice(45, 80))
    lum = np.array([0.2126, 0.7152, 0.0722], np.float32)
    assert float((auto[win] @ lum).sum()) > 5 * float((none[win] @ lum).sum())
    day_dir = tmp_path / "day"
    day_dir.mkdir()
    rng = np.random.default_rng(6)
    day = (0.1 + 0.3 * rng.random((H, W, 3))).astype(np.float32)
    day[20:24, 60:64] = 1.0
    _bokeh_pair(day_dir, day, z)
    np.testing.assert_array_equal(_cli_bokeh(day_dir, "auto"), _cli_bokeh(day_dir, "none", "--highlights", "none"))
