"""Standard stereo data-set layouts, as distributed, read into :class:`reference.io.Scene`.

Recognised (:data:`LAYOUTS`):

``middlebury-2014``
    A scene folder with ``im0``/``im1``, ``calib.txt`` and ``disp0.pfm`` (2014) or
    ``disp0GT.pfm`` (v3, with ``mask0nocc.png``); also what ``stereofx synth`` writes.
    Read by :func:`reference.io.read_scene`.
``middlebury-2001-2003``
    ``im2``/``im6`` (left/right, PPM or PNG) with ``disp2.pgm``/``disp2.png``: 8-bit ground
    truth stored as *disparity × scale factor*, 0 = unknown. Factors: 8 for the 2001 sets
    (PGM; Tsukuba's ``truedisp.row3.col3.pgm``: 16), and for the 2003 sets (PNG; Teddy,
    Cones) full-size 1800 px wide / image width (4 at the 450×375 quarter size).
``middlebury-2005-2006``
    ``view1``/``view5`` with ``disp1.png`` (and ``dmin.txt``): the same 8-bit encoding, factor
    1 / 2 / 3 for the full / half / third-size versions (told apart by the width).
``kitti-2012``, ``kitti-2015``
    A ``training`` (or ``testing``) folder: ``colored_0``/``colored_1`` (2012) or
    ``image_2``/``image_3`` (2015) with ``NNNNNN_10.png`` pairs, 16-bit ground truth
    ``disp_occ``/``disp_noc`` (2012) or ``disp_occ_0``/``disp_noc_0`` (2015) as value/256,
    0 = unknown, and the rectified projection matrices in ``calib/NNNNNN.txt`` (2012: ``P2``
    and ``P3``… as ``P0``–``P3``) or ``calib_cam_to_cam/NNNNNN.txt`` (2015: ``P_rect_02``,
    ``P_rect_03``). Every frame is one scene; ``disp_noc`` gives the non-occluded mask.

A folder may also hold a *ground-truth scale* file ``dispscale.txt`` (one number) that
overrides the factor the layout implies — for subsets whose factor differs.

The older Middlebury sets carry no calibration: the camera is nominal (focal length = image
width, baseline 0.16 m as the 2005/2006 rig, ``doffs`` from ``dmin.txt`` when present), which
is enough for the effects' depth order; a note says so.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from reference.errors import StereofxError

__all__ = ["LAYOUTS", "Found", "detect_layout", "find_scenes", "read_layout_scene", "layout_files",
           "disparity_scale"]

LAYOUTS = {
    "middlebury-2014": "Middlebury 2014 / v3 scene folder (im0, im1, calib.txt, disp0.pfm or disp0GT.pfm)",
    "middlebury-2001-2003": "Middlebury 2001–2003 (im2/im6, disp2.pgm or disp2.png × scale factor)",
    "middlebury-2005-2006": "Middlebury 2005–2006 (view1/view5, disp1.png × scale factor)",
    "kitti-2012": "KITTI 2012 (colored_0/colored_1, disp_occ/disp_noc, calib/)",
    "kitti-2015": "KITTI 2015 (image_2/image_3, disp_occ_0/disp_noc_0, calib_cam_to_cam/)",
}
_IMG = ("png", "ppm", "pgm", "jpg", "jpeg", "tif", "tiff")
_KITTI = {
    "kitti-2012": {"left": "colored_0", "right": "colored_1", "occ": "disp_occ", "noc": "disp_noc", "calib": "calib"},
    "kitti-2015": {"left": "image_2", "right": "image_3", "occ": "disp_occ_0", "noc": "disp_noc_0",
                   "calib": "calib_cam_to_cam"},
}
_FRAME = re.compile(r"^(\d{6})_10\.png$")
NOMINAL_BASELINE_M = 0.16  # the 2005/2006 rig's baseline (Scharstein & Pal 2007)


@dataclass(frozen=True)
class Found:
    """A scene in a recognised layout (``frame``: the KITTI frame id, else "")."""

    dataset: str
    name: str
    path: str
    layout: str
    frame: str = ""


def _first(folder: Path, stems, exts=_IMG) -> Path | None:
    for s in stems:
        for e in exts:
            p = folder / f"{s}.{e}"
            if p.exists():
                return p
    return None


def detect_layout(folder) -> str | None:
    """The layout of ``folder`` (a scene folder, or a KITTI ``training`` folder), or None."""
    f = Path(folder)
    if not f.is_dir():
        return None
    if (f / "calib.txt").exists() and _first(f, ["im0"]) is not None:
        return "middlebury-2014"
    if _first(f, ["im2"]) is not None and _first(f, ["im6"]) is not None:
        return "middlebury-2001-2003"
    if _first(f, ["view1"]) is not None and _first(f, ["view5"]) is not None:
        return "middlebury-2005-2006"
    for name, sub in _KITTI.items():
        if (f / sub["left"]).is_dir() and (f / sub["right"]).is_dir():
            return name
    return None


def _kitti_frames(folder: Path, layout: str) -> list[str]:
    sub = _KITTI[layout]
    out = []
    for p in sorted((folder / sub["left"]).iterdir()):
        m = _FRAME.match(p.name)
        if m and (folder / sub["right"] / p.name).exists():
            out.append(m.group(1))
    return out


def _expand(folder: Path, dataset: str) -> list[Found]:
    layout = detect_layout(folder)
    if layout is None:
        return []
    if layout.startswith("kitti"):
        # a KITTI split folder: every frame is a scene; the data set is named after the split's parent
        ds = folder.parent.name if folder.name in ("training", "testing") else folder.name
        return [Found(ds or dataset, f"{fr}_10", str(folder), layout, fr) for fr in _kitti_frames(folder, layout)]
    return [Found(dataset, folder.name, str(folder), layout)]


def find_scenes(root) -> list[Found]:
    """Scenes under ``root``: ``root`` itself, its sub-folders, or theirs (two levels, as
    :func:`evaluation.benchmark.discover_scenes`). Sorted by data set, then name."""
    r = Path(root)
    if not r.is_dir():
        raise StereofxError(f"data folder not found: {r}")
    here = _expand(r, r.parent.name or "data")
    if here:
        return here
    found: list[Found] = []
    for sub in sorted(p for p in r.iterdir() if p.is_dir()):
        got = _expand(sub, r.name)
        if got:
            found += got
            continue
        for s2 in sorted(p for p in sub.iterdir() if p.is_dir()):
            found += _expand(s2, sub.name)
    return found


def layout_files(path, layout: str, frame: str = "") -> list[Path]:
    """The files a scene of ``layout`` is read from (for cache keys)."""
    f = Path(path)
    if layout == "middlebury-2014":
        names = ["im0.png", "im1.png", "disp0GT.pfm", "disp0.pfm", "calib.txt", "meta.json"]
        return [f / n for n in names if (f / n).exists()]
    if layout.startswith("kitti"):
        sub = _KITTI[layout]
        ps = [f / sub["left"] / f"{frame}_10.png", f / sub["right"] / f"{frame}_10.png",
              f / sub["occ"] / f"{frame}_10.png", f / sub["calib"] / f"{frame}.txt"]
        return [p for p in ps if p.exists()]
    stems = ["im2", "im6", "disp2", "truedisp.row3.col3"] if layout == "middlebury-2001-2003" else \
        ["view1", "view5", "disp1", "dmin"]
    ps = [_first(f, [s], _IMG + ("txt",)) for s in stems] + [f / "dispscale.txt"]
    return [p for p in ps if p is not None and p.exists()]


def disparity_scale(path, layout: str, width: int, gt_file: Path | None = None) -> float:
    """The factor the layout's 8-bit ground truth is multiplied by (module doc)."""
    f = Path(path)
    if (f / "dispscale.txt").exists():
        try:
            v = float((f / "dispscale.txt").read_text().split()[0])
        except (ValueError, IndexError):
            raise StereofxError(f"{f / 'dispscale.txt'}: expected one number (the ground truth's scale factor)") from None
        if not v > 0:
            raise StereofxError(f"{f / 'dispscale.txt'}: the scale factor must be > 0, got {v}")
        return v
    if layout == "middlebury-2001-2003":
        if gt_file is not None and gt_file.name.startswith("truedisp"):
            return 16.0  # Tsukuba
        if gt_file is not None and gt_file.suffix.lower() == ".pgm":
            return 8.0  # the 2001 sets
        # 2003 (Teddy, Cones): full size 1800 px wide stored ×1, half ×2, quarter ×4
        return float(min((1, 2, 4), key=lambda s: abs(1800.0 / s - width)))
    if layout == "middlebury-2005-2006":
        # full size 1240–1396 px wide ×1, half ×2, third ×3
        return 1.0 if width > 1000 else 2.0 if width > 560 else 3.0
    raise StereofxError(f"layout {layout!r} has no 8-bit disparity scale")


