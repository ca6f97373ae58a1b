"""Physical diffraction stars: each clipped lamp's recovered light spread by the aperture's PSF (issue 11).

Beyond the thesis. A point source imaged through a lens of f-number ``N`` does not become
a point: the aperture diffracts its light into the Fraunhofer pattern
``I(u) ∝ |F{P}(u / (λ f))|²`` of the pupil ``P`` (thesis 6.1–6.2; Goodman, *Introduction to
Fourier Optics*, 3rd ed. 2005, §4.3–4.4), integrated over the visible spectrum. An image
of lamps is therefore ``(radiance − emitted) + emitted ⊛ PSF``, what synth renders as the
star reference. The star's **size and shape do not depend on the lamp** — they follow only
the aperture (blade count, f-number) and the sensor's pixel pitch — while its **energy is
the lamp's flux**: the PSF sums to 1 per channel, so the convolution keeps every
emitter's light (less what falls outside the image). A brighter lamp shows more of the
pattern's faint spikes above the background, which is why its star *looks* larger.

From a clipped photo the emitted light is unknown. :func:`physical_star` takes it from
:func:`reference.highlights_energy.recover_energy` (``return_emitters=True``): with depth
(``method="layers"``) the clipped pixels that see a source carry the recovered source
radiance and the lit surface around it stays surface; without depth the footprint model
spreads each region's flux over the region. The emitters are convolved per channel with
:func:`physical_psf` — :func:`reference.diffraction.star_psf` for a ``blades:N`` aperture at
the camera's real pixel pitch — and added to the image with the source pixels' clipped
values replaced by the spread light.

The thesis' star (:func:`reference.star.star`, 6.6–6.7) instead sizes a peak-1 texture by
``sqrt(V_S)`` with ``V_S ∝ d²`` (5.32). On the realism benchmark's 85 mm night streets the
physical star is closer to the physical reference (see ``docs/star.md``); the thesis star
stays the default of ``stereofx star``.
"""

from __future__ import annotations

import math

import numpy as np

from .errors import StereofxError
from .validation import as_image, positive

__all__ = ["physical_star", "physical_psf", "pixel_pitch_um_of", "default_psf_size", "DEFAULTS", "DEFAULT_F_NUMBER",
           "DEFAULT_BLADES"]

#: Defaults of the physical star, each written once (:class:`reference.params.PhysicalStarParams` and
#: the command line read them): f/16 (synth's star reference), a 6-blade aperture unrotated, and the
#: result kept linear HDR (``tone`` of :func:`reference.star.tone_map`, applied by the registry).
DEFAULTS = {"f_number": 16.0, "blades": 6, "rotation_deg": 0.0, "tone": "none"}
#: the f-number and blade count under their older names
DEFAULT_F_NUMBER = DEFAULTS["f_number"]
DEFAULT_BLADES = DEFAULTS["blades"]


