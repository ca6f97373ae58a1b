"""The camera a photo's EXIF names: focal length, sensor width, subject distance (issue 17).

A hand-held pair has no calibration, but the camera wrote down its lens. Read with Pillow:

- ``FocalLength`` (the actual focal length, mm) and ``FocalLengthIn35mmFilm`` (the
  full-frame equivalent): their ratio is the crop factor, so the sensor diagonal is
  ``43.27 mm / crop`` and its width follows from the image's aspect ratio (the 35 mm
  equivalent is defined on the diagonal, CIPA DC-008);
- without the 35 mm equivalent, ``FocalPlaneXResolution`` (pixels per unit on the sensor,
  written by most interchangeable-lens cameras) gives the width as
  ``PixelXDimension / FocalPlaneXResolution``;
- ``SubjectDistance`` (m; 0 means unknown) is the distance the camera focused at;
- ``Make``, ``Model``, ``FNumber`` for the record.

Nothing here guesses: a missing tag stays ``None``, and :func:`reference.camera.camera_without_calibration`
fills the gaps with the documented phone default.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

__all__ = ["ExifCamera", "read_exif", "FULL_FRAME_DIAGONAL_MM"]

#: Diagonal of a 36 × 24 mm frame: the 35 mm equivalent focal length is scaled by it.
FULL_FRAME_DIAGONAL_MM = math.hypot(36.0, 24.0)

_EXIF_IFD = 0x8769
_TAGS = {"make": 0x010F, "model": 0x0110}
_EXIF_TAGS = {"focal_length_mm": 0x920A, "focal_length_35mm": 0xA405, "subject_distance_m": 0x9206,
              "f_number": 0x829D, "focal_plane_x_resolution": 0xA20E, "focal_plane_unit": 0xA210,
              "pixel_x_dimension": 0xA002, "pixel_y_dimension": 0xA003}
#: FocalPlaneResolutionUnit → millimetres per unit (2 inch, 3 cm, 4 mm, 5 µm; 1 "none" read as
#: inch, as exiftool does).
_UNIT_MM = {1: 25.4, 2: 25.4, 3: 10.0, 4: 1.0, 5: 0.001}


@dataclass(frozen=True)
class ExifCamera:
    """Lens and sensor facts from one photo's EXIF (``None`` where the tag is missing or unusable)."""

    make: str | None = None
    model: str | None = None
    focal_length_mm: float | None = None
    focal_length_35mm: float | None = None
    subject_distance_m: float | None = None
    f_number: float | None = None
    sensor_width_mm: float | None = None
    width_px: int | None = None
    height_px: int | None = None

    @property
    def has_lens(self) -> bool:
        """Whether the field of view is known (a focal length with a sensor size, or a 35 mm equivalent)."""
        return self.focal_length_35mm is not None or (self.focal_length_mm is not None
                                                      and self.sensor_width_mm is not None)

    def describe(self) -> str:
        parts = [" ".join(p for p in (self.make, self.model) if p)] if (self.make or self.model) else []
        if self.focal_length_mm:
            parts.append(f"f = {self.focal_length_mm:g} mm")
        if self.focal_length_35mm:
            parts.append(f"{self.focal_length_35mm:g} mm equivalent")
        if self.sensor_width_mm:
            parts.append(f"sensor {self.sensor_width_mm:.2f} mm wide")
        if self.subject_distance_m:
            parts.append(f"focused at {self.subject_distance_m:g} m")
        return ", ".join(parts) or "no lens data"


def _number(v) -> float | None:
    try:
        x = float(v)
    except (TypeError, ValueError, ZeroDivisionError):
        return None
    return x if math.isfinite(x) else None


def _text(v) -> str | None:
    if v is None:
        return None
    if isinstance(v, bytes):
        v = v.decode("latin-1", "replace")
    s = str(v).strip("\x00 ").strip()
    return s or None


def read_exif(path) -> ExifCamera | None:
    """The EXIF camera facts of an image file, or ``None`` when it has no EXIF (or is not a raster Pillow reads).

    The sensor width is derived as the module docstring says; a 35 mm equivalent of 0 or
    a subject distance of 0 / 0xFFFFFFFF (unknown / infinity by the standard) read as missing.
    """
    from PIL import Image, UnidentifiedImageError

    p = Path(path)
    try:
        with Image.open(p) as im:
            exif = im.getexif()
            size = im.size
    except (OSError, UnidentifiedImageError, ValueError):
        return None
    if not exif:
        return None
    base = {k: _text(exif.get(t)) for k, t in _TAGS.items()}
    sub = exif.get_ifd(_EXIF_IFD) or {}
    raw = {k: sub.get(t, exif.get(t)) for k, t in _EXIF_TAGS.items()}
    f = _number(raw["focal_length_mm"])
    f = f if f and f > 0 else None
    f35 = _number(raw["focal_length_35mm"])
    f35 = f35 if f35 and f35 > 0 else None
    dist = _number(raw["subject_distance_m"])
    dist = dist if dist and 0 < dist < 4.0e9 else None  # 0: unknown; 0xFFFFFFFF: infinity
    fn = _number(raw["f_number"])
    fn = fn if fn and fn > 0 else None
    wpx = int(_number(raw["pixel_x_dimension"]) or 0) or size[0]
    hpx = int(_number(raw["pixel_y_dimension"]) or 0) or size[1]
    sensor = None
    if f and f35:
        diag = FULL_FRAME_DIAGONAL_MM * f / f35
        sensor = diag * wpx / math.hypot(wpx, hpx)
    else:
        res = _number(raw["focal_plane_x_resolution"])
        unit = _UNIT_MM.get(int(_number(raw["focal_plane_unit"]) or 2))
        if res and res > 0 and unit:
            sensor = wpx / res * unit
    if sensor is not None and not (0.5 < sensor < 100.0):  # nothing outside a tiny module … medium format
        sensor = None
    info = ExifCamera(make=base["make"], model=base["model"], focal_length_mm=f, focal_length_35mm=f35,
                      subject_distance_m=dist, f_number=fn, sensor_width_mm=sensor, width_px=wpx, height_px=hpx)
    if info == ExifCamera(width_px=wpx, height_px=hpx):
        return None
    return info
