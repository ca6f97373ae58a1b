"""Depth-aware bokeh (lens blur) from a stereo pair: thesis §5.4.

Examples::

    stereofx bokeh im0.png im1.png -o out.png --f-number 1.4 --scribbles scribbles0.png
    stereofx bokeh im0.png im1.png -o out.png --f-number 2 --disparity disp0GT.pfm --focus-point 320,240 \\
        --aperture blades:6 --swirl 0.4
    stereofx bokeh im0.png im1.png -o base.png --f-number 2 --alpha alpha0.png --baseline depth-free
    stereofx bokeh im0.png im1.png -o out.exr --f-number 1.4 --alpha alpha0.png --partial-occlusion
    stereofx bokeh im0.png im1.png -o out.png --f-number 2 --highlights energy
    stereofx bokeh L.jpg R.jpg -o out.png --focus-point 1200,900                 # hand-held: 2 % of the side
    stereofx bokeh L.jpg R.jpg -o out.png --focus-point 1200,900 --f-number 2 --focus-distance-m 1.5

Without a calibration (issue 17) the camera is the EXIF's (else a phone's, see
:func:`reference.camera.camera_without_calibration`) and the relative depth is scaled so
the focused point sits at ``--focus-distance-m`` (EXIF ``SubjectDistance``, else 2 m):
``--f-number`` then blurs as that lens would. ``--max-blur-px`` sets the largest circle of
confusion in pixels instead; it is the default without a calibration (2 % of the longer
side), f/2 the default with one.

Clipped highlights are restored first: ``--highlights auto`` (default, issue 17:
:func:`reference.highlights_energy.recover_highlights` — the energy recovery on dark-keyed
images, nothing where the clipping can be lit surfaces), ``thesis`` by the thesis' rule
(5.32), ``energy`` by :func:`reference.highlights_energy.recover_energy` (issue 11: a clipped
lamp gets the energy a real lamp carries, from its size and the image's key), ``none`` keeps
them clipped. ``--partial-occlusion`` renders the matte's object and the background as two
layers (:func:`reference.bokeh.partial_occlusion.layered_bokeh`, issue 11) so the blurred
background shows behind the object's edges and through hair; the default is the thesis'
single-layer scatter (§5.4).
"""

from __future__ import annotations

import numpy as np

from ..errors import StereofxError

from ..params import DEFAULT_REFINE as _REFINE
from ..params import COMMAND_BOKEH_HIGHLIGHTS, F_NUMBER_MIN, BokehParams, default_of

DEFAULT_REFINE = _REFINE["bokeh"]
#: Blur when neither --f-number nor --max-blur-px is given (issue 17: a default that shows).
#: With a calibration, physical: BokehParams' f/2, a fast portrait lens. Without one the lens
#: and the scale are guesses, so the default is in image terms: the largest circle of
#: confusion is 2 % of the image's longer side (24 px on a 1200 px image).
DEFAULT_F_NUMBER = default_of(BokehParams, "f_number")
DEFAULT_MAX_BLUR_FRACTION = 0.02
#: BokehParams fields -> the options that set them (for its error messages)
_FLAGS = {"f_number": "--f-number", "max_blur_px": "--max-blur-px", "focus_depth_m": "--focus-depth",
          "focus_point": "--focus-point", "swirl": "--swirl", "highlight_strength": "--highlight-strength",
          "focal_length_mm": "--focal-length-mm", "equivalent_focal_length_mm": "--equivalent-focal-length-mm",
          "sensor_width_mm": "--sensor-width-mm"}


