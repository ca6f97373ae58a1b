"""Star-effect gallery: textures, strengths, variations, baselines on real and synthetic pairs.

Run:  .venv/bin/python benchmarks/gallery_star.py [--scene DIR | --no-synth] [--spp 64]

Writes PNGs to ``docs/img/star/``:

- Motorcycle (Middlebury 2014, real): a night version — everything darkened ×0.08 except the
  spots that clip when the photo is exposed 2× longer (they are set to 1.0, as a camera
  would store them) — with the **ground-truth disparity** (its holes are left invalid, so
  highlights there use the neighbourhood fallback and are marked in the overlay);
- a synthetic night street rendered by ``synth`` (Mitsuba 3) with its ground-truth
  disparity, next to the physically rendered star reference (HDR emitters ⊛ Fraunhofer
  PSF); rendered here unless ``--scene`` names an existing scene folder.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

MAX_W = 560


def save(out: Path, name: str, image, *, encoded: bool = False) -> str:
    import cv2

    from reference import io

    img = np.asarray(image, np.float32)
    if img.shape[1] > MAX_W:
        h = int(round(img.shape[0] * MAX_W / img.shape[1]))
        img = cv2.resize(img, (MAX_W, h), interpolation=cv2.INTER_AREA)
    path = out / f"{name}.png"
    io.write_image(path, img, encoded=encoded)
    return path.name


def _night(image):
    clipped = (image * 2.0 >= 1.0).all(axis=2)
    return np.where(clipped[..., None], 1.0, image * 0.08).astype(np.float32)


def night_motorcycle(*, right: bool = False):
    from reference.data import motorcycle

    s = motorcycle()
    if right:
        return _night(s.left), _night(s.right), s.disparity
    return _night(s.left), s.disparity


def highlight_overlay(image, highlights):
    """sRGB picture with a circle per highlight: green = own depth, orange = fallback, red = none."""
    import cv2

    from reference.color import linear_to_srgb

    enc = (linear_to_srgb(np.clip(image, 0, 1)) * 255).astype(np.uint8)[..., ::-1].copy()
    colours = {"region": (80, 220, 80), "fallback": (0, 160, 255), "none": (60, 60, 255)}
    for h in highlights:
        cv2.circle(enc, (int(round(h.x)), int(round(h.y))), int(round(h.radius_px * 2 + 3)),
                   colours.get(h.depth_source, (255, 255, 255)), 1, cv2.LINE_AA)
    return enc[..., ::-1].astype(np.float32) / 255.0


def texture_sheet(names, size=127):
    from reference.star import get_texture

    tiles = [np.clip(get_texture(n, size=size), 0, 1) for n in names]
    return np.concatenate(tiles, axis=1)


def motorcycle_gallery(out: Path) -> list:
    import dataclasses

    from reference.baselines.star import baseline
    from reference.highlights import estimate_luminance
    from reference.star import star

    img, disp = night_motorcycle()
    items = []

    def add(name, image, caption, **kw):
        items.append((save(out, name, image, **kw), caption))

    add("moto_input", img, "input: night version of Motorcycle (brightest spots clipped)")
    base, hs = star(img, disp, texture="blades:6", strength=2.0, return_highlights=True)
    add("moto_highlights", highlight_overlay(img, hs), "registered highlights (green: own depth, orange: fallback)",
        encoded=False)
    add("moto_blades6", base, "physical 6-blade star (6 spikes), strength 2")
    add("moto_blades7", star(img, disp, texture="blades:7", strength=2.0), "physical 7-blade star (14 spikes)")
    add("moto_blades8_curved", star(img, disp, texture="blades:8:0:0.4", strength=2.0),
        "8 curved blades (curvature 0.4): weaker spikes")
    add("moto_filter4", star(img, disp, texture="filter:4", strength=2.0), "4-point star filter")
    add("moto_snowflake", star(img, disp, texture="snowflake", strength=2.0), "non-realistic: snowflake")
    for c in (0.5, 8.0):
        add(f"moto_strength_{c:g}", star(img, disp, texture="blades:6", strength=c), f"strength C = {c:g}")
    add("moto_variations", star(img, disp, texture="filter:4", strength=2.0, variations=3, seed=1),
        "4-point filter with 3 seeded rotated copies (6.8)")
    add("moto_reinhard", star(img, disp, texture="blades:6", strength=8.0, tone="reinhard"),
        "strength 8, Reinhard tone mapping instead of clipping")
    add("moto_thesis_gamma", star(img, disp, texture="blades:6", strength=2.0, gamma_space=True),
        "thesis switch: stars added to sRGB-encoded values")
    add("moto_baseline_uniform", baseline(img, method="uniform", texture="blades:6"),
        "baseline: uniform stars on every clipped region (tutorials)")
    add("moto_baseline_random", baseline(img, method="random", texture="blades:6", seed=0),
        "baseline: random-sized stars (Fig. 6.11)")
    # The whole pipeline from the pair alone: self-calibration (uncalibrated, §6.3), SGM,
    # joint-bilateral refinement, disparity sampled at the highlights.
    from reference.pipeline import depth_from_pair

    left, right, _ = night_motorcycle(right=True)
    res = depth_from_pair(left, right, uncalibrated=True, max_disparity=64, refine="joint-bilateral")
    matched, hs_m = star(left, res.disparity, texture="blades:6", strength=2.0, return_highlights=True)
    add("moto_uncalibrated", matched, "depth from the pair alone: self-calibration + SGM + joint bilateral")
    raw_sources = estimate_luminance(hs_m, res.raw, fallback="none")
    add("moto_uncalibrated_highlights", highlight_overlay(left, [
        dataclasses.replace(h, depth_source="fallback" if r.depth_source == "none" else h.depth_source)
        for h, r in zip(hs_m, raw_sources)]), "highlights without valid matched disparity (orange)")
    names = ["blades:5", "blades:6", "blades:7", "blades:8:0:0.4", "circle", "filter:4", "filter:6", "filter:8",
             "sparkle", "snowflake", "halo", "burst"]
    add("textures", np.concatenate([texture_sheet(names[:6]), texture_sheet(names[6:])], axis=0),
        "textures: " + ", ".join(names))
    fallback = [h for h in hs if h.depth_source == "fallback"]
    report = {"highlights": len(hs), "fallback": [[round(h.x, 1), round(h.y, 1)] for h in fallback],
              "disparity": "Middlebury ground truth (holes left invalid → neighbourhood fallback)",
              "uncalibrated": {"report": res.report, "highlights": len(hs_m),
                               "no_matched_disparity": [[round(h.x, 1), round(h.y, 1)] for h, r in
                                                        zip(hs_m, raw_sources) if r.depth_source == "none"]}}
    return items, report


def synthetic_gallery(out: Path, scene_dir: Path) -> tuple:
    from reference import io
    from reference.baselines.star import baseline
    from reference.star import star

    scene = io.read_scene(scene_dir)
    img, disp = scene.left, scene.disparity
    items = []

    def add(name, image, caption, **kw):
        items.append((save(out, name, image, **kw), caption))

    add("synth_input", img, "synthetic night street (Mitsuba 3), 8-bit clipped left view")
    refs = [r for r in scene.meta.get("references", []) if r.get("effect") == "star"]
    # The scene's disparities are small (a few px at 480 px): pick C_intensity so that the
    # nearest registered light gets a star 35 % of the width wide (a user's choice, stated).
    from reference.highlights import estimate_luminance, find_highlights

    d_near = max([h.disparity for h in estimate_luminance(find_highlights(img), disp)
                  if np.isfinite(h.disparity)] or [1.0])
    strength = float((0.35 * img.shape[1] / max(d_near, 1e-3)) ** 2)
    report = {"scene": scene_dir.name, "strength": strength, "references": []}
    for ref in refs:
        p = ref["params"]
        spec = f"blades:{int(p['blades'])}:{float(p.get('rotation_deg', 0.0)):g}"
        ours, hs = star(img, disp, texture=spec, strength=strength, return_highlights=True)
        add(f"synth_{ref['id']}_ours", ours, f"ours, {spec}, GT disparity, strength {strength:.0f}")
        png = scene_dir / "gt" / f"{ref['id']}.png"
        exr = scene_dir / "gt" / f"{ref['id']}.exr"
        if png.exists() or exr.exists():
            gt = io.read_image(exr if exr.exists() else png)
            add(f"synth_{ref['id']}_reference", gt, f"physical reference: HDR emitters ⊛ PSF of {p['blades']} "
                                                    f"blades at f/{p['f_number']:g}")
        report["references"].append({"id": ref["id"], "params": p, "highlights": len(hs),
                                     "fallback": sum(h.depth_source == "fallback" for h in hs)})
    report["registration_vs_lights"] = compare_with_lights(scene_dir, estimate_luminance(find_highlights(img), disp))
    add("synth_baseline_uniform", baseline(img, method="uniform", texture="blades:6"), "baseline: uniform")
    add("synth_baseline_random", baseline(img, method="random", texture="blades:6", seed=0), "baseline: random")
    return items, report


EXPECTED_CLASS = {"sodium": "yellow", "amber": "yellow", "red": "red", "green": "green", "cool": "other",
                  "white": "other"}


def compare_with_lights(scene_dir: Path, highlights) -> dict:
    """Registered highlights against the scene's true emitters (``lights.json``): which lamps
    were found, whether the colour class is right, and whether ``V_S`` orders the lamps
    like their true irradiance at the camera (∝ radiance · radius² / depth²)."""
    from scipy.stats import spearmanr

    from reference import io

    lights = io.read_json(scene_dir / "lights.json")
    lights = lights if isinstance(lights, list) else lights.get("lights", [])
    rows = []
    for light in lights:
        if not (light.get("visible", True) and light.get("in_frame", True)):
            continue
        x, y = light["centroid_px"]
        near = [h for h in highlights if np.hypot(h.x - x, h.y - y) <= max(3.0, 1.5 * light["radius_px"])]
        h = min(near, key=lambda h: np.hypot(h.x - x, h.y - y)) if near else None
        true_e = float(np.mean(light["radiance"]) * light["radius_m"] ** 2 / light["depth_m"] ** 2)
        rows.append({"name": light["name"], "colour": light.get("color_name"), "found": h is not None,
                     "class": None if h is None else h.color_class,
                     "class_ok": None if h is None else h.color_class == EXPECTED_CLASS.get(light.get("color_name")),
                     "luminance": None if h is None else float(h.luminance), "true_irradiance": true_e})
    found = [r for r in rows if r["found"] and np.isfinite(r["luminance"])]
    rho = float(spearmanr([r["luminance"] for r in found], [r["true_irradiance"] for r in found])[0]) \
        if len(found) >= 3 else float("nan")
    return {"lights": len(rows), "found": sum(r["found"] for r in rows),
            "class_correct": sum(bool(r["class_ok"]) for r in rows),
            "spearman_luminance_vs_true_irradiance": rho,
            "false_highlights": max(0, len(highlights) - sum(r["found"] for r in rows)), "per_light": rows}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", default=str(ROOT / "docs" / "img" / "star"))
    ap.add_argument("--scene", help="an existing synthetic night-street scene folder (default: render one)")
    ap.add_argument("--no-synth", action="store_true", help="Motorcycle only")
    ap.add_argument("--spp", type=int, default=64, help="samples per pixel when rendering the synthetic scene")
    args = ap.parse_args(argv)
    os.environ.setdefault("STEREOFX_QUIET", "1")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    items, report = motorcycle_gallery(out)
    print(f"motorcycle: {len(items)} images in {time.perf_counter() - t0:.1f} s", file=sys.stderr)
    if not args.no_synth:
        scene = Path(args.scene) if args.scene else None
        if scene is None:
            from synth.dataset import generate_scene
            from synth.scenes import build_scene

            scene = Path(tempfile.mkdtemp(prefix="stereofx-star-gallery-")) / "night_street"
            desc = build_scene("night_street", seed=0, width=480, height=320)
            refs = [r for r in desc["references"] if r["effect"] == "star"]
            t1 = time.perf_counter()
            generate_scene(scene, family="night_street", seed=0, width=480, height=320, spp=args.spp,
                           references=refs, noise_floor=False)
            print(f"synthetic night street rendered in {time.perf_counter() - t1:.0f} s: {scene}", file=sys.stderr)
        s_items, s_report = synthetic_gallery(out, scene)
        items += s_items
        report["synthetic"] = s_report
    (out / "gallery.json").write_text(json.dumps({"images": items, "report": report}, indent=1) + "\n")
    print(f"gallery written to {out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
