"""synth.fraunhofer: the ground-truth star's PSF by a route of its own (closed-form polygon
transform), checked against the Airy pattern and against reference.diffraction's sampled pupil."""

from __future__ import annotations

import ast
from pathlib import Path

import numpy as np
import pytest
from scipy.special import j1

from reference.diffraction import star_psf
from reference.errors import StereofxError
from synth.fraunhofer import polygon_intensity, polygon_psf, polygon_transform, regular_polygon


def test_square_transform_is_the_product_of_sincs():
    # The edge-sum formula against the separable closed form of a unit square (side 1).
    sq = np.array([[-0.5, -0.5], [0.5, -0.5], [0.5, 0.5], [-0.5, 0.5]])
    rng = np.random.default_rng(0)
    kx, ky = rng.uniform(-40, 40, 200), rng.uniform(-40, 40, 200)
    want = np.sinc(kx / (2 * np.pi)) * np.sinc(ky / (2 * np.pi))
    got = polygon_transform(sq, kx, ky)
    assert np.abs(got - want).max() < 1e-12
    # clockwise vertices: same transform (orientation handled), k = 0 is the area
    assert np.abs(polygon_transform(sq[::-1], kx, ky) - want).max() < 1e-12
    assert polygon_transform(sq, np.array([0.0]), np.array([0.0]))[0] == pytest.approx(1.0)


def test_many_sided_polygon_gives_the_airy_pattern():
    v = regular_polygon(720)                        # circumscribed diameter D = 1
    b = np.linspace(1.15, 1.30, 3001)               # λ/D
    first_zero = b[np.argmin(polygon_intensity(v, b, np.zeros_like(b)))]
    assert first_zero == pytest.approx(1.2197, abs=2e-3)  # 1.22 λ/D
    r = np.linspace(0.0, 5.0, 501)
    x = np.pi * r
    airy = np.ones_like(x)
    airy[1:] = (2 * j1(x[1:]) / x[1:]) ** 2
    peak = polygon_intensity(v, np.array([0.0]), np.array([0.0]))[0]
    assert peak == pytest.approx((np.pi / 4) ** 2, rel=1e-4)  # |F(0)|² = area²
    assert np.abs(polygon_intensity(v, r, np.zeros_like(r)) / peak - airy).max() < 1e-4


@pytest.mark.parametrize("blades,rotation", [(5, 0.0), (6, 0.0), (6, 10.0), (7, 25.0)])
def test_agrees_with_the_sampled_pupil_route(blades, rotation):
    kw = dict(size=65, f_number=16.0, pixel_pitch_um=4.0, rotation_deg=rotation)
    ours = polygon_psf(blades, **kw)
    fft = star_psf(f"blades:{blades}", **kw)
    assert ours.shape == fft.shape == (65, 65, 3) and ours.dtype == np.float32
    assert np.allclose(ours.sum(axis=(0, 1)), 1.0, atol=1e-5)
    l1 = np.abs(ours - fft).sum(axis=(0, 1))       # each channel sums to 1: 2 would be disjoint
    assert (l1 < 5e-3).all(), l1
    if rotation:
        # the rotation turns the same way in both: the mirror image is far off
        assert (np.abs(ours - fft[:, ::-1]).sum(axis=(0, 1)) > 20 * l1).all()


def test_colour_fringes_red_spreads_wider():
    psf = polygon_psf(6, size=41, f_number=22.0, pixel_pitch_um=2.0)
    yy, xx = np.mgrid[:41, :41] - 20
    r2 = (xx ** 2 + yy ** 2)[..., None]
    spread = (psf * r2).sum(axis=(0, 1))
    assert spread[0] > spread[1] > spread[2]


def test_bad_input_is_refused():
    with pytest.raises(StereofxError, match="blades"):
        polygon_psf(2, size=15, f_number=8.0, pixel_pitch_um=4.0)
    with pytest.raises(StereofxError, match="size"):
        polygon_psf(6, size=2, f_number=8.0, pixel_pitch_um=4.0)
    with pytest.raises(StereofxError, match="f_number"):
        polygon_psf(6, size=15, f_number=0.0, pixel_pitch_um=4.0)


def test_synth_star_reference_uses_it_not_the_model_code():
    from synth import references

    psf = references._psf(6, 33, 8.0, 3.0, 15.0)
    assert np.array_equal(psf, polygon_psf(6, size=33, f_number=8.0, pixel_pitch_um=3.0, rotation_deg=15.0))
    src = Path(references.__file__).read_text(encoding="utf-8")
    names = {a.name for n in ast.walk(ast.parse(src)) if isinstance(n, ast.ImportFrom) for a in n.names}
    assert "star_psf" not in names and "physical_psf" not in names