def default_psf_size(width: int) -> int:
    """PSF window edge (px) for an image ``width`` px wide: ``max(15, (width // 8) | 1)`` (synth's reference)."""
    return int(max(15, (int(width) // 8) | 1))


def pixel_pitch_um_of(camera, width: int) -> float:
    """Sensor pixel pitch (µm) of an image ``width`` px wide taken by ``camera``: sensor width / width.

    Raises StereofxError when the camera has no ``sensor_width_mm`` (a Middlebury ``calib.txt``
    has none unless it was written with one): give the pitch explicitly then.
    """
    sensor = getattr(camera, "sensor_width_mm", None) if camera is not None else None
    if sensor is None:
        raise StereofxError("pixel_pitch_um is needed for the physical star (the diffraction pattern's scale): give "
                            "it, or a camera with sensor_width_mm (pitch = sensor width / image width)")
    return float(positive(sensor, "camera.sensor_width_mm")) * 1000.0 / float(width)


def physical_psf(*, size: int, f_number: float = DEFAULTS["f_number"], blades: int = DEFAULTS["blades"],
                 rotation_deg: float = DEFAULTS["rotation_deg"], pixel_pitch_um: float) -> np.ndarray:
    """Spectral Fraunhofer PSF of an ``blades``-blade aperture, ``(size, size, 3)`` float32, unit sum per channel.

    :func:`reference.diffraction.star_psf` of ``"blades:N"`` at ``f_number`` and the sensor's
    ``pixel_pitch_um`` (``λ·N/p`` px per ``λ/D``), ``size`` made odd (a centred kernel). The
    pupil grid follows synth's star reference (so the physical star and its reference share
    one PSF): enough samples that the sampled pupil's spectrum repeats no closer than the
    window at 400 nm, 256–512 samples (at very small pitches the faint far tails then wrap).
    Even blade counts give ``N`` spikes, odd ones ``2N``.
    """
    from .diffraction import star_psf

    try:
        n_blades = int(blades)
    except (TypeError, ValueError):
        raise StereofxError(f"blades must be an integer ≥ 3, got {blades!r}") from None
    if n_blades != blades or n_blades < 3:
        raise StereofxError(f"blades must be an integer ≥ 3, got {blades!r}")
    try:
        n = int(size)
    except (TypeError, ValueError):
        raise StereofxError(f"psf_size must be an integer ≥ 3, got {size!r}") from None
    if n != size or n < 3:
        raise StereofxError(f"psf_size must be an integer ≥ 3, got {size!r}")
    n |= 1
    fnum = positive(f_number, "f_number")
    pitch = positive(pixel_pitch_um, "pixel_pitch_um")
    rot = float(rotation_deg)
    if not math.isfinite(rot):
        raise StereofxError(f"rotation_deg must be a finite angle, got {rotation_deg!r}")
    m = int(math.ceil(n / (0.4 * fnum / pitch)))
    m = max(256, min(512, m + (m % 2)))
    return star_psf(f"blades:{n_blades}", size=n, f_number=fnum, pixel_pitch_um=pitch, rotation_deg=rot,
                    pupil_samples=m)


def _check_psf(psf) -> np.ndarray:
    k = np.asarray(psf, dtype=np.float32)
    if k.ndim == 2:
        k = np.repeat(k[..., None], 3, axis=-1)
    if k.ndim != 3 or k.shape[-1] != 3 or k.shape[0] < 1 or k.shape[1] < 1:
        raise StereofxError(f"psf must be a (S, S) or (S, S, 3) array, got shape {np.shape(psf)}")
    if not np.isfinite(k).all() or (k < 0).any():
        raise StereofxError("psf must hold finite values ≥ 0")
    if (k.sum(axis=(0, 1)) <= 0).any():
        raise StereofxError("psf must have a positive sum in every channel (it spreads the lamps' light)")
    return k


def physical_star(image, *, depth=None, camera=None, f_number: float = DEFAULTS["f_number"],
                  blades: int = DEFAULTS["blades"], rotation_deg: float = DEFAULTS["rotation_deg"],
                  pixel_pitch_um: float | None = None, psf=None, psf_size: int | None = None,
                  emitters=None, return_estimates: bool = False, supported: bool = True, **energy_options):
    """Physical diffraction stars: ``base + emitters ⊛ PSF`` (module doc; issue 11).

    Parameters
    ----------
    image : (M, N, 3) float
        Linear RGB with clipped highlights (every channel ``≥ clip_level``, 1.0 for a decoded
        8-bit photo).
    depth : (M, N) float, optional
        z-depth in metres (``+inf`` sky, NaN unknown). With it the source light is recovered
        per pixel (``method="layers"`` of :func:`reference.highlights_energy.recover_energy`):
        only the pixels that see a lamp emit, the clipped wall it lights does not.
        Without it the footprint model spreads each region's recovered flux over the region.
    camera : reference.camera.StereoCamera, optional
        Gives ``focal_px`` (the sources' physical size, with ``depth``) and, through its
        ``sensor_width_mm``, the pixel pitch.
    f_number : float
        ``N = f/D`` of the lens (default 16): the pattern scales with ``λ·N``.
    blades : int
        Aperture blade count (≥ 3): an even count gives ``N`` spikes, an odd one ``2N``.
    rotation_deg : float
        Counter-clockwise rotation of the aperture (and the spikes).
    pixel_pitch_um : float, optional
        Sensor pixel pitch (µm); default the camera's sensor width / the image width. A star
        is ``λ·N/p`` px per ``λ/D`` wide (:func:`reference.diffraction.pixels_per_lambda_over_d`).
    psf : (S, S, 3) or (S, S) float, optional
        Use this point-spread function instead (then ``f_number``, ``blades``,
        ``rotation_deg`` are ignored and ``pixel_pitch_um``/``psf_size`` must not be given).
        It is used as given: a PSF summing to 1 per channel keeps the lamps' flux.
    psf_size : int, optional
        PSF window edge (px, made odd); default ``max(15, (N // 8) | 1)`` for an image ``N``
        px wide. Light the window cuts off is dropped and the rest renormalised.
    emitters : (M, N, 3) float, optional
        Emitted light (exposed linear RGB) to spread instead of the recovered one, used on the
        clipped regions only (e.g. the true HDR values: a perfect recovery).
    return_estimates : bool
        Also return the recovery's list of :class:`reference.highlights_energy.LampEstimate`
        (``None`` with ``emitters``).
    supported : bool
        With depth (``method="layers"``) and ``focal_px``: spread light only from the sources
        :func:`reference.highlights_energy.lamp_sources` supports (issue 17: the per-pixel test only
        on planar depth, every source at most a lamp's size, lit spots just above the clip level
        excluded); ``False``: every source :func:`~reference.highlights_energy.source_layers` finds.
    **energy_options
        Passed to :func:`reference.highlights_energy.recover_energy` (``method``,
        ``key_ratio``, ``clip_level``, ``focal_px`` — default the camera's …).

    Returns
    -------
    (M, N, 3) float32
        Linear RGB, not clipped (the lamps' cores exceed 1): on the source pixels the clipped
        value is replaced by the spread light; elsewhere the image (and, with depth, the
        recovered lit surface) plus the spread light. With ``return_estimates`` a tuple
        ``(image, estimates)``.

    Raises
    ------
    StereofxError
        No clipped region in the image (nothing to spread), a depth of the wrong shape, no
        way to get the pixel pitch, or bad PSF options.

    Notes
    -----
    Energy: ``Σ(output − base) = Σ emitters · (1 − the PSF's share falling outside the
    image)`` per channel, the PSF summing to 1. The star's shape is that of the reference
    ``(hdr − emitted) + emitted ⊛ PSF`` of synth; the recovery supplies ``emitted``.
    Fraunhofer PSF via the matrix Fourier transform (Soummer et al. 2007, Opt. Express
    15(24)); energy recovery: :mod:`reference.highlights_energy`.

    Examples
    --------
    >>> img = np.full((48, 48, 3), 0.02, np.float32)
    >>> img[23:26, 23:26] = 1.0
    >>> z = np.full((48, 48), 30.0, np.float32); z[23:26, 23:26] = 10.0   # a lamp before a wall
    >>> out = physical_star(img, depth=z, pixel_pitch_um=4.0, psf_size=31, focal_px=600.0)
    >>> out.shape, bool(out[24, 24, 1] > 1.0), bool(out[24, 34, 1] > img[24, 34, 1])
    ((48, 48, 3), True, True)
    """
    from scipy.signal import fftconvolve

    from .highlights_energy import lamp_sources, recover_energy, region_labels
    from .progress import progress


    img = as_image(image, "image").astype(np.float32, copy=False)
    h, w = img.shape[:2]
    if depth is not None:
        depth = np.asarray(depth)
        if not np.issubdtype(depth.dtype, np.floating) and not np.issubdtype(depth.dtype, np.integer):
            raise StereofxError(f"depth must be a numeric (M, N) array of metres, got dtype {depth.dtype}")
        if depth.shape != (h, w):
            raise StereofxError(f"depth must have the image's shape {h}×{w}, got shape {depth.shape}")
    if psf is not None:
        given = [name for name, v in (("pixel_pitch_um", pixel_pitch_um), ("psf_size", psf_size)) if v is not None]
        if given:
            raise StereofxError(f"psf is given, so {' and '.join(given)} cannot apply; give one or the other")
        kernel = _check_psf(psf)
    else:
        pitch = pixel_pitch_um_of(camera, w) if pixel_pitch_um is None else positive(pixel_pitch_um, "pixel_pitch_um")
        size = default_psf_size(w) if psf_size is None else psf_size
        kernel = None
    clip_level = float(energy_options.get("clip_level", 1.0))
    n, lab = region_labels(img, clip_level=clip_level)
    if n == 0:
        raise StereofxError(f"no clipped highlights (regions with every channel ≥ {clip_level:g}) in the image: "
                            "no light to spread into stars")
    opts = dict(energy_options)
    if depth is not None:
        opts["depth"] = depth
    if camera is not None and "focal_px" not in opts:
        opts["focal_px"] = float(camera.focal_px)
    with progress(3, "physical star") as bar:
        if kernel is None:
            kernel = physical_psf(size=size, f_number=f_number, blades=blades, rotation_deg=rotation_deg,
                                  pixel_pitch_um=pitch)
        bar.update(note="psf")
        est = None
        if emitters is None:
            method = opts.get("method", "auto")
            layers = method == "layers" or (method == "auto" and depth is not None)
            kinds = None
            if layers and depth is not None and opts.get("focal_px") is not None and supported:
                # sources only where the image and the depth support a lamp (issue 17): a planar-depth gate,
                # a lamp's physical size, lit spots just above the clip level excluded
                kinds = lamp_sources(img, depth, focal_px=float(opts["focal_px"]), labels=(n, lab),
                                     clip_level=clip_level)
            hdr, est, em = recover_energy(img, return_estimates=True, return_emitters=True, kinds=kinds, **opts)
            # layers: the source pixels hold emitted light only (all of it is in em); footprint: the
            # region keeps its clipped value under the spread source flux
            base = np.where((em.max(axis=-1) > 0)[..., None], 0.0, hdr) if layers else img
        else:
            em_in = as_image(emitters, "emitters")
            if em_in.shape != img.shape:
                raise StereofxError(f"emitters must have the image's shape {img.shape}, got {em_in.shape}")
            m = lab > 0
            em = np.where(m[..., None], em_in, 0.0).astype(np.float32)
            base = np.where(m[..., None], 0.0, img)
        bar.update(note="energy")
        out = np.empty_like(img)
        for c in range(3):
            out[..., c] = fftconvolve(em[..., c], kernel[..., c], mode="same")
        bar.update(note="convolution")
    result = (base + np.maximum(out, 0.0)).astype(np.float32)
    return (result, est) if return_estimates else result
