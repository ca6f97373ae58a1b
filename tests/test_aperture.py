"""Aperture textures (thesis (5.33)–(5.38)): shapes, conventions, mean-transmission rule, cat's eye."""

import math

import numpy as np
import pytest

from reference import aperture as ap
from reference.errors import StereofxError


@pytest.mark.parametrize("spec", ["circle", "blades:5", "blades:6:15:0.3", "heart", "star", "drip"])
def test_builtins_are_transmission_textures(spec):
    a = ap.get_aperture(spec, 48)
    assert a.shape == (48, 48) and a.dtype == np.float32
    assert a.min() >= 0 and a.max() <= 1
    assert 0.2 < ap.mean_transmission(a) < 0.8
    # The shape is centred and passes light at the centre.
    assert a[24, 24] == 1.0


def test_disc_area_matches_circle():
    a = ap.disc(200)
    assert ap.mean_transmission(a) == pytest.approx(math.pi / 4, rel=2e-3)


def test_polygon_vertex_up_and_rotation():
    p = ap.polygon(5, 101)
    # A vertex up: light reaches the top row's centre but not the bottom row (a flat edge is lower).
    top = np.nonzero(p.max(axis=1) > 0)[0][0]
    bottom = np.nonzero(p.max(axis=1) > 0)[0][-1]
    assert top <= 1 and bottom < 100 - 3
    r = ap.polygon(5, 101, rotation_deg=180.0)
    assert np.allclose(r, p[::-1], atol=0.05)
    # Polygon area: (n/2)·sin(2π/n)·R².
    area = 5 / 2 * math.sin(2 * math.pi / 5) * 0.25
    assert ap.mean_transmission(p) == pytest.approx(area, rel=0.01)


def test_curvature_blends_polygon_to_circle():
    means = [ap.mean_transmission(ap.polygon(6, 96, curvature=c)) for c in (0.0, 0.5, 1.0)]
    assert means[0] < means[1] < means[2]
    assert np.allclose(ap.polygon(6, 96, curvature=1.0), ap.disc(96))


@pytest.mark.parametrize("coc", [0.5, 3.0, 10.0, 23.5])
@pytest.mark.parametrize("spec", ["circle", "heart", "star"])
def test_scale_to_coc_mean_transmission_rule(spec, coc):
    k = ap.scale_to_coc(ap.get_aperture(spec, 192), coc)
    assert k.shape[0] % 2 == 1 and k.shape[0] == k.shape[1]
    assert k.sum() == pytest.approx(1.0, abs=1e-5)
    if coc >= 10:
        # Light-carrying area equals the disc's: number of (mostly) lit pixels ≈ π φ²/4.
        lit = (k / k.max()).sum()
        assert lit == pytest.approx(math.pi * coc ** 2 / 4, rel=0.06)


def test_scale_to_coc_in_focus_is_identity():
    k = ap.scale_to_coc(ap.disc(64), 0.0)
    assert k.shape == (1, 1) and k[0, 0] == 1.0
    k = ap.scale_to_coc(ap.disc(64), 0.4)
    assert k[k.shape[0] // 2, k.shape[1] // 2] == pytest.approx(1.0)


def test_cat_eye_is_elongated_perpendicular_to_shift():
    c = ap.cat_eye(ap.disc(128), 0.5, direction=(1.0, 0.0), secondary_scale=1.0)
    cols = np.nonzero(c.max(axis=0) > 0.5)[0]
    rows = np.nonzero(c.max(axis=1) > 0.5)[0]
    assert rows.size > 1.5 * cols.size  # shift along x → tall, narrow lens shape
    assert ap.cat_eye(ap.disc(64), 0.0, secondary_scale=1.25).sum() == pytest.approx(ap.disc(64).sum())


def test_image_texture(tmp_path):
    from reference import io

    m = np.zeros((40, 60), np.uint8)
    m[10:30, 20:40] = 255
    io.write_mask(tmp_path / "square.png", m)
    a = ap.get_aperture(str(tmp_path / "square.png"), 30)
    assert a.shape == (30, 30)
    assert a[15, 15] == pytest.approx(1.0) and a[2, 15] == 0.0


@pytest.mark.parametrize("spec", ["hexagon", "blades", "blades:2", "blades:x", "nothere.png", 3])
def test_bad_specs_name_the_valid_ones(spec):
    with pytest.raises(StereofxError):
        ap.get_aperture(spec, 16)


def test_registry_and_bad_sizes():
    assert {"circle", "heart", "star", "drip"} <= set(ap.APERTURES)
    for bad in (0, -3, 2.5):
        with pytest.raises(StereofxError):
            ap.disc(bad)
    with pytest.raises(StereofxError):
        ap.polygon(6, 32, curvature=2.0)
