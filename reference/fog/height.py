"""Height fog: density falling exponentially with altitude, integrated in closed form per ray.

Beyond the thesis. The extinction coefficient at altitude ``h`` above the ground is

    σt(h) = ρ · exp(−k · (h − h0))

with ``ρ = density_per_m`` (the density at the reference altitude ``h0``) and falloff
``k`` per metre — the same medium the synthetic references are rendered with (DESIGN:
``σt = density_per_m``, height-varying medium ``exp(−(h − h0)·falloff)``). A point at
distance ``s`` along the unit ray ``r̂`` of a pixel lies at altitude ``h(s) = hc + s·u``,
``hc`` the camera's altitude and ``u = r̂·up`` the ray's vertical component. The optical
depth to a surface at ray distance ``L`` is then, in closed form,

    ∫₀ᴸ σt(h(s)) ds = ρ · e^{−k(hc − h0)} · L · φ(k·u·L),   φ(a) = (1 − e^{−a}) / a,  φ(0) = 1,

so ``τ = exp(−ρ·g)`` with the *effective length* ``g`` computed here. ``k = 0`` gives
``g = L`` (homogeneous fog). For the sky (``L = ∞``) a ray that climbs (``k·u > 0``)
meets only a finite amount of fog, ``g = e^{−k(hc−h0)}/(k·u)``: the sky above the fog
bank stays visible while the view along the ground is lost in it — the 3-D structure a
2-D overlay cannot give.

Camera orientation: the camera looks along +z with x right and y down (DESIGN); it is
tilted up by ``pitch_deg`` and rolled by ``roll_deg`` about its optical axis, so the
world's up direction in camera coordinates is
``up = (sin(roll)·cos(pitch), −cos(roll)·cos(pitch), sin(pitch))``. Instead of the pitch one
may give the image row of the (level) horizon, ``horizon_row``: a horizontal ray has
``u = 0``, so ``tan(pitch) = (horizon_row − cy)/f`` (rows below the centre mean the camera
looks up).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from ..errors import StereofxError

__all__ = ["HeightFog", "effective_length"]


@dataclass(frozen=True)
class HeightFog:
    """Exponential height fog parameters (see the module docstring for the model).

    Parameters
    ----------
    falloff_per_m : float
        ``k ≥ 0``: the density divides by ``e`` every ``1/k`` metres of altitude. 0 gives
        homogeneous fog.
    camera_height_m : float
        Altitude of the camera above the ground (``h = 0``), metres.
    h0_m : float
        Reference altitude at which the density equals ``density_per_m`` (default: the
        ground).
    pitch_deg : float
        Upward tilt of the camera's optical axis from the horizontal, degrees.
    roll_deg : float
        Roll about the optical axis, degrees (positive tilts "up" towards the image's
        right edge).
    horizon_row : float or None
        Image row of the level horizon; overrides ``pitch_deg`` when given.

    With a relative (uncalibrated) depth, heights are in the same relative units as the
    distances (see :func:`reference.fog.fog`).
    """

    falloff_per_m: float = 0.5
    camera_height_m: float = 1.6
    h0_m: float = 0.0
    pitch_deg: float = 0.0
    roll_deg: float = 0.0
    horizon_row: float | None = None

    def __post_init__(self):
        for name in ("falloff_per_m", "camera_height_m", "h0_m", "pitch_deg", "roll_deg"):
            v = getattr(self, name)
            try:
                v = float(v)
            except (TypeError, ValueError):
                raise StereofxError(f"height fog {name} must be a number, got {v!r}") from None
            if not np.isfinite(v):
                raise StereofxError(f"height fog {name} must be finite, got {v!r}")
            object.__setattr__(self, name, v)
        if self.falloff_per_m < 0:
            raise StereofxError(f"height fog falloff_per_m must be ≥ 0, got {self.falloff_per_m!r}")
        if not -90 < self.pitch_deg < 90:
            raise StereofxError(f"height fog pitch_deg must be in (−90, 90), got {self.pitch_deg!r}")
        if self.horizon_row is not None:
            v = float(self.horizon_row)
            if not np.isfinite(v):
                raise StereofxError(f"height fog horizon_row must be finite, got {self.horizon_row!r}")
            object.__setattr__(self, "horizon_row", v)

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict) -> "HeightFog":
        names = set(cls.__dataclass_fields__)
        unknown = set(data) - names
        if unknown:
            raise StereofxError(f"height fog has no option(s) {sorted(unknown)}; valid: {sorted(names)}")
        return cls(**data)

    @classmethod
    def from_reference_params(cls, params: dict, *, pitch_deg: float = 0.0, roll_deg: float = 0.0) -> "HeightFog":
        """From a synthetic fog reference's parameters (``scene.meta["references"][i]["params"]``).

        Maps ``height_falloff_per_m`` → ``falloff_per_m``, ``fog_base_height_m`` → ``h0_m``
        and ``camera_height_m``; the camera's orientation is not in those parameters.
        """
        try:
            return cls(falloff_per_m=float(params.get("height_falloff_per_m", 0.0)),
                       camera_height_m=float(params["camera_height_m"]),
                       h0_m=float(params.get("fog_base_height_m", 0.0)), pitch_deg=pitch_deg, roll_deg=roll_deg)
        except KeyError:
            raise StereofxError("reference parameters lack camera_height_m") from None

    @classmethod
    def from_ground(cls, depth, camera, *, falloff_per_m: float = 0.5, h0_m: float = 0.0, region=None,
                    scale: float = 1.0) -> "HeightFog":
        """Height fog whose ground is the plane fitted to the depth in ``region``.

        Fits a plane to the 3-D points ``z·(x', y', 1)`` of ``region`` (default: the bottom
        15 % of the rows, where the ground usually is) by least squares (SVD), twice
        refitted without the points whose residual exceeds 2.5× the median; the plane's
        normal gives pitch and roll, its distance from the camera centre the camera
        height. Raises when the region holds fewer than 50 finite depths or the plane is
        vertical (no ground in view).

        Parameters
        ----------
        depth : (M, N) z-depth (metres, ``inf`` sky); relative depth works in relative units.
        camera : StereoCamera
        falloff_per_m, h0_m : see the class.
        region : (M, N) bool array, optional
        scale : float
            Divide the fitted height by this (the renderer's relative unit), default 1.
        """
        z = np.asarray(depth, dtype=np.float64)
        h, w = z.shape
        if region is None:
            region = np.zeros((h, w), bool)
            region[int(round(0.85 * h)):] = True
        region = np.asarray(region, bool) & np.isfinite(z) & (z > 0)
        if region.sum() < 50:
            raise StereofxError(f"ground fit needs at least 50 finite depths in the region, got {int(region.sum())}")
        ys, xs = np.nonzero(region)
        zz = z[ys, xs]
        pts = np.stack([(xs - camera.cx) / camera.focal_px * zz, (ys - camera.cy) / camera.focal_px * zz, zz], 1)
        keep = np.ones(len(pts), bool)
        for _ in range(3):
            c = pts[keep].mean(axis=0)
            n = np.linalg.svd(pts[keep] - c, full_matrices=False)[2][-1]
            res = np.abs((pts - c) @ n)
            keep = res <= 2.5 * max(np.median(res[keep]), 1e-12)
        if n[1] > 0:
            n = -n  # up points against the image's y (down) axis
        if n[1] > -0.2:
            raise StereofxError("the fitted ground plane is nearly vertical; give a region that shows the ground")
        height = float(-(c @ n))  # camera centre above the plane along the normal
        if height <= 0:
            raise StereofxError("the fitted ground plane is above the camera; give a region that shows the ground")
        pitch = float(np.degrees(np.arcsin(np.clip(n[2], -1, 1))))
        cp = np.sqrt(max(1 - n[2] ** 2, 1e-12))
        roll = float(np.degrees(np.arctan2(n[0] / cp, -n[1] / cp)))
        return cls(falloff_per_m=falloff_per_m, camera_height_m=height / scale, h0_m=h0_m, pitch_deg=pitch,
                   roll_deg=roll)

    def up_vector(self, camera) -> np.ndarray:
        """World up in camera coordinates for ``camera`` (uses ``horizon_row`` if set)."""
        pitch = np.radians(self.pitch_deg)
        if self.horizon_row is not None:
            pitch = np.arctan((self.horizon_row - camera.cy) / camera.focal_px)
        roll = np.radians(self.roll_deg)
        return np.array([np.sin(roll) * np.cos(pitch), -np.cos(roll) * np.cos(pitch), np.sin(pitch)])


def _phi(a: np.ndarray) -> np.ndarray:
    """``(1 − e^{−a}) / a`` with ``φ(0) = 1``, stable near 0 (float64)."""
    out = np.ones_like(a)
    nz = a != 0
    with np.errstate(over="ignore", invalid="ignore"):
        out[nz] = -np.expm1(-a[nz]) / a[nz]
    return out


def effective_length(length, camera, height_fog: HeightFog, *, scale: float = 1.0) -> np.ndarray:
    """Per-pixel effective path length ``g`` (metres, or relative units) so that ``τ = exp(−ρ·g)``.

    Parameters
    ----------
    length : (M, N) array
        Path length ``L`` from the camera to the surface along each pixel's ray (``inf``
        for the sky), in the same units as the heights divided by ``scale``.
    camera : StereoCamera
        Gives each pixel's ray direction.
    height_fog : HeightFog
    scale : float
        Length of one unit of ``length`` in the heights' units (1 for metric depth).

    Returns
    -------
    (M, N) float32, in units of ``length``; ``inf`` where the ray never leaves the fog.
    """
    L = np.asarray(length, dtype=np.float64) * scale
    k = height_fog.falloff_per_m
    hc = height_fog.camera_height_m
    base = np.exp(-k * (hc - height_fog.h0_m))
    if k == 0:
        return (L * base / scale).astype(np.float32)
    rays = camera.rays(L.shape).astype(np.float64)
    u = rays @ height_fog.up_vector(camera)
    ku = k * u
    finite = np.isfinite(L)
    g = np.empty_like(L)
    Lf = np.where(finite, L, 0.0)
    g[:] = Lf * _phi(ku * Lf)
    # Sky / infinite distance: finite only when the ray climbs out of the fog.
    with np.errstate(divide="ignore"):
        g_inf = np.where(ku > 0, 1.0 / np.where(ku > 0, ku, 1.0), np.inf)
    g = np.where(finite, g, g_inf)
    with np.errstate(over="ignore", invalid="ignore"):
        out = g * base / scale
    # Downward rays deep into dense fog exceed float32: they are opaque, so store inf explicitly.
    out = np.where(out > np.finfo(np.float32).max, np.inf, out)
    return out.astype(np.float32)
