"""Depth-aware fog on the left image of a stereo pair (thesis §4.4, SPEC §3).

Depth comes from the pair (matching + refinement) or from --disparity. With a
calibration (calib.txt beside LEFT, or --calib) --density is per metre and distances
run along each pixel's ray; without one the depth is relative and --density is per
median scene depth. --baseline uniform|gradient renders the depth-free Photoshop-style
haze instead (SPEC §7) and needs no depth.

Examples::

    stereofx fog scene/im0.png scene/im1.png -o fog.png --density 0.2 --air 0.8,0.85,0.9
    stereofx fog L.png R.png -o fog.png --disparity d.pfm --refine none --arc 0,0.2,0.3,0.2,0.6,1,0.8,1
    stereofx fog L.png R.png -o fog.png --height-fog falloff=0.8,camera_height=1.5,pitch=5
    stereofx fog L.png R.png -o fog.png --height-fog falloff=2,ground=fit
    stereofx fog L.png R.png -o haze.png --baseline gradient --set top=0.7
"""

from __future__ import annotations

import argparse

import numpy as np

from ..errors import StereofxError
from .common import (add_output_argument, add_pair_arguments, check_output_path, load_pair, parse_floats,
                     parse_settings, write_result)

#: Short keys accepted by --height-fog, mapped to :class:`reference.fog.HeightFog` fields.
_HEIGHT_KEYS = {"falloff": "falloff_per_m", "camera_height": "camera_height_m", "h0": "h0_m", "pitch": "pitch_deg",
                "roll": "roll_deg", "horizon_row": "horizon_row"}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_pair_arguments(parser, default_refine="segment-median")
    add_output_argument(parser)
    from ..fog import DEFAULTS

    g = parser.add_argument_group("fog (thesis (4.6)-(4.11))")
    g.add_argument("--density", type=float, default=DEFAULTS["density_per_m"], metavar="R",
                   help="optical density rho: per metre with a calibration, per median scene depth without "
                        f"(default {DEFAULTS['density_per_m']})")
    g.add_argument("--air", default=",".join(f"{v:g}" for v in DEFAULTS["air"]), metavar="R,G,B",
                   help="air colour C_air, linear RGB (default %(default)s)")
    g.add_argument("--omega", type=float, default=DEFAULTS["omega"], metavar="W",
                   help="weight of the blurred image in the fog colour (default %(default)s)")
    g.add_argument("--sigma", type=float, default=None, metavar="S",
                   help="blur of the fog colour in pixels (default 2%% of the longer side)")
    g.add_argument("--texture", metavar="PNG", help="texture map T (grey values as stored; resized to the image)")
    g.add_argument("--mask", metavar="PNG", help="mask M (8/16-bit; 255 = full fog)")
    g.add_argument("--strokes", metavar="JSON",
                   help="depth-aware brush strokes painted into M (a list of strokes or {'strokes': [...]}); "
                        "without --mask they paint onto an empty mask")
    g.add_argument("--arc", metavar="X0,Y0,X1,Y1,X2,Y2,X3,Y3",
                   help="Bezier tone arc f_alpha on transmittance, points ordered by increasing tau")
    g.add_argument("--no-extend", action="store_true", help="arc without horizontal end segments")
    g.add_argument("--height-fog", metavar="K=V,...",
                   help="exponential height fog: falloff (1/m), camera_height (m), h0 (m), pitch (deg), roll (deg), "
                        "horizon_row (px), e.g. falloff=0.5,camera_height=1.6; or ground=fit to take the camera's "
                        "height and tilt from a plane fitted to the bottom of the depth map, e.g. falloff=2,ground=fit")
    g.add_argument("--distance", choices=("ray", "z"), default="ray",
                   help="path length along each ray (default) or the thesis' z-depth")
    g.add_argument("--sky-distance", type=float, default=float("inf"), metavar="M",
                   help="distance given to the sky (default: infinite, pure fog colour)")
    g.add_argument("--gamma-space", action="store_true", help="thesis maths on sRGB-encoded values")
    g.add_argument("--tone", choices=("clip", "reinhard"), default="clip", help="output tone mapping")
    g.add_argument("--recipe", metavar="JSON", help="replay an edit exported by 'stereofx edit' (its parameters, "
                   "strokes and depth settings replace the options above)")
    b = parser.add_argument_group("depth-free baseline (SPEC §7)")
    b.add_argument("--baseline", choices=("uniform", "gradient"),
                   help="render a depth-free haze instead (uses --air, --gamma-space and --set)")
    b.add_argument("--set", action="append", metavar="KEY=VALUE",
                   help="baseline option, e.g. amount=0.5 (uniform) or top=0.8, bottom=0, start=0, end=1 (gradient)")


