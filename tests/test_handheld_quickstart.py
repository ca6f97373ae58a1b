"""The README's Quick-start commands on its pair (Motorcycle as written by ``write_motorcycle``:
741×500, calibrated) with the defaults it shows (issue 17: each effect visible at its default)."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from scipy import ndimage

from reference import io
from reference.data import motorcycle, write_motorcycle
from stereofx.cli import main

ENGINE = (370, 250)  # the README's --focus-point


@pytest.fixture(scope="module")
def quickstart(tmp_path_factory):
    folder = write_motorcycle(tmp_path_factory.mktemp("qs") / "motorcycle")
    return folder, io.read_image(folder / "im0.png", linear=False)


def _run(folder, out, command, *extra):
    code = main([command, str(folder / "im0.png"), str(folder / "im1.png"), "-o", str(out), "--quiet", *extra])
    assert code == 0
    return io.read_image(out, linear=False)


def _change(before, after):
    return np.abs(after - before).max(axis=2) * 255.0


def test_fog_default_visible(quickstart, tmp_path):
    folder, before = quickstart
    change = _change(before, _run(folder, tmp_path / "fog.png", "fog"))
    assert float(np.median(change)) > 20


def test_bokeh_default_visible(quickstart, tmp_path):
    """Default f/2 with the calibration: the background (twice the engine's distance and more) loses
    most of its detail, the engine keeps it."""
    folder, before = quickstart
    after = _run(folder, tmp_path / "bokeh.png", "bokeh", "--focus-point", "%d,%d" % ENGINE)
    gt = np.nan_to_num(motorcycle().disparity, nan=-1.0)
    x, y = ENGINE
    d_f = float(np.median(gt[y - 5:y + 6, x - 5:x + 6]))
    engine = ndimage.binary_erosion(np.abs(gt - d_f) < 0.05 * d_f, iterations=3)
    background = ndimage.binary_erosion((gt >= 0) & (gt < 0.5 * d_f), iterations=3)
    la = cv2.Laplacian(before.mean(axis=2).astype(np.float32), cv2.CV_32F)
    lb = cv2.Laplacian(after.mean(axis=2).astype(np.float32), cv2.CV_32F)
    kept = {n: float((lb[m] ** 2).sum() / (la[m] ** 2).sum()) for n, m in (("bg", background), ("engine", engine))}
    assert kept["bg"] <= 0.5 and kept["engine"] >= 0.7, kept


def test_star_default_visible(quickstart, tmp_path):
    """Motorcycle clips only on specular glints (two of them pass the thesis' R_S > 2 px rule; the default
    stars every clipped spot from one pixel up, 59 here); the default star size (8 % of the longer side)
    draws a star, not a dot: its rays change the image over a span of ≥ 4 % of the width (C_intensity = 1,
    the thesis' value: 0.03 % of the pixels over 23 px; the default: 1.6 % of the pixels)."""
    folder, before = quickstart
    change = _change(before, _run(folder, tmp_path / "star.png", "star", "--blades", "6"))
    seen = change > 10
    assert seen.mean() > 0.001
    lab, n = ndimage.label(ndimage.binary_dilation(seen, iterations=2))
    spans = [max(s[0].stop - s[0].start, s[1].stop - s[1].start) for s in ndimage.find_objects(lab)]
    assert max(spans) >= 0.04 * before.shape[1], spans
