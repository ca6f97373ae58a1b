"""EXIF → camera (issue 17): lens and sensor from a photo's metadata, the phone default without it,
and the circle of confusion a JPEG's EXIF focal length gives, measured on the rendered bokeh."""

from __future__ import annotations

import math

import numpy as np
import pytest
from PIL import Image

from reference import io
from reference.camera import PHONE_EQUIVALENT_FOCAL_MM, PHONE_SENSOR_WIDTH_MM, camera_without_calibration
from reference.exif import read_exif
from stereofx.cli import main

DIAG_FF = math.hypot(36.0, 24.0)


def _save(path, rgb_u8, *, exif_tags=None, sub_tags=None, **save):
    im = Image.fromarray(rgb_u8)
    ex = Image.Exif()
    for k, v in (exif_tags or {}).items():
        ex[k] = v
    if sub_tags:
        ifd = ex.get_ifd(0x8769)
        for k, v in sub_tags.items():
            ifd[k] = v
    im.save(path, exif=ex, **save)
    return path


def test_lens_sensor_and_distance_from_exif(tmp_path, rng):
    img = (rng.random((120, 160, 3)) * 255).astype(np.uint8)
    p = _save(tmp_path / "a.jpg", img, exif_tags={0x010F: "Maker", 0x0110: "Model X"},
              sub_tags={0x920A: 6.0, 0xA405: 26, 0x9206: 1.5, 0x829D: 1.8}, quality=90)
    e = read_exif(p)
    assert (e.make, e.model, e.focal_length_mm, e.focal_length_35mm, e.subject_distance_m, e.f_number) == \
        ("Maker", "Model X", 6.0, 26.0, 1.5, 1.8)
    # crop 26/6; the 35 mm equivalent is on the diagonal, the width follows from the 4:3 aspect
    assert e.sensor_width_mm == pytest.approx(DIAG_FF * 6.0 / 26.0 * 0.8, rel=1e-9)
    cam, note = camera_without_calibration(160, 120, exif=e)
    assert cam.focal_px == pytest.approx(26.0 / DIAG_FF * 200.0) and cam.baseline_m == 1.0
    assert cam.focal_length_mm == pytest.approx(6.0, rel=1e-6)  # focal_px · sensor / width: the actual lens
    assert "EXIF" in note and "Model X" in note


def test_sensor_from_focal_plane_resolution(tmp_path, rng):
    """A camera without the 35 mm equivalent (most DSLRs): sensor width = pixels / FocalPlaneXResolution."""
    img = (rng.random((100, 150, 3)) * 255).astype(np.uint8)
    res = 6000 / (23.5 / 25.4)  # pixels per inch of a 23.5 mm wide, 6000 px sensor
    p = _save(tmp_path / "d.jpg", img, sub_tags={0x920A: 35.0, 0xA20E: res, 0xA210: 2, 0xA002: 6000, 0xA003: 4000})
    e = read_exif(p)
    assert e.sensor_width_mm == pytest.approx(23.5, rel=1e-4) and e.focal_length_35mm is None
    cam, _ = camera_without_calibration(150, 100, exif=e)  # the image was resized: the field of view stays
    assert cam.focal_px == pytest.approx(35.0 / 23.5 * 150, rel=1e-4)


def test_no_exif_is_the_documented_phone(tmp_path, rng):
    p = tmp_path / "n.png"
    io.write_image(p, rng.random((90, 120, 3)).astype(np.float32))
    assert read_exif(p) is None
    cam, note = camera_without_calibration(120, 90)
    assert cam.focal_px == pytest.approx(PHONE_EQUIVALENT_FOCAL_MM / DIAG_FF * 150.0)
    assert cam.sensor_width_mm == PHONE_SENSOR_WIDTH_MM and "phone" in note


def _second_moment(img, centre, radius):
    """E[r²] of the light in a window about ``centre``, background removed."""
    y0, x0 = centre
    win = img[y0 - radius:y0 + radius + 1, x0 - radius:x0 + radius + 1].mean(axis=2).astype(np.float64)
    win = np.clip(win - np.median(img), 0, None)
    yy, xx = np.mgrid[-radius:radius + 1, -radius:radius + 1]
    return float((win * (xx * xx + yy * yy)).sum() / win.sum())


def _disc_diameter(out, src, centre, radius):
    """Diameter of the uniform disc ``src`` was convolved with: second moments add under convolution,
    and a disc of radius R has E[r²] = R²/2."""
    return 2.0 * math.sqrt(2.0 * (_second_moment(out, centre, radius) - _second_moment(src, centre, radius)))


@pytest.mark.parametrize("lens", [(85.0, 136), (50.0, 80)])
def test_exif_focal_length_sets_the_circle_of_confusion(tmp_path, lens):
    """A point light on a far plane behind a focused near square, the same pixels under two EXIF lenses:
    the rendered disc has the thin lens' diameter f²·W / (w·F·(D_f − f)) · (1 − d_bg/d_fg), with the
    relative depth scaled so that the focused square sits at the EXIF's subject distance."""
    f_mm, f35 = lens
    h, w = 120, 160
    d_bg, d_fg = 5.0, 20.0
    img = np.full((h, w, 3), 10, np.uint8)
    img[40:80, 10:50] = 60  # the near square, in focus
    img[58:63, 108:113] = 250  # the point light on the far plane (a 5×5 block: JPEG keeps it compact)
    disp = np.full((h, w), d_bg, np.float32)
    disp[40:80, 10:50] = d_fg
    tags = dict(sub_tags={0x920A: f_mm, 0xA405: f35, 0x9206: 2.4}, exif_tags={0x0110: "tele"},
                quality=100, subsampling=0)
    _save(tmp_path / "L.jpg", img, **tags)
    _save(tmp_path / "R.jpg", img, **tags)
    io.write_disparity(tmp_path / "d.pfm", disp)
    out = tmp_path / "out.exr"
    code = main(["bokeh", str(tmp_path / "L.jpg"), str(tmp_path / "R.jpg"), "-o", str(out), "--quiet", "--disparity",
                 str(tmp_path / "d.pfm"), "--refine", "none", "--f-number", "2", "--focus-point", "30,60",
                 "--highlights", "none"])
    assert code == 0
    res = io.read_image(out)
    sensor = DIAG_FF * f_mm / f35 * w / math.hypot(w, h)
    expect = f_mm ** 2 * w / (sensor * 2.0 * (2400.0 - f_mm)) * (1 - d_bg / d_fg)
    src = io.read_image(tmp_path / "L.jpg")
    got = _disc_diameter(res, src, (60, 110), 14)
    assert abs(got - expect) < 0.1 * expect + 0.5, (got, expect)
    # the square is in focus: unchanged
    assert np.abs(res[45:75, 15:45] - src[45:75, 15:45]).max() < 1e-3
