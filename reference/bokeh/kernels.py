"""Point-spread kernels of the (possibly shaped, possibly vignetted) aperture for bokeh.

:class:`ApertureModel` turns an aperture spec and a swirl strength into per-pixel
kernels: ``dense(coc_px, x, y)`` is the exact kernel for one source pixel (used by the
reference implementation), :meth:`ApertureModel.bank` the quantised kernels the fast
path uses, stored as sparse **horizontal derivatives** so a scatter costs the number
of kernel edges per row, not its area (SPEC §5; any kernel works, a kernel whose rows
are single intervals costs about four entries per row).

Swirl / cat's eye (5.37–5.38): at image point ``p`` the working aperture is the main
aperture ∩ a secondary disc ``secondary_scale`` times larger, shifted along the radial
direction from the image centre ``O`` by ``d_block = Δ·tan θ``,
``tan θ = ‖pO‖·(1/f − 1/D_focus)``: linear in ``‖pO‖`` for a given focus. We write it
as ``offset(p) = swirl · ‖pO‖ / ‖corner − O‖`` in units of the main aperture's
diameter, so ``swirl`` is the shift at the frame's corner (0 = off, 0.3 a vintage lens,
≥ 1 extreme). The kernel's scale is that of the unvignetted aperture (mean-transmission
rule on the main texture) and it is normalised to carry the pixel's energy.
"""

from __future__ import annotations

import math

import numpy as np

from .. import aperture as ap
from ..errors import StereofxError

__all__ = ["ApertureModel", "coc_level", "level_coc", "KernelBank", "disc_rows", "disc_overlap"]


def disc_overlap(offset, scale: float) -> np.ndarray:
    """Area of a unit-diameter disc ∩ a disc of diameter ``scale`` whose centre is ``offset``
    diameters away, over the unit disc's area (the lens-chord formula for two circles)."""
    d = np.abs(np.asarray(offset, np.float64))
    r1, r2 = 0.5, 0.5 * float(scale)
    with np.errstate(divide="ignore", invalid="ignore"):
        a1 = np.arccos(np.clip((d * d + r1 * r1 - r2 * r2) / (2 * d * r1), -1.0, 1.0))
        a2 = np.arccos(np.clip((d * d + r2 * r2 - r1 * r1) / (2 * d * r2), -1.0, 1.0))
        k = np.sqrt(np.maximum((-d + r1 + r2) * (d + r1 - r2) * (d - r1 + r2) * (d + r1 + r2), 0.0))
        lens = r1 * r1 * a1 + r2 * r2 * a2 - 0.5 * k
    inside = math.pi * min(r1, r2) ** 2
    area = np.where(d <= abs(r2 - r1), inside, np.where(d >= r1 + r2, 0.0, lens))
    return area / (math.pi * r1 * r1)

_BASE = 192      # texture resolution for the main aperture
_STEP_SMALL = 0.0625  # CoC quantisation below _SMALL_MAX px
_SMALL_MAX = 4.0
_RATIO = 1.01    # geometric CoC quantisation above (1 % steps)
_N_SMALL = int(round(_SMALL_MAX / _STEP_SMALL))


def coc_level(coc_px) -> np.ndarray:
    """Quantisation level of a CoC diameter (0.0625 px steps up to 4 px, then 1 % steps)."""
    c = np.asarray(coc_px, dtype=np.float64)
    small = np.rint(c / _STEP_SMALL)
    with np.errstate(divide="ignore", invalid="ignore"):
        big = _N_SMALL + np.rint(np.log(np.maximum(c, _SMALL_MAX) / _SMALL_MAX) / math.log(_RATIO))
    return np.where(c <= _SMALL_MAX, small, big).astype(np.int32)


def level_coc(level) -> np.ndarray:
    """Inverse of :func:`coc_level`: the CoC diameter a level stands for."""
    lv = np.asarray(level, dtype=np.float64)
    return np.where(lv <= _N_SMALL, lv * _STEP_SMALL, _SMALL_MAX * _RATIO ** (lv - _N_SMALL))


