"""Fraunhofer diffraction of lens apertures: physical star PSFs and star textures (thesis §6.1, 6.1–6.2).

A point light imaged through an aperture (pupil) ``P`` spreads into the Fraunhofer
pattern ``I(u) ∝ |F{P}(u / (λ f))|²``. Each straight blade edge sends a pair of streaks
perpendicular to it; for an even blade count opposite edges are parallel and their
streaks coincide (``n`` spikes), for an odd count they do not (``2n`` spikes). Curved
blades weaken the streaks; a circular pupil gives the Airy pattern.

Angular scale (what :func:`star_psf` returns)
---------------------------------------------
For a lens of f-number ``N`` the pattern in the focal (sensor) plane scales with
``λ·N``: one ``λ/D`` of angle is ``λ·f/D = λ·N`` on the sensor. With sensor pixels of
pitch ``p`` that is

    ``pixels per λ/D = λ·N / p``   (:func:`pixels_per_lambda_over_d`)

e.g. 550 nm at f/8 on 4 µm pixels: 1.1 px per λ/D, the first Airy zero (1.22 λ/D) at
1.34 px. The pattern is sampled at the pixel centres, centred on pixel
``(size // 2, size // 2)``; it is computed exactly (no FFT grid constraint) with the
matrix Fourier transform of Soummer et al. (2007), "Fast computation of Lyot-style
coronagraph propagation", Opt. Express 15(24), so any ``λ``, ``N`` and pitch are honoured
without resampling. Colour comes from integrating over wavelengths: each wavelength's
pattern (unit sum) is weighted by the CIE 1931 colour-matching functions (the analytic
fit of Wyman, Sloan & Shirley 2013, JCGT 2(2)) taken to linear sRGB; red light spreads
wider than blue, so the streaks' tails get coloured fringes.

Star textures (what the star effect pastes, :func:`star_texture`)
-----------------------------------------------------------------
The effect (thesis 6.6–6.7) scales an ``N×N`` texture ``α ∈ [0, 1]`` per highlight. A
physical texture is the spectral PSF mapped to visibility: brighter sources reveal more
of the pattern's tail (thesis §6.5), which a logarithmic map models —
``α = clip(1 + log10(I/I_peak)/decades, 0, 1)^gamma`` per channel, feathered to 0 at the
texture edge — with the angular scale chosen so that the streaks reach the edge.
"""

from __future__ import annotations

import functools
import math

import numpy as np

from .errors import StereofxError
from .validation import positive

__all__ = [
    "DEFAULT_WAVELENGTHS_NM",
    "cie_1931_cmf",
    "spectral_weights",
    "pixels_per_lambda_over_d",
    "pupil",
    "monochromatic_psf",
    "star_psf",
    "star_texture",
]

#: 16 wavelengths, 400–700 nm every 20 nm.
DEFAULT_WAVELENGTHS_NM: tuple = tuple(float(v) for v in range(400, 701, 20))

# Linear sRGB (D65) from CIE XYZ (IEC 61966-2-1).
_XYZ_TO_SRGB = np.array([[3.2404542, -1.5371385, -0.4985314],
                         [-0.9692660, 1.8760108, 0.0415560],
                         [0.0556434, -0.2040259, 1.0572252]])

# Wyman, Sloan & Shirley (2013) multi-lobe piecewise Gaussian fit of the CIE 1931 2° CMFs:
# per channel, lobes (amplitude, mean nm, sigma below the mean nm, sigma above nm).
_CMF_LOBES = (
    ((1.056, 599.8, 37.9, 31.0), (0.362, 442.0, 16.0, 26.7), (-0.065, 501.1, 20.4, 26.2)),
    ((0.821, 568.8, 46.9, 40.5), (0.286, 530.9, 16.3, 31.1)),
    ((1.217, 437.0, 11.8, 36.0), (0.681, 459.0, 26.0, 13.8)),
)


