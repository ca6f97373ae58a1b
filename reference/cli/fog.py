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
    stereofx fog scene/im0.png scene/im1.png -o fog.exr --model physical --visibility-m 150 --layer-top-m 40
    stereofx fog scene/im0.png scene/im1.png -o fog.png --model physical --sun 35,-20 --height-falloff 0.05

--model thesis (the default) is the thesis' Koschmieder mix with one fog colour (4.6)–(4.11);
--model physical is the fog layer lit by the sun and the sky of
:func:`reference.fog.physical.physical_fog` (issue 11), set with a photographer's
quantities (visibility in metres, the layer's height, the sun's direction or "auto"). It
needs metric depth: a calibration (calib.txt beside LEFT, or --calib).
"""

from __future__ import annotations

import argparse
from dataclasses import replace

import numpy as np

from ..errors import StereofxError
from ..params import DEFAULT_REFINE, FogParams, PhysicalFogParams, default_of
from .common import (GivenFlag, GivenStore, add_output_argument, add_pair_arguments, build_params, given,
                     load_pair, parse_auto_floats, parse_floats, parse_settings, refuse_other_model, write_result)

#: --density without a calibration when none is given, per median scene depth (issue 17): half
#: the light is lost at the median depth (τ = e^-0.7 ≈ 0.5), a fog that shows on any photo.
#: FogParams' 0.1 stays the default with a calibration, where it is per metre (visibility 39 m).
RELATIVE_DENSITY = 0.7

#: Short keys accepted by --height-fog, mapped to :class:`reference.fog.HeightFog` fields.
_HEIGHT_KEYS = {"falloff": "falloff_per_m", "camera_height": "camera_height_m", "h0": "h0_m", "pitch": "pitch_deg",
                "roll": "roll_deg", "horizon_row": "horizon_row"}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_pair_arguments(parser, default_refine=DEFAULT_REFINE["fog"],
                       refine_default_help=f"{DEFAULT_REFINE['fog']} with --model thesis, "
                                           f"{DEFAULT_REFINE['fog-physical']} with --model physical")
    add_output_argument(parser)
    density, air, omega = (default_of(FogParams, k) for k in ("density_per_m", "air", "omega"))

    parser.add_argument("--model", choices=("thesis", "physical"), default="thesis",
                        help="fog model: 'thesis' (default) mixes each pixel with one fog colour by Koschmieder's "
                             "law, thesis (4.6)-(4.11); 'physical' is a fog layer lit by the sun and the sky "
                             "(visibility, layer height, sun), issue 11; it needs a calibration")
    g = parser.add_argument_group("fog, thesis model (4.6)-(4.11) (--model thesis)")
    g.add_argument("--density", action=GivenStore, type=float, default=density, metavar="R",
                   help="optical density rho: per metre with a calibration (default "
                        f"{density:g}), per median scene depth without (default "
                        f"{RELATIVE_DENSITY:g}: half the light lost at the median depth)")
    g.add_argument("--air", action=GivenStore, default=",".join(f"{v:g}" for v in air), metavar="R,G,B",
                   help="air colour C_air, linear RGB (default %(default)s)")
    g.add_argument("--omega", action=GivenStore, type=float, default=omega, metavar="W",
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
    g.add_argument("--no-extend", action=GivenFlag, help="arc without horizontal end segments")
    g.add_argument("--height-fog", metavar="K=V,...",
                   help="exponential height fog: falloff (1/m), camera_height (m), h0 (m), pitch (deg), roll (deg), "
                        "horizon_row (px), e.g. falloff=0.5,camera_height=1.6; or ground=fit to take the camera's "
                        "height and tilt from a plane fitted to the bottom of the depth map, e.g. falloff=2,ground=fit")
    g.add_argument("--distance", action=GivenStore, choices=("ray", "z"), default=default_of(FogParams, "distance"),
                   help="path length along each ray (default) or the thesis' z-depth")
    g.add_argument("--sky-distance", action=GivenStore, type=float, default=default_of(FogParams, "sky_distance_m"),
                   metavar="M",
                   help="distance given to the sky (default: infinite, pure fog colour)")
    g.add_argument("--gamma-space", action=GivenFlag, help="thesis maths on sRGB-encoded values")
    parser.add_argument("--tone", choices=("clip", "reinhard"), default="clip",
                        help="output tone mapping (both models)")
    g.add_argument("--recipe", metavar="JSON", help="replay an edit exported by 'stereofx edit' (its parameters, "
                   "strokes and depth settings replace the options above)")
    _add_physical_arguments(parser)
    from .views import add_views_arguments

    add_views_arguments(parser)
    b = parser.add_argument_group("depth-free baseline (SPEC §7)")
    b.add_argument("--baseline", choices=("uniform", "gradient"),
                   help="render a depth-free haze instead (uses --air, --gamma-space and --set)")
    b.add_argument("--set", action="append", metavar="KEY=VALUE",
                   help="baseline option, e.g. amount=0.5 (uniform) or top=0.8, bottom=0, start=0, end=1 (gradient)")


#: options of the thesis model, refused with --model physical: dest -> flag
_THESIS_ONLY = {"density": "--density", "air": "--air", "omega": "--omega", "sigma": "--sigma", "texture": "--texture",
                "mask": "--mask", "strokes": "--strokes", "arc": "--arc", "no_extend": "--no-extend",
                "height_fog": "--height-fog", "distance": "--distance", "sky_distance": "--sky-distance",
                "gamma_space": "--gamma-space", "recipe": "--recipe", "baseline": "--baseline", "set": "--set"}
#: options of the physical model, refused with --model thesis: dest -> flag
_PHYSICAL_ONLY = {"visibility_m": "--visibility-m", "layer_top_m": "--layer-top-m",
                  "height_falloff": "--height-falloff", "camera_height_m": "--camera-height-m",
                  "pitch_deg": "--pitch-deg", "roll_deg": "--roll-deg", "sun": "--sun",
                  "sun_irradiance": "--sun-irradiance", "sky_radiance": "--sky-radiance", "albedo": "--albedo",
                  "no_glow": "--no-glow", "no_multiple_scattering": "--no-multiple-scattering",
                  "depth_precision": "--depth-precision", "exposure": "--exposure"}


def _add_physical_arguments(parser: argparse.ArgumentParser) -> None:
    D = {f: default_of(PhysicalFogParams, f) for f in ("visibility_m", "layer_top_m", "height_falloff_per_m",
                                                       "camera_height_m", "albedo")}
    p = parser.add_argument_group(
        "fog, physical model (--model physical; issue 11, reference.fog.physical.physical_fog)",
        "A fog layer over the ground, lit by the sun and the sky; surfaces are dimmed by the light the layer "
        "takes away and veiled by the light it scatters. Needs metric depth (a calibration). By default "
        "the depth from a pair is refined for this fog (--refine fog-transmittance: the fog of the mean "
        "transmittance of like-coloured neighbours, least error where the matched depth is uncertain).")
    p.add_argument("--visibility-m", type=float, default=None, metavar="V",
                   help="meteorological visibility at the ground (m): the distance at which a black object's "
                        "contrast drops to 2 %%, extinction 3.912/V per metre (default "
                        f"{D['visibility_m']:g})")
    p.add_argument("--layer-top-m", type=float, default=None, metavar="H",
                   help=f"height of the fog layer's top above the ground (m); clear air above (default "
                        f"{D['layer_top_m']:g})")
    p.add_argument("--height-falloff", type=float, default=None, metavar="K",
                   help="density falls as exp(-K·height), K per metre: 0 is a uniform layer, larger values a "
                        f"ground fog thinning upwards (default {D['height_falloff_per_m']:g})")
    p.add_argument("--camera-height-m", type=float, default=None, metavar="H",
                   help=f"camera height above the ground (m) (default {D['camera_height_m']:g})")
    p.add_argument("--pitch-deg", type=float, default=None, metavar="DEG",
                   help="camera tilt up from level (degrees) (default 0)")
    p.add_argument("--roll-deg", type=float, default=None, metavar="DEG", help="camera roll (degrees) (default 0)")
    p.add_argument("--sun", default=None, metavar="auto|ELEV,AZIM",
                   help="direction towards the sun: elevation above the horizon and azimuth from the view "
                        "direction, positive to the right, in degrees (e.g. 30,-45: 30° up, 45° to the left; "
                        "±180 behind); 'auto' (default) estimates it from the shading of the depth map's surfaces")
    p.add_argument("--sun-irradiance", default=None, metavar="auto|R,G,B",
                   help="sunlight falling on a surface facing the sun, linear RGB in the image's exposure "
                        "(a white surface facing the sun shows about this/π); 'auto' (default) from the "
                        "lit/shaded contrast")
    p.add_argument("--sky-radiance", default=None, metavar="auto|R,G,B",
                   help="brightness of the clear sky, linear RGB in the image's exposure; 'auto' (default) the "
                        "median of the sky pixels, or with no sky in the picture the colour of its brightest surfaces (a "
                        "rough guess: give R,G,B, and --sun, when you know them; without sky in view the estimated "
                        "light cost 11-14 dB on synthetic portraits, benchmarks/results/realism_fog_fast.md)")
    p.add_argument("--albedo", type=float, default=None, metavar="A",
                   help="share of the light a fog droplet scatters rather than absorbs, in [0, 1]: ~0.9-1 for "
                        f"water fog, lower for smoke or smog (default {D['albedo']:g})")
    p.add_argument("--no-glow", action="store_true",
                   help="no glow around light sources far brighter than the sky (lamps, the sun disc)")
    p.add_argument("--depth-precision", type=float, default=None, metavar="PX",
                   help="sub-pixel precision of the disparity (px): the surfaces' light is then an average over the "
                        "orientations a depth that precise allows (a phone pair cannot tell a far wall's tilt). "
                        "Default: the matcher's, 0.25, when the pair is matched here; none (the depth taken as "
                        "exact) with --disparity")
    p.add_argument("--exposure", choices=("auto", "keep"), default=None,
                   help="'auto' (default): re-exposed as a camera's metering would, the fogged photo's median "
                        "luminance brought to the clear photo's (a dense fog under a thick layer takes most of the "
                        "daylight: at the clear photo's exposure it is nearly black); 'keep': the clear photo's "
                        "exposure, the physical brightness (what the realism benchmark compares)")
    p.add_argument("--no-multiple-scattering", action="store_true",
                   help="single scattering only (light scattered once); by default the light scattered many "
                        "times inside the layer is approximated too")


def _thesis_conflicts(args) -> list[str]:
    """Thesis-model options the user gave (typed ones, or ones without a default)."""
    out = []
    for dest, flag in _THESIS_ONLY.items():
        v = getattr(args, dest, None)
        if given(args, dest) or (dest not in ("density", "air", "omega", "distance", "sky_distance", "gamma_space",
                                             "no_extend") and v not in (None, False, [])):
            out.append(flag)
    return out


#: PhysicalFogParams fields -> the options that set them (for its error messages)
_PHYSICAL_FLAGS = {"visibility_m": "--visibility-m", "layer_top_m": "--layer-top-m",
                   "height_falloff_per_m": "--height-falloff", "camera_height_m": "--camera-height-m",
                   "pitch_deg": "--pitch-deg", "roll_deg": "--roll-deg", "sun": "--sun",
                   "sun_irradiance": "--sun-irradiance", "sky_radiance": "--sky-radiance", "albedo": "--albedo",
                   "depth_precision_px": "--depth-precision"}


def _physical_options(args) -> PhysicalFogParams:
    """The physical model's params from the options given (checked by the dataclass; cheap)."""
    kw = {}
    for dest, field in (("visibility_m", "visibility_m"), ("layer_top_m", "layer_top_m"),
                        ("height_falloff", "height_falloff_per_m"), ("camera_height_m", "camera_height_m"),
                        ("pitch_deg", "pitch_deg"), ("roll_deg", "roll_deg"), ("albedo", "albedo"),
                        ("depth_precision", "depth_precision_px")):
        if getattr(args, dest) is not None:
            kw[field] = getattr(args, dest)
    if args.sun is not None:
        kw["sun"] = parse_auto_floats(args.sun, 2, "--sun")
    for dest, name in (("sun_irradiance", "--sun-irradiance"), ("sky_radiance", "--sky-radiance")):
        v = getattr(args, dest)
        if v is not None:
            kw[dest] = parse_auto_floats(v, 3, name, nonnegative=True)
    return build_params(PhysicalFogParams, _PHYSICAL_FLAGS, glow=not args.no_glow,
                        multiple_scattering=not args.no_multiple_scattering, **kw)


