"""Argument handling shared by the effect commands (fog, bokeh, star, depth, refine).

A stereo pair is given as two image paths; ``calib.txt`` beside the left image is used
when ``--calib`` is not given, so a scene folder (``im0.png``, ``im1.png``, ``calib.txt``)
works unchanged.
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import StereofxError

__all__ = ["add_pair_arguments", "add_output_argument", "load_pair", "PairInput", "parse_floats", "parse_settings",
           "check_output_path", "write_result", "GivenStore", "GivenFlag", "given", "parse_auto_floats",
           "check_image_output", "check_depth_options", "pair_size", "IMAGE_OUTPUTS"]


def _mark(namespace, dest: str) -> None:
    seen = set(getattr(namespace, "_given", ()) or ())
    seen.add(dest)
    setattr(namespace, "_given", seen)


class GivenStore(argparse.Action):
    """``store`` that also records, in ``args._given``, that the user typed the option.

    Lets a command refuse an option that does not apply to the chosen model even when its
    value equals the default (see :func:`given`)."""

    def __call__(self, parser, namespace, values, option_string=None):
        setattr(namespace, self.dest, values)
        _mark(namespace, self.dest)


class GivenFlag(argparse.Action):
    """``store_true`` that records the option in ``args._given`` (see :class:`GivenStore`)."""

    def __init__(self, option_strings, dest, default=False, required=False, help=None):
        super().__init__(option_strings, dest, nargs=0, default=default, required=required, help=help)

    def __call__(self, parser, namespace, values, option_string=None):
        setattr(namespace, self.dest, True)
        _mark(namespace, self.dest)


def refuse_other_model(flags, model: str, hint: str) -> None:
    """One line naming the options that belong to another ``model`` of the command (none: no-op)."""
    if flags:
        verb = "belongs" if len(flags) == 1 else "belong"
        raise StereofxError(f"{', '.join(flags)} {verb} to the {model}; {hint}")


def given(args, dest: str) -> bool:
    """Whether the option stored in ``dest`` was typed (options with :class:`GivenStore`/:class:`GivenFlag`)."""
    return dest in (getattr(args, "_given", None) or ())


def parse_auto_floats(text, n: int, name: str, *, nonnegative: bool = False):
    """``"auto"`` → ``"auto"``; otherwise :func:`parse_floats` (``n`` numbers, ≥ 0 with ``nonnegative``)."""
    if str(text).strip().lower() == "auto":
        return "auto"
    try:
        vals = parse_floats(text, n, name)
    except StereofxError:
        raise StereofxError(f"{name} must be 'auto' or {n} comma-separated numbers, got {text!r}") from None
    if nonnegative and any(v < 0 for v in vals):
        raise StereofxError(f"{name} must be 'auto' or {n} numbers ≥ 0, got {text!r}")
    return vals


def add_output_argument(parser: argparse.ArgumentParser, *, help: str = "output image (PNG, TIFF, JPEG, EXR)") -> None:
    parser.add_argument("-o", "--output", required=True, metavar="OUT", help=help)


def add_pair_arguments(parser: argparse.ArgumentParser, *, default_refine: str | None, depth_options: bool = True) -> None:
    """LEFT RIGHT plus the options that say how to get depth for them."""
    parser.add_argument("left", metavar="LEFT", help="left (base) image")
    parser.add_argument("right", metavar="RIGHT", help="right image")
    if not depth_options:
        return
    g = parser.add_argument_group("depth")
    g.add_argument("--disparity", metavar="PFM", help="use this disparity (PFM/EXR/KITTI PNG) instead of matching")
    g.add_argument("--calib", metavar="TXT", help="Middlebury calib.txt (default: calib.txt beside LEFT, if any)")
    g.add_argument("--uncalibrated", action="store_true", help="pair not rectified: self-calibrate (relative depth)")
    g.add_argument("--assume-rectified", action="store_true",
                   help="match the pair as given; by default the features' vertical disparity is measured first and "
                        "an unrectified pair is self-calibrated (without a calibration; said on stderr) or refused "
                        "(with one)")
    g.add_argument("--matcher", default="default", help="stereo matcher (see 'stereofx depth --help')")
    g.add_argument("--max-disparity", type=int, default=None, metavar="N", help="disparity search range")
    g.add_argument("--scale", type=float, default=1.0, metavar="S",
                   help="match at S times the size (0 < S ≤ 1, e.g. 0.5 for big photos) and upsample the disparity "
                        "guided by the full-size image")
    g.add_argument("--refine", default=default_refine, metavar="METHOD",
                   help=f"refinement strategy (default: {default_refine}; 'none' keeps raw disparity)")


@dataclass
class PairInput:
    left: np.ndarray
    right: np.ndarray
    calib: dict | None
    result: object  # reference.pipeline.DepthResult
    #: depth is relative (no calibration, or self-calibrated): effects read it in relative terms
    relative: bool = False
    #: where the camera of a pair without calibration came from (EXIF or the phone default)
    camera_note: str = ""
    exif: object = None  # reference.exif.ExifCamera of LEFT, when it has one


def parse_floats(text: str, n: int | None, name: str) -> tuple[float, ...]:
    """``"0.1,0.2,0.3"`` → floats; exactly ``n`` of them when ``n`` is given."""
    try:
        vals = tuple(float(t) for t in str(text).replace(" ", "").split(",") if t != "")
    except ValueError:
        raise StereofxError(f"{name} must be comma-separated numbers, got {text!r}") from None
    if n is not None and len(vals) != n:
        raise StereofxError(f"{name} needs {n} comma-separated numbers, got {len(vals)} in {text!r}")
    if not all(np.isfinite(vals)):
        raise StereofxError(f"{name} must be finite numbers, got {text!r}")
    return vals


def parse_settings(items) -> dict:
    """``["k=v", ...]`` → dict with numbers, booleans and strings decoded."""
    out = {}
    for item in items or []:
        if "=" not in item:
            raise StereofxError(f"--set expects key=value, got {item!r}")
        k, v = item.split("=", 1)
        k = k.strip().replace("-", "_")
        low = v.strip().lower()
        if low in ("true", "false"):
            out[k] = low == "true"
        else:
            try:
                out[k] = int(v)
            except ValueError:
                try:
                    out[k] = float(v)
                except ValueError:
                    out[k] = v
    return out


def check_output_path(path) -> Path:
    """Fail early (before long work) if the output cannot be written."""
    p = Path(path)
    if p.exists() and p.is_dir():
        raise StereofxError(f"output {p} is a folder; give a file name")
    if not p.parent.exists():
        raise StereofxError(f"output folder {p.parent} does not exist")
    return p


#: Extensions an effect's result can be written as (what :func:`reference.io.write_image` takes).
IMAGE_OUTPUTS = (".png", ".jpg", ".jpeg", ".tif", ".tiff", ".exr", ".pfm", ".bmp", ".ppm", ".pgm")


def check_image_output(path, name: str = "output") -> Path:
    """:func:`check_output_path` plus an image extension the writers know — before any work."""
    p = check_output_path(path)
    if p.suffix.lower() not in IMAGE_OUTPUTS:
        raise StereofxError(f"{name} {p.name} must end in one of {', '.join(IMAGE_OUTPUTS)} "
                            f"(got {p.suffix or 'no extension'!r})")
    return p


def check_depth_options(args) -> None:
    """The depth options (--matcher, --refine, --max-disparity) checked before anything is read or matched."""
    from ..refine import REFINERS

    method = getattr(args, "refine", None)
    if method not in (None, "", "none") and method not in REFINERS:
        raise StereofxError(f"unknown --refine {method!r}; choose from none, {', '.join(sorted(REFINERS))}")
    matcher = getattr(args, "matcher", None)
    if matcher is not None and getattr(args, "disparity", None) is None:
        from ..stereo import matcher_names

        names = matcher_names()
        if matcher != "default" and matcher not in names:
            raise StereofxError(f"unknown matcher {matcher!r} (--matcher); choose from default, {', '.join(names)}")
    max_d = getattr(args, "max_disparity", None)
    if max_d is not None and max_d < 1:
        raise StereofxError(f"--max-disparity must be ≥ 1, got {max_d}")


def pair_size(args) -> tuple[int, int]:
    """``(width, height)`` of LEFT from its header, RIGHT checked to match — nothing decoded yet.

    Also applies the pixel limit (``--max-pixels``) to both, so a huge or bogus image is
    refused before any allocation."""
    from .. import io

    w, h = io.image_size(args.left)
    wr, hr = io.image_size(args.right)
    if (wr, hr) != (w, h):
        raise StereofxError(f"right image is {wr}×{hr} but left image is {w}×{h}")
    return w, h


def load_pair(args, *, refine_options: dict | None = None) -> PairInput:
    """Read LEFT/RIGHT (and calib, disparity) named in ``args``; compute depth as asked."""
    from .. import io
    from ..pipeline import depth_from_pair
    from ..validation import check_same_size

    check_depth_options(args)
    pair_size(args)
    calib_path = getattr(args, "calib", None)
    if calib_path is None:
        beside = Path(args.left).parent / "calib.txt"
        calib_path = beside if beside.exists() else None
    calib = io.read_calib(calib_path) if calib_path else None  # checked before the images are decoded
    left = io.read_image(args.left)
    right = io.read_image(args.right)
    check_same_size(left, right)
    camera = io.camera_from_calib(calib, width=left.shape[1], height=left.shape[0]) if calib else None
    if camera is not None and (camera.width, camera.height) != (left.shape[1], left.shape[0]):
        raise StereofxError(f"calib.txt is for {camera.width}×{camera.height} images but LEFT is "
                            f"{left.shape[1]}×{left.shape[0]}")
    disparity = io.read_disparity(args.disparity) if getattr(args, "disparity", None) else None
    max_d = getattr(args, "max_disparity", None)
    if max_d is None and calib and int(calib.get("ndisp", 0)) > 0:
        max_d = min(int(calib["ndisp"]), left.shape[1] - 1)
    method = getattr(args, "refine", None)
    if method in (None, "", "none"):
        method = None
    from ..exif import read_exif

    exif = read_exif(args.left)
    note = ""
    if camera is None:  # no calibration: the camera the EXIF names, else the documented phone (issue 17)
        from ..camera import camera_without_calibration

        camera, note = camera_without_calibration(left.shape[1], left.shape[0], exif=exif)
    uncalibrated = bool(getattr(args, "uncalibrated", False))
    check = None
    if not getattr(args, "assume_rectified", False):
        check = "refuse" if calib else "self-calibrate"
    result = depth_from_pair(left, right, camera=camera, disparity=disparity, matcher=getattr(args, "matcher", "default"),
                             max_disparity=max_d, uncalibrated=uncalibrated, refine=method,
                             refine_options=refine_options, check_rectified=check, scale=getattr(args, "scale", 1.0))
    if result.report.get("auto_uncalibrated"):
        import sys

        print(f"stereofx: {result.report['rectification'].message()}: self-calibrated it as with --uncalibrated "
              f"(relative depth; --assume-rectified skips the check)", file=sys.stderr)
    return PairInput(left=left, right=right, calib=calib, result=result,
                     relative=calib is None or uncalibrated or bool(result.report.get("auto_uncalibrated")),
                     camera_note=note, exif=exif)


def write_result(path, image, *, tone: str = "clip") -> Path:
    """Write an effect's linear result: ``tone`` "clip" (default) or "reinhard" for HDR output."""
    from .. import io

    img = np.asarray(image, dtype=np.float32)
    if tone == "reinhard" and Path(path).suffix.lower() not in (".exr", ".pfm"):
        img = img / (1.0 + img)
    elif tone not in ("clip", "reinhard"):
        raise StereofxError(f"tone must be 'clip' or 'reinhard', got {tone!r}")
    return io.write_image(path, img)