def cie_1931_cmf(wavelengths_nm) -> np.ndarray:
    """CIE 1931 2° colour-matching functions ``x̄, ȳ, z̄`` at the given wavelengths, ``(n, 3)``.

    Analytic multi-lobe fit of Wyman, Sloan & Shirley (2013); within ~1 % of the tables.

    >>> np.round(cie_1931_cmf([555.0])[0, 1], 2)  # ȳ peaks near 555 nm
    np.float64(1.0)
    """
    lam = np.asarray(wavelengths_nm, dtype=np.float64).reshape(-1)
    out = np.zeros((lam.size, 3))
    for c, lobes in enumerate(_CMF_LOBES):
        for amp, mu, s_lo, s_hi in lobes:
            t = (lam - mu) / np.where(lam < mu, s_lo, s_hi)
            out[:, c] += amp * np.exp(-0.5 * t * t)
    return out


def spectral_weights(wavelengths_nm) -> np.ndarray:
    """Per-wavelength weights of the linear sRGB channels, ``(n, 3)``, each column summing to 1.

    The CMFs are taken to linear sRGB and negative lobes clipped (a spectral colour is out
    of gamut); a single wavelength, or a channel that no given wavelength reaches, gets
    equal weights (a monochromatic pattern in every channel).
    """
    lam = _wavelengths(wavelengths_nm)
    if lam.size == 1:
        return np.ones((1, 3))
    rgb = np.clip(cie_1931_cmf(lam) @ _XYZ_TO_SRGB.T, 0.0, None)
    col = rgb.sum(axis=0)
    rgb[:, col <= 0] = 1.0
    return rgb / rgb.sum(axis=0, keepdims=True)


def _wavelengths(wavelengths_nm) -> np.ndarray:
    lam = np.asarray(wavelengths_nm, dtype=np.float64).reshape(-1)
    if lam.size == 0 or not np.isfinite(lam).all() or (lam <= 0).any():
        raise StereofxError(f"wavelengths_nm must be positive numbers (nm), got {wavelengths_nm!r}")
    return lam


def pixels_per_lambda_over_d(wavelength_nm: float, f_number: float, pixel_pitch_um: float) -> float:
    """Pixels spanned by one ``λ/D`` of diffraction angle on the sensor: ``λ·N / p``.

    >>> round(pixels_per_lambda_over_d(550.0, 8.0, 4.0), 3)
    1.1
    """
    return float(wavelength_nm) * 1e-3 * float(f_number) / float(pixel_pitch_um)


def pupil(aperture, samples: int, *, rotation_deg: float = 0.0) -> np.ndarray:
    """Pupil transmission ``(samples, samples)`` in ``[0, 1]``, the aperture spanning the square.

    ``aperture`` is a spec for :func:`reference.aperture.get_aperture` (``"blades:6"``,
    ``"blades:7:10:0.2"`` = 7 blades, 10° rotation, curvature 0.2, ``"circle"``, …) or a
    2-D array. ``rotation_deg`` turns it counter-clockwise (exactly for ``blades``
    specs, by interpolation otherwise).
    """
    from .aperture import get_aperture, polygon

    rot = float(rotation_deg)
    if isinstance(aperture, str) and aperture.strip().lower().startswith("blades:") and rot != 0.0:
        parts = aperture.split(":")[1:]
        try:
            k = int(parts[0])
            r0 = float(parts[1]) if len(parts) > 1 else 0.0
            c = float(parts[2]) if len(parts) > 2 else 0.0
        except (ValueError, IndexError):
            return get_aperture(aperture, samples)  # let it raise its own message
        return polygon(k, samples, rotation_deg=r0 + rot, curvature=c)
    p = get_aperture(aperture, samples)
    if rot != 0.0:
        import cv2

        m = cv2.getRotationMatrix2D(((samples - 1) / 2.0, (samples - 1) / 2.0), rot, 1.0)
        p = np.clip(cv2.warpAffine(p, m, (samples, samples), flags=cv2.INTER_LINEAR), 0.0, 1.0)
    return np.asarray(p, dtype=np.float32)


