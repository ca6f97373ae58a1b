"""The ground-truth star's point-spread function, computed independently of the star effect.

:mod:`reference.diffraction` (what the physical star model uses) samples the pupil on a
grid and transforms it numerically (matrix Fourier transform). The synthetic reference
must not share that code, or comparing model and reference would partly check the code
against itself. Here the Fraunhofer integral over a polygonal aperture is evaluated in
closed form instead — the Fourier transform of a polygon is a sum over its edges — at the
pixel centres, for each wavelength.

Derivation. With ``G = i·k·e^{−i k·x}/|k|²`` (so ``∇·G = e^{−i k·x}``), the divergence
theorem turns the area integral into edge integrals::

    F(k) = ∫_P e^{−i k·x} dA = (i/|k|²) Σ_j (k·n_j) L_j e^{−i k·m_j} sinc(k·e_j / 2)

for edge ``j`` with vector ``e_j``, length ``L_j``, midpoint ``m_j`` and outward unit normal
``n_j`` (``sinc t = sin t / t``); ``F(0)`` is the area. Pupil coordinates are in units of
the circumscribed diameter ``D`` and focal coordinates ``b`` in ``λ/D``, so ``k = 2π b`` and
the intensity is ``|F(2π b)|²``; on the sensor one ``λ/D`` spans ``λ·N/p`` pixels.

The conventions follow :func:`reference.aperture.polygon`: a regular ``n``-gon with a vertex
up at rotation 0, rotated counter-clockwise; image rows run downwards. Colour: each
wavelength's pattern is normalised to unit sum in the window and weighted by the CIE 1931
colour-matching functions in linear sRGB (:func:`reference.diffraction.spectral_weights` —
the only piece shared with the model: a colour convention, not the optics).

>>> import numpy as np
>>> psf = polygon_psf(6, size=33, f_number=8.0, pixel_pitch_um=4.0)
>>> psf.shape, bool(np.allclose(psf.sum(axis=(0, 1)), 1.0)), bool(psf[16, 16, 1] == psf[..., 1].max())
((33, 33, 3), True, True)
"""

from __future__ import annotations

import math

import numpy as np

from reference.errors import StereofxError

__all__ = ["regular_polygon", "polygon_transform", "polygon_intensity", "polygon_psf", "DEFAULT_WAVELENGTHS_NM"]

#: 16 wavelengths, 400–700 nm every 20 nm (as the model integrates; the test also uses fewer).
DEFAULT_WAVELENGTHS_NM = tuple(float(v) for v in range(400, 701, 20))


def regular_polygon(n: int, *, rotation_deg: float = 0.0) -> np.ndarray:
    """Vertices ``(n, 2)`` (x right, y up; counter-clockwise) of a regular ``n``-gon of
    circumscribed diameter 1 with a vertex up at rotation 0."""
    if int(n) != n or n < 3:
        raise StereofxError(f"a polygon needs an integer number of blades ≥ 3, got {n!r}")
    t = math.pi / 2 + math.radians(float(rotation_deg)) + 2.0 * math.pi * np.arange(int(n)) / int(n)
    return 0.5 * np.stack([np.cos(t), np.sin(t)], axis=1)


def polygon_transform(vertices, kx, ky) -> np.ndarray:
    """``F(k) = ∫_P e^{−i k·x} dA`` of a simple polygon (vertices in order) at angular
    frequencies ``(kx, ky)`` (any matching shapes), complex128."""
    v = np.asarray(vertices, np.float64)
    if v.ndim != 2 or v.shape[1] != 2 or len(v) < 3:
        raise StereofxError(f"vertices must be an (n ≥ 3, 2) array, got shape {v.shape}")
    kx = np.asarray(kx, np.float64)
    ky = np.asarray(ky, np.float64)
    a, b = v, np.roll(v, -1, axis=0)
    e = b - a
    area2 = float(np.sum(a[:, 0] * b[:, 1] - b[:, 0] * a[:, 1]))  # twice the signed area
    if area2 == 0.0:
        raise StereofxError("the polygon has no area")
    sign = 1.0 if area2 > 0 else -1.0
    nx, ny = sign * e[:, 1], -sign * e[:, 0]  # outward normal × edge length (L_j n_j)
    mid = 0.5 * (a + b)
    k2 = kx * kx + ky * ky
    acc = np.zeros(np.broadcast(kx, ky).shape, np.complex128)
    for j in range(len(v)):
        kn = kx * nx[j] + ky * ny[j]
        ke = kx * e[j, 0] + ky * e[j, 1]
        km = kx * mid[j, 0] + ky * mid[j, 1]
        acc += kn * np.exp(-1j * km) * np.sinc(ke / (2.0 * np.pi))  # np.sinc(t) = sin(πt)/(πt)
    with np.errstate(divide="ignore", invalid="ignore"):
        out = 1j * acc / k2
    # Near k = 0 the edge sum cancels to the area (relative error ~ 1e-16/|k|²): use the area there.
    tiny = k2 < 1e-12
    out[tiny] = abs(area2) / 2.0
    return out


def polygon_intensity(vertices, bx, by) -> np.ndarray:
    """Fraunhofer intensity ``|F(2π b)|²`` at focal coordinates ``b`` in ``λ/D`` (pupil in units of D)."""
    f = polygon_transform(vertices, 2.0 * np.pi * np.asarray(bx, np.float64), 2.0 * np.pi * np.asarray(by, np.float64))
    return f.real ** 2 + f.imag ** 2


def polygon_psf(blades: int, *, size: int, f_number: float, pixel_pitch_um: float, rotation_deg: float = 0.0,
                wavelengths_nm=DEFAULT_WAVELENGTHS_NM) -> np.ndarray:
    """Spectral PSF ``(size, size, 3)`` float32 of a ``blades``-gon aperture, centred on pixel
    ``(size // 2, size // 2)``, each channel summing to 1 (light outside the window dropped)."""
    from reference.diffraction import spectral_weights

    n = int(size)
    if n != size or n < 3:
        raise StereofxError(f"size must be an integer ≥ 3, got {size!r}")
    if not (f_number > 0 and pixel_pitch_um > 0):
        raise StereofxError(f"f_number and pixel_pitch_um must be > 0, got {f_number!r}, {pixel_pitch_um!r}")
    lam = np.asarray(wavelengths_nm, np.float64).reshape(-1)
    verts = regular_polygon(blades, rotation_deg=rotation_deg)
    c = n // 2
    offs = np.arange(n, dtype=np.float64) - c
    col, row = np.meshgrid(offs, offs)
    weights = spectral_weights(lam)
    out = np.zeros((n, n, 3), np.float64)
    for k, wl in enumerate(lam):
        px_per_ld = wl * 1e-3 * float(f_number) / float(pixel_pitch_um)
        mono = polygon_intensity(verts, col / px_per_ld, -row / px_per_ld)  # rows run down, y up
        out += (mono / mono.sum())[..., None] * weights[k][None, None, :]
    out /= out.sum(axis=(0, 1), keepdims=True)
    return out.astype(np.float32)
