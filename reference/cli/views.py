"""``--views both`` for ``stereofx fog|bokeh|star``: the effect on both images of the pair (issue 22).

The left view decides (depth, masks, strokes, matte, focus, highlights) and the right view
gets the same through the disparity (:mod:`reference.views`); the right image is also
matched on its own, for the left-right check of the holes. Output (``--views-format``, or
the file extension): ``pair`` (default) writes ``OUT_left.EXT`` and ``OUT_right.EXT``;
``sbs`` one side-by-side image; ``anaglyph`` one red-cyan image; ``mpo`` (default for a
``.mpo`` name) the multi-picture file 3D cameras and viewers read.
"""

from __future__ import annotations

import numpy as np

from ..errors import StereofxError

__all__ = ["add_views_arguments", "run_views"]


def add_views_arguments(parser) -> None:
    from ..io import VIEW_FORMATS

    g = parser.add_argument_group("both views (3D displays, VR; issue 22)")
    g.add_argument("--views", choices=("left", "both"), default="left",
                   help="'left' (default): the effect on the left image; 'both': on both images, consistently "
                        "(the same fog on the same surface, one focus, the same star on each lamp)")
    g.add_argument("--views-format", choices=VIEW_FORMATS, default=None,
                   help="with --views both: 'pair' writes OUT_left.EXT and OUT_right.EXT (default), 'sbs' one "
                        "side-by-side image, 'anaglyph' one red-cyan image, 'mpo' a multi-picture file (default for "
                        "an OUT ending in .mpo)")


def _refuse(args, items) -> None:
    bad = [flag for dest, flag, off in items if getattr(args, dest, off) not in (off, None, False)]
    if bad:
        raise StereofxError(f"--views both renders the thesis model from the pair; it does not take "
                            f"{', '.join(bad)}")


def _tone(image, tone: str, path) -> np.ndarray:
    from pathlib import Path

    img = np.asarray(image, np.float32)
    if tone == "reinhard" and Path(path).suffix.lower() not in (".exr", ".pfm"):
        return img / (1.0 + img)
    return img


def run_views(effect: str, args) -> int:
    """Run ``effect`` ("fog", "bokeh", "star") on both views as ``args`` say; write them."""
    from .. import io
    from .common import check_output_path, load_pair, parse_floats

    if getattr(args, "views_format", None) is not None and args.views != "both":
        raise StereofxError("--views-format is for --views both")
    form = io.views_format(args.output, args.views_format)
    for p in io.view_paths(args.output, form):
        check_output_path(p)
    if getattr(args, "uncalibrated", False):
        raise StereofxError("--views both needs a rectified pair (the right view is reached through the "
                            "disparity); drop --uncalibrated")
    _refuse(args, [("model", "--model physical", "thesis"), ("baseline", "--baseline", None),
                   ("recipe", "--recipe", None)])
    if effect == "fog":
        out = _fog(args, load_pair, parse_floats)
    elif effect == "bokeh":
        out = _bokeh(args, load_pair, parse_floats)
    else:
        out = _star(args, load_pair)
    left, right = out
    io.write_views(args.output, left, right, form=form)
    return 0


def _matched_right(pair, args):
    from ..pipeline import default_max_disparity
    from ..views import match_right

    w = pair.left.shape[1]
    max_d = args.max_disparity or default_max_disparity(w, calib=pair.calib)
    if getattr(args, "disparity", None):
        return None  # a given left disparity: the right one comes from it alone
    return match_right(pair.left, pair.right, method=args.matcher, max_disparity=int(max_d))


def _fog(args, load_pair, parse_floats):
    from .. import io
    from ..fog import BezierArc
    from ..validation import as_mask
    from ..views import fog_views
    from .fog import _height_fog, _strokes, _texture

    _refuse(args, [(d, f, None) for d, f in (("visibility_m", "--visibility-m"), ("layer_top_m", "--layer-top-m"),
                                            ("sun", "--sun"), ("albedo", "--albedo"))])
    air = parse_floats(args.air, 3, "--air")
    arc = BezierArc.from_flat(parse_floats(args.arc, 8, "--arc"), extend=not args.no_extend) if args.arc else None
    height_fog, fit = _height_fog(args.height_fog) if args.height_fog else (None, False)
    if fit:
        raise StereofxError("--views both takes --height-fog with the camera pose given (falloff, camera_height, "
                            "pitch …), not ground=fit")
    strokes = _strokes(args.strokes) if args.strokes else None
    pair = load_pair(args)
    camera = pair.result.camera if pair.calib is not None else None
    texture = _texture(args.texture, pair.left.shape) if args.texture else None
    mask = as_mask(io.read_mask(args.mask), "--mask", shape=pair.left.shape) if args.mask else None
    v = fog_views(pair.left, pair.right, pair.result.disparity, disparity_right=_matched_right(pair, args),
                  camera=camera, mask=mask, texture=texture, strokes=strokes, density_per_m=args.density, air=air,
                  omega=args.omega, sigma_px=args.sigma, arc=arc, height_fog=height_fog, distance=args.distance,
                  sky_distance_m=args.sky_distance, gamma_space=args.gamma_space)
    return _tone(v.left, args.tone, args.output), _tone(v.right, args.tone, args.output)