def _calibrated(args) -> bool:
    from pathlib import Path

    if getattr(args, "uncalibrated", False):
        return False
    return bool(args.calib) or (Path(args.left).parent / "calib.txt").exists()


def _run_physical(args) -> int:
    from ..effects import render

    bad = _thesis_conflicts(args)
    refuse_other_model(bad, "thesis model (or its depth-free baseline)",
                       "with --model physical use --visibility-m, --layer-top-m, --height-falloff, --sun … (see --help)"
                       + (f"; --density {args.density:g} per metre is --visibility-m {3.912 / args.density:.4g}"
                          if "--density" in bad and args.density > 0 else ""))
    from .common import check_depth_options, check_image_output, pair_size

    check_image_output(args.output)
    params = _physical_options(args)
    pair_size(args)
    check_depth_options(args)
    if not _calibrated(args):
        raise StereofxError("--model physical needs metric depth: give a calibration (calib.txt beside LEFT or "
                            "--calib), not --uncalibrated")
    from ..progress import progress

    if not given(args, "refine"):  # the physical model's own default (issue 23, DEFAULT_REFINE)
        args.refine = DEFAULT_REFINE["fog-physical"]
    # 'fog-transmittance' reads the fog's extinction and the camera (issue 23): refined once both are known
    fog_refine = args.refine == "fog-transmittance"
    if fog_refine:
        args.refine = "none"
    with progress(2, "physical fog") as bar:
        pair = load_pair(args)
        depth = pair.result.depth
        if fog_refine:
            from ..fog.physical import KOSCHMIEDER
            from ..pipeline import fog_refine_options
            from ..refine import refine

            cam = pair.result.camera
            d = refine(pair.result.raw, pair.left, method="fog-transmittance", right=pair.right,
                       **fog_refine_options(cam, KOSCHMIEDER / params.visibility_m))
            depth = cam.depth(d)
        nan = int(np.isnan(depth).sum())
        if nan:
            raise StereofxError(f"depth has {nan} invalid (NaN) pixels; the physical fog needs a dense depth — "
                                "refine the disparity (e.g. --refine segment-median)")
        bar.update(note="depth")
        if args.depth_precision is None and not getattr(args, "disparity", None):
            # matched here: its normals are as uncertain as the matcher's sub-pixel precision (issue 23)
            from ..stereo import SUBPIXEL_PRECISION_PX

            params = replace(params, depth_precision_px=SUBPIXEL_PRECISION_PX)
        try:
            out = render("fog", pair.left, depth, model="physical", camera=pair.result.camera, params=params).image
        except StereofxError as exc:  # name the command's options, not the function's keywords
            msg = str(exc)
            msg = msg.replace("=(r, g, b)", " R,G,B")
            for key, flag in _KEYWORD_FLAGS.items():
                msg = msg.replace(key, flag)
            raise StereofxError(msg) from None
        if (args.exposure or "auto") == "auto":
            from ..color import reexposed

            out = reexposed(out, pair.left)
        bar.update(note="fog")
    write_result(args.output, out, tone=args.tone)
    return 0


