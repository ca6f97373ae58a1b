"""Physically rendered references (``gt/``) and their analytic twins.

* **fog** — the scene inside a participating medium (homogeneous, or height-varying
  ``σt(h) = density_per_m · exp(−falloff·(h − fog_base_height_m))``), path traced with
  Mitsuba's ``volpath``; camera rays start inside the medium. Its **analytic twin**
  (``effect = "fog-analytic"``) is Koschmieder's law on the clear render,
  ``τ·I + (1 − τ)·air`` with ``τ = exp(−∫σt ds)`` integrated exactly along each
  pixel-centre ray up to the exact hit distance (or the medium's boundary), and ``air`` the
  least-squares airlight of the physical render. Fog − twin is *model* error; twin −
  ``reference.fog`` on estimated depth is *depth* error.
* **bokeh** — a thin lens focused at ``focus_depth_m``: circular aperture (exact disc
  sampling) or any :func:`reference.aperture.get_aperture` texture (a lens-sample table
  drawn from it, scaled to the disc's light-carrying area as SPEC 5.36 does), optionally a
  secondary stop in front of the lens for cat-eye vignetting (5.37–5.38, here physical: rays
  the stop blocks carry nothing). The effective pupil is ``(f/N)·D_f/(D_f − f)`` so the
  blur circle equals SPEC (5.20) exactly: ``φ = f_px·f·|D_f − D| / (N·D·(D_f − f))``.
* **star** — the HDR image with the directly seen emitter radiance replaced by that
  radiance convolved with the Fraunhofer PSF of the ``blades``-gon aperture (rotated by
  ``rotation_deg``) at the camera's pixel pitch, computed in closed form by
  :mod:`synth.fraunhofer` — not by :func:`reference.diffraction.star_psf`, which the
  physical star model uses (the two agree to ~0.1 % L1, ``tests/test_fraunhofer.py``).

All reference images are stored in *exposed* linear units (the camera exposure applied,
unclipped: 1.0 = white clip), so they compare directly with effects applied to ``im0``.
"""

from __future__ import annotations

import functools
import math

import numpy as np

from reference.errors import StereofxError

from .render import GRID_Z, Lens, MitsubaScene, aperture_samples, height_profile, load_scene, render_view

__all__ = ["optical_depth", "fog_render", "fog_twin", "fit_air", "bokeh_lens", "bokeh_render", "star_render",
           "psnr_8bit", "coc_px", "star_pixel_pitch_um"]