def _bokeh(args, load_pair, parse_floats):
    from .. import aperture as ap
    from ..validation import positive
    from ..views import bokeh_views
    from .bokeh import _highlight_mode, _read_mask_for

    if args.f_number is None:
        raise StereofxError("--f-number is required")
    positive(args.f_number, "--f-number")
    if args.partial_occlusion:
        raise StereofxError("--views both renders the single-layer bokeh; drop --partial-occlusion")
    mode = _highlight_mode(args)
    if mode == "energy":
        raise StereofxError("--views both restores highlights by the thesis' rule (matched across views); use "
                            "--highlights thesis or none")
    focus_point = parse_floats(args.focus_point, 2, "--focus-point") if args.focus_point else None
    ap.get_aperture(args.aperture, 16)
    from .. import io

    shape = io.read_image(args.left).shape
    refine_options, alpha, scribbles = {}, None, None
    if args.scribbles:
        scribbles, _ = _read_mask_for(args.scribbles, shape, "--scribbles")
        if scribbles.dtype != np.uint8:
            scribbles = (scribbles // 257).astype(np.uint8)
        refine_options["scribbles"] = scribbles
    if args.alpha:
        _, alpha = _read_mask_for(args.alpha, shape, "--alpha")
        refine_options["alpha"] = alpha
    if args.refine is None:
        from ..refine import REFINERS
        from .bokeh import DEFAULT_REFINE

        args.refine = DEFAULT_REFINE if (DEFAULT_REFINE in REFINERS and refine_options) else "joint-bilateral"
    pair = load_pair(args, refine_options=refine_options)
    if scribbles is not None and alpha is None:
        from ..refine.matting import closed_form_matte

        alpha = closed_form_matte(pair.left, scribbles)
    v = bokeh_views(pair.left, pair.right, pair.result.disparity, disparity_right=_matched_right(pair, args),
                    camera=pair.result.camera, f_number=args.f_number, focus_depth_m=args.focus_depth,
                    focus_point=focus_point, alpha=alpha, highlights=mode == "thesis",
                    highlight_strength=args.highlight_strength, seed=args.seed, aperture=args.aperture,
                    swirl=args.swirl, occlusion=args.occlusion, hidden=not args.no_hidden,
                    gamma_space=args.gamma_space, thesis_form=args.thesis_coc, focal_length_mm=args.focal_length_mm,
                    equivalent_focal_length_mm=args.equivalent_focal_length_mm, sensor_width_mm=args.sensor_width_mm)
    return _tone(v.left, args.tone, args.output), _tone(v.right, args.tone, args.output)


def _star(args, load_pair):
    from ..star import get_texture
    from ..validation import positive
    from ..views import star_views
    from .star import _texture_spec

    _refuse(args, [("f_number", "--f-number", None), ("pixel_pitch_um", "--pixel-pitch-um", None),
                   ("psf_size", "--psf-size", None)])
    from . import star as star_cli
    from .common import given

    if getattr(args, "luminance", "depth") == "energy":  # depth/thesis: both size by V_S (5.32)
        raise StereofxError("--views both sizes the stars by the thesis' luminance (5.32), matched across the "
                            "views; drop --luminance energy")
    positive(args.strength, "--strength", allow_zero=True)
    limit = getattr(star_cli, "MAX_VARIATIONS", 64)
    if not 0 <= args.variations <= limit:
        raise StereofxError(f"--variations must be in [0, {limit}], got {args.variations}")
    spec = _texture_spec(args)
    get_texture(spec)
    pair = load_pair(args)
    kw = dict(disparity_right=_matched_right(pair, args), texture=spec, variations=args.variations, seed=args.seed,
              tone=args.tone, fallback=args.fallback, gamma_space=args.gamma_space)
    fraction = getattr(star_cli, "AUTO_STAR_FRACTION", None)
    if fraction and not given(args, "strength"):
        # as `stereofx star`: one C_intensity (for both views) so that the largest star has the default size
        kw["largest_star_px"] = fraction * max(pair.left.shape[:2])
    v = star_views(pair.left, pair.right, pair.result.disparity, strength=args.strength, **kw)
    hs_l, hs_r = v.info["highlights"]
    lit = sum(1 for h in hs_l if h.luminance == h.luminance and h.luminance > 0)
    if not hs_l:
        raise StereofxError(f"no clipped highlights in {args.left} or {args.right}: nothing to put stars on")
    m = v.info["matching"]
    print(f"{len(hs_l)} lamps, {lit} stars in the left view; {m['matched']} matched in both images, "
          f"{m['projected']} placed by their disparity, {m['hidden']} hidden in one view, {m['right_only']} found "
          "in the right image only")
    return v.left, v.right