def _mft_intensity(p: np.ndarray, size: int, px_per_ld: float, *, rows: int | None = None) -> np.ndarray:
    """``|F{p}|²`` on ``size²`` pixel centres, ``px_per_ld`` pixels per λ/D (matrix Fourier transform).

    ``F(b_y, b_x) = Σ_jk p_jk exp(−2πi (b_y a_j + b_x a_k))`` with pupil coordinates ``a`` in
    units of D and focal coordinates ``b`` in λ/D: two matrix products (real pupil → four
    real ones). A real pupil's pattern is point-symmetric, so only the first ``rows`` rows
    (by default up to the centre) are transformed and the rest mirrored.
    """
    m = p.shape[0]
    c0 = size // 2
    a = (np.arange(m) - (m - 1) / 2.0) / m                       # pupil coordinate in units of D
    b = (np.arange(size) - c0) / px_per_ld                       # focal coordinate in λ/D
    phase = 2.0 * np.pi * np.outer(b, a)
    c = np.cos(phase).astype(np.float32)
    s = np.sin(phase).astype(np.float32)
    pf = p.astype(np.float32)
    br = pf @ c.T                                                # (m, size)
    bi = -(pf @ s.T)
    top = c0 + 1 if rows is None else rows
    ct, st = c[:top], s[:top]
    er = ct @ br + st @ bi
    ei = ct @ bi - st @ br
    half = er.astype(np.float64) ** 2 + ei.astype(np.float64) ** 2
    if top >= size:
        return half
    out = np.empty((size, size), np.float64)
    out[:top] = half
    # I(c0 + i, c0 + j) = I(c0 − i, c0 − j): rows below the centre from rows above it.
    k = np.arange(top, size)
    src_r = 2 * c0 - k
    cols = 2 * c0 - np.arange(size)
    ok = (cols >= 0) & (cols < size)
    out[top:] = 0.0
    valid_rows = (src_r >= 0) & (src_r < top)
    rr = k[valid_rows]
    out[np.ix_(rr, np.nonzero(ok)[0])] = half[np.ix_(src_r[valid_rows], cols[ok])]
    if not valid_rows.all() or not ok.all():
        # Even sizes: the last row/column has no mirror partner inside the window; compute it.
        miss_r = k[~valid_rows]
        if miss_r.size:
            er2 = c[miss_r] @ br + s[miss_r] @ bi
            ei2 = c[miss_r] @ bi - s[miss_r] @ br
            out[miss_r] = er2.astype(np.float64) ** 2 + ei2.astype(np.float64) ** 2
        if not ok.all():
            bad_c = np.nonzero(~ok)[0]
            er3 = c[top:] @ br[:, bad_c] + s[top:] @ bi[:, bad_c]
            ei3 = c[top:] @ bi[:, bad_c] - s[top:] @ br[:, bad_c]
            out[top:, bad_c] = er3.astype(np.float64) ** 2 + ei3.astype(np.float64) ** 2
    return out


def monochromatic_psf(pupil_array, *, size: int, px_per_lambda_over_d: float) -> np.ndarray:
    """Fraunhofer PSF of one wavelength, ``(size, size)`` float64 with unit sum.

    Parameters
    ----------
    pupil_array : (m, m) array in [0, 1]
        The aperture spanning the square (its circumscribed diameter is ``D``).
    size : int
        Output edge length (px); the centre is pixel ``size // 2``.
    px_per_lambda_over_d : float
        Angular scale, :func:`pixels_per_lambda_over_d`.
    """
    p = np.asarray(pupil_array, dtype=np.float32)
    if p.ndim != 2 or p.shape[0] != p.shape[1]:
        raise StereofxError(f"pupil must be a square 2-D array, got shape {p.shape}")
    intensity = _mft_intensity(p, _size(size), positive(px_per_lambda_over_d, "px_per_lambda_over_d"))
    total = intensity.sum()
    if total <= 0:
        raise StereofxError("the pupil transmits no light")
    return intensity / total


def _size(size) -> int:
    try:
        n = int(size)
    except (TypeError, ValueError):
        raise StereofxError(f"size must be an integer ≥ 3, got {size!r}") from None
    if n < 3 or n != size:
        raise StereofxError(f"size must be an integer ≥ 3, got {size!r}")
    if n > 4096:
        raise StereofxError(f"size must be at most 4096 px, got {n}")
    return n


def _auto_pupil_samples(size: int, px_per_ld_min: float) -> int:
    # The sampled pupil's spectrum repeats every m λ/D; keep the output's half-range
    # (size/2 / px_per_ld) within a quarter of that period.
    m = int(math.ceil(2.0 * size / px_per_ld_min))
    m = max(256, min(2048, m))
    return m + (m % 2)


