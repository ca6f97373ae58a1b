"""Fraunhofer star PSFs and textures (SPEC §6, thesis 6.1–6.2)."""

from __future__ import annotations

import doctest

import numpy as np
import pytest
from scipy.ndimage import map_coordinates
from scipy.signal import find_peaks

import reference.diffraction as diff
from reference.aperture import polygon
from reference.diffraction import (monochromatic_psf, pixels_per_lambda_over_d, spectral_weights, star_psf,
                                   star_texture)
from reference.errors import StereofxError


# Three wavelengths keep the tests fast; the default 16 are exercised below.
RGB_NM = (460.0, 550.0, 640.0)


def angular_profile(img, r1, r2, n_angles=1440, log=True):
    """Mean (log-)intensity on rings r1..r2 around the centre pixel, vs angle (0 = right, CCW)."""
    lum = img.mean(axis=2) if img.ndim == 3 else img
    lum = lum.astype(np.float64)
    c = lum.shape[0] // 2
    th = np.linspace(0, 2 * np.pi, n_angles, endpoint=False)
    prof = np.zeros_like(th)
    radii = np.linspace(r1, r2, 12)
    for r in radii:
        v = map_coordinates(lum, [c - r * np.sin(th), c + r * np.cos(th)], order=1)
        prof += np.log10(v + 1e-30) if log else v
    return th, prof / radii.size


def spike_angles(img, r1, r2, prominence=0.5, log=True):
    th, prof = angular_profile(img, r1, r2, log=log)
    if not log:  # linear profiles: prominence as a fraction of the strongest spike
        prominence = prominence * float(prof.max())
    n = prof.size
    ext = np.concatenate([prof, prof, prof])  # circular peak finding
    pk, _ = find_peaks(ext, prominence=prominence)
    pk = pk[(pk >= n) & (pk < 2 * n)] - n
    return np.degrees(th[pk])


def test_doctests():
    res = doctest.testmod(diff)
    assert res.attempted > 0 and res.failed == 0


@pytest.mark.parametrize("blades", [5, 6, 7, 8, 9, 10])
def test_spike_count_even_n_odd_2n(blades):
    # 1 px per λ/D at 550 nm; the ring 25–55 px lies well outside the core.
    psf = star_psf(f"blades:{blades}", size=129, f_number=8.0, pixel_pitch_um=4.4, wavelengths_nm=RGB_NM)
    want = blades if blades % 2 == 0 else 2 * blades
    assert len(spike_angles(psf, 25, 55)) == want


def test_rotation_turns_the_spikes():
    a = spike_angles(star_psf("blades:6", size=129, pixel_pitch_um=4.4, wavelengths_nm=RGB_NM), 25, 55)
    b = spike_angles(star_psf("blades:6", size=129, pixel_pitch_um=4.4, rotation_deg=10.0, wavelengths_nm=RGB_NM), 25, 55)
    assert len(a) == len(b) == 6
    shift = (np.sort(b) - np.sort(a) + 30.0) % 60.0 - 30.0
    np.testing.assert_allclose(np.abs(shift), 10.0, atol=1.5)


def test_curved_blades_weaken_the_streaks_and_a_circle_has_none():
    def contrast(spec):
        _, prof = angular_profile(star_psf(spec, size=129, pixel_pitch_um=4.4, wavelengths_nm=RGB_NM), 25, 55)
        return prof.max() - np.median(prof)

    straight, curved = contrast("blades:6"), contrast("blades:6:0:0.6")
    assert curved < straight - 0.5
    assert len(spike_angles(star_psf("circle", size=129, pixel_pitch_um=4.4, wavelengths_nm=RGB_NM), 25, 55)) == 0


def test_unit_sum_centre_and_symmetry():
    psf = star_psf("blades:5", size=65, f_number=11.0, pixel_pitch_um=3.0)
    assert psf.shape == (65, 65, 3) and psf.dtype == np.float32
    np.testing.assert_allclose(psf.sum(axis=(0, 1)), 1.0, rtol=1e-5)
    assert np.unravel_index(np.argmax(psf[..., 1]), psf.shape[:2]) == (32, 32)
    np.testing.assert_allclose(psf, psf[::-1, ::-1], rtol=1e-4, atol=1e-9)  # real pupil: point symmetric


