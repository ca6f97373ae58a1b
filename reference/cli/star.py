"""Depth-aware diffraction stars on the highlights of a photo, from a stereo pair: thesis ch. 6.

Examples::

    stereofx star im0.png im1.png -o stars.png --uncalibrated --blades 7 --strength 2
    stereofx star im0.png im1.png -o stars.png --disparity disp0GT.pfm --texture filter:4 --variations 2
    stereofx star im0.png im1.png -o base.png --baseline uniform

    stereofx star scene/im0.png scene/im1.png -o stars.exr --model physical --f-number 11 --tone none
    stereofx star im0.png im1.png -o stars.png --model physical --disparity d.pfm --pixel-pitch-um 4.3

Depth: self-calibrated matching for an uncalibrated pair (two hand-held shots,
``--uncalibrated``) or rectified matching, then joint-bilateral refinement (thesis §6.3);
or ``--disparity PFM``. Prints how many highlights got a star and which ones had no
valid depth of their own (they use the surrounding depth unless ``--fallback none``).

``--model thesis`` (the default) is the thesis' star (6.6–6.7): a peak-1 texture sized by
``sqrt(V_S)``. ``--model physical`` (issue 11, :func:`reference.star_physical.physical_star`)
recovers each clipped lamp's light from the clipped photo and its metric depth and spreads
it with the aperture's Fraunhofer PSF at the sensor's real pixel pitch: every star has the
same shape, its energy is the lamp's. It needs a calibration (calib.txt beside LEFT or
``--calib``) and the pixel pitch (``sensor_width_mm`` in calib.txt, or ``--pixel-pitch-um``).
"""

from __future__ import annotations

import dataclasses

from ..errors import StereofxError
# without --strength the largest star's edge is this fraction of the longer side (--strength 1: the thesis)
from ..star import AUTO_STAR_FRACTION  # noqa: F401  (also read by cli/views)
from ..params import DEFAULT_REFINE as _REFINE
from ..params import MAX_VARIATIONS, PhysicalStarParams, StarParams, default_of  # noqa: F401 (cli/views)
from .common import GivenFlag, GivenStore, build_params, given, refuse_other_model

DEFAULT_REFINE = _REFINE["star"]
#: StarParams / PhysicalStarParams fields -> the options that set them (for their error messages)
_FLAGS = {"strength": "--strength", "variations": "--variations", "tone": "--tone", "fallback": "--fallback",
          "luminance": "--luminance", "f_number": "--f-number", "blades": "--blades", "rotation_deg": "--rotation",
          "pixel_pitch_um": "--pixel-pitch-um", "psf_size": "--psf-size"}

#: options of the thesis model (and its baselines), refused with --model physical: dest -> flag
_THESIS_ONLY = {"texture": "--texture", "curvature": "--curvature", "strength": "--strength",
                "variations": "--variations", "seed": "--seed", "fallback": "--fallback",
                "gamma_space": "--gamma-space", "baseline": "--baseline", "star_size": "--star-size",
                "recipe": "--recipe"}
#: options of the physical model, refused with --model thesis: dest -> flag
_PHYSICAL_ONLY = {"f_number": "--f-number", "pixel_pitch_um": "--pixel-pitch-um", "psf_size": "--psf-size"}


