"""Bokeh gallery: renders every image of docs/bokeh.md into docs/img/bokeh/.

    .venv/bin/python benchmarks/gallery_bokeh.py                 # Motorcycle only
    .venv/bin/python benchmarks/gallery_bokeh.py --synth DIR     # + synthetic scenes (scene folders in DIR)
    .venv/bin/python benchmarks/gallery_bokeh.py --synth DIR --render   # render them first if missing

Synthetic scene folders come from ``stereofx synth`` (e.g. ``stereofx synth --families
portrait night_street --count 2 --size 480x320 --spp 16 --out DIR``); without ``--synth``
only the Motorcycle part is rebuilt. Motorcycle uses its ground-truth disparity with
holes filled by the scanline refinement (matching/refinement are evaluated elsewhere),
its calibrated field of view on a 36 mm sensor (a 48 mm lens), focus on the engine.
Images are written as 8-bit sRGB PNG, at most 480 px wide, linear results clipped.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
OUT = ROOT / "docs" / "img" / "bokeh"
WIDTH = 460
SYNTH_WIDTH = 400  # path-traced noise compresses badly


def save(name: str, image, *, width: int | None = None):
    import cv2

    from reference import io

    img = np.clip(np.asarray(image, np.float32), 0.0, 1.0)
    width = width or (WIDTH if name.startswith("motorcycle") else SYNTH_WIDTH)
    if img.shape[1] > width:
        h = int(round(img.shape[0] * width / img.shape[1]))
        img = cv2.resize(img, (width, h), interpolation=cv2.INTER_AREA)
    p = OUT / f"{name}.png"
    io.write_image(p, img)
    print(f"{p.relative_to(ROOT)}  {p.stat().st_size // 1024} KB", flush=True)
    return p


def coc_picture(coc, vmax):
    """CoC map as a grey ramp (white = vmax px), for display."""
    from reference.color import srgb_to_linear

    g = np.clip(np.asarray(coc, np.float32) / vmax, 0, 1)
    return srgb_to_linear(np.repeat(g[..., None], 3, axis=2))


def crop_zoom(image, y0, y1, x0, x1, factor=3):
    import cv2

    c = np.ascontiguousarray(image[y0:y1, x0:x1])
    return cv2.resize(c, ((x1 - x0) * factor, (y1 - y0) * factor), interpolation=cv2.INTER_NEAREST)


def motorcycle_part():
    from reference.baselines.bokeh import baseline
    from reference.bokeh import render_bokeh
    from reference.data import motorcycle
    from reference.refine import refine

    s = motorcycle()
    disp = refine(s.disparity, s.left, method="scanline")
    z = s.camera.depth(disp)
    fp = (330, 250)  # the engine
    common = dict(focus_point=fp, camera=s.camera, disparity=disp, seed=0)
    save("motorcycle_input", s.left)
    base = render_bokeh(s.left, z, f_number=1.0, **common)
    save("motorcycle_f1.0", base.image)
    save("motorcycle_coc_f1.0", coc_picture(base.coc_px, 12.0))
    for F in (2.0, 5.6):
        save(f"motorcycle_f{F:g}", render_bokeh(s.left, z, f_number=F, **common).image)
    save("motorcycle_f1.0_medium_format", render_bokeh(s.left, z, f_number=1.0, sensor_width_mm=54.0, **common).image)
    for name, spec in (("blades6", "blades:6:0:0.15"), ("heart", "heart"), ("star", "star")):
        save(f"motorcycle_f1.0_{name}", render_bokeh(s.left, z, f_number=1.0, aperture=spec,
                                                      sensor_width_mm=54.0, **common).image)
    save("motorcycle_f1.0_swirl", render_bokeh(s.left, z, f_number=1.0, swirl=0.7, sensor_width_mm=54.0,
                                               **common).image)
    # Occlusion: focus on the back shelves so the motorcycle is a blurred foreground; zoom on its
    # silhouette (headlight, handlebar, fork) with our rule + hidden background vs the thesis' rule.
    back = dict(common, focus_point=(600, 60))
    ours = render_bokeh(s.left, z, f_number=1.0, sensor_width_mm=54.0, **back).image
    thesis = render_bokeh(s.left, z, f_number=1.0, sensor_width_mm=54.0, occlusion="thesis", hidden=False,
                          **back).image
    gamma = render_bokeh(s.left, z, f_number=1.0, sensor_width_mm=54.0, gamma_space=True, **back).image
    save("motorcycle_focus_back", ours)
    box = (40, 240, 440, 680)
    save("motorcycle_zoom_input", crop_zoom(s.left, *box, factor=2))
    save("motorcycle_zoom_ours", crop_zoom(ours, *box, factor=2))
    save("motorcycle_zoom_thesis_rule", crop_zoom(thesis, *box, factor=2))
    save("motorcycle_zoom_gamma_space", crop_zoom(gamma, *box, factor=2))
    # Highlights: a night version (as in the star gallery: pixels whose every channel is ≥ ½ are
    # clipped to 1, the rest darkened ×0.08), focused on the back so the chrome's clipped glints
    # become out-of-focus light spots; restored (coloured, bright) vs not.
    clipped = (s.left * 2.0 >= 1.0).all(axis=2)
    night = np.where(clipped[..., None], 1.0, s.left * 0.08).astype(np.float32)
    save("motorcycle_night_input", night)
    for tag, kw in (("highlights", {}), ("no_highlights", dict(highlights=False)),
                    ("highlights_blades6", dict(aperture="blades:6:0:0.1")), ("highlights_heart", dict(aperture="heart"))):
        r = render_bokeh(night, z, f_number=1.0, sensor_width_mm=54.0, highlight_strength=0.3, **back, **kw)
        if tag == "highlights":
            print(f"  night: {len(r.highlights)} highlights restored", flush=True)
        save(f"motorcycle_night_{tag}", r.image)
    # Depth-free baseline (SPEC §7): matte = everything nearer than 1.25× the focus distance (GT depth):
    # the motorcycle and the floor in front of the shelves.
    zf = base.focus_depth_m
    alpha = (np.isfinite(z) & (z < zf * 1.25)).astype(np.float32)
    from scipy import ndimage

    alpha = ndimage.binary_opening(alpha > 0, iterations=2).astype(np.float32)
    phi = float(np.median(np.abs(render_bokeh(s.left, z, f_number=1.0, sensor_width_mm=54.0, highlights=False,
                                              **common).coc_px)[alpha < 0.5]))
    save("motorcycle_depth_free", baseline(s.left, method="depth-free", alpha=alpha, coc_px=phi))


def synth_part(folder: Path):
    """Per scene: input; ours next to each physically rendered bokeh reference (same parameters);
    then a shallow-focus set (focus at the 10th-percentile depth, f-number giving a largest CoC of
    6 % of the width) with apertures, swirl,
    highlights on/off and the depth-free baseline."""
    from reference import io
    from reference.baselines.bokeh import baseline
    from reference.bokeh import render_bokeh, signed_coc_px

    for scene_dir in sorted(p for p in folder.iterdir() if (p / "meta.json").exists()):
        sc = io.read_scene(scene_dir)
        name = scene_dir.name.split("-")[0]
        depth = sc.depth if sc.depth is not None else sc.camera.depth(sc.disparity)
        cam = (sc.meta or {}).get("camera", {})
        lens = dict(focal_length_mm=cam.get("focal_length_mm"), sensor_width_mm=cam.get("sensor_width_mm"))
        save(f"{name}_input", sc.left)
        for ref in (sc.meta or {}).get("references", []):
            if ref.get("effect") != "bokeh":
                continue
            p = ref["params"]
            stem = Path(ref["file"]).stem
            r = render_bokeh(sc.left, depth, f_number=p["f_number"], focus_depth_m=p["focus_depth_m"],
                             focal_length_mm=p.get("focal_length_mm", lens["focal_length_mm"]),
                             sensor_width_mm=p.get("sensor_width_mm", lens["sensor_width_mm"]),
                             aperture=p.get("aperture", "circle"), cat_eye=p.get("cat_eye"), camera=sc.camera,
                             disparity=sc.disparity, seed=0)
            save(f"{name}_{stem}_ours", r.image)
            if stem in sc.references:
                save(f"{name}_{stem}_reference", io.read_exr(sc.references[stem]))
            if stem.endswith("_0") and sc.scribbles is not None and r.coc_px.max() > 2:
                # The full pipeline, as `stereofx bokeh im0 im1 --scribbles scribbles0.png` runs it:
                # matching, matting-layered refinement, closed-form matte for the focus.
                from reference.pipeline import depth_from_pair
                from reference.refine.matting import closed_form_matte

                scr = sc.scribbles if sc.scribbles.dtype == np.uint8 else (sc.scribbles // 257).astype(np.uint8)
                est = depth_from_pair(sc.left, sc.right, camera=sc.camera, max_disparity=sc.max_disparity(),
                                      refine="matting-layered", refine_options={"scribbles": scr})
                matte = closed_form_matte(sc.left, scr)
                rp = render_bokeh(sc.left, est.depth, f_number=p["f_number"], alpha=matte,
                                  focal_length_mm=p.get("focal_length_mm", lens["focal_length_mm"]),
                                  sensor_width_mm=p.get("sensor_width_mm", lens["sensor_width_mm"]),
                                  camera=sc.camera, disparity=est.disparity, seed=0)
                save(f"{name}_{stem}_pipeline", rp.image)
                print(f"  {name}: pipeline (matched + matting-layered) focus {rp.focus_depth_m:.2f} m vs "
                      f"reference {p['focus_depth_m']:.2f} m", flush=True)
        fin = depth[np.isfinite(depth)]
        zf = float(np.percentile(fin, 10))
        # f-number such that the largest CoC is 6 % of the width (a strong, clearly visible blur).
        c1 = float(np.nanmax(np.abs(signed_coc_px(depth, f_number=1.0, focus_depth_m=zf, width_px=sc.left.shape[1],
                                                  focal_length_mm=lens["focal_length_mm"],
                                                  sensor_width_mm=lens["sensor_width_mm"]))))
        F = max(c1 / (0.06 * sc.left.shape[1]), 0.5)
        common = dict(f_number=F, focus_depth_m=zf, camera=sc.camera, disparity=sc.disparity, seed=0,
                      highlight_strength=0.3, **lens)
        print(f"{name}: focus {zf:.2f} m, f/{F:.2f}", flush=True)
        r = render_bokeh(sc.left, depth, **common)
        save(f"{name}_shallow", r.image)
        save(f"{name}_shallow_no_highlights", render_bokeh(sc.left, depth, highlights=False, **common).image)
        save(f"{name}_shallow_blades6", render_bokeh(sc.left, depth, aperture="blades:6:0:0.1", **common).image)
        save(f"{name}_shallow_heart", render_bokeh(sc.left, depth, aperture="heart", **common).image)
        save(f"{name}_shallow_swirl", render_bokeh(sc.left, depth, swirl=0.6, **common).image)
        if sc.alpha is not None:
            a = sc.alpha.astype(np.float32) / float(np.iinfo(sc.alpha.dtype).max)
            phi = float(np.median(r.coc_px[a < 0.5])) if (a < 0.5).any() else 0.0
            save(f"{name}_depth_free", baseline(sc.left, method="depth-free", alpha=a, coc_px=phi))


def overview():
    """docs/img/bokeh/overview.png: a labelled 3×2 grid of gallery images (for the README)."""
    import cv2

    tiles = [("motorcycle_input", "input"), ("motorcycle_f1.0_medium_format", "f/1.0, focus on the engine"),
             ("motorcycle_f1.0_swirl", "swirl (cat's eyes)"),
             ("motorcycle_night_no_highlights", "night, highlights off"),
             ("motorcycle_night_highlights", "night, highlights restored"),
             ("motorcycle_night_highlights_heart", "heart aperture")]
    tw = 264
    cells = []
    for name, label in tiles:
        im = cv2.imread(str(OUT / f"{name}.png"))
        if im is None:
            return
        im = cv2.resize(im, (tw, int(round(im.shape[0] * tw / im.shape[1]))), interpolation=cv2.INTER_AREA)
        cv2.rectangle(im, (0, 0), (tw, 18), (0, 0, 0), -1)
        cv2.putText(im, label, (4, 13), cv2.FONT_HERSHEY_SIMPLEX, 0.42, (255, 255, 255), 1, cv2.LINE_AA)
        cells.append(im)
    h = min(c.shape[0] for c in cells)
    cells = [c[:h] for c in cells]
    grid = np.concatenate([np.concatenate(cells[:3], axis=1), np.concatenate(cells[3:], axis=1)], axis=0)
    p = OUT / "overview.png"
    cv2.imwrite(str(p), grid, [cv2.IMWRITE_PNG_COMPRESSION, 9])
    print(f"{p.relative_to(ROOT)}  {p.stat().st_size // 1024} KB", flush=True)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--synth", type=Path, default=None, help="folder of synthetic scene folders")
    ap.add_argument("--no-motorcycle", action="store_true")
    ap.add_argument("--render", action="store_true",
                    help="first render the synthetic scenes into --synth (night_street seed 1, portrait seed 2, 480×320) if "
                         "they are not there yet (Mitsuba 3; minutes)")
    ap.add_argument("--spp", type=int, default=64, help="samples per pixel for --render (default 64)")
    args = ap.parse_args(argv)
    os.environ.setdefault("STEREOFX_QUIET", "1")
    OUT.mkdir(parents=True, exist_ok=True)
    if args.render:
        if args.synth is None:
            ap.error("--render needs --synth DIR")
        from synth.dataset import generate_scene

        for i, family in enumerate(("night_street", "portrait")):  # = stereofx synth --seed 1 --count 2
            folder = args.synth / f"{family}-{i + 1:05d}"
            if not (folder / "meta.json").exists():
                print(f"rendering {folder} …", flush=True)
                generate_scene(folder, family=family, seed=i + 1, width=480, height=320, spp=args.spp,
                               noise_floor=False)
    if not args.no_motorcycle:
        motorcycle_part()
    if args.synth is not None:
        synth_part(args.synth)
    overview()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
