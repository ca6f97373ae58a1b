"""Energy of clipped highlights (reference.highlights_energy, issue 11)."""

from __future__ import annotations

import doctest
import math

import numpy as np
import pytest
from scipy.stats import spearmanr

import reference.highlights_energy as he
from reference.errors import StereofxError
from reference.highlights_energy import estimate_energy, image_key, recover_energy, source_area_px


def disc_image(discs, *, shape=(96, 160), background=0.05, ss=8):
    """HDR image of discs ``(x, y, r, L)`` with exact box-filter coverage (ss×ss supersampled)."""
    h, w = shape
    o = (np.arange(ss) + 0.5) / ss - 0.5
    yy, xx = np.mgrid[:h, :w].astype(np.float64)
    img = np.full((h, w, 3), background)
    for x, y, r, L in discs:
        cov = np.zeros((h, w))
        for oy in o:
            for ox in o:
                cov += ((xx + ox - x) ** 2 + (yy + oy - y) ** 2 <= r * r)
        img += (L * cov / ss ** 2)[..., None]
    return img


def test_doctest():
    assert doctest.testmod(he).failed == 0


def test_footprint_inverts_minkowski_area():
    r = np.array([0.0, 0.5, 1.0, 2.0, 5.0])
    n = math.pi * r ** 2 + 4 * r + 1
    assert np.allclose(source_area_px(n, min_area_px=0.0), math.pi * r ** 2)
    assert source_area_px(1, min_area_px=0.5) == 0.5


def test_flux_of_clipped_discs_recovered_and_ranked():
    L = 2000.0
    discs = [(20.3, 20.6, 1.0, L), (60.1, 30.2, 2.0, L), (100.7, 50.4, 3.5, L), (130.2, 70.9, 5.0, L)]
    hdr = disc_image(discs)
    clipped = np.minimum(hdr, 1.0).astype(np.float32)
    key = image_key(clipped)
    assert key == pytest.approx(0.05, rel=1e-2)
    est = estimate_energy(clipped, key_ratio=L / key)
    assert len(est) == 4
    est.sort(key=lambda e: e.x)
    true = [L * math.pi * r * r for _, _, r, _ in discs]
    got = [e.flux for e in est]
    assert spearmanr(true, got)[0] == pytest.approx(1.0)
    ratio = np.array(got) / np.array(true)
    assert np.all(np.abs(np.log(ratio[1:])) < np.log(1.35)), ratio  # r ≥ 2 px: within 35 %
    # the recovered image carries the flux where the disc was
    out = recover_energy(clipped, key_ratio=L / key)
    for (x, y, r, _), t in zip(discs[1:], true[1:]):
        win = out[int(y) - 8:int(y) + 9, int(x) - 8:int(x) + 9, 1] - 0.05
        assert win.sum() == pytest.approx(t, rel=0.35)
    # far better than the clipped image, which keeps a few units per lamp
    assert clipped[..., 1].sum() < 0.02 * out[..., 1].sum()


def test_depth_bounds_the_source_and_lit_surface_counts_little():
    img = np.full((60, 60, 3), 0.05, np.float32)
    img[10:40, 10:40] = 1.0  # a large clipped lit wall at 10 m: not a 30-px source
    depth = np.full((60, 60), 10.0)
    free = estimate_energy(img, key_ratio=1e4)[0]
    bound = estimate_energy(img, key_ratio=1e4, depth=depth, focal_px=300.0, source_radius_m=0.1)[0]
    assert bound.radius_px == pytest.approx(3.0, rel=1e-6)
    assert bound.flux < 0.1 * free.flux
    assert bound.flux == pytest.approx(1e4 * image_key(img) * math.pi * 9 + 20.0 * (900 - (math.pi * 9 + 13)),
                                       rel=1e-6)


def test_colour_from_the_ring():
    img = np.full((40, 40, 3), 0.02, np.float32)
    img[18:22, 18:22] = 1.0
    img[17, 17:23] = img[22, 17:23] = (0.9, 0.3, 0.05)
    e = estimate_energy(img)[0]
    c = np.array(e.color)
    assert c[0] > c[1] > c[2]
    assert 0.2126 * c[0] + 0.7152 * c[1] + 0.0722 * c[2] == pytest.approx(1.0)


def test_no_clipped_pixels_and_errors():
    img = np.full((8, 8, 3), 0.5, np.float32)
    assert estimate_energy(img) == []
    assert np.array_equal(recover_energy(img), img)
    with pytest.raises(StereofxError, match="key_ratio"):
        estimate_energy(img, key_ratio=-1)
    img[2:4, 2:4] = 1.0
    with pytest.raises(StereofxError, match="focal_px"):
        estimate_energy(img, depth=np.ones((8, 8)))