def add_arguments(parser) -> None:
    from .common import add_output_argument, add_pair_arguments

    add_pair_arguments(parser, default_refine=DEFAULT_REFINE)
    add_output_argument(parser)
    parser.add_argument("--model", choices=("thesis", "physical"), default="thesis",
                        help="star model: 'thesis' (default) sizes a star texture by the highlight's luminance "
                             "from its depth, thesis (5.32), (6.6)-(6.7); 'physical' spreads each lamp's recovered "
                             "light with the aperture's Fraunhofer diffraction pattern, issue 11 (needs a "
                             "calibration and the pixel pitch)")
    g = parser.add_argument_group("star (both models; --blades and --rotation set the physical aperture too)")
    t = g.add_mutually_exclusive_group()
    t.add_argument("--texture", default=None, metavar="NAME|PATH",
                   help="star texture: blades:N[:rotation_deg[:curvature]] (physical, the default blades:6), "
                        "circle, filter:4|6|8, sparkle, snowflake, halo, burst, or an image file")
    t.add_argument("--blades", type=int, default=None, metavar="N",
                   help="physical star of an N-blade aperture (N even: N spikes, N odd: 2N)")
    g.add_argument("--rotation", type=float, default=default_of(PhysicalStarParams, "rotation_deg"), metavar="DEG",
                   help="blade rotation for --blades")
    g.add_argument("--curvature", action=GivenStore, type=float, default=0.0, metavar="C",
                   help="blade curvature in [0, 1] for --blades (thesis model)")
    g.add_argument("--strength", action=GivenStore, type=float, default=default_of(StarParams, "strength"), metavar="C",
                   help="C_intensity of (5.32); size ∝ sqrt(C). Default: chosen so that the largest star's edge "
                        f"is {AUTO_STAR_FRACTION * 100:g}%% of the image's longer side (give 1 for the thesis' value)")
    g.add_argument("--variations", action=GivenStore, type=int, default=default_of(StarParams, "variations"),
                   metavar="K",
                   help="rotated copies merged per star (6.8)")
    g.add_argument("--seed", action=GivenStore, type=int, default=0, metavar="S", help="seed of the variations")
    g.add_argument("--tone", choices=("clip", "reinhard", "none"), default=default_of(StarParams, "tone"),
                   help="clip to [0, 1], tone-map (Reinhard), or keep HDR (for EXR output)")
    g.add_argument("--fallback", action=GivenStore, choices=("median", "far", "none"),
                   default=default_of(StarParams, "fallback"),
                   help="depth for highlights without valid disparity ('none': no star, the thesis)")
    g.add_argument("--gamma-space", action=GivenFlag, help="add stars to sRGB-encoded values as the thesis did")
    g.add_argument("--luminance", choices=("depth", "thesis", "energy"), default=default_of(StarParams, "luminance"),
                   help="thesis model: 'depth' (default) sizes by V = C·C_color·d² (5.32) on every clipped lamp "
                        "from one pixel up (8-bit/JPEG clipping a few codes below 255 read too); 'thesis' is the "
                        "thesis' detection exactly (R=G=B=255, 4-connected, radius > 2 px, 5.26-5.27); 'energy' "
                        "(issue 17) sizes each lamp's star by a share of its recovered flux (needs no depth)")
    g.add_argument("--baseline", choices=("uniform", "random"), default=None,
                   help="depth-free baseline of SPEC §7 instead: uniform-sized stars on every clipped region, "
                        "or random-sized ones")
    g.add_argument("--star-size", type=float, default=None, metavar="PX",
                   help="edge length of the uniform baseline's stars (default 8%% of the width)")
    g.add_argument("--table", metavar="JSON", help="also write the highlight table (position, colour, depth source; "
                   "with --model physical the recovered lamps: radiance, flux, colour, source pixels)")
    g.add_argument("--recipe", metavar="JSON", help="replay an edit exported by 'stereofx edit' (its star section and "
                   "depth settings replace the options above)")
    p = parser.add_argument_group(
        "star, physical model (--model physical; issue 11, reference.star_physical.physical_star)",
        "Each clipped lamp's light, recovered from the photo and its depth, spread by the Fraunhofer diffraction "
        "pattern of an N-blade aperture at the sensor's real pixel pitch (same shape for every lamp; energy = "
        "the lamp's). Its scale: one λ/D of diffraction angle spans λ·N/pitch pixels.")
    p.add_argument("--f-number", type=float, default=None, metavar="N",
                   help=f"lens f-number: stars grow with N (default {default_of(PhysicalStarParams, 'f_number'):g})")
    p.add_argument("--pixel-pitch-um", type=float, default=None, metavar="P",
                   help="sensor pixel pitch in µm (default: sensor_width_mm in calib.txt / image width)")
    p.add_argument("--psf-size", type=int, default=None, metavar="PX",
                   help="edge of the diffraction pattern's window in px, made odd; light beyond it is dropped "
                        "(default max(15, width/8))")
    from .views import add_views_arguments

    add_views_arguments(parser)


def _texture_spec(args) -> str:
    if args.blades is not None:
        if args.blades < 3:
            raise StereofxError(f"--blades must be ≥ 3, got {args.blades}")
        if not (0.0 <= args.curvature <= 1.0):
            raise StereofxError(f"--curvature must be in [0, 1], got {args.curvature}")
        return f"blades:{args.blades}:{args.rotation:g}:{args.curvature:g}"
    if args.rotation or args.curvature:
        raise StereofxError("--rotation and --curvature go with --blades N (or put them in --texture blades:N:R:C)")
    return args.texture or default_of(StarParams, "texture")


