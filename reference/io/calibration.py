"""Middlebury 2014 ``calib.txt``: read, check, write, and convert to and from a StereoCamera."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..camera import StereoCamera
from ..errors import StereofxError
from .files import _existing, atomic_path


def read_calib(path) -> dict:
    """Read a Middlebury 2014 ``calib.txt`` into a dict.

    ``cam0``/``cam1`` become 3×3 float arrays; numeric keys become ``float`` (``width``,
    ``height``, ``ndisp``, ``isint`` become ``int``). Unknown keys are kept.
    """
    p = _existing(path)
    try:
        text = p.read_text()
    except UnicodeDecodeError:
        raise StereofxError(f"{p.name}: not a text calib file") from None
    out: dict = {}
    for lineno, line in enumerate(text.splitlines(), 1):
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        if "=" not in line:
            raise StereofxError(f"{p.name} line {lineno}: expected key=value, got {line!r}")
        key, value = (s.strip() for s in line.split("=", 1))
        try:
            if value.startswith("["):
                rows = [r.split() for r in value.strip("[]").split(";")]
                out[key] = np.array(rows, dtype=np.float64)
                if out[key].shape != (3, 3):
                    raise ValueError
            elif key in ("width", "height", "ndisp", "isint"):
                out[key] = int(float(value))
            else:
                out[key] = float(value)
        except ValueError:
            raise StereofxError(f"{p.name} line {lineno}: cannot read {key}={value!r}") from None
    for key in ("cam0", "baseline"):
        if key not in out:
            raise StereofxError(f"{p.name}: missing {key}= (Middlebury 2014 calib.txt format)")
    _check_calib(out, p.name)
    return out


def _check_calib(c: dict, name: str) -> None:
    """Refuse values no camera has, so they fail here and not as a huge search or a NaN depth."""
    for key, v in c.items():
        if isinstance(v, np.ndarray) and not np.isfinite(v).all():
            raise StereofxError(f"{name}: {key} has non-finite entries")
        if isinstance(v, float) and not np.isfinite(v) and key not in ("vmin", "vmax"):
            raise StereofxError(f"{name}: {key}={v} must be a finite number")
    for cam in ("cam0", "cam1"):
        if cam in c and not (c[cam][0, 0] > 0 and c[cam][1, 1] > 0):
            raise StereofxError(f"{name}: {cam} focal lengths must be > 0 px, got {c[cam][0, 0]:g}, {c[cam][1, 1]:g}")
    if not c["baseline"] > 0:
        raise StereofxError(f"{name}: baseline={c['baseline']:g} must be > 0 (millimetres)")
    for key in ("width", "height"):
        if key in c and not 1 <= c[key] <= 1_000_000:
            raise StereofxError(f"{name}: {key}={c[key]} must be between 1 and 1000000 pixels")
    if "ndisp" in c:
        top = c.get("width", 1_000_000)
        if not 0 <= c["ndisp"] <= top:
            where = f"the width ({top})" if "width" in c else str(top)
            raise StereofxError(f"{name}: ndisp={c['ndisp']} must be a disparity count between 0 and {where}")


def camera_from_calib(calib: dict, *, width: int | None = None, height: int | None = None) -> StereoCamera:
    """A :class:`StereoCamera` from a Middlebury calib dict (baseline in mm → m)."""
    cam0 = calib["cam0"]
    cam1 = calib.get("cam1", cam0)
    w = int(calib.get("width", width or round(2 * cam0[0, 2] + 1)))
    h = int(calib.get("height", height or round(2 * cam0[1, 2] + 1)))
    doffs = float(calib.get("doffs", cam1[0, 2] - cam0[0, 2]))
    sensor = calib.get("sensor_width_mm")
    return StereoCamera(focal_px=float(cam0[0, 0]), baseline_m=float(calib["baseline"]) / 1000.0,
                        cx=float(cam0[0, 2]), cy=float(cam0[1, 2]), width=w, height=h, doffs=doffs,
                        sensor_width_mm=None if sensor is None else float(sensor))


def calib_from_camera(camera: StereoCamera, *, ndisp: int, vmin: float = 0.0, vmax: float | None = None) -> dict:
    """The Middlebury calib dict for ``camera``."""
    f = camera.focal_px
    cam0 = np.array([[f, 0, camera.cx], [0, f, camera.cy], [0, 0, 1]], dtype=np.float64)
    cam1 = cam0.copy()
    cam1[0, 2] += camera.doffs
    out = {"cam0": cam0, "cam1": cam1, "doffs": camera.doffs, "baseline": camera.baseline_m * 1000.0,
           "width": camera.width, "height": camera.height, "ndisp": int(ndisp), "isint": 0,
           "vmin": float(vmin), "vmax": float(ndisp if vmax is None else vmax)}
    if camera.sensor_width_mm is not None:
        out["sensor_width_mm"] = float(camera.sensor_width_mm)
    return out


def write_calib(path, calib: dict) -> Path:
    """Write a calib dict in Middlebury 2014 format."""
    lines = []
    for key, value in calib.items():
        if isinstance(value, np.ndarray):
            rows = "; ".join(" ".join(f"{x:.10g}" for x in r) for r in value)
            lines.append(f"{key}=[{rows}]")
        elif isinstance(value, (int, np.integer)):
            lines.append(f"{key}={int(value)}")
        else:
            lines.append(f"{key}={float(value):.10g}")
    p = Path(path)
    with atomic_path(p) as tmp:
        tmp.write_text("\n".join(lines) + "\n")
    return p