def add_arguments(parser) -> None:
    from .common import GivenStore, add_output_argument, add_pair_arguments

    add_pair_arguments(parser, default_refine=None)
    add_output_argument(parser)
    g = parser.add_argument_group("bokeh")
    blur = g.add_mutually_exclusive_group()
    blur.add_argument("--f-number", type=float, default=None, metavar="F",
                      help="f-number: the blur the lens gives (5.20). Without a calibration the lens is the EXIF's "
                           "(else a phone's) and the relative depth is scaled so the focused point sits at "
                           "--focus-distance-m. Default: f/2 with a calibration, --max-blur-px without")
    blur.add_argument("--max-blur-px", type=float, default=None, metavar="PX",
                      help="blur in image terms (as BokehMe's blur parameter): the largest circle of confusion in "
                           f"the image, pixels; default without a calibration: {DEFAULT_MAX_BLUR_FRACTION * 100:g}%% of "
                           "the longer side")
    g.add_argument("--recipe", metavar="JSON", help="replay an edit exported by 'stereofx edit' (its bokeh section, "
                   "scribbles and depth settings replace the options)")
    m = g.add_mutually_exclusive_group()
    m.add_argument("--scribbles", metavar="PNG", help="matting strokes (255 object, 0 background, 128 unmarked)")
    m.add_argument("--alpha", metavar="PNG", help="matte of the main object (8/16-bit)")
    f = g.add_mutually_exclusive_group()
    f.add_argument("--focus-depth", type=float, metavar="M", help="focus distance in metres")
    f.add_argument("--focus-point", metavar="X,Y", help="pixel to focus on")
    g.add_argument("--focus-distance-m", type=float, default=None, metavar="M",
                   help="without a calibration: how far the focused point is, metres (default: the EXIF's "
                        "SubjectDistance, else 2 m); relative depth is scaled to it so --f-number blurs as that lens "
                        "would")
    g.add_argument("--aperture", default=default_of(BokehParams, "aperture"),
                   help="circle | blades:N[:rotation_deg[:curvature]] | heart | star | drip | PATH (grayscale image)")
    g.add_argument("--swirl", type=float, default=default_of(BokehParams, "swirl"), metavar="S",
                   help="cat's-eye strength at the corners (0 off)")
    g.add_argument("--sensor-width-mm", type=float, default=None, metavar="W", help="sensor width (default 36)")
    lens = g.add_mutually_exclusive_group()
    lens.add_argument("--focal-length-mm", type=float, default=None, metavar="F",
                      help="actual focal length (default: the calibrated field of view)")
    lens.add_argument("--equivalent-focal-length-mm", type=float, default=None, metavar="F",
                      help="full-frame equivalent focal length")
    g.add_argument("--highlights", choices=("auto", "thesis", "energy", "none"), default=None,
                   help="how clipped highlights get back the light the sensor lost before blurring: 'auto' "
                        "(default, issue 17) 'energy' where the image is too dark for its clipping to be lit "
                        "surfaces (night), nothing elsewhere; 'thesis' the thesis' rule (5.32), brightness grows "
                        "with the disparity squared; 'energy' "
                        "a clipped lamp gets the energy of a real lamp (about 10^4 times the scene's average "
                        "brightness over its estimated area; issue 11), so its bokeh disc stays bright; 'none' "
                        "keeps them clipped")
    g.add_argument("--no-highlights", action="store_true", help="same as --highlights none (kept for old scripts)")
    g.add_argument("--highlight-strength", action=GivenStore, type=float,
                   default=default_of(BokehParams, "highlight_strength"), metavar="C",
                   help="C_intensity of (5.32), for --highlights thesis")
    g.add_argument("--partial-occlusion", action="store_true",
                   help="render the main object (the matte of --alpha or --scribbles, required) and the background "
                        "as two layers, as a real wide aperture sees around the object's edges: the blurred "
                        "background continues behind the silhouette and through hair (issue 11). Default: the "
                        "thesis' single-layer scatter (5.21)-(5.25)")
    g.add_argument("--occlusion", choices=("saturate", "thesis"), default=default_of(BokehParams, "occlusion"),
                   help="occlusion rule")
    g.add_argument("--no-hidden", action="store_true", help="do not extend the background behind foreground edges")
    g.add_argument("--gamma-space", action="store_true", help="blur sRGB-encoded values as the thesis did")
    g.add_argument("--thesis-coc", action="store_true", help="the thesis' printed CoC formula (w_SS²)")
    g.add_argument("--seed", type=int, default=0, help="seed for the highlight blur sizes")
    g.add_argument("--tone", choices=("clip", "reinhard"), default="clip", help="tone mapping of the HDR result")
    g.add_argument("--baseline", choices=("depth-free",), default=None,
                   help="render the depth-free baseline of SPEC §7 instead (needs --alpha or --scribbles)")
    from .views import add_views_arguments

    add_views_arguments(parser)


