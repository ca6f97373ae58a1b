"""Disparity from a stereo pair: ``stereofx depth LEFT RIGHT -o OUT.pfm``.

A rectified pair is matched directly (``--matcher``, ``--cost``); an unrectified one
(two hand-held shots) with ``--uncalibrated`` is self-calibrated first (thesis §6.3) and
its disparity is returned in the unrectified left image (relative depth). The output is
a PFM (or EXR) disparity in pixels with ``inf`` for invalid, Middlebury style;
``--preview`` also writes a colour-coded PNG (invalid black).

Examples::

    stereofx depth im0.png im1.png -o disp.pfm                  # calib.txt beside im0.png sets ndisp
    stereofx depth left.jpg right.jpg -o d.pfm --uncalibrated --preview d.png
    stereofx depth im0.png im1.png -o d.pfm --matcher opencv-sgbm-3way --max-disparity 128
    stereofx depth big_l.jpg big_r.jpg -o d.pfm --scale 0.5 --max-memory 2G   # a 12-MP preview
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from ..errors import StereofxError


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from ..stereo import COSTS, DEFAULT_MATCHER, matcher_names

    parser.formatter_class = argparse.RawDescriptionHelpFormatter
    parser.epilog = __doc__.split("Examples::", 1)[1].replace("\n    ", "\n") if "Examples::" in __doc__ else None
    parser.add_argument("left", metavar="LEFT", help="left (base) image")
    parser.add_argument("right", metavar="RIGHT", help="right image")
    parser.add_argument("-o", "--output", required=True, metavar="OUT.pfm", help="disparity output (.pfm or .exr)")
    parser.add_argument("--matcher", default="default", metavar="NAME",
                        help=f"one of {', '.join(matcher_names())} (default = {DEFAULT_MATCHER})")
    parser.add_argument("--cost", default=None, metavar="NAME",
                        help=f"data cost for our matchers: {', '.join(sorted(COSTS))} (default census)")
    parser.add_argument("--max-disparity", type=int, default=None, metavar="N",
                        help="largest disparity searched (default: ndisp from calib.txt, else width/4)")
    parser.add_argument("--calib", metavar="calib.txt", help="Middlebury calib.txt (default: calib.txt beside LEFT)")
    parser.add_argument("--uncalibrated", action="store_true",
                        help="the pair is not rectified: self-calibrate first (relative depth)")
    parser.add_argument("--preview", metavar="PNG", help="also write a colour-coded preview image")
    parser.add_argument("--scale", type=float, default=1.0, metavar="S",
                        help="match at S times the size (0 < S ≤ 1; e.g. 0.5 for a quick, small-memory preview of "
                             "a big pair) and upsample the disparity guided by the full-size image")
    parser.add_argument("--set", action="append", metavar="KEY=VALUE", default=[],
                        help="matcher option, e.g. --set paths=4 --set uniqueness=0.1 (repeatable)")


def _check_output(path, suffixes, what) -> Path:
    from .common import check_output_path

    p = check_output_path(path)
    if p.suffix.lower() not in suffixes:
        raise StereofxError(f"{what} {p.name} must end in {' or '.join(suffixes)}")
    return p


def preview_image(disparity, *, max_disparity: float | None = None) -> np.ndarray:
    """Colour-coded disparity (turbo colour map, near = warm, invalid = black) as sRGB-encoded float RGB."""
    import cv2

    d = np.asarray(disparity, dtype=np.float32)
    valid = np.isfinite(d)
    top = float(max_disparity) if max_disparity else (float(np.nanmax(d)) if valid.any() else 1.0)
    top = top if top > 0 else 1.0
    u8 = np.clip(np.where(valid, d, 0) / top * 255.0, 0, 255).astype(np.uint8)
    rgb = cv2.applyColorMap(u8, cv2.COLORMAP_TURBO)[..., ::-1].astype(np.float32) / 255.0
    rgb[~valid] = 0.0
    return rgb


def stereo_names() -> list[str]:
    from ..stereo import matcher_names

    return matcher_names()


def run(args) -> int:
    from .. import io
    from ..pipeline import default_max_disparity
    from ..validation import check_same_size, size_text
    from .common import parse_settings

    out = _check_output(args.output, (".pfm", ".exr"), "output")
    prev = _check_output(args.preview, (".png", ".jpg", ".jpeg", ".tif", ".tiff"), "preview") if args.preview else None
    options = parse_settings(args.set)
    if not (0 < args.scale <= 1):
        raise StereofxError(f"--scale must be in (0, 1] (0.5 matches at half size), got {args.scale:g}")
    if args.scale < 1 and args.uncalibrated:
        raise StereofxError("--scale works on rectified pairs; with --uncalibrated leave it out")
    w, h = io.image_size(args.left)  # headers first: the pixel limit before anything is decoded
    wr, hr = io.image_size(args.right)
    if (wr, hr) != (w, h):
        raise StereofxError(f"RIGHT is {wr}×{hr} but LEFT is {w}×{h}")
    names = stereo_names()
    if args.matcher != "default" and args.matcher not in names:
        raise StereofxError(f"unknown matcher {args.matcher!r}; choose from default, {', '.join(names)}")
    if args.max_disparity is not None and not (1 <= args.max_disparity < w):
        raise StereofxError(f"--max-disparity must be between 1 and the image width − 1 ({w - 1}), "
                            f"got {args.max_disparity}")
    calib_path = args.calib
    if calib_path is None and not args.uncalibrated:
        beside = Path(args.left).parent / "calib.txt"
        calib_path = beside if beside.exists() else None
    calib = io.read_calib(calib_path) if calib_path else None  # checked before the images are decoded
    left = io.read_image(args.left)
    right = io.read_image(args.right)
    check_same_size(left, right, "LEFT", "RIGHT")
    h, w = left.shape[:2]
    if w < 2 or h < 2:
        raise StereofxError(f"images must be at least 2×2 pixels, got {size_text(left.shape)}")
    if calib is not None and "width" in calib and (int(calib["width"]), int(calib.get("height", h))) != (w, h):
        raise StereofxError(f"calib.txt is for {calib['width']}×{calib.get('height', '?')} images but LEFT is {w}×{h}")
    max_d = args.max_disparity
    if max_d is not None and not (1 <= max_d < w):
        raise StereofxError(f"--max-disparity must be between 1 and the image width − 1 ({w - 1}), got {max_d}")
    from .. import stereo

    if args.uncalibrated:
        cal = stereo.self_calibrate(left, right, max_disparity=max_d, matcher=args.matcher, cost=args.cost, **options)
        disp, used = cal.disparity, cal.max_disparity
        note = (f"self-calibration: {cal.inliers} inlier pairs (of {cal.pairs}), residual vertical error "
                f"{cal.vertical_error_px:.2f} px; disparity is relative (unknown baseline)")
    else:
        used = max_d if max_d is not None else default_max_disparity(w, calib=calib)
        disp = stereo.match(left, right, method=args.matcher, cost=args.cost, max_disparity=int(used),
                            scale=args.scale, **options)
        note = ""
    io.write_disparity(out, disp)
    if prev is not None:
        io.write_image(prev, preview_image(disp, max_disparity=used), encoded=True)
    valid = 100.0 * float(np.isfinite(disp).mean())
    print(f"wrote {out} ({w}×{h}, disparities 0…{used}, {valid:.1f} % valid)" + (f"; {note}" if note else ""),
          file=sys.stderr)
    return 0