#: FogParams fields -> the options that set them (for its error messages)
_THESIS_FLAGS = {"density_per_m": "--density", "air": "--air", "omega": "--omega", "sigma_px": "--sigma",
                 "distance": "--distance", "sky_distance_m": "--sky-distance"}
#: physical_fog keywords -> the options that set them (for its error messages)
_KEYWORD_FLAGS = {"sky_radiance": "--sky-radiance", "sun_irradiance": "--sun-irradiance",
                  "visibility_m": "--visibility-m", "layer_top_m": "--layer-top-m",
                  "height_falloff_per_m": "--height-falloff", "camera_height_m": "--camera-height-m"}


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


def _strokes(path, shape=None):
    """The strokes of a JSON file, checked against the image size (count, points, radius, work)."""
    from .. import io
    from ..fog import Stroke
    from ..fog.brush import MAX_STROKES, check_stroke

    data = io.read_json(path)
    if isinstance(data, dict):
        data = data.get("strokes")
    if not isinstance(data, list):
        raise StereofxError(f"{path}: expected a list of strokes or {{'strokes': [...]}}")
    if len(data) > MAX_STROKES:
        raise StereofxError(f"--strokes {path}: at most {MAX_STROKES} strokes, got {len(data)}")
    strokes = [Stroke.from_dict(s) for s in data]
    if shape is not None:
        for i, s in enumerate(strokes):
            try:
                check_stroke(s, shape)
            except StereofxError as exc:
                raise StereofxError(f"--strokes {path}, stroke {i}: {exc}") from None
    return strokes