def _read_mask_for(path, shape, name):
    from .. import io
    from ..validation import as_mask, size_text

    m = io.read_mask(path)
    if m.shape != tuple(shape[:2]):
        raise StereofxError(f"{name} {path} is {size_text(m.shape)} but LEFT is {size_text(shape)}")
    return m, as_mask(m, name)


def _highlight_mode(args) -> str:
    """``--highlights`` with ``--no-highlights`` as an alias of ``none``; conflicting or stray options refused."""
    from .common import given

    mode = args.highlights
    if args.no_highlights:
        if mode not in (None, "none"):
            raise StereofxError(f"--no-highlights means --highlights none; it contradicts --highlights {mode}")
        mode = "none"
    mode = mode or COMMAND_BOKEH_HIGHLIGHTS
    if mode != "thesis" and given(args, "highlight_strength"):
        raise StereofxError(f"--highlight-strength is C_intensity of the thesis' rule (5.32); it does nothing with "
                            f"--highlights {mode}")
    if args.baseline and args.highlights is not None:
        raise StereofxError("--highlights chooses the depth-aware renderer's recovery; the depth-free baseline has "
                            "none")
    if mode == "thesis" and given(args, "highlight_strength"):
        from ..validation import positive

        positive(args.highlight_strength, "--highlight-strength", allow_zero=True)
    return mode


def _restore(pair, args, mode: str):
    """The left image with its clipped highlights restored as ``mode`` says (linear HDR)."""
    result = pair.result
    if mode == "none":
        return pair.left
    if mode == "auto":
        from ..highlights_energy import recover_highlights

        metric = pair.calib is not None and not args.uncalibrated
        raw = getattr(result, "raw", None)  # where the matcher found a disparity: filled holes are no evidence
        valid = ~np.isnan(raw) if raw is not None and np.shape(raw) == np.shape(result.depth) else None
        return recover_highlights(pair.left, depth=result.depth if metric else None,
                                  focal_px=result.camera.focal_px if metric else None, valid=valid)
    if mode == "energy":
        from ..highlights_energy import recover_energy

        metric = pair.calib is not None and not args.uncalibrated
        if metric:  # the source-size bound and the light cast around need metres
            return recover_energy(pair.left, depth=result.depth, focal_px=result.camera.focal_px)
        return recover_energy(pair.left)
    from ..highlights import restore_highlights

    restored, _ = restore_highlights(pair.left, result.disparity, strength=args.highlight_strength, seed=args.seed)
    return restored


