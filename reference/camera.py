"""Rectified stereo camera geometry and the only disparity ↔ depth conversions.

Conventions (DESIGN.md): disparity in pixels, left image is the base,
``x_right = x_left − d``; depth ``z`` along the optical axis in metres, ``+inf`` at
infinity, NaN invalid. Middlebury's ``doffs`` (the difference of the principal points,
``cx1 − cx0``) enters as in its 2014 data set: ``z = f·b / (d + doffs)`` (thesis (3.11)
with Δ = doffs).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from .errors import StereofxError

__all__ = ["StereoCamera", "disparity_to_depth", "depth_to_disparity", "camera_without_calibration",
           "PHONE_EQUIVALENT_FOCAL_MM", "PHONE_SENSOR_WIDTH_MM", "DEFAULT_FOCUS_DISTANCE_M"]

#: The documented camera of a photo without calibration or EXIF (issue 17): a phone's main
#: camera, 26 mm full-frame equivalent (diagonal field of view 79°) on a sensor 7.0 mm wide
#: (the 1/1.8″–1/1.7″ class of most phones' main modules; actual focal length ≈ 5.2 mm).
PHONE_EQUIVALENT_FOCAL_MM = 26.0
PHONE_SENSOR_WIDTH_MM = 7.0
#: Distance of the focused subject in a hand-held photo when neither the user
#: (``--focus-distance-m``) nor the EXIF (``SubjectDistance``) says: 2 m, a person or an
#: object photographed whole. Relative depth is scaled so that the focused point sits there.
DEFAULT_FOCUS_DISTANCE_M = 2.0


@dataclass(frozen=True)
class StereoCamera:
    """A rectified, parallel stereo pair.

    Parameters
    ----------
    focal_px : float
        Focal length in pixels (both cameras, rectified).
    baseline_m : float
        Distance between the optical centres in metres. For an uncalibrated pair use 1
        and read depths as relative (in units of the baseline).
    cx, cy : float
        Principal point of the left (base) camera, pixels.
    doffs : float
        ``cx_right − cx_left`` in pixels (Middlebury's ``doffs``); 0 for identical cameras.
    width, height : int
        Image size in pixels.
    sensor_width_mm : float or None
        Physical sensor width, when known (bokeh uses it for the circle of confusion).
    """

    focal_px: float
    baseline_m: float
    cx: float
    cy: float
    width: int
    height: int
    doffs: float = 0.0
    sensor_width_mm: float | None = None

    def __post_init__(self):
        for name in ("focal_px", "baseline_m"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v > 0):
                raise StereofxError(f"{name} must be a positive finite number, got {v!r}")
        if int(self.width) < 1 or int(self.height) < 1:
            raise StereofxError(f"camera size must be positive, got {self.width}×{self.height}")

    # -- construction -------------------------------------------------------------
    @classmethod
    def from_physical(cls, *, width: int, height: int, focal_length_mm: float, sensor_width_mm: float,
                      baseline_m: float, doffs: float = 0.0) -> "StereoCamera":
        """Camera from lens and sensor: ``focal_px = focal_length_mm / sensor_width_mm · width``."""
        if not (focal_length_mm > 0 and sensor_width_mm > 0):
            raise StereofxError("focal_length_mm and sensor_width_mm must be > 0")
        f = focal_length_mm / sensor_width_mm * width
        return cls(focal_px=f, baseline_m=baseline_m, cx=(width - 1) / 2, cy=(height - 1) / 2,
                   width=int(width), height=int(height), doffs=doffs, sensor_width_mm=sensor_width_mm)

    @classmethod
    def relative(cls, width: int, height: int, *, focal_px: float | None = None,
                 sensor_width_mm: float | None = None) -> "StereoCamera":
        """A camera for an uncalibrated pair: baseline 1 (relative depth), focal ≈ image width
        unless given (see :func:`camera_without_calibration` for one from EXIF)."""
        f = float(focal_px) if focal_px else float(max(width, height))
        return cls(focal_px=f, baseline_m=1.0, cx=(width - 1) / 2, cy=(height - 1) / 2,
                   width=int(width), height=int(height), sensor_width_mm=sensor_width_mm)

    def scaled(self, factor: float) -> "StereoCamera":
        """The same camera for an image resized by ``factor`` (disparities scale too)."""
        return replace(self, focal_px=self.focal_px * factor, cx=(self.cx + 0.5) * factor - 0.5,
                       cy=(self.cy + 0.5) * factor - 0.5, doffs=self.doffs * factor,
                       width=max(1, round(self.width * factor)), height=max(1, round(self.height * factor)))

    @property
    def focal_length_mm(self) -> float | None:
        if self.sensor_width_mm is None:
            return None
        return self.focal_px * self.sensor_width_mm / self.width

    # -- conversions --------------------------------------------------------------
    def depth(self, disparity) -> np.ndarray:
        """Disparity (px) → z-depth (m); see :func:`disparity_to_depth`."""
        return disparity_to_depth(disparity, focal_px=self.focal_px, baseline_m=self.baseline_m, doffs=self.doffs)

    def disparity(self, depth) -> np.ndarray:
        """z-depth (m) → disparity (px); see :func:`depth_to_disparity`."""
        return depth_to_disparity(depth, focal_px=self.focal_px, baseline_m=self.baseline_m, doffs=self.doffs)

    def ray_factor(self, shape=None) -> np.ndarray:
        """Per-pixel ``‖ray‖ / z`` = ``sqrt(1 + ((x−cx)/f)² + ((y−cy)/f)²)``, shape ``(M, N)``.

        Multiply a z-depth by it to get the distance along each pixel's ray.
        """
        h, w = (self.height, self.width) if shape is None else shape[:2]
        y, x = np.mgrid[0:h, 0:w].astype(np.float64)
        u = (x - self.cx) / self.focal_px
        v = (y - self.cy) / self.focal_px
        return np.sqrt(1.0 + u * u + v * v).astype(np.float32)

    def ray_distance(self, depth) -> np.ndarray:
        """z-depth (m) → distance along each pixel's ray (m); ``inf`` stays ``inf``."""
        z = np.asarray(depth, dtype=np.float32)
        return (z * self.ray_factor(z.shape)).astype(np.float32)

    def rays(self, shape=None) -> np.ndarray:
        """Unit viewing directions ``(M, N, 3)`` in camera coordinates (x right, y down, z forward)."""
        h, w = (self.height, self.width) if shape is None else shape[:2]
        y, x = np.mgrid[0:h, 0:w].astype(np.float64)
        d = np.stack([(x - self.cx) / self.focal_px, (y - self.cy) / self.focal_px, np.ones_like(x)], axis=-1)
        return (d / np.linalg.norm(d, axis=-1, keepdims=True)).astype(np.float32)


def disparity_to_depth(disparity, *, focal_px: float, baseline_m: float, doffs: float = 0.0) -> np.ndarray:
    """Thesis (3.11): ``z = f·b / (d + doffs)``.

    ``d + doffs = 0`` gives ``+inf`` (infinity); ``d + doffs < 0`` (behind the camera) and
    NaN give NaN. No epsilon is added: infinity is represented, not approximated.

    >>> disparity_to_depth(np.array([10.0, 0.0, np.nan]), focal_px=100, baseline_m=0.1)
    array([ 1., inf, nan], dtype=float32)
    """
    d = np.asarray(disparity, dtype=np.float64) + doffs
    # in place, one float64 temporary (a 12-MP map: 0.8 → 0.13 s); NaN stays NaN, d < 0 gives NaN
    z = np.full(d.shape, np.nan)
    np.divide(focal_px * baseline_m, d, out=z, where=d > 0)
    z[d == 0] = np.inf
    return z.astype(np.float32)


def depth_to_disparity(depth, *, focal_px: float, baseline_m: float, doffs: float = 0.0) -> np.ndarray:
    """Inverse of :func:`disparity_to_depth`: ``d = f·b / z − doffs``; ``z = inf`` → ``−doffs``.

    Non-positive and NaN depths give NaN.
    """
    z = np.asarray(depth, dtype=np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        d = np.where(z > 0, focal_px * baseline_m / np.where(z > 0, z, 1.0) - doffs, np.nan)
    return d.astype(np.float32)


def camera_without_calibration(width: int, height: int, *, exif=None) -> tuple[StereoCamera, str]:
    """The relative-depth camera of a pair without calibration, from its EXIF where it has one.

    Field of view: the 35 mm equivalent focal length ``f35`` gives
    ``focal_px = f35 / 43.27 mm · √(W² + H²)`` (the equivalent is defined on the diagonal);
    else an actual focal length with a sensor width gives ``focal_px = f / w_sensor · W``;
    else the phone default (:data:`PHONE_EQUIVALENT_FOCAL_MM`). Sensor width: EXIF's (see
    :mod:`reference.exif`), else :data:`PHONE_SENSOR_WIDTH_MM` — it sets how much a given
    f-number blurs (a phone's small sensor blurs about 5× less than full frame at the same
    field of view and f-number). The baseline is 1: depth is relative.

    Returns the camera and one line saying where its numbers came from.
    """
    from .exif import FULL_FRAME_DIAGONAL_MM

    w, h = int(width), int(height)
    diag = float(np.hypot(w, h))
    sensor = getattr(exif, "sensor_width_mm", None) if exif is not None else None
    f35 = getattr(exif, "focal_length_35mm", None) if exif is not None else None
    f = getattr(exif, "focal_length_mm", None) if exif is not None else None
    if f35:
        focal_px, src = f35 / FULL_FRAME_DIAGONAL_MM * diag, f"EXIF {exif.describe()}"
    elif f and sensor:
        focal_px, src = f / sensor * w, f"EXIF {exif.describe()}"
    else:
        focal_px = PHONE_EQUIVALENT_FOCAL_MM / FULL_FRAME_DIAGONAL_MM * diag
        src = (f"no EXIF lens data: the default phone camera ({PHONE_EQUIVALENT_FOCAL_MM:g} mm equivalent, "
               f"{PHONE_SENSOR_WIDTH_MM:g} mm sensor)")
    if sensor is None:
        sensor = PHONE_SENSOR_WIDTH_MM
        if f35 or f:
            src += f", sensor width not in the EXIF: {PHONE_SENSOR_WIDTH_MM:g} mm assumed"
    return StereoCamera.relative(w, h, focal_px=focal_px, sensor_width_mm=float(sensor)), src