def run(args) -> int:
    from .. import io
    from ..effects import render
    from ..star import get_texture
    from ..validation import check_same_size, positive
    from .common import check_depth_options, check_image_output, check_output_path, load_pair, pair_size, write_result

    if getattr(args, "views", "left") == "both" or getattr(args, "views_format", None):
        from .views import run_views  # --views both: both images, consistently (issue 22)

        return run_views("star", args)
    if args.model == "physical":
        return _run_physical(args)
    refuse_other_model([flag for dest, flag in _PHYSICAL_ONLY.items() if getattr(args, dest, None) is not None],
                       "physical model", "add --model physical (the default --model thesis takes --texture, "
                       "--strength, --variations …)")
    if getattr(args, "recipe", None):
        from .recipe import run_star

        check_image_output(args.output)
        pair_size(args)
        return run_star(args)
    out_path = check_image_output(args.output)
    table_path = check_output_path(args.table) if args.table else None
    w, h = pair_size(args)  # headers only: the pixel limit before anything is decoded
    check_depth_options(args)
    params = build_params(StarParams, _FLAGS, strength=args.strength, variations=args.variations, tone=args.tone,
                          fallback=args.fallback, gamma_space=args.gamma_space,
                          luminance=getattr(args, "luminance", default_of(StarParams, "luminance")))
    if args.star_size is not None and not (0 < args.star_size <= 4 * max(w, h)):
        raise StereofxError(f"--star-size must be in (0, {4 * max(w, h)}] px (4× the image's longer side), "
                            f"got {args.star_size:g}")
    spec = _texture_spec(args)
    texture = get_texture(spec)  # fail early on a bad texture
    params = dataclasses.replace(params, texture=texture)
    if args.baseline:
        from ..baselines.star import baseline

        left = io.read_image(args.left)
        check_same_size(left, io.read_image(args.right))
        opts = dict(texture=texture, seed=args.seed, variations=args.variations, tone=args.tone,
                    return_highlights=True)
        if args.baseline == "uniform" and args.star_size is not None:
            opts["size_px"] = positive(args.star_size, "--star-size")
        image, hs = baseline(left, method=args.baseline, **opts)
        if not hs:
            raise StereofxError(f"no clipped regions in {args.left}: nothing to put stars on")
        print(f"{args.baseline} baseline: {len(hs)} stars (no depth)")
    else:
        pair = load_pair(args)

        def stars(p, found=None):
            res = render("star", pair.left, pair.result.depth, camera=pair.result.camera, params=p, rng=args.seed,
                         disparity=pair.result.disparity, highlights=found)
            return res.image, res.info["highlights"]

        image, hs = stars(params)
        if hs and not given(args, "strength"):
            # size ∝ sqrt(C_intensity · V_S): rescale C so the largest star has the default size
            from ..star import auto_strength

            strength = auto_strength(hs, pair.left.shape, strength=args.strength)
            if strength is not None:
                # the same highlights again (their luminance is recomputed at the new strength): detecting
                # them reads every pixel several times, which at 12 MP is most of the command's time. The
                # energy model's luminances come with its detection, so it detects again.
                image, hs = stars(dataclasses.replace(params, strength=strength),
                                  None if params.luminance == "energy" else hs)
        if not hs:
            rule = ("4-connected R=G=B=255 regions of radius > 2 px passing the shape filter, SPEC §4"
                    if params.luminance == "thesis" else "clipped cores at or a few codes below 255; any size up to a 3x3 block, "
                    "larger ones round and under 3 % of the width")
            raise StereofxError(f"no clipped highlights in {args.left} ({rule}): nothing to put stars on")
        fell = [h for h in hs if h.depth_source == "fallback"]
        none = [h for h in hs if h.depth_source == "none"]
        lit = sum(1 for h in hs if h.luminance == h.luminance and h.luminance > 0)
        print(f"{len(hs)} highlights, {lit} stars; {len(fell)} used the surrounding depth, {len(none)} had no depth")
        for h in fell:
            print(f"  fallback depth: highlight {h.index} at ({h.x:.1f}, {h.y:.1f}), disparity {h.disparity:.2f} px")
        for h in none:
            print(f"  no depth, no star: highlight {h.index} at ({h.x:.1f}, {h.y:.1f})")
        if pair.result.raw is not pair.result.disparity:
            # The refinement filled holes: say which highlights had no valid raw disparity.
            from ..highlights import estimate_luminance

            raw = estimate_luminance(hs, pair.result.raw, fallback="none")
            filled = [h for h in raw if h.depth_source == "none"]
            for h in filled:
                print(f"  no raw disparity, depth from the {args.refine} refinement: highlight {h.index} "
                      f"at ({h.x:.1f}, {h.y:.1f})")
    if table_path is not None:
        from ..highlights import highlights_table

        io.write_json(table_path, {"texture": spec, "highlights": highlights_table(hs)})
    write_result(out_path, image, tone="clip")  # already tone-mapped; EXR keeps HDR with --tone none
    return 0