def _scaled_spectral(pup, n: int, scales, weights) -> np.ndarray:
    """Spectral sum from one oversampled transform at the bluest scale, zoomed per wavelength.

    The monochromatic pattern at wavelength λ is the one at λ_min magnified by λ/λ_min
    (6.1: only ``sin θ / λ`` enters), so one transform on a 2× finer grid is resampled
    (bilinear) for every wavelength instead of transforming again.
    """
    import cv2

    s_min = float(np.min(scales))
    n_ref = 2 * n + 1
    ref = _mft_intensity(pup, n_ref, 2.0 * s_min).astype(np.float32)
    c, c_ref = n // 2, n_ref // 2
    out = np.zeros((n, n, 3), np.float64)
    for k, sc in enumerate(scales):
        z = 2.0 * s_min / float(sc)  # reference samples per output pixel
        mat = np.array([[z, 0.0, c_ref - z * c], [0.0, z, c_ref - z * c]], np.float64)
        mono = cv2.warpAffine(ref, mat, (n, n), flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
                              borderMode=cv2.BORDER_CONSTANT, borderValue=0.0).astype(np.float64)
        mono /= mono.sum()
        out += mono[..., None] * weights[k][None, None, :]
    return out


SPECTRAL_METHODS = ("exact", "scaled")


def star_psf(aperture, *, size: int, f_number: float = 8.0, wavelengths_nm=DEFAULT_WAVELENGTHS_NM,
             pixel_pitch_um: float = 4.0, rotation_deg: float = 0.0, pupil_samples: int | None = None,
             spectral: str = "exact") -> np.ndarray:
    """Spectral Fraunhofer point-spread function of an aperture, ``(size, size, 3)`` float32.

    Parameters
    ----------
    aperture : str or (m, m) array
        A :func:`reference.aperture.get_aperture` spec (``"blades:6"``, ``"blades:7:0:0.3"``
        for 7 blades with curvature 0.3, ``"circle"``, ``"heart"``, an image path) or a
        pupil array (the aperture's circumscribed diameter spans the array).
    size : int
        Edge length in pixels; the PSF centre is pixel ``(size // 2, size // 2)``. Odd
        sizes give a symmetric kernel for convolution.
    f_number : float
        ``N = f/D``.
    wavelengths_nm : sequence of float
        Wavelengths integrated with CIE-1931-to-sRGB weights (:func:`spectral_weights`);
        one wavelength gives the same monochromatic pattern in all channels.
    pixel_pitch_um : float
        Sensor pixel pitch (µm). Angular scale: ``λ·N/p`` pixels per ``λ/D``
        (:func:`pixels_per_lambda_over_d`).
    rotation_deg : float
        Counter-clockwise rotation of the aperture (and so of the pattern).
    pupil_samples : int, optional
        Pupil grid size; by default enough that the sampled pupil's spectrum does not
        alias inside the output (≥ 2·size/(pixels per λ/D at the bluest λ), 256–2048).
    spectral : {"exact", "scaled"}
        ``"exact"`` transforms once per wavelength; ``"scaled"`` transforms once, at the
        bluest wavelength on a 2× finer grid, and magnifies that pattern by ``λ/λ_min``
        for the others (≈ ``len(wavelengths)``× faster, bilinear-interpolation accurate;
        used for textures).

    Returns
    -------
    (size, size, 3) float32
        Linear RGB, each channel summing to 1 (energy outside the window is dropped and
        the rest renormalised). Convolve an HDR radiance image with it for a physical star
        reference (``synth``).

    Examples
    --------
    >>> psf = star_psf("blades:6", size=65, f_number=16.0)
    >>> psf.shape, bool(np.allclose(psf.sum(axis=(0, 1)), 1.0))
    ((65, 65, 3), True)
    """
    n = _size(size)
    fnum = positive(f_number, "f_number")
    pitch = positive(pixel_pitch_um, "pixel_pitch_um")
    lam = _wavelengths(wavelengths_nm)
    if spectral not in SPECTRAL_METHODS:
        raise StereofxError(f"spectral must be one of {', '.join(SPECTRAL_METHODS)}, got {spectral!r}")
    scales = np.array([pixels_per_lambda_over_d(v, fnum, pitch) for v in lam])
    m = _auto_pupil_samples(n, float(scales.min())) if pupil_samples is None else int(pupil_samples)
    if m < 16:
        raise StereofxError(f"pupil_samples must be ≥ 16, got {pupil_samples!r}")
    pup = pupil(aperture, m, rotation_deg=rotation_deg)
    if float(pup.max()) <= 0.0:
        raise StereofxError("the aperture transmits no light")
    weights = spectral_weights(lam)
    if spectral == "scaled" and lam.size > 1:
        out = _scaled_spectral(pup, n, scales, weights)
    else:
        out = np.zeros((n, n, 3), np.float64)
        for k, scale in enumerate(scales):
            psf = monochromatic_psf(pup, size=n, px_per_lambda_over_d=float(scale))
            out += psf[..., None] * weights[k][None, None, :]
    out /= out.sum(axis=(0, 1), keepdims=True)
    return out.astype(np.float32)


