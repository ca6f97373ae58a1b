"""Hand-computed cases for the thesis' rules (4.1)–(4.4), (5.5)–(5.12)."""

import numpy as np
import pytest

from reference.refine import rules
from reference.refine.segment_median import segment_median, segment_median_pass

nan = np.nan


def test_sky_rule_upper_half_and_blue_threshold():
    img = np.zeros((4, 3, 3), np.float32)
    img[0, 0, 2] = 1.0          # upper half, bright blue → sky
    img[1, 1, 2] = 0.7          # upper half, encoded 0.854 < 0.9 → not sky
    img[1, 2, 2] = 0.8          # encoded 0.906 > 0.9 → sky
    img[3, 0, 2] = 1.0          # lower half → never sky
    d = np.full((4, 3), 5.0, np.float32)
    d[0, 1] = nan
    out = rules.sky_rule(d, img)
    expect = np.full((4, 3), 5.0, np.float32)
    expect[0, 0] = 0.0
    expect[1, 2] = 0.0
    expect[0, 1] = nan
    np.testing.assert_array_equal(out, expect)
    assert d[0, 0] == 5.0  # input untouched
    # linear comparison when asked: 0.8 < 0.9
    assert rules.sky_rule(d, img, encoded=False)[1, 2] == 5.0


def test_row_means_ignore_missing():
    d = np.array([[1, 2, nan, 3], [nan, nan, nan, nan]], np.float32)
    m = rules.row_means(d)
    assert m[0] == pytest.approx(2.0) and np.isnan(m[1])


def test_left_band_mask_and_outliers_by_hand():
    # N = 50 → C_relax = 1 px. Row 0 mean = 3 → band x < 4. Row 1 mean = 1 → band x < 2.
    n = 50
    d = np.full((2, n), 3.0, np.float32)
    d[1] = 1.0
    band = rules.left_band_mask(d)
    assert band[0].tolist() == [True] * 4 + [False] * (n - 4)
    assert band[1].tolist() == [True] * 2 + [False] * (n - 2)
    # Outliers: dmax = 20 after edits → T = 6; row 0: d[0,0]=20 → mean (20+49*3)/50=3.34, |20-3.34|>6 → removed
    d[0, 0] = 20.0
    d[0, 2] = 8.0   # |8 - 3.34| = 4.66 < 6 → kept
    d[0, 10] = 20.0  # outlier value but outside the band → kept
    mean0 = (20 + 20 + 8 + 47 * 3) / 50.0  # 3.78 → band x < 4.78 → x ≤ 4
    assert rules.row_means(d)[0] == pytest.approx(mean0)
    out = rules.remove_left_band_outliers(d)
    assert np.isnan(out[0, 0]) and out[0, 2] == 8.0 and out[0, 10] == 20.0
    assert np.isfinite(out[1]).all()


def test_left_band_all_nan_and_empty_row():
    d = np.full((2, 5), nan, np.float32)
    assert not rules.left_band_mask(d).any()
    assert np.isnan(rules.remove_left_band_outliers(d)).all()


def test_layer_row_stats_by_hand():
    d = np.array([[1, 3, 100, nan], [2, 2, 2, 2]], np.float32)
    layer = np.array([[1, 1, 0, 1], [0, 0, 0, 0]], bool)
    mu, sd = rules.layer_row_stats(d, layer)
    assert mu[0] == pytest.approx(2.0) and sd[0] == pytest.approx(1.0)
    assert np.isnan(mu[1]) and np.isnan(sd[1])


def test_fringe_masks_by_distance():
    a = np.zeros((1, 10), np.float32)
    a[0, 5:] = 1.0  # object on the right half; Ω_s = x < 5, Ω_o = x ≥ 5
    fo, fs = rules.fringe_masks(a, 2.0)
    assert np.flatnonzero(fo[0]).tolist() == [5, 6]   # distance 1, 2 from x = 4
    assert np.flatnonzero(fs[0]).tolist() == [3, 4]


