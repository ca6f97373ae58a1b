"""The physical star (issue 11): reference.star_physical.physical_star and `stereofx star --model physical`.

Tiny synthetic night scenes with exact depth: a dark, slightly textured wall at 20 m and
clipped lamps hanging in front of it (so the energy model's layer test calls them sources).
Physics checked: the PSF keeps the lamps' flux (less what leaves the image), a brighter or
larger lamp gets a larger star, the spikes follow the blade count (N even → N, N odd → 2N).
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy.ndimage import map_coordinates
from scipy.signal import find_peaks

from reference import io
from reference.camera import StereoCamera
from reference.errors import StereofxError
from reference.highlights_energy import recover_energy
from reference.star_physical import default_psf_size, physical_psf, physical_star, pixel_pitch_um_of
from stereofx.cli import main

LUMA = np.array([0.2126, 0.7152, 0.0722])


def night(h=64, w=96, lamps=((31, 41, 1, 5.0),), *, seed=1, wall_m=20.0):
    """Image, depth, camera: a wall at ``wall_m`` and square lamps ``(y, x, half-size px, z m)``."""
    rng = np.random.default_rng(seed)
    img = (0.02 + 0.03 * rng.random((h, w, 3))).astype(np.float32)
    z = np.full((h, w), wall_m, np.float32)
    for y, x, r, d in lamps:
        img[y - r:y + r + 1, x - r:x + r + 1] = 1.0
        z[y - r:y + r + 1, x - r:x + r + 1] = d
    cam = StereoCamera(focal_px=120.0, baseline_m=0.1, cx=w / 2 - 0.5, cy=h / 2 - 0.5, width=w, height=h,
                       sensor_width_mm=w * 2.2e-3)  # 2.2 µm pixels
    return img, z, cam


def kept_fraction(em, psf):
    """Σ_p em(p)·(share of the PSF centred on p that lands in the image) / Σ em, per channel (direct sum)."""
    h, w = em.shape[:2]
    s = psf.shape[0]
    c = s // 2
    kept = np.zeros(3)
    for y, x in zip(*np.nonzero(em.max(axis=-1) > 0)):
        y0, y1 = max(0, c - y), min(s, c + h - y)
        x0, x1 = max(0, c - x), min(s, c + w - x)
        kept += em[y, x] * psf[y0:y1, x0:x1].sum(axis=(0, 1))
    return kept / em.sum(axis=(0, 1))


def second_moment_radius(added, cy, cx):
    y = np.maximum(np.asarray(added, np.float64) @ LUMA, 0.0)
    yy, xx = np.mgrid[:y.shape[0], :y.shape[1]]
    return float(np.sqrt((y * ((yy - cy) ** 2 + (xx - cx) ** 2)).sum() / y.sum()))


def spike_count(added, cy, cx, r1, r2):
    """Peaks of the mean log-luminance on rings r1..r2 around (cy, cx) vs angle (circular)."""
    lum = np.maximum(np.asarray(added, np.float64) @ LUMA, 1e-30)
    th = np.linspace(0, 2 * np.pi, 1440, endpoint=False)
    radii = np.linspace(r1, r2, 12)
    prof = np.mean([np.log10(map_coordinates(lum, [cy - r * np.sin(th), cx + r * np.cos(th)], order=1) + 1e-30)
                    for r in radii], axis=0)
    ext = np.concatenate([prof, prof, prof])
    pk, _ = find_peaks(ext, prominence=0.5)
    return int(((pk >= prof.size) & (pk < 2 * prof.size)).sum())


# ----------------------------------------------------------------------------- library
def test_flux_is_kept_in_the_middle_and_at_the_border():
    img, z, cam = night(lamps=((31, 41, 1, 5.0), (2, 90, 1, 6.0)))
    psf = physical_psf(size=31, f_number=16.0, pixel_pitch_um=2.2)
    np.testing.assert_allclose(psf.sum(axis=(0, 1)), 1.0, rtol=1e-5)
    _, est, em = recover_energy(img, depth=z, focal_px=cam.focal_px, return_estimates=True, return_emitters=True)
    assert len(est) == 2 and all(e.source_px == 9 for e in est)  # both lamps are sources
    out = physical_star(img, depth=z, camera=cam, psf_size=31)
    np.testing.assert_array_equal(out, physical_star(img, depth=z, camera=cam, psf=psf))  # pitch from the camera
    src = em.max(axis=-1) > 0
    base = np.where(src[..., None], 0.0, img)
    # Σ(out − base) = emitter flux × (1 − loss at the borders), per channel
    added = (out.astype(np.float64) - base).sum(axis=(0, 1))
    want = em.astype(np.float64).sum(axis=(0, 1)) * kept_fraction(em, psf)
    np.testing.assert_allclose(added, want, rtol=0.01)
    assert kept_fraction(em, psf).max() < 0.97  # the corner lamp really loses light
    # the estimates' flux is the emitted light (white: luminance = every channel)
    np.testing.assert_allclose(em.sum(axis=(0, 1)), sum(e.flux for e in est), rtol=1e-3)
    # a lamp well inside: output − input = its flux within 1 % (the clipped values it replaces are tiny)
    one, _, cam1 = night()
    out1, est1 = physical_star(one, depth=z, camera=cam1, psf_size=31, return_estimates=True)
    np.testing.assert_allclose((out1.astype(np.float64) - one).sum(axis=(0, 1)), est1[0].flux, rtol=0.01)


def test_brighter_and_larger_lamps_get_larger_stars():
    img, z, cam = night()
    big, zb, _ = night(lamps=((31, 41, 3, 5.0),))
    kw = dict(camera=cam, psf_size=41, f_number=16.0)
    out = physical_star(img, depth=z, **kw)
    bright = physical_star(img, depth=z, key_ratio=4.0e5, **kw)  # 10× the default source radiance
    larger = physical_star(big, depth=zb, **kw)
    r_small = second_moment_radius(out - img, 31, 41)
    r_large = second_moment_radius(larger - big, 31, 41)
    # moments of a convolution add: r² = r²(source) + r²(PSF); uniform squares of 3 and 7 px have
    # r² = 2·(k² − 1)/12 = 4/3 and 8, so the 7 px lamp's star is wider by r² + 6.67 px²
    assert r_large > r_small + 0.5
    assert r_large ** 2 - r_small ** 2 == pytest.approx(8.0 - 4.0 / 3.0, rel=0.05)
    # same PSF, 10× the light: far more of the star saturates (reaches the clip level)
    visible = (((out - img) @ LUMA) >= 1.0).sum()
    visible_bright = (((bright - img) @ LUMA) >= 1.0).sum()
    assert visible_bright > 2 * visible
    assert ((bright - img) @ LUMA).sum() == pytest.approx(10 * ((out - img) @ LUMA).sum(), rel=0.01)


@pytest.mark.parametrize("blades", [5, 6, 7, 8])
def test_spikes_follow_the_blade_count(blades):
    # 2 px per λ/D at 550 nm: the ring 20–42 px lies well outside the core
    img, z, cam = night(h=101, w=101, lamps=((50, 50, 0, 5.0),))
    out = physical_star(img, depth=z, blades=blades, f_number=16.0, pixel_pitch_um=4.4, psf_size=101)
    assert spike_count(out - img, 50, 50, 20, 42) == (blades if blades % 2 == 0 else 2 * blades)


def test_rotation_turns_the_star_and_emitters_replace_the_recovery():
    img, z, cam = night(h=101, w=101, lamps=((50, 50, 0, 5.0),))
    a = physical_star(img, depth=z, pixel_pitch_um=4.4, psf_size=61) - img
    b = physical_star(img, depth=z, pixel_pitch_um=4.4, psf_size=61, rotation_deg=30.0) - img
    # 6 blades turned by 30°: the pattern along the row is the unturned one along the column (0° ↔ 90°)
    row, col = b[50, 22:79] @ LUMA, a[22:79, 50] @ LUMA
    np.testing.assert_allclose(row, col, rtol=0.05, atol=1e-3 * row.max())
    assert not np.allclose(a[50, 22:79] @ LUMA, col, rtol=0.05, atol=1e-3 * row.max())
    em = np.zeros_like(img)
    em[50, 50] = 500.0
    c = physical_star(img, emitters=em, pixel_pitch_um=4.4, psf_size=61)
    assert (c - np.where(img >= 1, 0, img)).sum() == pytest.approx(1500.0, rel=1e-3)


def test_defaults_follow_the_image_and_camera():
    assert default_psf_size(96) == 15 and default_psf_size(1000) == 125 and default_psf_size(1001) == 125
    img, z, cam = night()
    assert pixel_pitch_um_of(cam, img.shape[1]) == pytest.approx(2.2)
    assert physical_psf(size=20, pixel_pitch_um=2.2).shape == (21, 21, 3)
    # without depth: the footprint model (the whole region emits)
    out, est = physical_star(img, pixel_pitch_um=2.2, return_estimates=True)
    added = (out - img) @ LUMA
    assert est[0].method == "footprint" and added[31, 48] > 0 and added.sum() == pytest.approx(est[0].flux, rel=0.01)


@pytest.mark.parametrize("kwargs, message", [
    (dict(pixel_pitch_um=2.2, psf=np.ones((5, 5, 3))), "psf is given"),
    (dict(psf=np.zeros((5, 5, 3))), "positive sum"),
    (dict(psf=np.ones((5, 5, 4))), "psf must be"),
    (dict(), "pixel_pitch_um is needed"),
    (dict(pixel_pitch_um=-1.0), "pixel_pitch_um"),
    (dict(pixel_pitch_um=2.2, blades=2), "blades"),
    (dict(pixel_pitch_um=2.2, psf_size=2), "psf_size"),
    (dict(pixel_pitch_um=2.2, f_number=0.0), "f_number"),
    (dict(pixel_pitch_um=2.2, depth=np.ones((3, 3))), "depth must have"),
    (dict(pixel_pitch_um=2.2, emitters=np.ones((3, 3, 3))), "emitters must have"),
    (dict(pixel_pitch_um=2.2, method="layers"), "needs depth"),
])
def test_bad_arguments(kwargs, message):
    img, _, _ = night()
    with pytest.raises(StereofxError, match=message):
        physical_star(img, **kwargs)


def test_no_highlights_is_an_error():
    img, z, cam = night(lamps=())
    with pytest.raises(StereofxError, match="no clipped highlights"):
        physical_star(img, depth=z, camera=cam)


# ----------------------------------------------------------------------------- command line
@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    """A scene folder (im0, im1, calib.txt with sensor_width_mm) with its exact disparity."""
    d = tmp_path_factory.mktemp("star_physical")
    img, z, cam = night(h=120, w=240, lamps=((60, 80, 4, 5.0), (40, 170, 3, 8.0)))  # the thesis sees them too
    io.write_image(d / "im0.png", img)
    io.write_image(d / "im1.png", img)
    io.write_disparity(d / "d.pfm", cam.disparity(z))
    io.write_calib(d / "calib.txt", io.calib_from_camera(cam, ndisp=16))
    bare = d / "bare"
    bare.mkdir()
    calib = io.calib_from_camera(cam, ndisp=16)
    del calib["sensor_width_mm"]
    io.write_calib(bare / "calib.txt", calib)
    for name in ("im0.png", "im1.png"):
        (bare / name).write_bytes((d / name).read_bytes())
    dark = d / "dark"
    dark.mkdir()
    io.write_image(dark / "im0.png", np.full_like(img, 0.05))
    io.write_image(dark / "im1.png", np.full_like(img, 0.05))
    io.write_calib(dark / "calib.txt", io.calib_from_camera(cam, ndisp=16))
    return {"dir": d, "img": img, "depth": z, "cam": cam}


def _star(folder, out, *extra):
    return main(["star", str(folder / "im0.png"), str(folder / "im1.png"), "-o", str(out), "--disparity",
                 str(folder.parent / "d.pfm" if folder.name in ("bare", "dark") else folder / "d.pfm"),
                 "--refine", "none", "--quiet", *extra])


def test_cli_physical_end_to_end(scene, tmp_path, capsys):
    d = scene["dir"]
    out, table = tmp_path / "stars.exr", tmp_path / "lamps.json"
    assert _star(d, out, "--model", "physical", "--tone", "none", "--f-number", "11", "--table", str(table)) == 0
    text = capsys.readouterr().out
    assert "2 clipped regions, 2 light sources; blades:6 at f/11, 2.2 µm pixels" in text and "31 px window" in text
    got = io.read_image(out)
    lamps = json.loads(table.read_text())["lamps"]
    assert len(lamps) == 2 and json.loads(table.read_text())["pixel_pitch_um"] == pytest.approx(2.2)
    # the same as the library on the same inputs (depth from the exact disparity)
    depth = scene["cam"].depth(io.read_disparity(d / "d.pfm"))
    want = physical_star(io.read_image(d / "im0.png"), depth=depth, camera=scene["cam"], f_number=11.0)
    np.testing.assert_allclose(got, want, rtol=1e-3, atol=1e-4)
    # the lamps' flux went into the picture (both well inside the 15 px PSF window's reach)
    assert (got.astype(np.float64) - io.read_image(d / "im0.png")).sum() == \
        pytest.approx(3 * sum(e["flux"] for e in lamps), rel=0.01)
    # PNG output clips; --blades/--rotation/--pixel-pitch-um/--psf-size reach the PSF
    png = tmp_path / "stars.png"
    assert _star(d, png, "--model", "physical", "--blades", "7", "--rotation", "5", "--pixel-pitch-um", "3.0",
                 "--psf-size", "21") == 0
    assert "blades:7 at f/16, 3 µm pixels" in capsys.readouterr().out
    assert io.read_image(png).max() <= 1.0 and io.read_image(png)[60, 90, 1] > scene["img"][60, 90, 1] + 0.01


def test_cli_thesis_stays_the_default(scene, tmp_path):
    d = scene["dir"]
    a, b = tmp_path / "a.png", tmp_path / "b.png"
    assert _star(d, a) == 0 and _star(d, b, "--model", "thesis") == 0
    np.testing.assert_array_equal(io.read_image(a), io.read_image(b))


@pytest.mark.parametrize("where, args, message", [
    ("", ["--model", "physical", "--strength", "1"], "--strength belongs to the thesis model"),
    ("", ["--model", "physical", "--variations", "0", "--seed", "0"], "--variations, --seed belong to the thesis"),
    ("", ["--model", "physical", "--texture", "circle"], "--texture belongs"),
    ("", ["--model", "physical", "--baseline", "uniform"], "--baseline belongs"),
    ("", ["--model", "physical", "--gamma-space"], "--gamma-space belongs"),
    ("", ["--model", "physical", "--fallback", "median"], "--fallback belongs"),
    ("", ["--model", "physical", "--blades", "6", "--curvature", "0.2"], "--curvature belongs"),
    ("", ["--psf-size", "31"], "--psf-size belongs to the physical model"),
    ("", ["--pixel-pitch-um", "2", "--f-number", "8"], "--f-number, --pixel-pitch-um belong to the physical"),
    ("", ["--model", "physical", "--f-number", "0"], "--f-number must be"),
    ("", ["--model", "physical", "--pixel-pitch-um", "-2"], "--pixel-pitch-um must be"),
    ("", ["--model", "physical", "--psf-size", "2"], "--psf-size must be"),
    ("", ["--model", "physical", "--blades", "2"], "--blades must be"),
    ("", ["--model", "physical", "--uncalibrated"], "needs metric depth"),
    ("bare", ["--model", "physical"], "no sensor_width_mm; give --pixel-pitch-um"),
    ("dark", ["--model", "physical"], "no clipped highlights"),
])
def test_cli_bad_options(scene, tmp_path, capsys, where, args, message):
    folder = scene["dir"] / where if where else scene["dir"]
    out = tmp_path / "bad.png"
    rc = _star(folder, out, *args)
    err = capsys.readouterr().err
    assert rc == 2 and message in err and err.count("\n") == 1 and "Traceback" not in err
    assert not out.exists()


def test_cli_bare_calibration_with_a_pitch_works(scene, tmp_path):
    out = tmp_path / "ok.png"
    assert _star(scene["dir"] / "bare", out, "--model", "physical", "--pixel-pitch-um", "2.2") == 0
    assert out.exists()
