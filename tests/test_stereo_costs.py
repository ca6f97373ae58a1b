"""Each data cost against a brute-force evaluation of its thesis formula on a tiny pair."""

from __future__ import annotations

import numpy as np
import pytest

from reference.errors import StereofxError
from reference.stereo import COSTS, cost_volume
from reference.stereo.costs import census_transform, to_gray


def _windows(g, y, x, ry, rx):
    """The (2ry+1)×(2rx+1) window around (y, x) with edge replication, as float64."""
    m, n = g.shape
    ys = np.clip(np.arange(y - ry, y + ry + 1), 0, m - 1)
    xs = np.clip(np.arange(x - rx, x + rx + 1), 0, n - 1)
    return g[np.ix_(ys, xs)].astype(np.float64)


def _brute(cost, gl, gr, dmax, ry, rx):
    m, n = gl.shape
    out = np.full((m, n, dmax + 1), np.nan)
    for y in range(m):
        for x in range(n):
            b = _windows(gl, y, x, ry, rx)
            for d in range(dmax + 1):
                if x - d < 0:
                    continue
                w = _windows(gr, y, x - d, ry, rx)
                if cost == "ssd":  # (3.15)
                    c = np.sum((b - w) ** 2)
                elif cost == "zssd":  # (3.16–3.18)
                    c = np.sum(((b - b.mean()) - (w - w.mean())) ** 2)
                elif cost == "zncc":  # (3.19–3.21)
                    vb, vw = np.sum((b - b.mean()) ** 2), np.sum((w - w.mean()) ** 2)
                    c = 1.0 if vb * vw <= 1e-12 * b.size**2 else 1 - np.sum((b - b.mean()) * (w - w.mean())) / np.sqrt(vb * vw)
                else:  # census (3.22–3.23): window pixels whose relation to the window mean differs
                    c = np.sum((b > b.mean()) != (w > w.mean()))
                out[y, x, d] = c
    return out


@pytest.fixture(scope="module")
def tiny_pair():
    rng = np.random.default_rng(7)
    left = rng.random((9, 14, 3)).astype(np.float32)
    right = np.roll(left, -3, axis=1) * 0.9 + 0.05 * rng.random((9, 14, 3)).astype(np.float32)
    left[2:5, 3:7] = 0.25  # a flat patch: ZNCC's undefined case and census ties
    return left, right


@pytest.mark.parametrize("cost", sorted(COSTS))
@pytest.mark.parametrize("radius", [1, (2, 1), (1, 3)])
def test_cost_matches_brute_force(tiny_pair, cost, radius):
    left, right = tiny_pair
    gl, gr = to_gray(left), to_gray(right)
    ry, rx = (radius, radius) if np.ndim(radius) == 0 else radius
    got = cost_volume(left, right, cost=cost, max_disparity=5, radius=radius)
    want = _brute(cost, gl, gr, 5, ry, rx)
    assert got.shape == (9, 14, 6) and got.dtype == np.float32
    np.testing.assert_array_equal(np.isnan(got), np.isnan(want))
    ok = np.isfinite(want)
    np.testing.assert_allclose(got[ok], want[ok], rtol=1e-5, atol=1e-5)


def test_census_multiword_window_matches_brute_force(tiny_pair):
    """A 9×9 window has 81 bits: two 64-bit words."""
    left, right = tiny_pair
    gl, gr = to_gray(left), to_gray(right)
    bits = census_transform(gl, radius=4)
    assert bits.shape == (9, 14, 2)
    got = cost_volume(left, right, cost="census", max_disparity=3, radius=4)
    want = _brute("census", gl, gr, 3, 4, 4)
    ok = np.isfinite(want)
    np.testing.assert_array_equal(got[ok], want[ok])


@pytest.mark.parametrize("cost", sorted(COSTS))
def test_true_disparity_wins_on_exact_shift(planes_pair, cost):
    left, right, disp, occ = planes_pair
    vol = cost_volume(left, right, cost=cost, max_disparity=16)
    # Away from the square's edges (windows straddling a depth edge), the true label is the best.
    valid = ~occ
    valid[:, :20] = False
    inner = np.zeros_like(valid)
    inner[3:-3, 3:-3] = True
    edges = np.abs(np.diff(disp, axis=1, prepend=disp[:, :1])) > 0
    import scipy.ndimage as ndi

    edges |= np.abs(np.diff(disp, axis=0, prepend=disp[:1])) > 0
    near_edge = ndi.binary_dilation(edges, iterations=5)
    keep = valid & inner & ~near_edge
    best = np.nanargmin(np.where(np.isnan(vol), np.inf, vol), axis=2)
    assert keep.sum() > 1000
    assert np.mean(best[keep] == disp[keep]) > 0.99


def test_cost_volume_errors(tiny_pair):
    left, right = tiny_pair
    with pytest.raises(StereofxError, match="unknown cost 'sad'.*census"):
        cost_volume(left, right, cost="sad", max_disparity=3)
    with pytest.raises(StereofxError, match="max_disparity"):
        cost_volume(left, right, cost="ssd", max_disparity=14)
    with pytest.raises(StereofxError, match="13×9"):
        cost_volume(left, right[:, :13], cost="ssd", max_disparity=3)
    with pytest.raises(StereofxError, match="radius"):
        cost_volume(left, right, cost="ssd", max_disparity=3, radius=-1)
    with pytest.raises(StereofxError, match="NaN"):
        bad = left.copy()
        bad[0, 0, 0] = np.nan
        cost_volume(bad, right, cost="census", max_disparity=3)
