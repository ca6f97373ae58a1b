"""Render the fog gallery into docs/img/fog/ (one command: ``.venv/bin/python benchmarks/gallery_fog.py``).

Real data: the Middlebury Motorcycle pair (ground-truth disparity, holes filled with the
``scanline`` refinement; calibrated, so densities are per metre). Synthetic data: a
``landscape`` scene from ``synth`` (rendered here with Mitsuba unless ``--scene DIR``
points at an existing scene folder, or ``--no-synth``), where the ground-truth depth
drives our fog and the path-traced fog references of the scene are shown beside it.

Every image is a PNG ≤ 800 px wide. ``overview.png`` is a labelled contact sheet for the
README.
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


def mist_texture(shape, *, seed: int, octaves: int = 5, low: float = 0.15) -> np.ndarray:
    """Seeded fractal value noise in ``[low, 1]`` (a procedural "mist" texture map T)."""
    import cv2

    h, w = shape[:2]
    rng = np.random.default_rng(seed)
    acc = np.zeros((h, w), np.float64)
    for o in range(octaves):
        n = 3 * 2 ** o
        grid = rng.random((n + 1, int(n * w / h) + 2))
        acc += cv2.resize(grid, (w, h), interpolation=cv2.INTER_CUBIC) * 0.55 ** o
    acc = (acc - acc.min()) / (acc.max() - acc.min())
    acc = acc * acc * (3 - 2 * acc)
    return (low + (1 - low) * acc).astype(np.float32)


def depth_view(depth) -> np.ndarray:
    """Inverse depth as a colour map (near = bright), sky black, for display."""
    import matplotlib

    inv = np.where(np.isfinite(depth), 1.0 / depth, 0.0)
    fin = inv[inv > 0]
    lo, hi = (np.percentile(fin, 1), np.percentile(fin, 99)) if fin.size else (0, 1)
    v = np.clip((inv - lo) / max(hi - lo, 1e-9), 0, 1)
    rgb = matplotlib.colormaps["magma"](v)[..., :3].astype(np.float32)
    rgb[inv == 0] = 0
    return rgb  # display values (sRGB-encoded)


def save(folder: Path, name: str, image, *, encoded: bool = False) -> Path:
    import cv2

    from reference import io

    img = np.clip(np.asarray(image, np.float32), 0, 1)
    if img.shape[1] > 800:
        f = 800 / img.shape[1]
        img = cv2.resize(img, (800, round(img.shape[0] * f)), interpolation=cv2.INTER_AREA)
    p = folder / f"{name}.png"
    io.write_image(p, img, encoded=encoded)
    if p.stat().st_size > 300_000:  # keep the repository light: a 256-colour palette (dithered) instead
        from PIL import Image

        with Image.open(p) as im:
            q = im.convert("RGB").quantize(256, method=Image.Quantize.MEDIANCUT, dither=Image.Dither.FLOYDSTEINBERG)
        q.save(p, optimize=True)
    return p


def motorcycle_gallery(out: Path) -> list[tuple[str, str]]:
    from reference.baselines.fog import gradient, uniform
    from reference.data import motorcycle
    from reference.fog import BezierArc, FogRenderer, HeightFog, Stroke, paint_mask
    from reference.refine import refine

    s = motorcycle()
    disp = refine(s.disparity, s.left, method="scanline")
    depth = s.camera.depth(disp)
    cam = s.camera
    air = (0.85, 0.87, 0.9)
    r = FogRenderer(s.left, depth, camera=cam)
    shown = []

    def add(name, img, label, **kw):
        save(out, name, img, **kw)
        shown.append((name, label))

    add("moto_original", s.left, "input (left view)")
    add("moto_depth", depth_view(depth), "depth (GT, scanline-filled)", encoded=True)
    rho = 0.35
    add("moto_homogeneous", r.render(density_per_m=rho, air=air, omega=0.3), f"homogeneous, rho={rho}/m")
    add("moto_gamma", r.render(density_per_m=rho, air=air, omega=0.3, gamma_space=True),
        "same, thesis gamma-space maths")
    add("moto_zdistance", r.render(density_per_m=rho, air=air, omega=0.3, distance="z"), "same, z-depth (thesis)")
    tex = mist_texture(depth.shape, seed=3)
    add("moto_texture", r.render(density_per_m=0.8, air=air, omega=0.3, texture=tex), "texture T (mist), rho=0.8/m")
    add("moto_texture_map", np.repeat(tex[..., None], 3, 2), "the texture T", encoded=True)
    strokes = [Stroke([(40, 60), (250, 40), (500, 30), (700, 60), (720, 250)], radius_px=70, feather=0.5),
               Stroke([(20, 250), (720, 250)], radius_px=45, strength=1.0)]  # starts behind the bike, crosses it
    mask = paint_mask(depth.shape, depth, strokes)
    (out / "moto_strokes.json").write_text(json.dumps([st.to_dict() for st in strokes], indent=1) + "\n")
    add("moto_mask", r.render(density_per_m=1.2, air=air, omega=0.3, mask=mask), "painted mask M (depth-aware brush)")
    blind = paint_mask(depth.shape, depth, strokes, depth_aware=False)
    add("moto_mask_map", np.repeat(mask[..., None], 3, 2), "M: the same strokes, depth-aware", encoded=True)
    add("moto_mask_map_blind", np.repeat(blind[..., None], 3, 2), "M: the same strokes, ordinary brush", encoded=True)
    # Arc: no fog nearer than 3 m, at most 80 % fog, rising steeply behind 3 m.
    rho_a = 0.6
    t_start, t_far = float(np.exp(-rho_a * 3.0)), float(np.exp(-rho_a * 5.2))
    arc = BezierArc((t_far, 0.2), (t_far + 0.3 * (t_start - t_far), 0.2), (t_start - 0.2 * (t_start - t_far), 0.9),
                    (t_start, 1.0))
    add("moto_arc", r.render(density_per_m=rho_a, air=air, omega=0.3, arc=arc), "arc: fog from 3 m, capped at 80 %")
    hf = HeightFog.from_ground(depth, cam, falloff_per_m=3.0)
    add("moto_height", r.render(density_per_m=1.5, air=air, omega=0.3, height_fog=hf),
        f"height fog (ground fitted: {hf.camera_height_m:.2f} m, pitch {hf.pitch_deg:.0f} deg)")
    add("moto_baseline_uniform", uniform(s.left, amount=0.5, air=air), "baseline: uniform haze (no depth)")
    add("moto_baseline_gradient", gradient(s.left, top=0.8, bottom=0.1, air=air), "baseline: gradient haze (no depth)")
    return shown


def synthetic_gallery(out: Path, scene_dir: Path) -> list[tuple[str, str]]:
    from reference import io
    from reference.fog import FogRenderer, HeightFog

    sc = io.read_scene(scene_dir)
    depth = sc.depth if sc.depth is not None else sc.camera.depth(sc.disparity)
    depth = np.where(np.isnan(depth), np.inf, depth).astype(np.float32)
    cam_meta = sc.meta.get("camera", {})
    exposure = float(cam_meta.get("exposure", 1.0))
    # The references are "exposed linear": compare with the exposed HDR view, not the clipped 8-bit one.
    clear = sc.hdr_left * exposure if sc.hdr_left is not None else sc.left
    fwd = cam_meta.get("forward", [0.0, 1.0, 0.0])
    pitch = float(np.degrees(np.arcsin(np.clip(fwd[2] / np.linalg.norm(fwd), -1, 1))))  # world z is up
    refs = [r for r in sc.meta.get("references", []) if r.get("effect") == "fog"]
    shown = []

    def add(name, img, label, **kw):
        save(out, name, img, **kw)
        shown.append((name, label))

    add("synth_original", clear, "synthetic landscape (clear)")
    add("synth_depth", depth_view(depth), "ground-truth depth", encoded=True)
    r = FogRenderer(clear, depth, camera=sc.camera)
    report = {}
    for ref in refs:
        rid, params = ref["id"], ref.get("params", {})
        ref_path = sc.references.get(rid)
        if ref_path is None:
            continue
        ref_img = io.read_image(ref_path)
        rho = float(params["density_per_m"])
        k = float(params.get("height_falloff_per_m", 0.0))
        hf = None
        if k > 0:
            hf = HeightFog.from_reference_params(params, pitch_deg=pitch)
        tau = r.transmittance(density_per_m=rho, height_fog=hf)
        # Air colour by least squares against the reference (Koschmieder: ref ≈ τ·clear + (1−τ)·C).
        wgt = (1 - tau)[..., None]
        air = np.clip(((ref_img - tau[..., None] * clear) * wgt).sum((0, 1))
                      / np.maximum((wgt ** 2).sum((0, 1)), 1e-9), 0, None)
        ours = r.render(density_per_m=rho, air=air, omega=0.0, height_fog=hf)
        kind = f"height fog k={k:g}/m" if hf else "homogeneous"
        add(f"synth_{rid}_ours", ours, f"ours on GT depth, {kind}")
        add(f"synth_{rid}_reference", ref_img, f"path-traced reference ({kind})")
        err = float(np.abs(np.clip(ours, 0, 1) - np.clip(ref_img, 0, 1)).mean())
        report[rid] = {"density_per_m": rho, "falloff_per_m": k, "air_fitted": [round(float(a), 4) for a in air],
                       "mean_abs_error_vs_path_traced": round(err, 4)}
        # The scene's analytic twin (Koschmieder on the HDR view with its own air colour) is the same model:
        # ours must agree with it up to the medium's finite box (the sky) and float precision.
        twin = next((t for t in sc.meta.get("references", []) if t.get("twin_of") == rid), None)
        if twin is not None and twin["id"] in sc.references:
            twin_img = io.read_image(sc.references[twin["id"]])
            air_t = twin.get("params", {}).get("air", air)
            ours_t = r.render(density_per_m=rho, air=air_t, omega=0.0, height_fog=hf)
            finite = np.isfinite(depth)
            report[rid]["max_abs_error_vs_analytic_twin_on_surfaces"] = round(
                float(np.abs(ours_t - twin_img)[finite].max()), 5)
    (out / "synth_report.json").write_text(json.dumps(report, indent=1) + "\n")
    return shown


def contact_sheet(out: Path, items: list[tuple[str, str]], name: str = "overview", cols: int = 3, width: int = 260):
    import cv2

    from reference import io

    tiles = []
    for stem, label in items:
        img = io.read_image(out / f"{stem}.png", linear=False)
        h = round(img.shape[0] * width / img.shape[1])
        t = cv2.resize(img, (width, h), interpolation=cv2.INTER_AREA)
        band = np.full((22, width, 3), 255, np.uint8)
        cv2.putText(band, label[:46], (4, 15), cv2.FONT_HERSHEY_SIMPLEX, 0.36, (0, 0, 0), 1, cv2.LINE_AA)
        tiles.append(np.concatenate([t, band.astype(np.float32) / 255.0], 0))
    th = max(t.shape[0] for t in tiles)
    tiles = [np.pad(t, ((0, th - t.shape[0]), (0, 0), (0, 0)), constant_values=1) for t in tiles]
    while len(tiles) % cols:
        tiles.append(np.ones_like(tiles[0]))
    rows = [np.concatenate(tiles[i:i + cols], 1) for i in range(0, len(tiles), cols)]
    save(out, name, np.concatenate(rows, 0), encoded=True)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", default=str(ROOT / "docs" / "img" / "fog"))
    ap.add_argument("--scene", help="an existing synthetic scene folder (default: render one with synth)")
    ap.add_argument("--no-synth", action="store_true", help="Motorcycle only")
    ap.add_argument("--spp", type=int, default=32, help="samples per pixel when rendering the synthetic scene")
    args = ap.parse_args(argv)
    os.environ.setdefault("STEREOFX_QUIET", "1")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    items = motorcycle_gallery(out)
    print(f"motorcycle: {len(items)} images in {time.perf_counter() - t0:.1f} s", file=sys.stderr)
    synth_items = []
    if not args.no_synth:
        scene = Path(args.scene) if args.scene else None
        if scene is None:
            from synth.dataset import generate_scene
            from synth.scenes import build_scene

            scene = Path(tempfile.mkdtemp(prefix="stereofx-fog-gallery-")) / "landscape"
            desc = build_scene("landscape", seed=1, width=400, height=300)
            refs = [ref for ref in desc["references"] if str(ref["effect"]).startswith("fog")]
            t1 = time.perf_counter()
            generate_scene(scene, family="landscape", seed=1, width=400, height=300, spp=args.spp, references=refs,
                           noise_floor=False)
            print(f"synthetic landscape rendered in {time.perf_counter() - t1:.0f} s: {scene}", file=sys.stderr)
        synth_items = synthetic_gallery(out, scene)
    pick = {"moto_original", "moto_homogeneous", "moto_texture", "moto_mask", "moto_arc", "moto_height",
            "moto_baseline_uniform", "moto_baseline_gradient"}
    sheet = [it for it in items if it[0] in pick] + [it for it in synth_items if it[0] != "synth_depth"][:4]
    contact_sheet(out, sheet)
    print(f"gallery written to {out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