def _check_thesis_options(args):
    """Every option of the thesis model checked before any image is decoded or matched."""
    from .. import io
    from ..validation import blur_sigma
    from .common import check_depth_options, check_image_output, pair_size

    check_image_output(args.output)
    w, h = pair_size(args)
    check_depth_options(args)
    # the values FogParams checks, before anything is decoded; the blur also against the image size
    build_params(FogParams, _THESIS_FLAGS, density_per_m=args.density, omega=args.omega,
                 sky_distance_m=args.sky_distance, distance=args.distance)
    if args.sigma is not None:
        blur_sigma(args.sigma, (h, w), "--sigma")
    for flag, path in (("--texture", args.texture), ("--mask", args.mask)):
        if path:
            try:  # decoded here too (small, within the pixel limit): a corrupt file fails before matching
                io.image_size(path)
                io.read_mask(path) if flag == "--mask" else io.read_image(path, linear=False, gray=True)
            except StereofxError as exc:
                raise StereofxError(f"{flag}: {exc}") from None
    return w, h


def run(args) -> int:
    from .. import io
    from ..validation import as_mask

    if getattr(args, "views", "left") == "both" or getattr(args, "views_format", None):
        from .views import run_views  # --views both: both images, consistently (issue 22)

        return run_views("fog", args)
    if args.model == "physical":
        return _run_physical(args)
    refuse_other_model([flag for dest, flag in _PHYSICAL_ONLY.items() if getattr(args, dest, None) not in (None, False)],
                       "physical model", "add --model physical (the default --model thesis takes --density, --air, "
                       "--omega …)")
    if getattr(args, "recipe", None):
        from .recipe import run_fog
        from .common import check_image_output, pair_size

        check_image_output(args.output)
        pair_size(args)
        return run_fog(args)
    air = parse_floats(args.air, 3, "--air")
    if args.baseline:
        from ..baselines.fog import baseline
        from .common import check_image_output

        check_image_output(args.output)
        io.image_size(args.left)
        left = io.read_image(args.left)
        opts = parse_settings(args.set)
        opts.setdefault("air", air)
        opts.setdefault("gamma_space", args.gamma_space)
        write_result(args.output, baseline(left, method=args.baseline, **opts), tone=args.tone)
        return 0
    if args.set:
        raise StereofxError("--set is for --baseline options; fog parameters have their own flags")
    # Parse everything cheap before the (possibly long) depth computation.
    from ..effects import prepare
    from ..fog import BezierArc, paint_mask

    w, h = _check_thesis_options(args)
    arc = BezierArc.from_flat(parse_floats(args.arc, 8, "--arc"), extend=not args.no_extend) if args.arc else None
    height_fog, fit_ground = _height_fog(args.height_fog) if args.height_fog else (None, False)
    strokes = _strokes(args.strokes, (h, w)) if args.strokes else None
    pair = load_pair(args)
    left = pair.left
    calibrated = not pair.relative  # also False for a pair found unrectified and self-calibrated
    camera = pair.result.camera if calibrated else None
    density = args.density if (calibrated or given(args, "density")) else RELATIVE_DENSITY
    texture = _texture(args.texture, left.shape) if args.texture else None
    mask = None
    if args.mask:
        mask = as_mask(io.read_mask(args.mask), "--mask", shape=left.shape)
    if strokes:
        mask = paint_mask(mask if mask is not None else left.shape[:2], pair.result.depth, strokes)
    p = build_params(FogParams, _THESIS_FLAGS, density_per_m=density, air=air, omega=args.omega, sigma_px=args.sigma,
                     distance=args.distance, sky_distance_m=args.sky_distance, gamma_space=args.gamma_space, arc=arc)
    # prepared once, as the editor does: a ground fit needs the renderer's depth scale
    fog = prepare("fog", left, pair.result.depth, camera=camera, params=p, texture=texture, mask=mask)
    if fit_ground:
        from ..camera import StereoCamera
        from ..fog import HeightFog

        cam = camera or StereoCamera.relative(left.shape[1], left.shape[0])
        height_fog = HeightFog.from_ground(pair.result.depth, cam, scale=fog.engine.scale, **height_fog)
    out = fog.render(replace(p, height_fog=height_fog)).image
    write_result(args.output, out, tone=args.tone)
    return 0