def _height_fog(text: str):
    """``k=v,...`` → HeightFog, or ``(options, True)`` for ``ground=fit`` (fitted once the depth is known)."""
    from ..fog import HeightFog

    opts = {}
    settings = parse_settings([t for t in text.split(",") if t.strip()])
    fit = settings.pop("ground", None)
    if fit is not None and fit != "fit":
        raise StereofxError(f"--height-fog ground must be 'fit', got {fit!r}")
    for key, value in settings.items():
        field = _HEIGHT_KEYS.get(key, key)
        if field not in HeightFog.__dataclass_fields__:
            raise StereofxError(f"--height-fog has no key {key!r}; valid: {', '.join(_HEIGHT_KEYS)}")
        if isinstance(value, (str, bool)):
            raise StereofxError(f"--height-fog {key} must be a number, got {value!r}")
        opts[field] = value
    if fit:
        unknown = set(opts) - {"falloff_per_m", "h0_m"}
        if unknown:
            raise StereofxError(f"--height-fog ground=fit estimates the camera pose; drop {sorted(unknown)}")
        return opts, True
    return HeightFog(**opts), False


def _texture(path, shape):
    import cv2

    from .. import io

    t = io.read_image(path, linear=False, gray=True)
    if t.shape != shape[:2]:
        t = cv2.resize(t, (shape[1], shape[0]), interpolation=cv2.INTER_AREA if t.shape[0] > shape[0]
                       else cv2.INTER_LINEAR)
    return np.clip(t, 0.0, 1.0).astype(np.float32)


def _strokes(path):
    from .. import io
    from ..fog import Stroke

    data = io.read_json(path)
    if isinstance(data, dict):
        data = data.get("strokes")
    if not isinstance(data, list):
        raise StereofxError(f"{path}: expected a list of strokes or {{'strokes': [...]}}")
    return [Stroke.from_dict(s) for s in data]


def run(args) -> int:
    from .. import io
    from ..validation import as_mask

    if getattr(args, "recipe", None):
        from ..recipe import run_fog

        return run_fog(args)
    check_output_path(args.output)
    air = parse_floats(args.air, 3, "--air")
    if args.baseline:
        from ..baselines.fog import baseline

        left = io.read_image(args.left)
        opts = parse_settings(args.set)
        opts.setdefault("air", air)
        opts.setdefault("gamma_space", args.gamma_space)
        write_result(args.output, baseline(left, method=args.baseline, **opts), tone=args.tone)
        return 0
    if args.set:
        raise StereofxError("--set is for --baseline options; fog parameters have their own flags")
    # Parse everything cheap before the (possibly long) depth computation.
    from ..fog import BezierArc, FogRenderer, paint_mask

    arc = BezierArc.from_flat(parse_floats(args.arc, 8, "--arc"), extend=not args.no_extend) if args.arc else None
    height_fog, fit_ground = _height_fog(args.height_fog) if args.height_fog else (None, False)
    strokes = _strokes(args.strokes) if args.strokes else None
    pair = load_pair(args)
    left = pair.left
    calibrated = pair.calib is not None and not args.uncalibrated
    camera = pair.result.camera if calibrated else None
    texture = _texture(args.texture, left.shape) if args.texture else None
    mask = None
    if args.mask:
        mask = as_mask(io.read_mask(args.mask), "--mask", shape=left.shape)
    if strokes:
        mask = paint_mask(mask if mask is not None else left.shape[:2], pair.result.depth, strokes)
    renderer = FogRenderer(left, pair.result.depth, camera=camera, sigma_px=args.sigma, distance=args.distance,
                           sky_distance_m=args.sky_distance, gamma_space=args.gamma_space)
    if fit_ground:
        from ..camera import StereoCamera
        from ..fog import HeightFog

        cam = camera or StereoCamera.relative(left.shape[1], left.shape[0])
        height_fog = HeightFog.from_ground(pair.result.depth, cam, scale=renderer.scale, **height_fog)
    out = renderer.render(density_per_m=args.density, air=air, omega=args.omega, texture=texture, mask=mask, arc=arc,
                          height_fog=height_fog)
    write_result(args.output, out, tone=args.tone)
    return 0
