"""The rectification check (issue 17) on real Middlebury data: a warp is found, a rectified
pair is never called unrectified — not even a small crop with a few dozen feature pairs,
where the fitted field's extrapolation to the corners is noisy."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from reference.data import motorcycle
from reference.stereo.rectification_check import T_VERTICAL_PX, check_rectified


@pytest.fixture(scope="module")
def pair():
    s = motorcycle()
    return s.left, s.right


def _shifted(image, dy_px, roll_deg=0.0):
    h, w = image.shape[:2]
    m = cv2.getRotationMatrix2D(((w - 1) / 2, (h - 1) / 2), roll_deg, 1.0)
    m[1, 2] += dy_px
    return cv2.warpAffine(image, m, (w, h), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)


def test_rectified_pair_passes_and_a_shift_or_roll_is_found(pair):
    left, right = pair
    ok = check_rectified(left, right)
    assert ok.rectified is True and ok.max_vertical_px < T_VERTICAL_PX
    shifted = check_rectified(left, _shifted(right, 3.0))
    assert shifted.rectified is False and 2.0 < shifted.max_vertical_px < 4.0
    rolled = check_rectified(left, _shifted(right, 0.0, roll_deg=0.5))
    assert rolled.rectified is False


@pytest.mark.parametrize("size", [(240, 180), (200, 150), (160, 120)])
def test_small_rectified_crops_are_never_called_unrectified(pair, size):
    # Crops of a rectified pair (a few dozen feature pairs each): "rectified" or "cannot tell",
    # never a false alarm that would self-calibrate a good pair. (Before the fit started from
    # the median shift, the 200×150 crop at (270, 60) read 6.7 px: 21 of its 35 pairs at 0 px.)
    left, right = pair
    w, h = size
    verdicts = []
    for y in range(0, left.shape[0] - h + 1, 60):
        for x in range(0, left.shape[1] - w + 1, 90):
            verdicts.append(check_rectified(left[y:y + h, x:x + w], right[y:y + h, x:x + w]).rectified)
    assert len(verdicts) >= 30 and False not in verdicts
    assert verdicts.count(True) >= 8  # the check still decides where it has features


def test_the_same_crop_shifted_is_found(pair):
    left, right = pair
    x, y, w, h = 270, 60, 200, 150
    rc = check_rectified(left[y:y + h, x:x + w], _shifted(right, 3.0)[y:y + h, x:x + w])
    assert rc.rectified is False
