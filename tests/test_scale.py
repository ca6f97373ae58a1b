"""Big pairs: coarse-to-fine matching with per-pixel ranges, the memory guard, ``--scale``.

bad-2.0 as in benchmarks/stereo.py: share of pixels with ground truth off by more than
2 px, over all of them, after the same scanline hole fill.
"""

from __future__ import annotations

import os
import subprocess
import sys

import numpy as np
import pytest

from reference import memory
from reference.errors import StereofxError
from reference.refine.scanline import scanline_fill
from reference.stereo import match


def bad2(d, gt):
    known = np.isfinite(gt)
    return 100.0 * float(np.mean(np.abs(scanline_fill(d)[known] - gt[known]) > 2.0))


@pytest.fixture(scope="module")
def full_motorcycle(motorcycle):
    s = motorcycle
    return match(s.left, s.right, max_disparity=63)


# ----------------------------------------------------------------------------- ranged SGM
def test_ranged_aggregation_equals_full_range_when_ranges_are_full():
    """With every pixel's range = all labels, the ragged recursion is the full-range one."""
    from reference.stereo.ranged import _raggregate2
    from reference.stereo.sgm import _aggregate2

    rng = np.random.default_rng(5)
    m, n, nd = 9, 11, 7
    cost = rng.integers(0, 26, size=(m, n, nd)).astype(np.uint8)
    gray = rng.random((m, n)).astype(np.float32)
    lo = np.zeros((m, n), np.int32)
    cnt = np.full((m, n), nd, np.int32)
    off = np.arange(m * n + 1, dtype=np.int64) * nd
    args = (np.int32(8), np.float32(32.0), np.float32(8.0), np.int32(1), np.int32(1), np.int32(1))
    want = _aggregate2(cost, gray, True, *args)
    got = _raggregate2(cost.ravel(), off, lo, cnt, gray, True, *args, nd)
    np.testing.assert_array_equal(got.reshape(2, m, n, nd), want)


def test_ranged_aggregation_shifted_ranges_match_brute_force():
    """Different ranges per pixel: a label the neighbour lacks is reached by a jump only."""
    from reference.stereo.ranged import _raggregate2

    rng = np.random.default_rng(7)
    m, n, nd = 5, 6, 9
    full = rng.integers(0, 26, size=(m, n, nd)).astype(np.int64)
    gray = np.full((m, n), 0.5, np.float32)  # flat: P2 everywhere
    lo = rng.integers(0, 4, size=(m, n)).astype(np.int32)
    cnt = rng.integers(3, 6, size=(m, n)).astype(np.int32)
    off = np.zeros(m * n + 1, np.int64)
    np.cumsum(cnt.ravel(), out=off[1:])
    cost = np.concatenate([full[y, x, lo[y, x]:lo[y, x] + cnt[y, x]] for y in range(m) for x in range(n)])
    c1, p2 = 8, 32
    got = _raggregate2(cost.astype(np.uint8), off, lo, cnt, gray, False, np.int32(c1), np.float32(p2),
                       np.float32(8.0), np.int32(1), np.int32(1), np.int32(1), int(cnt.max()))
    big = 10**9

    def path(dy, dx):  # brute force along one direction, labels outside a range = +inf
        L = np.full((m, n, nd), big, np.int64)
        ys = range(m) if dy >= 0 else range(m - 1, -1, -1)
        xs = range(n) if dx >= 0 else range(n - 1, -1, -1)
        for y in ys:
            for x in xs:
                r = np.arange(lo[y, x], lo[y, x] + cnt[y, x])
                py, px = y - dy, x - dx
                if 0 <= py < m and 0 <= px < n:
                    prev = L[py, px]
                    mn = prev.min()
                    for d in r:
                        a = min(prev[d], mn + p2)
                        if d > 0:
                            a = min(a, prev[d - 1] + c1)
                        if d < nd - 1:
                            a = min(a, prev[d + 1] + c1)
                        L[y, x, d] = full[y, x, d] + a - mn
                else:
                    L[y, x, r] = full[y, x, r]
        return L

    down = path(0, 1) + path(1, 0)
    up = path(0, -1) + path(-1, 0)
    for t, want in enumerate((down, up)):
        flat = np.concatenate([want[y, x, lo[y, x]:lo[y, x] + cnt[y, x]] for y in range(m) for x in range(n)])
        np.testing.assert_array_equal(got[t], flat)


def test_coarse_to_fine_on_motorcycle_keeps_quality_and_few_labels(motorcycle, full_motorcycle):
    from reference.stereo.ranged import range_limits

    s = motorcycle
    full = bad2(full_motorcycle, s.disparity)
    # force two coarse-to-fine levels on a pair the full-range path would take
    d = match(s.left, s.right, max_disparity=63, full_range_labels=2**21)
    ctf = bad2(d, s.disparity)
    assert ctf <= full + 1.5, (ctf, full)
    assert np.isnan(d).mean() < 0.2
    # memory ∝ pixels: the ranges above the coarse level hold few labels a pixel
    half = d[::2, ::2] / 2.0
    lo, cnt = range_limits(half, d.shape, max_disparity=63)
    assert cnt.mean() < 16 and (lo >= 0).all() and (lo + cnt - 1 <= 63).all()