def disc_rows(coc_px: float) -> np.ndarray:
    """Disc kernel of diameter ``coc_px`` whose rows are single intervals (sum 1).

    Row ``dy`` holds the exact area of the disc inside the band ``[dy − ½, dy + ½]``, spread
    as a centred interval of that length with fractional end pixels: exact vertical
    anti-aliasing and energy, at most four derivative entries per row (the horizontal edge
    within a row is treated as vertical). Below one pixel it is the identity.
    """
    r = 0.5 * float(coc_px)
    if r <= 1e-6:
        return np.ones((1, 1), np.float32)
    half = max(0, int(math.ceil(r - 0.5)))

    def prim(t):
        t = np.clip(t, -r, r)
        return t * np.sqrt(np.maximum(r * r - t * t, 0.0)) + r * r * np.arcsin(t / r)

    dy = np.arange(-half, half + 1, dtype=np.float64)
    length = prim(dy + 0.5) - prim(dy - 0.5)  # band area = interval length (band height 1)
    x = np.arange(-half, half + 1, dtype=np.float64)
    lo = -0.5 * length[:, None]
    hi = 0.5 * length[:, None]
    cover = np.clip(np.minimum(x[None, :] + 0.5, hi) - np.maximum(x[None, :] - 0.5, lo), 0.0, None)
    total = cover.sum()
    return (cover / total).astype(np.float32)


