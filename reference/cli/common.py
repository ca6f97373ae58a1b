"""Argument handling shared by the effect commands (fog, bokeh, star, depth, refine).

A stereo pair is given as two image paths; ``calib.txt`` beside the left image is used
when ``--calib`` is not given, so a scene folder (``im0.png``, ``im1.png``, ``calib.txt``)
works unchanged.
"""

from __future__ import annotations

import argparse

import numpy as np

from ..errors import StereofxError
# The library-level pieces live outside the CLI (recipes and the editor use them too); re-exported here.
from ..output import IMAGE_OUTPUTS, check_image_output, check_output_path, write_result  # noqa: F401
from ..pipeline import PairInput  # noqa: F401
from ..pipeline import check_depth_options as _check_depth_options
from ..pipeline import load_pair as _load_pair
from ..pipeline import pair_size as _pair_size

__all__ = ["add_pair_arguments", "add_output_argument", "load_pair", "PairInput", "parse_floats", "parse_settings",
           "check_output_path", "write_result", "GivenStore", "GivenFlag", "given", "parse_auto_floats",
           "check_image_output", "check_depth_options", "pair_size", "IMAGE_OUTPUTS", "build_params"]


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


def build_params(cls, flags: dict, **values):
    """``cls(**values)`` (a :mod:`reference.params` dataclass, which checks every value once);
    a refused value is reported by its option (``flags``: field -> option, e.g.
    ``{"visibility_m": "--visibility-m"}``), not by the dataclass field."""
    try:
        return cls(**values)
    except StereofxError as exc:
        msg = str(exc)
        for field, flag in sorted(flags.items(), key=lambda kv: -len(kv[0])):
            msg = msg.replace(f"{cls.__name__}.{field}", flag)
        raise StereofxError(msg) from None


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


def add_pair_arguments(parser: argparse.ArgumentParser, *, default_refine: str | None, depth_options: bool = True,
                       refine_default_help: str | None = None) -> None:
    """LEFT RIGHT plus the options that say how to get depth for them (``refine_default_help``: what
    --refine's help says of its default, when the command's default depends on other options)."""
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
    g.add_argument("--refine", action=GivenStore, default=default_refine, metavar="METHOD",
                   help=f"refinement strategy (default: {refine_default_help or default_refine}; 'none' keeps raw "
                        "disparity)")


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


def check_depth_options(args) -> None:
    """The depth options (--matcher, --refine, --max-disparity) checked before anything is read or matched."""
    _check_depth_options(refine=getattr(args, "refine", None), matcher=getattr(args, "matcher", None),
                         max_disparity=getattr(args, "max_disparity", None), disparity=getattr(args, "disparity", None))


def pair_size(args) -> tuple[int, int]:
    """``(width, height)`` of LEFT from its header, RIGHT checked to match — nothing decoded yet
    (:func:`reference.pipeline.pair_size`, which applies the pixel limit, ``--max-pixels``)."""
    return _pair_size(args.left, args.right)


def load_pair(args, *, refine_options: dict | None = None) -> PairInput:
    """Read LEFT/RIGHT (and calib, disparity) named in ``args``; compute depth as asked
    (:func:`reference.pipeline.load_pair` with the options the namespace carries)."""
    return _load_pair(args.left, args.right, calib=getattr(args, "calib", None),
                      disparity=getattr(args, "disparity", None) or None,
                      uncalibrated=bool(getattr(args, "uncalibrated", False)),
                      assume_rectified=bool(getattr(args, "assume_rectified", False)),
                      matcher=getattr(args, "matcher", "default"), max_disparity=getattr(args, "max_disparity", None),
                      scale=getattr(args, "scale", 1.0), refine=getattr(args, "refine", None),
                      refine_options=refine_options)
