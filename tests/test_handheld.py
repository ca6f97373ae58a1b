"""A hand-held Motorcycle (issue 17): the right view rolled 0.5° and shifted 2 px, both views JPEG
quality 90, no calib.txt — what a photographer brings. The pair is found unrectified without
``--uncalibrated``, and bokeh, fog and stars visibly change the photo; at f/2 focused on the engine
the background loses at least half its detail (Laplacian energy) and the engine keeps 70 %."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from PIL import Image
from scipy import ndimage

from reference import io
from stereofx.cli import main

#: The engine of half-size Motorcycle (pixel, x, y) and the size the tests run at.
ENGINE = (185, 125)
SIZE = (370, 250)
#: EXIF of the shots: an APS-C camera (crop 1.5) whose field of view is Motorcycle's calibrated one
#: (35 mm equivalent 48 mm ⇔ focal 497 px at 370 px width; the calibration says 497.5), focused at 2.4 m.
EXIF = {0x920A: 32.0, 0xA405: 48, 0x9206: 2.4}


def _jpeg(path, rgb_u8, exif_tags):
    ex = Image.Exif()
    ex[0x0110] = "hand-held test camera"
    ifd = ex.get_ifd(0x8769)
    for k, v in exif_tags.items():
        ifd[k] = v
    Image.fromarray(rgb_u8).save(path, quality=90, exif=ex)
    return path


@pytest.fixture(scope="module")
def handheld(tmp_path_factory):
    import skimage.data

    folder = tmp_path_factory.mktemp("handheld")
    left, right, disp = skimage.data.stereo_motorcycle()
    w, h = SIZE
    left = cv2.resize(left, (w, h), interpolation=cv2.INTER_AREA)
    right = cv2.resize(right, (w, h), interpolation=cv2.INTER_AREA)
    roll = cv2.getRotationMatrix2D(((w - 1) / 2, (h - 1) / 2), 0.5, 1.0)
    roll[1, 2] += 2.0  # and 2 px down
    right = cv2.warpAffine(right, roll, (w, h), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    gt = np.asarray(disp, np.float32)[::2, ::2][:h, :w] / 2.0
    gt[~np.isfinite(gt)] = np.nan
    paths = {}
    for tag, tags in (("exif", EXIF), ("plain", {})):
        paths[tag] = (_jpeg(folder / f"L_{tag}.jpg", left, tags), _jpeg(folder / f"R_{tag}.jpg", right, tags))
    return folder, paths, gt


def _run(capsys, left, right, out, *extra):
    code = main([extra[0], str(left), str(right), "-o", str(out), "--quiet", *extra[1:]])
    return code, capsys.readouterr().err


def _grey(path):
    return io.read_image(path, linear=False).mean(axis=2)


def _laplacian_kept(before, after, region):
    la = cv2.Laplacian(before.astype(np.float32), cv2.CV_32F)
    lb = cv2.Laplacian(after.astype(np.float32), cv2.CV_32F)
    return float((lb[region] ** 2).sum() / (la[region] ** 2).sum())


def _regions(gt):
    """Engine: within 5 % of the engine's true disparity; background: below half of it (twice as far)."""
    x, y = ENGINE
    d_f = float(np.nanmedian(gt[y - 5:y + 6, x - 5:x + 6]))
    g = np.nan_to_num(gt, nan=-1.0)
    engine = ndimage.binary_erosion(np.abs(g - d_f) < 0.05 * d_f, iterations=3)
    background = ndimage.binary_erosion((g >= 0) & (g < 0.5 * d_f), iterations=3)
    return engine, background


def test_unrectified_pair_detected_and_bokeh_at_f2(handheld, tmp_path, capsys):
    folder, paths, gt = handheld
    left, right = paths["exif"]
    out = tmp_path / "bokeh.png"
    code, err = _run(capsys, left, right, out, "bokeh", "--f-number", "2", "--focus-point", "%d,%d" % ENGINE)
    assert code == 0
    # found without --uncalibrated, said in one line
    lines = [ln for ln in err.splitlines() if "not rectified" in ln]
    assert len(lines) == 1 and "self-calibrated" in lines[0], err
    engine, background = _regions(gt)
    assert engine.sum() > 2000 and background.sum() > 10000
    before, after = _grey(left), _grey(out)
    kept_bg, kept_engine = _laplacian_kept(before, after, background), _laplacian_kept(before, after, engine)
    assert kept_bg <= 0.5, kept_bg
    assert kept_engine >= 0.7, kept_engine