class ApertureModel:
    """The working aperture at every pixel of an ``(height, width)`` frame.

    Parameters
    ----------
    aperture : str or array
        A spec for :func:`reference.aperture.get_aperture`.
    shape : (height, width)
    swirl : float ≥ 0
        Cat's-eye shift at the frame corner in aperture diameters (see module doc).
    secondary_scale : float > 1
        ``φ(A2)/φ(A)``.
    n_angles, n_offsets : int
        Quantisation of the swirl geometry for the fast path.
    """

    def __init__(self, aperture="circle", shape=(1, 1), *, swirl: float = 0.0, secondary_scale: float = 1.25,
                 n_angles: int = 32, n_offsets: int = 8):
        self.spec = aperture
        self.height, self.width = int(shape[0]), int(shape[1])
        self.swirl = float(swirl)
        if not (np.isfinite(self.swirl) and self.swirl >= 0):
            raise StereofxError(f"swirl must be ≥ 0, got {swirl!r}")
        self.secondary_scale = float(secondary_scale)
        if not (np.isfinite(self.secondary_scale) and self.secondary_scale > 0):
            raise StereofxError(f"secondary_scale must be > 0, got {secondary_scale!r}")
        self.texture = ap.get_aperture(aperture, _BASE)
        if float(self.texture.max()) <= 0:
            raise StereofxError(f"aperture {aperture!r} passes no light")
        self.mean = ap.mean_transmission(self.texture)
        self.is_circle = isinstance(aperture, str) and aperture.strip().lower() == "circle"
        self.n_angles = int(n_angles)
        self.n_offsets = int(n_offsets)
        self._base_cache: dict = {}

    # -- geometry ---------------------------------------------------------------
    def swirl_geometry(self, x, y):
        """Per-pixel (offset in aperture diameters, unit direction dx, dy) of the cat's eye."""
        x = np.asarray(x, dtype=np.float64)
        y = np.asarray(y, dtype=np.float64)
        cx, cy = (self.width - 1) / 2.0, (self.height - 1) / 2.0
        rx, ry = x - cx, y - cy
        corner = max(math.hypot(cx, cy), 1e-9)
        r = np.hypot(rx, ry)
        off = self.swirl * r / corner
        safe = np.where(r > 0, r, 1.0)
        return off, np.where(r > 0, rx / safe, 1.0), np.where(r > 0, ry / safe, 0.0)

    def transmission(self, x, y) -> np.ndarray:
        """Share of the main aperture the secondary disc leaves open at pixel ``(x, y)``: the
        optical (cat's-eye) vignetting of the light a point there sends through the lens, in
        focus or not. Circle–circle overlap area over the main disc's (the main aperture
        taken as its equal-area disc for shaped apertures)."""
        off, _, _ = self.swirl_geometry(x, y)
        return disc_overlap(np.asarray(off, np.float64), self.secondary_scale)

    def base_kernel(self, coc_px: float) -> np.ndarray:
        """The main aperture's kernel (no vignetting): :func:`disc_rows` for the circle, else the
        texture scaled by the mean-transmission rule (5.36)."""
        if self.is_circle:
            return disc_rows(coc_px)
        return ap.scale_to_coc(self.texture, coc_px)

    def dense(self, coc_px: float, x: float = 0.0, y: float = 0.0) -> np.ndarray:
        """Exact (unquantised) kernel ``(k, k)`` summing to 1 for a source at pixel ``(x, y)``."""
        base = self.base_kernel(coc_px)
        if self.swirl <= 0:
            return base
        off, dx, dy = self.swirl_geometry(x, y)
        return self._vignette(base, float(coc_px), float(off), float(dx), float(dy))

    def _vignette(self, base, coc_px, off, dx, dy):
        """``base`` kernel × coverage of the secondary disc (5.37–5.38), renormalised.

        In pixels the main aperture is ``w = φ̂·sqrt(π/(4ᾱ_t))`` wide; the secondary disc has
        diameter ``secondary_scale·w`` and its centre is ``off·w`` from the kernel centre along
        ``(dx, dy)``. Coverage is anti-aliased by 4×4 supersampling.
        """
        k = base.shape[0]
        if k < 3 or off <= 0:
            return base
        wpx = coc_px * math.sqrt(math.pi / (4.0 * self.mean))
        r2 = 0.5 * self.secondary_scale * wpx
        cx, cy = off * wpx * dx, off * wpx * dy
        t = (np.arange(k * 4, dtype=np.float64) + 0.5) / 4.0 - k / 2.0
        inside = ((t[None, :] - cx) ** 2 + (t[:, None] - cy) ** 2) <= r2 * r2
        cover = inside.reshape(k, 4, k, 4).mean(axis=(1, 3))
        ker = base.astype(np.float64) * cover
        total = ker.sum()
        if total <= 1e-12:
            return base
        return (ker / total).astype(np.float32)

    # -- fast path -----------------------------------------------------------------
    def keys(self, coc_px, x, y) -> np.ndarray:
        """Integer kernel key per pixel: CoC level, and the quantised swirl geometry."""
        level = coc_level(coc_px).astype(np.int64)
        if self.swirl <= 0:
            return level
        # Cat's-eye kernels vary in three ways: use 2 % CoC steps above 4 px to keep their number down.
        level = np.where(level > _N_SMALL, _N_SMALL + 2 * ((level - _N_SMALL) // 2), level)
        off, dx, dy = self.swirl_geometry(x, y)
        ang = np.mod(np.rint(np.arctan2(dy, dx) / (2 * math.pi) * self.n_angles), self.n_angles).astype(np.int64)
        oq = np.clip(np.rint(off / self.swirl * (self.n_offsets - 1)), 0, self.n_offsets - 1).astype(np.int64)
        # Tiny kernels look the same whatever the swirl: share them.
        tiny = level <= 16
        ang = np.where(tiny, 0, ang)
        oq = np.where(tiny, 0, oq)
        return (level * self.n_angles + ang) * self.n_offsets + oq

    def kernel_for_key(self, key: int) -> np.ndarray:
        if self.swirl <= 0:
            return self.base_kernel(float(level_coc(key)))
        oq = key % self.n_offsets
        ang = (key // self.n_offsets) % self.n_angles
        level = key // (self.n_offsets * self.n_angles)
        phi = float(level_coc(level))
        base = self._base_cache.get(level)
        if base is None:
            base = self._base_cache[level] = self.base_kernel(phi)
        if level <= 16 or oq == 0:
            return base
        off = self.swirl * oq / (self.n_offsets - 1)
        a = 2 * math.pi * ang / self.n_angles
        return self._vignette(base, phi, off, math.cos(a), math.sin(a))

    def bank(self, keys) -> "KernelBank":
        """Sparse-derivative kernels for the given unique keys."""
        return KernelBank(self, np.unique(np.asarray(keys, dtype=np.int64)))


class KernelBank:
    """Kernels as sparse horizontal derivatives: ``entries[start[i]:start[i+1]]`` for kernel ``i``.

    For kernel ``K`` (rows ``dy``, columns ``dx``, centred) the entries are the non-zero
    ``K[dy, dx] − K[dy, dx − 1]``; a prefix sum along each row restores ``K``.
    """

    def __init__(self, model: ApertureModel, keys: np.ndarray):
        self.keys = keys
        dys, dxs, vals, starts, halves = [], [], [], [0], []
        for key in keys:
            k = model.kernel_for_key(int(key)).astype(np.float64)
            n = k.shape[0]
            half = n // 2
            d = np.zeros((n, n + 1))
            d[:, :n] = k
            d[:, 1:] -= k
            r, c = np.nonzero(np.abs(d) > 1e-12)
            dys.append((r - half).astype(np.int32))
            dxs.append((c - half).astype(np.int32))
            vals.append(d[r, c])
            starts.append(starts[-1] + r.size)
            halves.append(half)
        self.dy = np.concatenate(dys) if dys else np.zeros(0, np.int32)
        self.dx = np.concatenate(dxs) if dxs else np.zeros(0, np.int32)
        self.val = np.concatenate(vals) if vals else np.zeros(0)
        self.start = np.asarray(starts, dtype=np.int64)
        self.half = np.asarray(halves, dtype=np.int32)

    def index(self, keys) -> np.ndarray:
        """Kernel index for each key."""
        return np.searchsorted(self.keys, np.asarray(keys, dtype=np.int64)).astype(np.int32)
