"""Bundled example data: the Middlebury 2014 Motorcycle pair shipped with scikit-image.

scikit-image ships it at quarter resolution (741×500) with ground-truth disparity and
the calibration in its docstring (Scharstein et al., GCPR 2014). :func:`motorcycle`
returns it as a :class:`~reference.io.Scene`; :func:`write_motorcycle` writes it as a
Middlebury-style scene folder so folder-based tools can be tried on real data.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .camera import StereoCamera
from .io import Scene, write_scene

__all__ = ["motorcycle", "motorcycle_camera", "write_motorcycle"]


def motorcycle_camera() -> StereoCamera:
    """Calibration of the quarter-resolution Motorcycle pair (from scikit-image's docstring)."""
    return StereoCamera(focal_px=994.978, baseline_m=0.193001, cx=311.193, cy=254.877, width=741, height=500,
                        doffs=31.086)


def motorcycle() -> Scene:
    """The Motorcycle pair: linear float32 images, ground-truth disparity (NaN = unknown)."""
    import skimage.data

    from .io import _decode_integer

    left, right, disp = skimage.data.stereo_motorcycle()
    d = np.array(disp, dtype=np.float32)
    d[~np.isfinite(d)] = np.nan
    cam = motorcycle_camera()
    calib = {"ndisp": 64, "baseline": cam.baseline_m * 1000.0}
    return Scene(path=None, name="motorcycle", left=_decode_integer(left, True), right=_decode_integer(right, True),
                 camera=cam, calib=calib, disparity=d)


def write_motorcycle(folder) -> Path:
    """Write the Motorcycle pair as a Middlebury scene folder (im0, im1, calib.txt, disp0GT.pfm)."""
    import skimage.data

    left, right, _ = skimage.data.stereo_motorcycle()
    s = motorcycle()
    return write_scene(folder, left=left, right=right, camera=s.camera, ndisp=64, disparity=s.disparity)
