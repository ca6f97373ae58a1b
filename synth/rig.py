"""The stereo rig: two parallel pinhole cameras in physical units.

World frame (right-handed, metres): ``x`` east, ``y`` north, ``z`` up. A rig stands at
``position`` (the left camera's centre) and looks along ``forward`` (horizontal, from
``yaw_deg``: 0 looks along +y); image right is ``forward × up`` and the right camera sits
``baseline_m`` along it. Pixel ``(i, j)`` (column, row) has its centre at film coordinate
``(i + 0.5, j + 0.5)``, i.e. at ``cx = (width − 1)/2`` in index coordinates as
:class:`reference.camera.StereoCamera` has it, and looks along
``forward + (i − cx)/f·right − (j − cy)/f·up``.

Mitsuba's ``look_at`` builds a frame whose local +x is ``up × forward`` ("left"), and a
Mitsuba camera's +x points to the image's *left*: so the image's right is −x local, which
is ``forward × up``, the same as here (checked by the planes tests: a nearer plane has a
larger positive disparity with ``x_right = x_left − d``).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from reference.camera import StereoCamera
from reference.errors import StereofxError

__all__ = ["Rig"]


@dataclass(frozen=True)
class Rig:
    """Two identical parallel cameras.

    Parameters
    ----------
    width, height : int
        Image size in pixels.
    focal_length_mm, sensor_width_mm : float
        Lens focal length and sensor width; ``focal_px = focal_length_mm / sensor_width_mm · width``.
    baseline_m : float
        Distance between the two optical centres (m).
    position : (3,) float
        Left camera centre in world coordinates (m).
    yaw_deg : float
        Heading of the optical axis, degrees anticlockwise from +y about +z.
    """

    width: int = 320
    height: int = 240
    focal_length_mm: float = 50.0
    sensor_width_mm: float = 36.0
    baseline_m: float = 0.1
    position: tuple = (0.0, 0.0, 1.6)
    yaw_deg: float = 0.0

    def __post_init__(self):
        for name in ("focal_length_mm", "sensor_width_mm", "baseline_m"):
            v = float(getattr(self, name))
            if not (math.isfinite(v) and v > 0):
                raise StereofxError(f"rig {name} must be a positive number, got {v!r}")
        if int(self.width) < 2 or int(self.height) < 2:
            raise StereofxError(f"rig size must be at least 2×2, got {self.width}×{self.height}")

    # -- geometry -------------------------------------------------------------------
    @property
    def focal_px(self) -> float:
        return self.focal_length_mm / self.sensor_width_mm * self.width

    @property
    def pixel_pitch_um(self) -> float:
        return self.sensor_width_mm * 1000.0 / self.width

    @property
    def fov_x_deg(self) -> float:
        return math.degrees(2.0 * math.atan(self.sensor_width_mm / (2.0 * self.focal_length_mm)))

    @property
    def forward(self) -> np.ndarray:
        a = math.radians(self.yaw_deg)
        return np.array([-math.sin(a), math.cos(a), 0.0])

    @property
    def up(self) -> np.ndarray:
        return np.array([0.0, 0.0, 1.0])

    @property
    def right(self) -> np.ndarray:
        return np.cross(self.forward, self.up)

    def centre(self, view: int) -> np.ndarray:
        """Optical centre of the left (``view=0``) or right (``view=1``) camera."""
        if view not in (0, 1):
            raise StereofxError(f"view must be 0 (left) or 1 (right), got {view!r}")
        return np.asarray(self.position, dtype=np.float64) + view * self.baseline_m * self.right

    def camera(self) -> StereoCamera:
        """The :class:`~reference.camera.StereoCamera` (``doffs = 0``)."""
        return StereoCamera.from_physical(width=int(self.width), height=int(self.height),
                                          focal_length_mm=self.focal_length_mm,
                                          sensor_width_mm=self.sensor_width_mm, baseline_m=self.baseline_m)

    def pixel_directions(self, *, offsets=((0.5, 0.5),)) -> np.ndarray:
        """Unnormalised world directions of rays through film points, ``(len(offsets), M, N, 3)``.

        ``offsets`` are positions inside each pixel in ``[0, 1)²`` (``(0.5, 0.5)`` is the
        pixel centre).
        """
        w, h, f = int(self.width), int(self.height), self.focal_px
        offs = np.asarray(offsets, dtype=np.float64).reshape(-1, 2)
        jj, ii = np.mgrid[0:h, 0:w].astype(np.float64)
        out = np.empty((len(offs), h, w, 3), dtype=np.float64)
        for k, (ox, oy) in enumerate(offs):
            u = (ii + ox - w / 2.0) / f
            v = (jj + oy - h / 2.0) / f
            out[k] = self.forward + u[..., None] * self.right - v[..., None] * self.up
        return out

    def project(self, points, view: int = 0):
        """World points ``(..., 3)`` → pixel coordinates ``(..., 2)`` (index convention) and z-depth."""
        p = np.asarray(points, dtype=np.float64) - self.centre(view)
        z = p @ self.forward
        x = (p @ self.right) / z * self.focal_px + (self.width - 1) / 2.0
        y = -(p @ self.up) / z * self.focal_px + (self.height - 1) / 2.0
        return np.stack([x, y], axis=-1), z

    def to_dict(self) -> dict:
        d = asdict(self)
        d["position"] = [float(v) for v in self.position]
        return d

    def with_size(self, width: int, height: int) -> "Rig":
        d = self.to_dict()
        d.update(width=int(width), height=int(height))
        return Rig(**d)