def run(args) -> int:
    from .. import aperture as ap
    from ..refine import REFINERS
    from ..validation import positive
    from .common import (build_params, check_depth_options, check_image_output, load_pair, pair_size, parse_floats,
                         write_result)

    if getattr(args, "views", "left") == "both" or getattr(args, "views_format", None):
        from .views import run_views  # --views both: both images, consistently (issue 22)

        return run_views("bokeh", args)
    if getattr(args, "recipe", None):
        from .recipe import run_bokeh

        if args.partial_occlusion or args.highlights is not None:
            raise StereofxError("--recipe replays an edit with its own settings; drop --partial-occlusion/--highlights")
        check_image_output(args.output)
        pair_size(args)
        return run_bokeh(args)
    out_path = check_image_output(args.output)
    w, h = pair_size(args)  # from the headers: nothing decoded, the pixel limit applied
    check_depth_options(args)
    if args.f_number is not None:
        positive(args.f_number, "--f-number")
    if args.max_blur_px is not None:
        positive(args.max_blur_px, "--max-blur-px")
        if args.max_blur_px > 0.5 * min(w, h):  # render_bokeh's cap: a larger blur would not show
            raise StereofxError(f"--max-blur-px must be ≤ half the image's shorter side ({0.5 * min(w, h):g} px), "
                                f"got {args.max_blur_px:g}")
    if args.focus_distance_m is not None:
        positive(args.focus_distance_m, "--focus-distance-m")
        from pathlib import Path

        calibrated = (args.calib or (Path(args.left).parent / "calib.txt").exists()) and not args.uncalibrated
        if calibrated and args.focus_point:  # refused before matching; _blur_settings says why
            raise StereofxError("with a calibration the depth is in metres: --focus-point already sets the focus "
                                "distance; drop --focus-distance-m (or use it instead of --focus-point)")
    # no lens in air is faster than F_NUMBER_MIN; a smaller one would only grow the kernels without end
    if args.f_number is not None and args.f_number < F_NUMBER_MIN:
        raise StereofxError(f"--f-number must be ≥ {F_NUMBER_MIN:g} (the fastest a lens in air can be), "
                            f"got {args.f_number:g}")
    if args.focus_depth is not None:
        positive(args.focus_depth, "--focus-depth")
    focus_point = parse_floats(args.focus_point, 2, "--focus-point") if args.focus_point else None
    if focus_point is not None and not (0 <= focus_point[0] <= w - 1 and 0 <= focus_point[1] <= h - 1):
        raise StereofxError(f"--focus-point {focus_point[0]:g},{focus_point[1]:g} is outside the {w}×{h} image "
                            f"(x in 0…{w - 1}, y in 0…{h - 1})")
    ap.get_aperture(args.aperture, 16)  # fail early on a bad spec
    if args.swirl < 0 or not np.isfinite(args.swirl):
        raise StereofxError(f"--swirl must be ≥ 0, got {args.swirl}")
    if args.baseline and not (args.alpha or args.scribbles):
        raise StereofxError("--baseline depth-free needs the main object: give --alpha or --scribbles")
    mode = _highlight_mode(args)
    if args.partial_occlusion:
        if args.baseline:
            raise StereofxError("--partial-occlusion renders the depth-aware layers; it does not go with --baseline")
        if not (args.alpha or args.scribbles):
            raise StereofxError("--partial-occlusion needs the main object's matte: give --alpha PNG or "
                                "--scribbles PNG")

    left_shape = (h, w, 3)
    scribbles = alpha = None
    refine_options = {}
    if args.scribbles:
        scribbles, _ = _read_mask_for(args.scribbles, left_shape, "--scribbles")
        if scribbles.dtype != np.uint8:
            scribbles = (scribbles // 257).astype(np.uint8)
        refine_options["scribbles"] = scribbles
    if args.alpha:
        _, alpha = _read_mask_for(args.alpha, left_shape, "--alpha")
        refine_options["alpha"] = alpha
    if args.refine is None:
        with_matte = DEFAULT_REFINE in REFINERS and refine_options
        args.refine = DEFAULT_REFINE if with_matte else _REFINE["bokeh-without-matte"]
    pair = load_pair(args, refine_options=refine_options)
    result = pair.result
    if scribbles is not None and alpha is None:
        from ..refine.matting import closed_form_matte

        alpha = closed_form_matte(pair.left, scribbles)

    lens_kw = dict(focal_length_mm=args.focal_length_mm, equivalent_focal_length_mm=args.equivalent_focal_length_mm,
                   sensor_width_mm=args.sensor_width_mm)
    depth, f_number, focus_m = _blur_settings(args, pair, alpha=alpha, focus_point=focus_point)
    max_blur = _max_blur(args, pair)  # the registry derives the f-number that gives it
    # the thesis' rule restores inside the scatter; the others here (once, with the pair's
    # calibration deciding whether the depth is metric), then the effect renders without
    thesis = mode == "thesis" and not args.partial_occlusion
    params = build_params(BokehParams, _FLAGS, f_number=f_number, max_blur_px=max_blur, focus_depth_m=focus_m,
                          focus_point=focus_point, aperture=args.aperture, swirl=args.swirl,
                          highlights="thesis" if thesis else "none", highlight_strength=args.highlight_strength,
                          occlusion=args.occlusion, hidden=not args.no_hidden, gamma_space=args.gamma_space,
                          thesis_form=args.thesis_coc, **lens_kw)
    from ..effects import depth_free_blur_px, render

    if args.baseline:
        from ..baselines.bokeh import baseline

        phi = depth_free_blur_px(depth, camera=result.camera, params=params, alpha=alpha)
        image = baseline(pair.left, method=args.baseline, alpha=alpha, coc_px=phi, aperture=args.aperture)
    else:
        res = render("bokeh", pair.left if thesis else _restore(pair, args, mode), depth,
                     model="layered" if args.partial_occlusion else "thesis", camera=result.camera, params=params,
                     rng=args.seed, alpha=alpha, disparity=result.disparity)
        image = res.image
        _note_small_blur(args, res.info.get("coc_px"))
    write_result(out_path, image, tone=args.tone)
    return 0


#: Below this largest circle of confusion (px) an f-number's blur is hard to see at all.
VISIBLE_BLUR_PX = 2.0


def _note_small_blur(args, coc_px) -> None:
    """One line on stderr when the lens the user asked for barely blurs this photo (a phone's
    small sensor at f/2 blurs a background about a pixel at 12 MP: right, but surprising). A
    note on the result, not progress: like the rectification note it is not silenced by --quiet."""
    if args.f_number is None or coc_px is None:
        return
    c = np.asarray(coc_px, dtype=np.float32)
    largest = float(np.nanmax(c)) if np.isfinite(c).any() else 0.0
    if largest < VISIBLE_BLUR_PX:
        import sys

        print(f"stereofx bokeh: at f/{args.f_number:g} this lens blurs this photo by at most {largest:.1f} px (its "
              f"depth of field); --max-blur-px N sets the largest blur in pixels instead", file=sys.stderr)


def _max_blur(args, pair):
    """The blur in image terms (px) when the f-number is not given: --max-blur-px, or the
    default without a calibration; ``None`` when the f-number sets the blur."""
    if args.f_number is not None or (args.max_blur_px is None and not pair.relative):
        return None
    return args.max_blur_px if args.max_blur_px is not None else DEFAULT_MAX_BLUR_FRACTION * max(pair.left.shape[:2])


def _blur_settings(args, pair, *, alpha, focus_point):
    """``(depth, f_number, focus_depth_m)`` for the renderer (issue 17).

    Relative depth (no calibration) is scaled so the focused point sits at the focus
    distance (--focus-distance-m, --focus-depth, the EXIF's SubjectDistance, else 2 m).
    ``f_number`` is --f-number or the default; with --max-blur-px (or the uncalibrated
    default, :func:`_max_blur`) the registry derives the f-number that gives that blur.
    """
    from ..bokeh.coc import scale_relative_depth
    from ..camera import DEFAULT_FOCUS_DISTANCE_M

    result = pair.result
    depth, focus_m = result.depth, args.focus_depth
    if pair.relative:
        exif_d = getattr(pair.exif, "subject_distance_m", None)
        dist = args.focus_distance_m or args.focus_depth or exif_d or DEFAULT_FOCUS_DISTANCE_M
        depth, _ = scale_relative_depth(depth, focus_distance_m=dist, focus_point=focus_point, alpha=alpha)
        focus_m = dist
    elif args.focus_distance_m is not None:
        if focus_point is not None:
            raise StereofxError("with a calibration the depth is in metres: --focus-point already sets the focus "
                                "distance; drop --focus-distance-m (or use it instead of --focus-point)")
        focus_m = args.focus_distance_m
    return depth, DEFAULT_F_NUMBER if args.f_number is None else args.f_number, focus_m