def _read_8bit_disparity(p: Path, scale: float) -> np.ndarray:
    import cv2

    raw = cv2.imread(str(p), cv2.IMREAD_UNCHANGED)
    if raw is None:
        raise StereofxError(f"{p}: cannot read the ground-truth disparity")
    if raw.ndim == 3:
        raw = raw[..., 0]
    d = raw.astype(np.float32) / float(scale)
    d[raw == 0] = np.nan  # 0 = unknown in every Middlebury set
    return d


def _kitti_camera(calib: Path, layout: str, width: int, height: int):
    from reference.camera import StereoCamera

    mats = {}
    for line in calib.read_text().splitlines():
        if ":" not in line:
            continue
        k, v = line.split(":", 1)
        try:
            vals = [float(x) for x in v.split()]
        except ValueError:
            continue
        if len(vals) == 12:
            mats[k.strip()] = np.array(vals).reshape(3, 4)
    keys = ("P2", "P3") if layout == "kitti-2012" else ("P_rect_02", "P_rect_03")
    if not all(k in mats for k in keys):
        raise StereofxError(f"{calib}: needs the projection matrices {keys[0]} and {keys[1]}")
    p2, p3 = mats[keys[0]], mats[keys[1]]
    f = float(p2[0, 0])
    # P = K [I | t] with the x-translation of each camera in P[0, 3] = −f·t_x
    baseline = abs(p2[0, 3] - p3[0, 3]) / f
    if not (f > 0 and baseline > 0):
        raise StereofxError(f"{calib}: the projection matrices give no baseline")
    return StereoCamera(focal_px=f, baseline_m=float(baseline), cx=float(p2[0, 2]), cy=float(p2[1, 2]), width=width,
                        height=height)


