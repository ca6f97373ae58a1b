"""Refine a disparity map: ``stereofx refine DISP.pfm IMAGE -o OUT.pfm --refine NAME``.

DISP is a disparity in pixels (PFM/EXR, or a KITTI 16-bit PNG) with ``inf``/NaN for
missing values; IMAGE the base (left) image. The output is dense (no missing value).
Methods: the thesis' ``gaussian``, ``joint-bilateral``, ``segment-median`` (fog) and
``matting-layered`` (bokeh, needs ``--scribbles`` or ``--alpha``), and the baselines
``weighted-median``, ``wls``, ``guided``, ``bilateral-solver``, ``scanline``.

Examples::

    stereofx refine disp.pfm im0.png -o fog.pfm --refine segment-median --set k=7
    stereofx refine disp.pfm im0.png -o bokeh.pfm --refine matting-layered --scribbles scribbles0.png
    stereofx refine disp.pfm im0.png -o wls.pfm --refine wls --disparity-right disp1.pfm
    stereofx refine disp.pfm im0.png -o sm.pfm --refine segment-median --segments-preview seg.png
"""

from __future__ import annotations

import argparse

import numpy as np

from ..errors import StereofxError


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from ..refine import REFINERS

    parser.formatter_class = argparse.RawDescriptionHelpFormatter
    parser.epilog = "examples:" + __doc__.split("Examples::", 1)[1].replace("\n    ", "\n")
    parser.add_argument("disparity", metavar="DISP", help="raw disparity (.pfm, .exr or KITTI .png); inf/NaN = missing")
    parser.add_argument("image", metavar="IMAGE", help="base (left) image")
    parser.add_argument("-o", "--output", required=True, metavar="OUT.pfm", help="refined disparity (.pfm or .exr)")
    parser.add_argument("--refine", "--method", dest="method", required=True, metavar="NAME",
                        help="the strategy, as --refine of the effect commands (--method: the older name): one of "
                             + ", ".join(sorted(REFINERS)))
    parser.add_argument("--scribbles", metavar="PNG", help="matting strokes: 255 object, 0 background, 128 unmarked")
    parser.add_argument("--alpha", metavar="PNG", help="a ready matte of the main object (8/16-bit)")
    parser.add_argument("--disparity-right", metavar="PFM", help="right-view disparity (wls: left-right check)")
    parser.add_argument("--confidence", metavar="PNG", help="per-pixel confidence (8/16-bit, 0 = ignore)")
    parser.add_argument("--segments-preview", metavar="PNG",
                        help="also write the mean-shift segmentation, each segment in its mean colour")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                        help="method option, e.g. --set k=7 --set iterations=3 (repeatable)")


def run(args) -> int:
    from pathlib import Path

    from .. import io
    from ..refine import refine, refine_name
    from .common import check_output_path, parse_settings

    if refine_name(args.method) is None:
        raise StereofxError("stereofx refine needs a strategy (--refine NAME), not 'none'")
    out = check_output_path(args.output)
    if out.suffix.lower() not in (".pfm", ".exr"):
        raise StereofxError(f"output {out.name} must end in .pfm or .exr")
    if args.segments_preview:
        from .common import check_image_output

        check_image_output(args.segments_preview, "--segments-preview")
    dw, dh = io.image_size(args.disparity)
    iw, ih = io.image_size(args.image)  # headers first: the pixel limit before anything is decoded
    if (dw, dh) != (iw, ih):
        raise StereofxError(f"DISP is {dw}×{dh} but IMAGE is {iw}×{ih}")
    d = io.read_disparity(args.disparity)
    if not np.isfinite(d).any():
        raise StereofxError(f"{Path(args.disparity).name} has no valid (finite) disparity: nothing to refine from")
    img = io.read_image(args.image)
    options = parse_settings(args.set)
    if args.scribbles:
        options["scribbles"] = io.read_mask(args.scribbles)
    if args.alpha:
        options["alpha"] = io.read_mask(args.alpha)
    if args.disparity_right:
        options["disparity_right"] = io.read_disparity(args.disparity_right)
    if args.confidence:
        options["confidence"] = io.read_mask(args.confidence)
    if args.segments_preview:
        from ..refine import segment, segment_preview

        seg_opts = {k: options[k] for k in ("bin_size", "bandwidth") if k in options}
        labels = segment(img, **seg_opts)
        io.write_image(args.segments_preview, segment_preview(img, labels))
        if args.method == "segment-median" and "segments" not in options:
            options["segments"] = labels
    result = refine(d, img, method=args.method, **options)
    io.write_disparity(Path(args.output), result)
    return 0
