"""Depth-aware diffraction stars on the highlights of a photo, from a stereo pair: thesis ch. 6.

Examples::

    stereofx star im0.png im1.png -o stars.png --uncalibrated --blades 7 --strength 2
    stereofx star im0.png im1.png -o stars.png --disparity disp0GT.pfm --texture filter:4 --variations 2
    stereofx star im0.png im1.png -o base.png --baseline uniform

Depth: self-calibrated matching for an uncalibrated pair (two hand-held shots,
``--uncalibrated``) or rectified matching, then joint-bilateral refinement (thesis §6.3);
or ``--disparity PFM``. Prints how many highlights got a star and which ones had no
valid depth of their own (they use the surrounding depth unless ``--fallback none``).
"""

from __future__ import annotations

from ..errors import StereofxError

DEFAULT_REFINE = "joint-bilateral"


def add_arguments(parser) -> None:
    from .common import add_output_argument, add_pair_arguments

    add_pair_arguments(parser, default_refine=DEFAULT_REFINE)
    add_output_argument(parser)
    g = parser.add_argument_group("star")
    t = g.add_mutually_exclusive_group()
    t.add_argument("--texture", default=None, metavar="NAME|PATH",
                   help="star texture: blades:N[:rotation_deg[:curvature]] (physical, the default blades:6), "
                        "circle, filter:4|6|8, sparkle, snowflake, halo, burst, or an image file")
    t.add_argument("--blades", type=int, default=None, metavar="N",
                   help="physical star of an N-blade aperture (N even: N spikes, N odd: 2N)")
    g.add_argument("--rotation", type=float, default=0.0, metavar="DEG", help="blade rotation for --blades")
    g.add_argument("--curvature", type=float, default=0.0, metavar="C", help="blade curvature in [0, 1] for --blades")
    g.add_argument("--strength", type=float, default=1.0, metavar="C", help="C_intensity of (5.32); size ∝ sqrt(C)")
    g.add_argument("--variations", type=int, default=0, metavar="K", help="rotated copies merged per star (6.8)")
    g.add_argument("--seed", type=int, default=0, metavar="S", help="seed of the variations")
    g.add_argument("--tone", choices=("clip", "reinhard", "none"), default="clip",
                   help="clip to [0, 1], tone-map (Reinhard), or keep HDR (for EXR output)")
    g.add_argument("--fallback", choices=("median", "far", "none"), default="median",
                   help="depth for highlights without valid disparity ('none': no star, the thesis)")
    g.add_argument("--gamma-space", action="store_true", help="add stars to sRGB-encoded values as the thesis did")
    g.add_argument("--baseline", choices=("uniform", "random"), default=None,
                   help="depth-free baseline of SPEC §7 instead: uniform-sized stars on every clipped region, "
                        "or random-sized ones")
    g.add_argument("--star-size", type=float, default=None, metavar="PX",
                   help="edge length of the uniform baseline's stars (default 8%% of the width)")
    g.add_argument("--table", metavar="JSON", help="also write the highlight table (position, colour, depth source)")
    g.add_argument("--recipe", metavar="JSON", help="replay an edit exported by 'stereofx edit' (its star section and "
                   "depth settings replace the options above)")


def _texture_spec(args) -> str:
    if args.blades is not None:
        if args.blades < 3:
            raise StereofxError(f"--blades must be ≥ 3, got {args.blades}")
        if not (0.0 <= args.curvature <= 1.0):
            raise StereofxError(f"--curvature must be in [0, 1], got {args.curvature}")
        return f"blades:{args.blades}:{args.rotation:g}:{args.curvature:g}"
    if args.rotation or args.curvature:
        raise StereofxError("--rotation and --curvature go with --blades N (or put them in --texture blades:N:R:C)")
    return args.texture or "blades:6"


def run(args) -> int:
    from .. import io
    from ..star import get_texture, star
    from ..validation import check_same_size, positive
    from .common import check_output_path, load_pair, write_result

    if getattr(args, "recipe", None):
        from ..recipe import run_star

        return run_star(args)
    out_path = check_output_path(args.output)
    table_path = check_output_path(args.table) if args.table else None
    positive(args.strength, "--strength", allow_zero=True)
    if args.variations < 0:
        raise StereofxError(f"--variations must be ≥ 0, got {args.variations}")
    spec = _texture_spec(args)
    texture = get_texture(spec)  # fail early on a bad texture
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
        image, hs = star(pair.left, pair.result.disparity, texture=texture, strength=args.strength,
                         variations=args.variations, seed=args.seed, tone=args.tone, fallback=args.fallback,
                         gamma_space=args.gamma_space, return_highlights=True)
        if not hs:
            raise StereofxError(f"no clipped highlights in {args.left} (4-connected R=G=B=max regions passing the "
                                "shape filter, SPEC §4): nothing to put stars on")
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