# ----------------------------------------------------------------------------- fog
def _box_exit(origin, dirs, box):
    lo, hi = np.asarray(box, np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        t1 = (lo - origin) / dirs
        t2 = (hi - origin) / dirs
    tmax = np.nanmin(np.where(np.isnan(np.maximum(t1, t2)), np.inf, np.maximum(t1, t2)), axis=1)
    return np.maximum(tmax, 0.0)


def optical_depth(fog: dict, origin, dirs, t_hit) -> np.ndarray:
    """Exact optical depth ``∫₀^T σt(h(s)) ds`` along unit rays, ``T = min(t_hit, box exit)``.

    ``σt`` is the fog's density profile as the rendered medium has it: constant
    ``density_per_m`` (``height_falloff_per_m = 0``), or the piecewise-linear height grid of
    :func:`synth.render.height_profile` (clamped beyond its end nodes), whose integral over
    height is exact (piecewise quadratic). Along a ray ``h = h₀ + s·u``, so the integral is
    ``(G(h(T)) − G(h₀))/u`` with ``G`` the antiderivative in height (``σ(h₀)·T`` when ``u ≈ 0``).
    """
    o = np.asarray(origin, np.float64).reshape(1, 3)
    d = np.asarray(dirs, np.float64).reshape(-1, 3)
    d = d / np.linalg.norm(d, axis=1, keepdims=True)
    T = np.minimum(np.asarray(t_hit, np.float64).ravel(), _box_exit(o, d, fog["box"]))
    sigma = float(fog["density_per_m"])
    if float(fog.get("height_falloff_per_m", 0.0)) <= 0:
        return sigma * T
    hn, rel = height_profile(fog, GRID_Z)
    # antiderivative at the nodes, piecewise quadratic in between, linear beyond the ends
    seg = np.diff(hn)
    G = np.concatenate([[0.0], np.cumsum(0.5 * (rel[1:] + rel[:-1]) * seg)])

    def antider(h):
        h = np.asarray(h, np.float64)
        below = h < hn[0]
        above = h > hn[-1]
        i = np.clip(np.searchsorted(hn, h) - 1, 0, len(hn) - 2)
        x = np.clip(h, hn[0], hn[-1]) - hn[i]
        slope = (rel[i + 1] - rel[i]) / seg[i]
        inside = G[i] + rel[i] * x + 0.5 * slope * x * x
        return np.where(below, (h - hn[0]) * rel[0], np.where(above, G[-1] + (h - hn[-1]) * rel[-1], inside))

    def dens(h):
        return np.interp(h, hn, rel)

    h0 = o[0, 2]
    u = d[:, 2]
    small = np.abs(u) < 1e-7
    with np.errstate(divide="ignore", invalid="ignore"):
        val = (antider(h0 + T * u) - antider(h0)) / np.where(small, 1.0, u)
    val = np.where(small, dens(h0) * T, val)
    return sigma * val


#: Mitsuba path depth of the fog references (volpath counts every scattering or surface vertex
#: of a path against it): they hold ``FOG_MAX_DEPTH − 1`` scattering orders.
FOG_MAX_DEPTH = 6


def fog_render(desc: dict, fog: dict, *, spp: int, seed: int, max_depth: int = FOG_MAX_DEPTH, view: int = 0
               ) -> np.ndarray:
    """Left (``view=0``) or right (``view=1``) view through the fog medium (linear radiance),
    path traced with ``volpath``."""
    ms = load_scene(desc, fog=fog, integrator="volpath", max_depth=max_depth)
    return render_view(ms, view, spp=spp, seed=seed)


def fit_air(fogged: np.ndarray, clear: np.ndarray, tau: np.ndarray, *, valid=None) -> np.ndarray:
    """Least-squares airlight ``C`` of Koschmieder's law ``fogged ≈ τ·clear + (1 − τ)·C``, per channel,
    over the ``valid`` pixels (default all; the writer leaves out clipped pixels and emitters)."""
    w = (1.0 - tau)[..., None]
    if valid is not None and np.any(valid):
        w = w * np.asarray(valid, np.float64)[..., None]
    num = (w * (fogged - tau[..., None] * clear)).sum(axis=(0, 1))
    den = (w * (1.0 - tau)[..., None]).sum(axis=(0, 1))
    if float(den.min() if np.ndim(den) else den) <= 1e-12:
        return np.zeros(3, np.float32)
    return np.maximum(num / den, 0.0).astype(np.float32)


def fog_twin(clear: np.ndarray, tau: np.ndarray, air) -> np.ndarray:
    """Koschmieder's law on ``clear``: ``τ·clear + (1 − τ)·air`` (thesis (4.6) with ω = 0)."""
    a = np.asarray(air, np.float32).reshape(1, 1, 3)
    return (tau[..., None] * clear + (1.0 - tau[..., None]) * a).astype(np.float32)


# ----------------------------------------------------------------------------- bokeh
def coc_px(depth_m, *, focal_px: float, focal_length_mm: float, f_number: float, focus_depth_m: float):
    """SPEC (5.20) in pixels: ``f_px·f·|D_f − D| / (N·D·(D_f − f))`` (``D = inf`` → ``f_px·f/(N(D_f − f))``)."""
    f = focal_length_mm / 1000.0
    D = np.asarray(depth_m, np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.where(np.isinf(D), 1.0, np.abs(focus_depth_m - D) / D)
    return focal_px * f * ratio / (f_number * (focus_depth_m - f))


def bokeh_lens(params: dict, rig, *, seed: int = 0) -> Lens:
    """The :class:`~synth.render.Lens` for bokeh ``params`` (``f_number``, ``focus_depth_m``,
    ``aperture``, ``cat_eye``)."""
    N = float(params["f_number"])
    Df = float(params["focus_depth_m"])
    f = float(params.get("focal_length_mm", rig.focal_length_mm)) / 1000.0
    if not (N > 0 and Df > f):
        raise StereofxError(f"bokeh needs f_number > 0 and focus_depth_m > focal length, got {N}, {Df}")
    radius = 0.5 * (f / N) * Df / (Df - f)
    spec = params.get("aperture", "circle")
    samples = None
    if spec != "circle":
        from reference.aperture import get_aperture, mean_transmission

        tex = get_aperture(spec, 256)
        samples = aperture_samples(tex, count=1 << 16, seed=seed)
        # same light-carrying area as the disc (SPEC 5.36): texture width = 2r·sqrt(π/(4ᾱ))
        samples = samples * math.sqrt(math.pi / (4.0 * mean_transmission(tex)))
    stop = None
    ce = params.get("cat_eye")
    if ce:
        stop = (float(ce["stop_distance_mm"]) / 1000.0, float(ce["secondary_scale"]) * radius)
    return Lens(radius_m=radius, focus_m=Df, samples=samples, stop=stop)


def bokeh_render(ms: MitsubaScene, params: dict, *, spp: int, seed: int, view: int = 0) -> np.ndarray:
    """Left (``view=0``) or right (``view=1``) view through the thin lens of ``params`` (linear
    radiance); both cameras of the rig carry the same lens, focused at the same distance."""
    return render_view(ms, view, spp=spp, seed=seed, lens=bokeh_lens(params, ms.rig, seed=seed))


# ----------------------------------------------------------------------------- star
def star_pixel_pitch_um(rig) -> float:
    """Pixel pitch of the rendered image (µm) — the physical scale of the diffraction pattern."""
    return rig.pixel_pitch_um


@functools.lru_cache(maxsize=16)
def _psf(blades: int, size: int, f_number: float, pitch_um: float, rotation_deg: float) -> np.ndarray:
    # The closed-form polygon transform of synth.fraunhofer, not reference.diffraction's
    # sampled-pupil transform that the physical star model uses: the reference's optics are
    # computed by other code than the model it scores (issue 20).
    from .fraunhofer import polygon_psf

    psf = polygon_psf(blades, size=size, f_number=f_number, pixel_pitch_um=pitch_um, rotation_deg=rotation_deg)
    psf.setflags(write=False)
    return psf


def star_render(hdr: np.ndarray, emitted: np.ndarray, params: dict, *, pixel_pitch_um: float,
                psf_size: int) -> np.ndarray:
    """``(hdr − emitted) + emitted ⊛ PSF``, the PSF of :func:`synth.fraunhofer.polygon_psf`
    for ``blades`` at ``f_number``, rotated by ``rotation_deg`` (linear, same units as input)."""
    from scipy.signal import fftconvolve

    psf = _psf(int(params["blades"]), int(psf_size) | 1, float(params["f_number"]), float(pixel_pitch_um),
               float(params.get("rotation_deg", 0.0)))
    base = np.maximum(hdr - emitted, 0.0)
    out = np.empty_like(hdr)
    for ch in range(3):
        out[..., ch] = fftconvolve(emitted[..., ch], psf[..., ch], mode="same")
    return (base + np.maximum(out, 0.0)).astype(np.float32)


# ----------------------------------------------------------------------------- noise floor
from reference.quality import psnr_8bit  # noqa: E402,F401  (one definition; re-exported for synth's callers)
