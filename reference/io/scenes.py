"""The scene folder of DESIGN.md (real Middlebury scenes as distributed load unchanged)."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..camera import StereoCamera
from ..errors import StereofxError
from .calibration import calib_from_camera, camera_from_calib, read_calib, write_calib
from .files import read_json, write_json
from .images import (read_disparity, read_exr, read_image, read_mask, read_pfm, write_disparity, write_exr,
                     write_image, write_mask, write_pfm)


@dataclass
class Scene:
    """A scene folder (DESIGN.md): a stereo pair with calibration and whatever ground truth exists.

    Images are linear float32 RGB; disparities float32 with NaN for unknown; masks as
    stored (uint8/uint16). Optional entries are ``None`` when the folder lacks them.
    ``references`` maps a reference name (``"fog_0"``) to its EXR path (loaded on demand).
    """

    path: Path | None
    name: str
    left: np.ndarray
    right: np.ndarray
    camera: StereoCamera
    calib: dict
    disparity: np.ndarray | None = None
    mask_nocc: np.ndarray | None = None
    disparity_right: np.ndarray | None = None
    depth: np.ndarray | None = None
    hdr_left: np.ndarray | None = None
    hdr_right: np.ndarray | None = None
    alpha: np.ndarray | None = None
    scribbles: np.ndarray | None = None
    lights: list | None = None
    meta: dict = field(default_factory=dict)
    references: dict = field(default_factory=dict)

    def max_disparity(self) -> int:
        """A search range: calib ``ndisp`` if given, else from the ground truth, else width/4."""
        if int(self.calib.get("ndisp", 0)) > 0:
            return int(self.calib["ndisp"])
        if self.disparity is not None and np.isfinite(self.disparity).any():
            return int(np.ceil(np.nanmax(self.disparity))) + 1
        return max(16, self.left.shape[1] // 4)


def _first(folder: Path, *names):
    for n in names:
        if (folder / n).exists():
            return folder / n
    return None


def read_scene(folder, *, load_extras: bool = True) -> Scene:
    """Read a scene folder: Middlebury 2014 / v3 as distributed, or one written by ``synth``.

    Needs ``im0``/``im1`` (PNG, or PPM/JPEG) and ``calib.txt``; ground truth is taken from
    ``disp0GT.pfm`` (Middlebury v3) or ``disp0.pfm`` (Middlebury 2014).
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise StereofxError(f"scene folder not found: {folder}")
    im0 = _first(folder, "im0.png", "im0.ppm", "im0.jpg")
    im1 = _first(folder, "im1.png", "im1.ppm", "im1.jpg")
    calib_path = folder / "calib.txt"
    if im0 is None or im1 is None:
        raise StereofxError(f"{folder}: a scene folder needs im0.png and im1.png")
    if not calib_path.exists():
        raise StereofxError(f"{folder}: a scene folder needs calib.txt")
    left, right = read_image(im0), read_image(im1)
    if left.shape != right.shape:
        raise StereofxError(f"{folder.name}: im1 is {right.shape[1]}×{right.shape[0]} but im0 is {left.shape[1]}×{left.shape[0]}")
    calib = read_calib(calib_path)
    camera = camera_from_calib(calib, width=left.shape[1], height=left.shape[0])
    scene = Scene(path=folder, name=folder.name, left=left, right=right, camera=camera, calib=calib)
    gt = _first(folder, "disp0GT.pfm", "disp0.pfm")
    if gt is not None:
        scene.disparity = read_disparity(gt)
    if (folder / "mask0nocc.png").exists():
        scene.mask_nocc = read_mask(folder / "mask0nocc.png")
    if not load_extras:
        return scene
    gt1 = _first(folder, "disp1GT.pfm", "disp1.pfm")
    if gt1 is not None:
        scene.disparity_right = read_disparity(gt1)
    if (folder / "depth0.pfm").exists():
        scene.depth = read_pfm(folder / "depth0.pfm")
    if (folder / "hdr0.exr").exists():
        scene.hdr_left = read_exr(folder / "hdr0.exr")
    if (folder / "hdr1.exr").exists():
        scene.hdr_right = read_exr(folder / "hdr1.exr")
    if (folder / "alpha0.png").exists():
        scene.alpha = read_mask(folder / "alpha0.png")
    if (folder / "scribbles0.png").exists():
        scene.scribbles = read_mask(folder / "scribbles0.png")
    if (folder / "lights.json").exists():
        scene.lights = read_json(folder / "lights.json")
    if (folder / "meta.json").exists():
        scene.meta = read_json(folder / "meta.json")
    gt_dir = folder / "gt"
    if gt_dir.is_dir():
        scene.references = {p.stem: p for p in sorted(gt_dir.glob("*.exr"))}
    return scene


def write_scene(folder, *, left, right, camera: StereoCamera, ndisp: int, disparity=None, mask_nocc=None,
                disparity_right=None, depth=None, hdr_left=None, hdr_right=None, alpha=None, scribbles=None,
                lights=None, meta=None, encoded_8bit: bool = False) -> Path:
    """Write a scene folder in the DESIGN.md format (each file atomically).

    ``left``/``right`` are linear float images (clipped and sRGB-encoded to 8-bit PNG) or
    uint8 arrays stored as they are. ``alpha`` is written as 16-bit, masks as 8-bit.
    """
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    write_image(folder / "im0.png", left)
    write_image(folder / "im1.png", right)
    vmin = float(np.nanmin(disparity)) if disparity is not None and np.isfinite(disparity).any() else 0.0
    vmax = float(np.nanmax(disparity)) if disparity is not None and np.isfinite(disparity).any() else float(ndisp)
    write_calib(folder / "calib.txt", calib_from_camera(camera, ndisp=ndisp, vmin=vmin, vmax=vmax))
    if disparity is not None:
        write_disparity(folder / "disp0GT.pfm", disparity)
    if mask_nocc is not None:
        write_mask(folder / "mask0nocc.png", np.asarray(mask_nocc, dtype=np.uint8))
    if disparity_right is not None:
        write_disparity(folder / "disp1GT.pfm", disparity_right)
    if depth is not None:
        d = np.array(depth, dtype=np.float32)
        write_pfm(folder / "depth0.pfm", d)
    if hdr_left is not None:
        write_exr(folder / "hdr0.exr", hdr_left)
    if hdr_right is not None:
        write_exr(folder / "hdr1.exr", hdr_right)
    if alpha is not None:
        write_mask(folder / "alpha0.png", alpha, bit_depth=16)
    if scribbles is not None:
        write_mask(folder / "scribbles0.png", np.asarray(scribbles, dtype=np.uint8))
    if lights is not None:
        write_json(folder / "lights.json", lights)
    if meta is not None:
        write_json(folder / "meta.json", meta)
    return folder