def test_phone_default_blurs_less_than_the_exif_lens(handheld, tmp_path, capsys):
    """Same pixels, no EXIF: the documented phone (26 mm equivalent, 7 mm sensor) at f/2 keeps far more
    background detail than the APS-C lens — the physics of small sensors — while --max-blur-px (and the
    uncalibrated default blur) gives a visible blur in image terms on any camera."""
    folder, paths, gt = handheld
    engine, background = _regions(gt)
    left, right = paths["plain"]
    before = _grey(left)
    kept = {}
    for name, extra in (("phone f/2", ("--f-number", "2")), ("default", ()), ("6 px", ("--max-blur-px", "6"))):
        out = tmp_path / f"{name.replace(' ', '_').replace('/', '')}.png"
        code, _ = _run(capsys, left, right, out, "bokeh", "--focus-point", "%d,%d" % ENGINE, *extra)
        assert code == 0
        kept[name] = _laplacian_kept(before, _grey(out), background)
    assert kept["phone f/2"] > 0.7, kept
    assert kept["default"] <= 0.5 and kept["6 px"] <= 0.5, kept


def test_fog_default_visible(handheld, tmp_path, capsys):
    folder, paths, gt = handheld
    left, right = paths["plain"]
    out = tmp_path / "fog.png"
    code, err = _run(capsys, left, right, out, "fog")
    assert code == 0 and "not rectified" in err
    before, after = io.read_image(left, linear=False), io.read_image(out, linear=False)
    change = np.abs(after - before).max(axis=2) * 255
    assert float(np.median(change)) > 20  # a fog one sees, not a 2-level tint
    # and it is depth-aware: the far background is fogged more than the near engine
    engine, background = _regions(gt)
    assert change[background].mean() > change[engine].mean() + 10


def test_calibrated_but_unrectified_pair_is_refused_with_a_hint(handheld, tmp_path, capsys):
    from reference.data import motorcycle_camera

    folder, paths, gt = handheld
    left, right = paths["plain"]
    io.write_calib(tmp_path / "calib.txt", io.calib_from_camera(motorcycle_camera().scaled(0.5), ndisp=32))
    out = tmp_path / "o.png"
    code, err = _run(capsys, left, right, out, "fog", "--calib", str(tmp_path / "calib.txt"))
    assert code == 2 and not out.exists()
    assert len(err.strip().splitlines()) == 1 and "--uncalibrated" in err and "--assume-rectified" in err


def test_blur_options_refused_in_one_line(handheld, tmp_path, capsys):
    from reference.data import motorcycle_camera

    folder, paths, gt = handheld
    left, right = paths["plain"]
    calib = tmp_path / "calib.txt"
    io.write_calib(calib, io.calib_from_camera(motorcycle_camera().scaled(0.5), ndisp=32))
    out = tmp_path / "o.png"
    cases = [(("--max-blur-px", "400"), "half the image's shorter side"),
             (("--max-blur-px", "0"), "--max-blur-px"),
             (("--focus-distance-m", "-1"), "--focus-distance-m"),
             (("--calib", str(calib), "--focus-distance-m", "3", "--focus-point", "10,10"), "in metres")]
    for extra, words in cases:
        code, err = _run(capsys, left, right, out, "bokeh", *extra)
        assert code == 2 and not out.exists(), extra
        assert len(err.strip().splitlines()) == 1 and words in err, (extra, err)


def test_star_default_visible_on_the_jpeg(handheld, tmp_path, capsys):
    """The JPEG keeps Motorcycle's seat-handle glints a few codes below 255 (the thesis' exact-255 rule
    finds nothing there, so `stereofx star` used to exit 2); the default reads them as clipped and
    draws a visible star, its rays spanning ≥ 4 % of the width."""
    from reference.highlights import clipped_regions

    folder, paths, gt = handheld
    left, right = paths["plain"]
    img = io.read_image(left)
    assert clipped_regions(img)[0] >= 1
    out = tmp_path / "star.png"
    code, err = _run(capsys, left, right, out, "star", "--blades", "6")
    assert code == 0, err
    before, after = io.read_image(left, linear=False), io.read_image(out, linear=False)
    change = np.abs(after - before).max(axis=2) * 255
    seen = change > 10
    lab, n = ndimage.label(ndimage.binary_dilation(seen, iterations=2))
    assert n >= 1
    spans = [max(s[0].stop - s[0].start, s[1].stop - s[1].start) for s in ndimage.find_objects(lab)]
    assert max(spans) >= 0.04 * SIZE[0], spans
    # the thesis' switch keeps its rule: nothing at exactly 255 passes its filter on this JPEG
    code, err = _run(capsys, left, right, tmp_path / "thesis.png", "star", "--luminance", "thesis")
    assert code == 2 and "no clipped highlights" in err and not (tmp_path / "thesis.png").exists()
