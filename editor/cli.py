"""Interactive editor for fog, bokeh and stars on a stereo pair, in the browser (loopback only by default).

Computes depth once (in the background; the page shows progress), then serves a page with
the fog (density, air, ω, σ, height fog, depth-aware brush/eraser, texture, Bézier arc with
its density-vs-depth plot), bokeh (matting scribbles, focus click, f-number, aperture,
swirl) and star (strength, texture, variations, highlight list) panels, a depth view with
a selectable refinement, undo/redo, a before/after split, and export of the
full-resolution result with a recipe that ``stereofx fog ... --recipe`` replays.

Examples::

    stereofx edit scene/im0.png scene/im1.png
    stereofx edit L.png R.png --disparity d.pfm --refine none --port 8800 --out my-edit
"""

from __future__ import annotations

import argparse


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from reference.cli.common import add_pair_arguments

    add_pair_arguments(parser, default_refine="segment-median")
    g = parser.add_argument_group("editor")
    g.add_argument("--host", default="127.0.0.1", help="address to listen on (default: loopback only)")
    g.add_argument("--port", type=int, default=8765, help="port (default %(default)s)")
    g.add_argument("--out", default="stereofx-edit", metavar="DIR",
                   help="folder for exports: result, edit.json, mask/matte, texture (default %(default)s)")
    g.add_argument("--preview-pixels", type=int, default=2_000_000, metavar="N",
                   help="largest preview in pixels (default 2 Mpx; export is always full resolution)")
    g.add_argument("--views", choices=("left", "both"), default="left",
                   help="'both': export renders the edit on both views (reference.views: decided on the left, "
                        "carried to the right through the disparity) — stereofx fog|bokeh|star --views both")
    g.add_argument("--views-format", choices=("pair", "sbs", "anaglyph", "mpo"), default="pair",
                   help="with --views both: FX_left.png + FX_right.png (pair, default), one side-by-side or red-cyan "
                        "image, or an MPO file")
    g.add_argument("--token", default=None, help=argparse.SUPPRESS)  # tests: a known session token


def run(args) -> int:
    from reference.errors import StereofxError

    from .server import serve
    from .session import EditSession

    if not (0 < args.port < 65536):
        raise StereofxError(f"--port must be 1..65535, got {args.port}")
    if args.preview_pixels < 10_000:
        raise StereofxError(f"--preview-pixels must be at least 10000, got {args.preview_pixels}")
    if args.views_format != "pair" and args.views != "both":
        raise StereofxError("--views-format is for --views both")
    if args.views == "both" and args.uncalibrated:
        raise StereofxError("--views both needs a rectified pair (the right view is reached through the "
                            "disparity); drop --uncalibrated")
    import socket

    try:  # fail with one clear line (before computing anything) when the port is taken
        with socket.socket(socket.AF_INET6 if ":" in args.host else socket.AF_INET, socket.SOCK_STREAM) as sock:
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            sock.bind((args.host, args.port))
    except OSError as exc:
        raise StereofxError(f"cannot listen on {args.host}:{args.port} ({exc.strerror or exc}); "
                            "choose another --port or --host") from None
    session = EditSession(args.left, args.right, out_dir=args.out, disparity=args.disparity, calib=args.calib,
                          uncalibrated=args.uncalibrated, matcher=args.matcher, max_disparity=args.max_disparity,
                          refine=args.refine, max_preview_px=args.preview_pixels, views=args.views,
                          views_format=args.views_format)
    serve(session, host=args.host, port=args.port, token=args.token)
    return 0