@functools.lru_cache(maxsize=32)
def _cached_texture(aperture: str, size: int, extent: float, decades: float, gamma: float, wl: tuple,
                    rotation_deg: float) -> np.ndarray:
    return _make_texture(aperture, size, extent, decades, gamma, wl, rotation_deg)


def _make_texture(aperture, size, extent, decades, gamma, wl, rotation_deg) -> np.ndarray:
    n = size
    # Angular scale so the texture's half-width spans `extent` λ/D at 550 nm.
    px_per_ld_550 = (n / 2.0) / extent
    pitch = 0.55 * 8.0 / px_per_ld_550  # µm, with a nominal f/8: only the ratio matters
    psf = star_psf(aperture, size=n, f_number=8.0, wavelengths_nm=wl, pixel_pitch_um=pitch,
                   rotation_deg=rotation_deg, pupil_samples=256, spectral="scaled").astype(np.float64)
    peak = psf.max(axis=(0, 1), keepdims=True)
    level = np.log10(np.maximum(psf / peak, 1e-30))
    alpha = np.clip(1.0 + level / decades, 0.0, 1.0) ** gamma
    # Feather to 0 over the outer 20 % of the radius so no square edge shows.
    yy, xx = np.mgrid[:n, :n]
    r = np.hypot(xx - n // 2, yy - n // 2) / (n / 2.0)
    t = np.clip((1.0 - r) / 0.2, 0.0, 1.0)
    alpha *= (t * t * (3.0 - 2.0 * t))[..., None]
    return alpha.astype(np.float32)


def star_texture(aperture="blades:6", *, size: int = 255, extent_lambda_over_d: float = 25.0, decades: float = 5.0,
                 gamma: float = 1.3, wavelengths_nm=DEFAULT_WAVELENGTHS_NM, rotation_deg: float = 0.0) -> np.ndarray:
    """A physical star texture ``α`` for the star effect: ``(size, size, 3)`` float32 in ``[0, 1]``.

    The spectral Fraunhofer PSF of ``aperture`` (:func:`star_psf`), mapped to visibility
    by ``α = clip(1 + log10(I/I_peak)/decades, 0, 1)^gamma`` per channel (the peak is 1,
    white) and feathered to 0 over the outer fifth of the radius.

    Parameters
    ----------
    aperture : str or array
        As for :func:`star_psf`; ``"blades:N[:rotation_deg[:curvature]]"``.
    size : int
        Texture edge length (px); the centre is pixel ``size // 2``.
    extent_lambda_over_d : float
        Diffraction angle (in ``λ/D`` at 550 nm) spanned by the texture's half-width.
        With ``decades = 5`` the streaks of a straight-bladed aperture fade out near 25.
    decades : float
        Dynamic range shown: intensities below ``10^-decades`` of the peak are invisible.
        A brighter source reveals more decades; the star effect instead scales the
        texture with ``sqrt(V_S)`` (6.6), so this fixes the look, not the size.
    gamma : float
        Shapes the fall-off (> 1 thins the streaks' tails).
    wavelengths_nm, rotation_deg
        As for :func:`star_psf`.

    Examples
    --------
    >>> t = star_texture("blades:6", size=63)
    >>> t.shape, float(t[31, 31].min())
    ((63, 63, 3), 1.0)
    """
    n = _size(size)
    extent = positive(extent_lambda_over_d, "extent_lambda_over_d")
    dec = positive(decades, "decades")
    gam = positive(gamma, "gamma")
    wl = tuple(float(v) for v in _wavelengths(wavelengths_nm))
    if isinstance(aperture, np.ndarray):
        return _make_texture(aperture, n, extent, dec, gam, wl, float(rotation_deg))
    return _cached_texture(str(aperture), n, extent, dec, gam, wl, float(rotation_deg)).copy()
