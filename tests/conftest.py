"""Shared fixtures: real Middlebury data (Motorcycle, from scikit-image) and tiny
synthetic stereo pairs made with numpy, with exact ground truth."""

from __future__ import annotations

import os

import numpy as np
import pytest

os.environ.setdefault("STEREOFX_QUIET", "1")


@pytest.fixture(scope="session")
def motorcycle():
    """The real Middlebury 2014 Motorcycle pair at 741×500 with ground truth."""
    from reference.data import motorcycle

    return motorcycle()


@pytest.fixture(scope="session")
def motorcycle_half(motorcycle):
    """Motorcycle at half size (370×250), disparities halved: for faster tests."""
    import cv2

    from reference.io import Scene

    s = motorcycle
    h, w = s.left.shape[0] // 2, s.left.shape[1] // 2
    left = cv2.resize(s.left, (w, h), interpolation=cv2.INTER_AREA)
    right = cv2.resize(s.right, (w, h), interpolation=cv2.INTER_AREA)
    d = s.disparity[::2, ::2][:h, :w] / 2.0
    return Scene(path=None, name="motorcycle-half", left=left, right=right, camera=s.camera.scaled(0.5),
                 calib={"ndisp": 32}, disparity=d.astype(np.float32))


def make_planes_pair(width=96, height=64, *, disparities=(4.0, 12.0), seed=0):
    """A textured background plane at ``disparities[0]`` and a square at ``disparities[1]``.

    Integer disparities so the right image is an exact shift. Returns
    ``(left, right, disparity, occluded)``; ``occluded`` marks left pixels hidden in the
    right view.
    """
    rng = np.random.default_rng(seed)
    d_bg, d_fg = disparities
    pad = int(max(disparities)) + 2
    bg = rng.random((height, width + 2 * pad, 3)).astype(np.float32)
    fg = rng.random((height, width + 2 * pad, 3)).astype(np.float32) * 0.8 + 0.1
    y0, y1, x0, x1 = height // 4, 3 * height // 4, width // 3, 2 * width // 3
    xs = np.arange(width)
    left = np.empty((height, width, 3), np.float32)
    right = np.empty((height, width, 3), np.float32)
    disp = np.full((height, width), d_bg, np.float32)
    for y in range(height):
        for img, shift in ((left, 0), (right, 1)):
            for x in xs:
                # Which surface is seen at x in this view: the square occupies [x0, x1) in the left view.
                xf = x + shift * d_fg  # left-view coordinate of the fg point seen at x
                if y0 <= y < y1 and x0 <= xf < x1:
                    img[y, x] = fg[y, int(xf) + pad]
                else:
                    xb = x + shift * d_bg
                    img[y, x] = bg[y, int(xb) + pad]
    disp[y0:y1, x0:x1] = d_fg
    # Occluded in the right view: background left pixels whose right position is covered by the square.
    occ = np.zeros((height, width), bool)
    for y in range(y0, y1):
        for x in range(width):
            if disp[y, x] == d_bg:
                xr = x - d_bg
                xf_left = xr + d_fg
                if x0 <= xf_left < x1:
                    occ[y, x] = True
    occ[:, : int(d_bg)] = True  # leaves the right image at the left border
    return left, right, disp, occ


@pytest.fixture
def planes_pair():
    return make_planes_pair()


@pytest.fixture
def rng():
    return np.random.default_rng(12345)
