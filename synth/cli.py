"""Render synthetic stereo scenes with ground truth and physical references (Mitsuba 3).

Each scene becomes a folder ``OUT/<family>-<seed>/`` in the DESIGN.md format (im0/im1,
calib.txt, disp0GT.pfm, mask0nocc.png, disp1GT.pfm, depth0.pfm, hdr0/1.exr, alpha0.png,
scribbles0.png, lights.json, meta.json, gt/…). Batches run on Dask distributed: a local
cluster by default, an existing scheduler with ``--scheduler``. Complete folders are
skipped, so re-running resumes an interrupted batch.
"""

from __future__ import annotations

import sys

from reference.errors import StereofxError

FAMILY_NAMES = ("planes", "landscape", "portrait", "night_street")


def _size(text: str) -> tuple[int, int]:
    try:
        w, h = (int(v) for v in text.lower().replace("×", "x").split("x"))
    except ValueError:
        raise StereofxError(f"--size must be WxH (e.g. 320x240), got {text!r}") from None
    if w < 8 or h < 8:
        raise StereofxError(f"--size must be at least 8x8, got {text!r}")
    return w, h


def add_arguments(parser) -> None:
    parser.add_argument("--families", nargs="+", default=list(FAMILY_NAMES), metavar="FAMILY",
                        help=f"scene families, cycled (default: all: {', '.join(FAMILY_NAMES)})")
    parser.add_argument("--count", type=int, default=8, metavar="N", help="number of scenes (default 8)")
    parser.add_argument("--size", default="320x240", metavar="WxH", help="image size (default 320x240)")
    parser.add_argument("--spp", type=int, default=32, metavar="N", help="samples per pixel per render (default 32)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the first scene; scene i uses seed+i (default 0)")
    parser.add_argument("--out", default="out/synth", metavar="DIR", help="output folder (default out/synth)")
    parser.add_argument("--scheduler", default=None, metavar="ADDRESS",
                        help="address of a running Dask scheduler (tcp://host:port); default: a local cluster")
    parser.add_argument("--workers", type=int, default=1, metavar="N",
                        help="local cluster worker processes (default 1: each render already uses every core)")
    parser.add_argument("--no-noise-floor", action="store_true",
                        help="render each stochastic reference once (no noise-floor estimate)")
    parser.add_argument("--scene-option", action="append", default=[], metavar="FAMILY:KEY=VALUE",
                        help="an option of a family's builder, e.g. night_street:lens=tele (85 mm night bokeh); "
                             "repeatable")


def _scene_options(items) -> dict:
    """``["night_street:lens=tele", …]`` → ``{"night_street": {"lens": "tele"}}`` (values: number or text)."""
    from .scenes import FAMILIES

    out: dict = {}
    for item in items:
        fam, sep, kv = str(item).partition(":")
        key, eq, value = kv.partition("=")
        if not (sep and eq and key):
            raise StereofxError(f"--scene-option must be FAMILY:KEY=VALUE (e.g. night_street:lens=tele), got {item!r}")
        if fam not in FAMILIES:
            raise StereofxError(f"--scene-option {item!r}: unknown family {fam!r}; choose from {', '.join(FAMILIES)}")
        try:
            parsed = float(value)
        except ValueError:
            parsed = value
        out.setdefault(fam, {})[key] = parsed
    return out


def run(args) -> int:
    from .dataset import generate, plan
    from .variants import choose_variant

    w, h = _size(args.size)
    if args.spp < 1:
        raise StereofxError(f"--spp must be ≥ 1, got {args.spp}")
    if args.workers < 1:
        raise StereofxError(f"--workers must be ≥ 1, got {args.workers}")
    plan(args.families, args.count, args.seed)  # validates families and count before any cluster starts
    options = _scene_options(args.scene_option)
    if options:
        from .scenes import build_scene

        for fam, opts in options.items():  # a wrong option fails here, not in a worker
            try:
                build_scene(fam, seed=args.seed, width=w, height=h, **opts)
            except TypeError as exc:
                raise StereofxError(f"--scene-option: family {fam!r} does not take {sorted(opts)} ({exc})") from None
    if not args.scheduler:
        print(f"synth: Mitsuba variant {choose_variant()}", file=sys.stderr)
    results = generate(args.out, families=args.families, count=args.count, width=w, height=h, spp=args.spp,
                       seed=args.seed, scheduler=args.scheduler, workers=args.workers,
                       noise_floor=not args.no_noise_floor, scene_options=options)
    rendered = [r for r in results if r["status"] == "rendered"]
    skipped = len(results) - len(rendered)
    variants = sorted({r.get("variant") for r in rendered if r.get("variant")})
    total = sum(r["seconds"] for r in rendered)
    samples = sum(r.get("samples", 0) for r in rendered)
    line = f"synth: {len(rendered)} rendered, {skipped} skipped (complete) in {args.out}"
    if rendered:
        line += (f"; variant {', '.join(variants)}; {total / len(rendered):.1f} s/scene; "
                 f"{samples / max(total, 1e-9) / 1e6:.2f} M samples/s")
    print(line)
    return 0