def _thesis_conflicts(args) -> list[str]:
    """Thesis-model options the user gave (typed ones, or ones without a default)."""
    out = []
    for dest, flag in _THESIS_ONLY.items():
        v = getattr(args, dest, None)
        typed = given(args, dest) if dest in ("curvature", "strength", "variations", "seed", "fallback",
                                             "gamma_space") else v not in (None, False)
        if typed:
            out.append(flag)
    return out


def _calibration_path(args):
    from pathlib import Path

    if args.calib:
        return Path(args.calib)
    beside = Path(args.left).parent / "calib.txt"
    return beside if beside.exists() else None


def _run_physical(args) -> int:
    """``--model physical``: :func:`reference.star_physical.physical_star` on the pair's left image."""
    import numpy as np

    from .. import io
    from ..effects import render
    from ..star_physical import default_psf_size
    from .common import check_depth_options, check_image_output, check_output_path, load_pair, pair_size, write_result

    refuse_other_model(_thesis_conflicts(args), "thesis model (or its depth-free baselines)",
                       "with --model physical use --blades, --rotation, --f-number, --pixel-pitch-um, --psf-size "
                       "(see --help)")
    out_path = check_image_output(args.output)
    table_path = check_output_path(args.table) if args.table else None
    w, h = pair_size(args)
    check_depth_options(args)
    given_kw = {k: v for k, v in (("blades", args.blades), ("f_number", args.f_number),
                                  ("pixel_pitch_um", args.pixel_pitch_um), ("psf_size", args.psf_size)) if v is not None}
    # HDR from the registry: the command's --tone (Reinhard per channel) is applied below
    params = build_params(PhysicalStarParams, _FLAGS, rotation_deg=args.rotation, tone="none", **given_kw)
    blades, f_number = params.blades, params.f_number
    if args.psf_size is not None and args.psf_size > 2 * max(w, h) + 1:  # the bound that needs the image size
        raise StereofxError(f"--psf-size must be in [3, {2 * max(w, h) + 1}] px (twice the image's longer side), "
                            f"got {args.psf_size}")
    calib_path = None if args.uncalibrated else _calibration_path(args)
    if calib_path is None:
        raise StereofxError("--model physical needs metric depth: give a calibration (calib.txt beside LEFT or "
                            "--calib), not --uncalibrated")
    if args.pixel_pitch_um is None and "sensor_width_mm" not in io.read_calib(calib_path):
        raise StereofxError(f"--model physical needs the sensor's pixel pitch: {calib_path} has no sensor_width_mm; "
                            "give --pixel-pitch-um P (µm)")
    pair = load_pair(args)
    width = pair.left.shape[1]
    size = default_psf_size(width) if args.psf_size is None else args.psf_size
    res = render("star", pair.left, pair.result.depth, model="physical", camera=pair.result.camera, params=params)
    image, est = res.image, res.info["lamps"]
    lamps = [e for e in est if e.method != "layers" or e.source_px > 0]
    if not lamps:
        raise StereofxError(f"none of the {len(est)} clipped regions of {args.left} looks like a light source (all lit "
                            "surface by their depth): no light to spread into stars")
    pitch = args.pixel_pitch_um or pair.result.camera.sensor_width_mm * 1000.0 / width
    from ..diffraction import pixels_per_lambda_over_d

    print(f"{len(est)} clipped regions, {len(lamps)} light sources; blades:{blades} at f/{f_number:g}, "
          f"{pitch:.3g} µm pixels ({pixels_per_lambda_over_d(550.0, f_number, pitch):.3g} px per λ/D at 550 nm), "
          f"{size | 1} px window")
    if table_path is not None:
        io.write_json(table_path, {"model": "physical", "blades": blades, "f_number": f_number,
                                   "rotation_deg": args.rotation, "pixel_pitch_um": pitch, "psf_size": size | 1,
                                   "lamps": [e.as_dict() for e in est]})
    if args.tone == "clip":
        image = np.clip(image, 0.0, 1.0)
    elif args.tone == "reinhard":
        image = image / (1.0 + image)
    write_result(out_path, image, tone="clip")  # tone applied above; EXR keeps HDR with --tone none
    return 0