def read_layout_scene(path, layout: str, frame: str = "", *, name: str | None = None):
    """Read one scene of a recognised layout as a :class:`reference.io.Scene`."""
    from reference.camera import StereoCamera
    from reference.io import Scene, read_image, read_scene

    f = Path(path)
    if layout == "middlebury-2014":
        return read_scene(f)
    if layout in _KITTI:
        sub = _KITTI[layout]
        lp, rp = f / sub["left"] / f"{frame}_10.png", f / sub["right"] / f"{frame}_10.png"
        if not lp.exists() or not rp.exists():
            raise StereofxError(f"{f}: frame {frame} needs {lp.name} in {sub['left']}/ and {sub['right']}/")
        left, right = read_image(lp), read_image(rp)
        calib = f / sub["calib"] / f"{frame}.txt"
        if not calib.exists():
            raise StereofxError(f"{f}: frame {frame} has no calibration {sub['calib']}/{frame}.txt")
        cam = _kitti_camera(calib, layout, left.shape[1], left.shape[0])
        s = Scene(path=f, name=name or f"{frame}_10", left=left, right=right, camera=cam,
                  calib={"ndisp": 0, "layout": layout})
        from reference.io import read_disparity

        occ = f / sub["occ"] / f"{frame}_10.png"
        if occ.exists():
            s.disparity = read_disparity(occ)
            noc = f / sub["noc"] / f"{frame}_10.png"
            if noc.exists():
                dn = read_disparity(noc)
                # Middlebury's convention: 255 non-occluded, 128 occluded but known, 0 unknown
                m = np.zeros(dn.shape, np.uint8)
                m[np.isfinite(s.disparity)] = 128
                m[np.isfinite(dn)] = 255
                s.mask_nocc = m
        s.meta = {"layout": layout}
        return s
    if layout == "middlebury-2001-2003":
        lp, rp = _first(f, ["im2"]), _first(f, ["im6"])
        gt = _first(f, ["disp2", "truedisp.row3.col3"], ("png", "pgm"))
    elif layout == "middlebury-2005-2006":
        lp, rp = _first(f, ["view1"]), _first(f, ["view5"])
        gt = _first(f, ["disp1"], ("png", "pgm"))
    else:
        raise StereofxError(f"unknown layout {layout!r}; choose from {', '.join(LAYOUTS)}")
    if lp is None or rp is None:
        raise StereofxError(f"{f}: not a {LAYOUTS[layout]} folder")
    left, right = read_image(lp), read_image(rp)
    if left.ndim == 2:
        left = np.repeat(left[..., None], 3, axis=2)
        right = np.repeat(right[..., None], 3, axis=2)
    if left.shape != right.shape:
        raise StereofxError(f"{f.name}: {rp.name} is {right.shape[1]}×{right.shape[0]} but {lp.name} is "
                            f"{left.shape[1]}×{left.shape[0]}")
    h, w = left.shape[:2]
    scale = disparity_scale(f, layout, w, gt)
    doffs = 0.0
    if (f / "dmin.txt").exists():
        try:
            doffs = float((f / "dmin.txt").read_text().split()[0]) / (1.0 if w > 1000 else 2.0 if w > 560 else 3.0)
        except (ValueError, IndexError):
            doffs = 0.0
    cam = StereoCamera(focal_px=float(w), baseline_m=NOMINAL_BASELINE_M, cx=(w - 1) / 2.0, cy=(h - 1) / 2.0,
                       width=w, height=h, doffs=doffs)
    s = Scene(path=f, name=name or f.name, left=left, right=right, camera=cam,
              calib={"ndisp": int(np.ceil(255.0 / scale)), "layout": layout, "disparity_scale": scale})
    if gt is not None:
        s.disparity = _read_8bit_disparity(gt, scale)
    s.meta = {"layout": layout, "disparity_scale": scale, "nominal_camera": True}
    return s
