"""Must show: on the real Motorcycle pair the default matcher is no worse than OpenCV SGBM.

bad-2.0 = share of pixels with ground truth whose disparity is off by more than 2 px,
over *all* pixels with ground truth, after the same simple hole fill
(:func:`reference.refine.scanline.scanline_fill`) for both matchers.
"""

from __future__ import annotations

import numpy as np
import pytest

from reference.refine.scanline import scanline_fill
from reference.stereo import match

# Measured on this pair (benchmarks/results/stereo.md): default 6.9 %, OpenCV SGBM 9.5 %, SGBM_3WAY 9.6 %
# (CNES Pandora census-SGM 7.0 %).
BOUND_BAD2 = 7.5


def bad2(d, gt):
    known = np.isfinite(gt)
    return 100.0 * float(np.mean(np.abs(scanline_fill(d)[known] - gt[known]) > 2.0))


@pytest.fixture(scope="module")
def scores(motorcycle):
    s = motorcycle
    out = {}
    for method in ("default", "opencv-sgbm", "opencv-sgbm-3way"):
        d = match(s.left, s.right, method=method, max_disparity=63)
        out[method] = (bad2(d, s.disparity), float(np.isnan(d).mean()))
    return out


def test_default_no_worse_than_opencv_sgbm(scores):
    ours = scores["default"][0]
    assert ours <= scores["opencv-sgbm"][0]
    assert ours <= scores["opencv-sgbm-3way"][0]
    assert ours <= BOUND_BAD2


def test_default_flags_rather_than_guesses(scores, motorcycle):
    # Occlusions and the left band are missing values: some are flagged, most pixels are kept.
    invalid = scores["default"][1]
    assert 0.03 < invalid < 0.25


def test_half_size_variants_beat_plain_winner_take_all(motorcycle_half):
    """Aggregation matters: SGM (4 and 8 paths, iSGM) all beat the raw census winner on real data."""
    from reference.stereo import cost_volume

    s = motorcycle_half
    vol = cost_volume(s.left, s.right, cost="census", max_disparity=31)
    wta = np.nanargmin(np.where(np.isnan(vol), np.inf, vol), axis=2).astype(np.float32)
    base = bad2(wta, s.disparity)
    for method in ("sgm", "sgm4", "isgm"):
        got = bad2(match(s.left, s.right, method=method, max_disparity=31), s.disparity)
        assert got < 0.7 * base, (method, got, base)