def test_angular_scale_first_airy_zero():
    # 550 nm at f/8 on 1.1 µm pixels: 4 px per λ/D; the Airy pattern's first zero is 1.22 λ/D.
    scale = pixels_per_lambda_over_d(550.0, 8.0, 1.1)
    assert scale == pytest.approx(4.0)
    psf = star_psf("circle", size=65, f_number=8.0, pixel_pitch_um=1.1, wavelengths_nm=(550.0,))[..., 0]
    r = np.linspace(2.0, 8.0, 601)
    prof = np.mean([map_coordinates(psf, [32 - r * np.sin(a), 32 + r * np.cos(a)], order=3)
                    for a in np.linspace(0, 2 * np.pi, 16, endpoint=False)], axis=0)
    assert r[np.argmin(prof)] == pytest.approx(1.2197 * scale, abs=0.15)


def test_matrix_fourier_transform_matches_a_zero_padded_fft():
    pup = polygon(7, 64)
    mft = monochromatic_psf(pup, size=65, px_per_lambda_over_d=4.0)  # 256-point FFT of a 64-px pupil
    pad = np.zeros((256, 256))
    pad[:64, :64] = pup
    fft = np.fft.fftshift(np.abs(np.fft.fft2(pad)) ** 2)[128 - 32:128 + 33, 128 - 32:128 + 33]
    fft /= fft.sum()
    np.testing.assert_allclose(mft, fft, rtol=1e-3, atol=1e-7 * fft.max())


def test_colour_fringes_red_spreads_wider_than_blue():
    psf = star_psf("blades:6", size=97, pixel_pitch_um=2.2).astype(np.float64)
    yy, xx = np.mgrid[:97, :97]
    r2 = (xx - 48) ** 2 + (yy - 48) ** 2
    spread = [(psf[..., c] * r2).sum() for c in range(3)]
    assert spread[0] > spread[1] > spread[2]
    w = spectral_weights(diff.DEFAULT_WAVELENGTHS_NM)
    np.testing.assert_allclose(w.sum(axis=0), 1.0)
    assert (w >= 0).all()
    lam = np.array(diff.DEFAULT_WAVELENGTHS_NM)
    mean_lam = (w * lam[:, None]).sum(axis=0)
    assert mean_lam[0] > mean_lam[1] > mean_lam[2]  # R is long, B short wavelengths


def test_scaled_spectral_sum_is_close_to_exact():
    a = star_psf("blades:6", size=65, pixel_pitch_um=2.0)
    b = star_psf("blades:6", size=65, pixel_pitch_um=2.0, spectral="scaled")
    assert np.abs(a - b).sum() / a.sum() < 0.1


def test_star_texture_is_a_visibility_map():
    t = star_texture("blades:6", size=95)
    assert t.shape == (95, 95, 3) and t.dtype == np.float32
    assert t.min() >= 0 and t.max() <= 1
    np.testing.assert_allclose(t[47, 47], 1.0)
    yy, xx = np.mgrid[:95, :95]
    r = np.hypot(xx - 47, yy - 47) / 47.5
    assert t[r >= 1].max() == 0 and t[r > 0.97].max() < 0.01  # feathered, no square edge
    assert len(spike_angles(t, 15, 35, prominence=0.3, log=False)) == 6
    t7 = star_texture("blades:7", size=95)
    assert len(spike_angles(t7, 15, 35, prominence=0.3, log=False)) == 14


def test_bad_input():
    with pytest.raises(StereofxError, match="size"):
        star_psf("blades:6", size=2)
    with pytest.raises(StereofxError, match="f_number"):
        star_psf("blades:6", size=33, f_number=0)
    with pytest.raises(StereofxError, match="wavelengths_nm"):
        star_psf("blades:6", size=33, wavelengths_nm=())
    with pytest.raises(StereofxError, match="unknown aperture"):
        star_psf("hexagon", size=33)
    with pytest.raises(StereofxError, match="spectral"):
        star_psf("blades:6", size=33, spectral="fast")
    with pytest.raises(StereofxError, match="n_blades"):
        star_psf("blades:2", size=33)