def test_remove_fringe_outliers_by_hand():
    # 3 rows × 12 cols; object (α=1) on x ≥ 6 with disparity 10 except one wrong 2 in its fringe;
    # surroundings 2 except an object-like 10 bleeding into the fringe.
    a = np.zeros((3, 12), np.float32)
    a[:, 6:] = 1.0
    d = np.full((3, 12), 2.0, np.float32)
    d[:, 6:] = 10.0
    d[1, 6] = 2.0     # object fringe, far from the object mean → dropped
    d[1, 5] = 10.0    # surroundings fringe, object-like and off its row → dropped
    d[1, 0] = 10.0    # object-like but outside the fringe (fringe width 1.1·mean_o ≈ 10.4 px … covers x ≥ 0!)
    d_o, d_s, info = rules.remove_fringe_outliers(d, a)
    vo = np.array([10.0] * 17 + [2.0])
    assert info["mean_object"] == pytest.approx(vo.mean())
    assert info["sigma_object"] == pytest.approx(vo.std())
    assert np.isnan(d_o[1, 6])
    assert np.isnan(d_s[1, 5])
    # row 1 of Ω_s: values [10,2,2,2,2,10] → µ = 4.67, σ = 3.77; the x=0 value 10 is also
    # object-like, off-row and (fringe ≈ 10.2 px) inside the fringe → dropped too.
    assert np.isnan(d_s[1, 0])
    assert np.isnan(d_o[:, :6]).all() and np.isnan(d_s[:, 6:]).all()
    assert np.isfinite(d_s[0]).sum() == 6 and np.isfinite(d_o[0, 6:]).all()


def test_fringe_with_empty_object():
    d = np.ones((3, 4), np.float32)
    d_o, d_s, info = rules.remove_fringe_outliers(d, np.zeros((3, 4)))
    assert np.isnan(d_o).all() and (d_s == 1).all() and np.isnan(info["mean_object"])


def test_segment_median_pass_respects_segments():
    d = np.array([[1, 2, 9, 9], [3, nan, 9, 8]], np.float32)
    lab = np.array([[0, 0, 1, 1], [0, 0, 1, 1]], np.int32)
    out = segment_median_pass(d, lab, k=1)
    # (0,0): segment-0 values in its 2×2 window: 1,2,3 → 2; (1,1): 1,2,3 → 2 (9s excluded)
    assert out[0, 0] == 2.0 and out[1, 1] == 2.0
    # (0,1): window cols 0..2 rows 0..1, segment 0: 1,2,3 → 2; (1,3): 9,9,8 → 9 (then 8.5? median of 9,9,9,8 = 9)
    assert out[0, 1] == 2.0 and out[1, 3] == 9.0
    # even count → mean of the two middle values: (1,0) window seg 0: 1,2,3 → 2 ; make an even case
    assert segment_median_pass(np.array([[1, 4]], np.float32), np.zeros((1, 2), np.int32), k=1)[0, 0] == 2.5


def test_iteration_until_no_gap_is_left():
    # A row with a 7-wide gap and k = 1: pass 1 fills the gap ends, each later pass one more px per side.
    d = np.array([[1, 1, nan, nan, nan, nan, nan, nan, nan, 5, 5]], np.float32)
    lab = np.zeros(d.shape, np.int32)
    out, passes = segment_median(d, lab, k=1)
    assert np.isfinite(out).all()
    assert passes == 4  # gap of 7 closes as 2 + 2 + 2 + 1
    np.testing.assert_allclose(out[0], [1, 1, 1, 1, 1, 3, 5, 5, 5, 5, 5])


def test_segment_without_valid_values_falls_back():
    d = np.array([[1, 1, nan, nan]], np.float32)
    lab = np.array([[0, 0, 1, 1]], np.int32)
    out, _ = segment_median(d, lab, k=1)
    assert np.isfinite(out).all() and (out == 1).all()


def test_segment_median_incremental_passes_equal_recomputing_every_hole(motorcycle_half):
    """The iteration recomputes only holes whose window gained a value: the same map as the
    plain rule (every hole a valid value reaches, every pass) on real data and segments."""
    import cv2

    from reference.refine.segmentation import segment

    s = motorcycle_half
    d = s.disparity.copy()
    d[:, 150:175] = nan  # a wide gap across segments, beside the real occlusion holes
    labels = segment(s.left)
    k = 2
    kernel = np.ones((2 * k + 1, 2 * k + 1), np.uint8)
    cur = segment_median_pass(d, labels, k=k)
    plain_passes = 1
    while True:
        hole = ~np.isfinite(cur)
        if not hole.any():
            break
        target = hole & (cv2.dilate((~hole).view(np.uint8), kernel) > 0)
        nxt = segment_median_pass(cur, labels, k=k, target=target)
        plain_passes += 1
        if not np.isfinite(nxt[target]).any():
            nxt = segment_median_pass(cur, labels, k=k, target=target, use_labels=False)
        cur = nxt
    out, passes = segment_median(d, labels, k=k)
    assert passes == plain_passes > 5
    np.testing.assert_array_equal(out, cur)
