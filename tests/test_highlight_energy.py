"""Energy of clipped highlights (reference.highlights_energy, issue 11)."""

from __future__ import annotations

import doctest
import math

import numpy as np
import pytest
from scipy.stats import spearmanr

import reference.highlights_energy as he
from reference.errors import StereofxError
from reference.highlights_energy import (RIM, SOURCE, SURFACE, estimate_energy, image_key, recover_energy,
                                         source_area_px, source_layers)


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
    bound = estimate_energy(img, key_ratio=1e4, depth=depth, focal_px=300.0, source_radius_m=0.1,
                            method="footprint")[0]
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
        estimate_energy(img, depth=np.ones((8, 8)), method="footprint")


# ----------------------------------------------------------------------------- method="layers"
F_PX = 400.0


def street_patch(shape=(60, 80)):
    """A wall plane seen at an angle (inverse depth affine in x), a lamp globe in front of it
    with the wall it lights clipped beside it, a clipped speck on the wall, a lit post."""
    h, w = shape
    yy, xx = np.mgrid[:h, :w].astype(np.float64)
    depth = 1.0 / (1.0 / 30.0 + 2e-4 * (xx - w / 2))  # a plane: 1/z affine in the image
    img = np.full((h, w, 3), 0.05, np.float32)
    hdr = img.astype(np.float64).copy()
    lamp = (xx - 20.0) ** 2 + (yy - 20.0) ** 2 <= 3.2 ** 2  # a 0.24 m globe at 20 m
    depth[lamp] = 20.0
    lit = ((xx - 26.0) ** 2 + (yy - 20.0) ** 2 <= 5.0 ** 2) & ~lamp  # the wall it lights, clipped
    speck = (yy == 45) & (xx == 60)  # one clipped pixel of bright wall
    post = (xx >= 50) & (xx <= 51) & (yy >= 8) & (yy <= 20)  # a lit post in front of the wall
    depth[(xx >= 50) & (xx <= 51) & (yy >= 8)] = 22.0
    hdr[lamp] = 3000.0
    hdr[lit] = 6.0
    hdr[speck] = 1.3
    hdr[post] = 4.0
    img = np.minimum(hdr, 1.0).astype(np.float32)
    return img, hdr, depth, lamp, lit, speck, post


def test_layers_tell_the_lamp_from_the_surfaces_it_lights():
    img, hdr, depth, lamp, lit, speck, post = street_patch()
    kinds = source_layers(img, depth, focal_px=F_PX)
    assert np.array_equal(kinds == SOURCE, lamp)  # exactly the globe
    assert np.all(kinds[lit] == SURFACE) and kinds[speck] == SURFACE and np.all(kinds[post] == SURFACE)
    assert not np.any(kinds[img.max(axis=-1) < 1.0])
    est = {e.label: e for e in estimate_energy(img, depth=depth, focal_px=F_PX, key_ratio=1e4)}
    big = max(est.values(), key=lambda e: e.flux)
    key = image_key(img)
    assert big.method == "layers" and big.source_px == int(lamp.sum()) and big.surface_px == int(lit.sum())
    assert big.flux == pytest.approx(1e4 * key * lamp.sum() + 2.0 * lit.sum(), rel=1e-9)
    assert sorted(e.flux for e in est.values())[:-1] == pytest.approx([2.0, 2.0 * post.sum()])
    # footprint spreads the lamp over the lit wall too; layers keep it on the globe
    hdr_l, em = recover_energy(img, depth=depth, focal_px=F_PX, key_ratio=1e4, return_emitters=True)
    assert np.allclose(hdr_l[lamp], 1e4 * key) and np.allclose(hdr_l[lit], 2.0)
    assert np.array_equal(em.max(axis=-1) > 0, lamp)
    assert em[..., 1].sum() == pytest.approx(1e4 * key * lamp.sum(), rel=1e-5)
    hdr_f = recover_energy(img, depth=depth, focal_px=F_PX, method="footprint")
    assert hdr_f[lit].mean() > 10 * hdr_l[lit].mean()


def test_rim_of_a_lamp_and_a_source_set_into_a_surface():
    h, w = 50, 50
    yy, xx = np.mgrid[:h, :w].astype(np.float64)
    depth = np.full((h, w), 40.0)
    img = np.full((h, w, 3), 0.05, np.float32)
    # a globe at 20 m with one partly covered pixel whose centre sees the wall behind
    globe = (xx - 12) ** 2 + (yy - 12) ** 2 <= 2.5 ** 2
    depth[globe] = 20.0
    img[globe] = 1.0
    img[12, 15] = 1.0
    # a round clipped patch on a wall facing the camera: the glow of a lamp set into it
    patch = (xx - 35) ** 2 + (yy - 35) ** 2 <= 6.0 ** 2
    img[patch] = 1.0
    kinds = source_layers(img, depth, focal_px=F_PX)
    assert kinds[12, 15] in (RIM, SURFACE) and np.all(kinds[globe] == SOURCE)  # rim: never a source
    inner = (kinds == SOURCE) & patch
    # the central π (f · 0.06 m / z)² pixels of the patch
    assert inner.sum() == round(math.pi * (F_PX * 0.06 / 40.0) ** 2)
    assert inner[35, 35] and np.all(kinds[patch & ~inner] == SURFACE)
    off = source_layers(img, depth, focal_px=F_PX, embed_radius_m=0.0)
    assert not np.any(off[patch] == SOURCE)


def test_layers_rank_disc_lamps_at_depth():
    """Lamps of one radiance, radius and depth spread: the source area follows (f r / z)²."""
    h, w = 80, 200
    yy, xx = np.mgrid[:h, :w].astype(np.float64)
    depth = np.full((h, w), np.inf)  # night sky behind
    img = np.full((h, w, 3), 0.05, np.float32)
    true = []
    for i, (z, r_m) in enumerate([(15.0, 0.2), (25.0, 0.25), (40.0, 0.15), (30.0, 0.15)]):
        r = F_PX * r_m / z
        disc = (xx - (25 + 45 * i)) ** 2 + (yy - 40) ** 2 <= r * r
        depth[disc] = z
        img[disc] = 1.0
        true.append(math.pi * r * r)
    est = sorted(estimate_energy(img, depth=depth, focal_px=F_PX), key=lambda e: e.x)
    got = np.array([e.area_px for e in est])
    assert spearmanr(true, got)[0] == pytest.approx(1.0)
    assert np.all(np.abs(np.log(got / np.array(true))) < np.log(1.3)), (got, true)


def test_layer_errors():
    img, hdr, depth, *_ = street_patch((30, 40))
    with pytest.raises(StereofxError, match="method"):
        estimate_energy(img, method="magic")
    with pytest.raises(StereofxError, match="needs depth"):
        recover_energy(img, method="layers")
    with pytest.raises(StereofxError, match="layers"):
        estimate_energy(img, method="footprint", depth=depth, focal_px=F_PX, max_continue=0.5)
    with pytest.raises(StereofxError, match="max_continue"):
        source_layers(img, depth, max_continue=2.0)
    with pytest.raises(StereofxError, match="shape"):
        source_layers(img, depth[:-1])
    with pytest.raises(StereofxError, match="color"):
        estimate_energy(img, depth=depth, color="pink")