# ----------------------------------------------------------------------------- --scale
def test_scale_half_within_3_points_of_full(motorcycle, full_motorcycle):
    s = motorcycle
    full = bad2(full_motorcycle, s.disparity)
    d = match(s.left, s.right, max_disparity=63, scale=0.5)
    assert d.shape == s.disparity.shape and d.dtype == np.float32
    half = bad2(d, s.disparity)
    assert half <= full + 3.0, (half, full)
    assert np.nanmax(d) <= 63 and np.nanmin(d) >= 0


def test_upsampling_keeps_depth_edges_sharp():
    from reference.stereo.upsample import upsample_disparity

    m, n = 40, 60
    guide = np.full((m, n), 0.2, np.float32)
    guide[:, 31:] = 0.8  # an intensity edge that is not on the low-resolution grid
    low = np.where(np.arange(30)[None, :] < 15, 5.0, 12.0).astype(np.float32).repeat(20, axis=0)
    low[4:7, 2:5] = np.nan  # a hole of 3×3 low-resolution pixels
    up = upsample_disparity(low, guide)
    assert up.shape == (m, n)
    vals = np.unique(np.round(up[np.isfinite(up)], 4))
    assert set(vals) == {10.0, 24.0}  # values × 2, no invented in-between disparities
    near = lambda a, v: np.isclose(a, v, atol=1e-4)  # noqa: E731
    assert near(up[:, :30], 10.0).mean() > 0.95 and near(up[:, 31:], 24.0).all()
    assert np.isnan(up[10:12, 6:8]).any()  # the hole stays a hole


def test_scale_errors(planes_pair):
    left, right, _, _ = planes_pair
    for bad in (0, 1.5, -0.5, "half"):
        with pytest.raises(StereofxError, match="scale"):
            match(left, right, max_disparity=16, scale=bad)


# ----------------------------------------------------------------------------- the memory guard
def test_parse_size_and_require():
    assert memory.parse_size("2G") == 2 * 2**30
    assert memory.parse_size("800M") == 800 * 2**20
    assert memory.parse_size("1.5GB") == int(1.5 * 2**30)
    for bad in ("lots", "-1G", "0", "2X"):
        with pytest.raises(StereofxError, match="memory size"):
            memory.parse_size(bad)
    with memory.limit("4G"):
        memory.require(2**20, "a small step")
    with memory.limit("10M"), pytest.raises(StereofxError, match=r"--max-memory 10 MB"):
        memory.require(2**30, "a big step")
    with pytest.raises(StereofxError, match="available"):
        memory.require(2**62, "an impossible step")


@pytest.fixture(scope="module")
def motorcycle_dir(tmp_path_factory):
    from reference.data import write_motorcycle

    return write_motorcycle(tmp_path_factory.mktemp("moto"))


def _depth(folder, out, *extra):
    env = dict(os.environ, STEREOFX_QUIET="1")
    return subprocess.run([sys.executable, "-m", "stereofx", "depth", str(folder / "im0.png"), str(folder / "im1.png"),
                           "-o", str(out), *extra], capture_output=True, text=True, env=env, timeout=300)


def test_beyond_max_memory_one_line_refusal_exit_2_no_file(motorcycle_dir, tmp_path):
    out = tmp_path / "d.pfm"
    p = _depth(motorcycle_dir, out, "--max-memory", "100M")
    assert p.returncode == 2, p.stderr
    lines = [ln for ln in p.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and "Traceback" not in p.stderr, p.stderr
    line = lines[0]
    assert line.startswith("stereofx depth: error: matching 741×500 with disparities 0…64 needs about"), line
    assert "--max-memory 100 MB" in line and "--scale" in line, line
    assert not out.exists() and not [f for f in os.listdir(tmp_path) if f.startswith(".")]
    # the same pair within a budget it fits: written, at half scale too
    p = _depth(motorcycle_dir, out, "--max-memory", "3G", "--scale", "0.5")
    assert p.returncode == 0, p.stderr
    from reference import io

    d = io.read_disparity(out)
    assert d.shape == (500, 741) and np.isfinite(d).mean() > 0.8


def test_scale_option_refuses_bad_values(motorcycle_dir, tmp_path):
    out = tmp_path / "d.pfm"
    p = _depth(motorcycle_dir, out, "--scale", "2")
    assert p.returncode == 2 and "--scale must be in (0, 1]" in p.stderr and not out.exists(), p.stderr
    p = _depth(motorcycle_dir, out, "--max-memory", "lots")
    assert p.returncode == 2 and "memory size" in p.stderr and not out.exists(), p.stderr


def test_effect_command_matches_at_scale(motorcycle_dir, tmp_path):
    """The effect commands that match take --scale too: full-size output from a half-size match."""
    out = tmp_path / "fog.png"
    env = dict(os.environ, STEREOFX_QUIET="1")
    p = subprocess.run([sys.executable, "-m", "stereofx", "fog", str(motorcycle_dir / "im0.png"),
                        str(motorcycle_dir / "im1.png"), "-o", str(out), "--scale", "0.5", "--refine", "scanline"],
                       capture_output=True, text=True, env=env, timeout=300)
    assert p.returncode == 0, p.stderr
    from reference import io

    img = io.read_image(out)
    assert img.shape == (500, 741, 3) and np.isfinite(img).all()
    p = subprocess.run([sys.executable, "-m", "stereofx", "fog", str(motorcycle_dir / "im0.png"),
                        str(motorcycle_dir / "im1.png"), "-o", str(tmp_path / "bad.png"), "--scale", "0"],
                       capture_output=True, text=True, env=env, timeout=300)
    assert p.returncode == 2 and "scale must be in (0, 1]" in p.stderr and not (tmp_path / "bad.png").exists()
