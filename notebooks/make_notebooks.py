"""Write the experiment notebooks (fog, bokeh, star, study) from the cell lists below.

    .venv/bin/python notebooks/make_notebooks.py            # write the four .ipynb (no outputs)
    .venv/bin/python notebooks/make_notebooks.py --execute  # … and run them at full size in place
    STEREOFX_NOTEBOOK_SMALL=1 .venv/bin/python notebooks/make_notebooks.py --execute   # small inputs

The notebooks use only the public API of ``reference``, ``evaluation``, ``study`` and
``synth``. ``STEREOFX_NOTEBOOK_SMALL=1`` (set by ``tests/test_notebooks.py``) shrinks every
input so the four run in the test suite in a few minutes.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import nbformat
from nbformat.v4 import new_code_cell, new_markdown_cell, new_notebook

HERE = Path(__file__).resolve().parent

# --------------------------------------------------------------------------------------
# shared set-up cell (each notebook is self-contained, so it is repeated in each)
SETUP = r'''
import os, time, json
from dataclasses import replace
from pathlib import Path
import numpy as np
import matplotlib.pyplot as plt
%matplotlib inline
plt.rcParams["figure.dpi"] = 72
from reference.color import linear_to_srgb

SMALL = os.environ.get("STEREOFX_NOTEBOOK_SMALL") == "1"   # set by the test suite
# small runs work in the current folder (the test's temporary folder); full runs keep their
# synthetic renders in a cache folder so a second run does not render them again
WORK = Path("stereofx-work") if SMALL else Path(os.environ.get("STEREOFX_NOTEBOOK_CACHE",
                                                              Path.home() / ".cache" / "stereofx" / "notebooks"))
WORK.mkdir(parents=True, exist_ok=True)
T_START = time.perf_counter()


def shown(img):
    """Linear RGB → clipped sRGB for display."""
    return np.clip(linear_to_srgb(np.clip(np.asarray(img, np.float32), 0, 1)), 0, 1)


def grid(images, titles, cols=3, width=3.6, cmap=None):
    rows = -(-len(images) // cols)
    h, w = np.asarray(images[0]).shape[:2]
    fig, axes = plt.subplots(rows, cols, figsize=(width * cols, width * rows * h / w + 0.4 * rows), squeeze=False)
    for ax in axes.ravel():
        ax.axis("off")
    for ax, img, title in zip(axes.ravel(), images, titles):
        img = np.asarray(img)
        if img.ndim == 2:
            ax.imshow(np.where(np.isfinite(img), img, np.nan), cmap=cmap or "turbo")
        else:
            ax.imshow(shown(img))
        ax.set_title(title, fontsize=9)
    plt.tight_layout()
    plt.show()


def shrink(scene, k):
    """The scene resized by 1/k (area-averaged images, every k-th disparity divided by k)."""
    if k == 1:
        return scene
    import cv2
    h, w = scene.left.shape[:2]
    size = (w // k, h // k)
    img = lambda a: cv2.resize(a, size, interpolation=cv2.INTER_AREA)
    disp = lambda d: None if d is None else (d[: size[1] * k : k, : size[0] * k : k] / k).astype(np.float32)
    return replace(scene, left=img(scene.left), right=img(scene.right), disparity=disp(scene.disparity),
                   disparity_right=disp(scene.disparity_right), camera=scene.camera.scaled(1.0 / k),
                   mask_nocc=None if scene.mask_nocc is None else scene.mask_nocc[: size[1] * k : k, : size[0] * k : k],
                   depth=None)


def synthetic(name, family, *, width, height, spp, references=None, **scene_options):
    """A synth scene folder under WORK (rendered once; reused when complete)."""
    from synth.dataset import generate_scene
    from reference.io import read_scene
    folder = WORK / name
    meta = folder / "meta.json"
    if not (meta.exists() and json.loads(meta.read_text()).get("complete")):
        t = time.perf_counter()
        generate_scene(folder, family=family, seed=1, width=width, height=height, spp=spp,
                       references=references, noise_floor=not SMALL, ss=2 if SMALL else 4,
                       scene_options=scene_options or None)
        print(f"rendered {family} {width}×{height} at {spp} spp in {time.perf_counter() - t:.1f} s")
    return read_scene(folder)


def table(rows, columns=None):
    import pandas as pd
    df = pd.DataFrame(rows, columns=columns)
    with pd.option_context("display.precision", 3, "display.width", 160):
        display(df)
    return df
'''

END = r'''
print(f"notebook ran in {time.perf_counter() - T_START:.0f} s ({'small' if SMALL else 'full'} inputs)")
'''


def md(text: str):
    return new_markdown_cell(text.strip())


def code(text: str):
    return new_code_cell(text.strip())


# ======================================================================================
FOG = [
    md(r'''
# Fog from a stereo pair — thesis chapter 4

This notebook reproduces the fog experiments of the thesis with the public API of
`stereofx`:

* **the refinement comparison and its effect on fog** (thesis Figs. 4.13–4.15): a raw
  stereo disparity, refined by each strategy of `reference.refine`, and the fog each one
  gives — now scored with numbers against the ground truth, not only by eye;
* **the density tools** (Figs. 4.7–4.9): a density texture `T`, a depth-aware painted mask
  `M` and the transfer arc `f_α`;
* **ground-truth numbers from synthetic scenes** (`synth`): fog from the ground-truth depth
  against its analytic Koschmieder twin and against a path-traced participating medium,
  and the cost of each refinement's depth errors.

Inputs: the Middlebury Motorcycle pair (`reference.data.motorcycle()`, real data with
ground truth) and a synthetic scene rendered here by Mitsuba 3. With
`STEREOFX_NOTEBOOK_SMALL=1` (the test suite) everything is shrunk: Motorcycle at ¼ size,
a 96×64 synthetic scene at 4 samples per pixel — the numbers are then only a smoke test.
Full size (Motorcycle 741×500, a 320×240 landscape at 32 spp): a few minutes on 2 cores,
most of it the Mitsuba render (cached in `~/.cache/stereofx/notebooks`).
'''),
    code(SETUP),
    md(r'''
## 1. Matching and refinement on Motorcycle (Figs. 4.13–4.15)

The default matcher (census SGM) leaves holes (occlusions, the left band, ambiguous
areas). Each refinement strategy turns that into a dense map. The thesis compared a
Gaussian fill, the joint bilateral filter and its segment-constrained median by eye; here
each is scored against the ground truth (Middlebury `bad-2`, and `edge_bleed`: the share of
silhouette pixels given an in-between depth — what shows as a halo in fog).
'''),
    code(r'''
from reference.data import motorcycle
from reference.stereo import match
from reference.refine import refine, REFINERS
from evaluation.disparity_metrics import disparity_metrics, edge_metrics

K = 4 if SMALL else 1
scene = shrink(motorcycle(), K)
cam = scene.camera
L, R, gt = scene.left, scene.right, scene.disparity
t = time.perf_counter()
raw = match(L, R, max_disparity=int(np.ceil(scene.max_disparity() / K)))
print(f"{L.shape[1]}×{L.shape[0]}: matched in {time.perf_counter() - t:.1f} s, {np.isnan(raw).mean():.1%} invalid")

methods = [m for m in REFINERS if m != "matting-layered"]   # matting-layered needs scribbles (bokeh notebook)
refined, rows = {}, []
m_raw = disparity_metrics(raw, gt)
rows.append(dict(method="raw (no refinement)", seconds=0.0, invalid=m_raw["invalid"], bad2=m_raw["bad-2"],
                 edge_bleed=edge_metrics(raw, gt)["edge_bleed"]))
for m in methods:
    t = time.perf_counter()
    refined[m] = refine(raw, L, method=m)
    dt = time.perf_counter() - t
    dm, em = disparity_metrics(refined[m], gt), edge_metrics(refined[m], gt)
    rows.append(dict(method=m, seconds=dt, invalid=dm["invalid"], bad2=dm["bad-2"], edge_bleed=em["edge_bleed"]))
disp_table = table(rows)
'''),
    code(r'''
from reference.fog import fog
from evaluation.effects import gt_depth, default_params
from evaluation.image_metrics import psnr, ssim

params = default_params("fog", scene)            # τ = ½ at the median depth (the benchmark's rule)
air = (0.8, 0.82, 0.85)
def fogged(disp):
    return fog(L, cam.depth(disp), camera=cam, air=air, **params)

fog_gt = fog(L, gt_depth(scene), camera=cam, air=air, **params)
fog_rows = []
for m, d in refined.items():
    out = fogged(d)
    fog_rows.append(dict(method=m, psnr_vs_fog_from_gt=psnr(fog_gt, out), ssim=ssim(fog_gt, out)))
import pandas as pd
fog_table = pd.DataFrame(fog_rows).sort_values("psnr_vs_fog_from_gt", ascending=False)
table(fog_table)
best_fog = fog_table.iloc[0]["method"]
print("closest to the fog from ground truth:", best_fog)
'''),
    code(r'''
show = ["gaussian", "joint-bilateral", "segment-median"]
grid([raw] + [refined[m] for m in show] + [gt], ["raw SGM (NaN = white)"] + show + ["ground truth"], cols=5, width=3.0)
grid([L] + [fogged(refined[m]) for m in show] + [fog_gt], ["input"] + [f"fog, {m}" for m in show] + ["fog from GT"],
     cols=5, width=3.0)
'''),
    md(r'''
## 2. The density tools (Figs. 4.7–4.9)

`τ̂ = f_α(exp(−ρ·g·T·M))`: a texture `T` modulates the density (here a seeded smooth noise),
a mask `M` painted with the depth-aware brush (`Stroke`, `paint_mask`) restricts it to the
surface the stroke starts on, and the Bézier arc `f_α` reshapes the transmittance (here: no
fog in the nearest part of the scene and at most 80 % fog).
'''),
    code(r'''
import cv2
from reference.fog import FogRenderer, BezierArc, Stroke, paint_mask

h, w = L.shape[:2]
depth = cam.depth(refined["segment-median"])
rng = np.random.default_rng(0)
T = cv2.GaussianBlur(rng.random((h, w)).astype(np.float32), (0, 0), w / 30)
T = (T - T.min()) / (T.max() - T.min())
# one stroke across the floor at the bottom of the frame (coordinates are fractions of the size)
stroke = Stroke([(0.05 * w, 0.93 * h), (0.5 * w, 0.9 * h), (0.95 * w, 0.93 * h)], radius_px=0.12 * w)
M = paint_mask(depth.shape, depth, [stroke])
arc = BezierArc((0.0, 0.8), (0.2, 0.8), (0.4, 1.0), (0.6, 1.0))
r = FogRenderer(L, depth, camera=cam)
rho = params["density_per_m"] * 2
frames = [r.render(density_per_m=rho, air=air), r.render(density_per_m=rho, air=air, texture=T),
          r.render(density_per_m=4 * rho, air=air, mask=M), r.render(density_per_m=rho, air=air, arc=arc)]
grid(frames, ["homogeneous", "× texture T", "× painted mask M (4× density)", "arc f_α"], cols=4, width=3.0)
grid([T, M], ["texture T", "depth-aware mask M"], cols=2, width=3.0, cmap="gray")
x, y = arc.curve(np.linspace(0, 1, 200))
plt.figure(figsize=(3, 3)); plt.plot(x, y); plt.plot([0, 1], [0, 1], ":"); plt.xlabel("τ"); plt.ylabel("f_α(τ)")
plt.title("transfer arc"); plt.show()
print(f"mask: {(M > 0.5).mean():.1%} of the pixels painted; mean τ̂ without/with arc: "
      f"{r.transmittance(density_per_m=rho).mean():.3f} / {r.transmittance(density_per_m=rho, arc=arc).mean():.3f}")
'''),
    md(r'''
## 3. Ground truth from a synthetic scene

`synth` renders a stereo pair with exact disparity, a physically based fog reference (Mitsuba
`volpath` through a participating medium) and its analytic twin (Koschmieder's law with the
exact optical depth along each pixel's ray). Three comparisons separate the error sources
(as `stereofx bench` does):

* *model-analytic*: our fog on the ground-truth depth vs the analytic twin — is the formula
  implemented right? (should be near-identical);
* *model*: the same vs the path-traced medium — what the thesis' single-colour model misses
  (sunlight scattered in the medium, volumetric shadows, Monte-Carlo noise);
* *depth*: our fog on each refined, *matched* depth vs on the ground truth — what depth errors cost.
'''),
    code(r'''
from reference.io import read_exr
from evaluation.effects import run_effect, gt_disparity, error_split

if SMALL:
    syn = synthetic("fog-planes-small", "planes", width=96, height=64, spp=4,
                    references=[{"id": "fog_0", "effect": "fog", "params": {"density_per_m": 0.08, "albedo": 0.8}}])
else:
    syn = synthetic("fog-landscape", "landscape", width=320, height=240, spp=32)
refs = {r["id"]: r for r in syn.meta["references"]}
fog_refs = [r for r in refs.values() if r["effect"] == "fog"]
syn_raw = match(syn.left, syn.right, max_disparity=syn.max_disparity())
syn_methods = ["gaussian", "joint-bilateral", "segment-median", "weighted-median", "scanline"]
syn_disp = {m: refine(syn_raw, syn.left, method=m) for m in syn_methods}
g = gt_disparity(syn)
rows = []
for ref in fog_refs:
    reference = read_exr(syn.path / ref["file"])
    twin = [t for t in refs.values() if t.get("twin_of") == ref["id"]]
    extra = {"analytic": read_exr(syn.path / twin[0]["file"])} if twin else {}
    e_gt, _ = run_effect("fog", syn, g, ref["params"])
    for m, d in syn_disp.items():
        e, _ = run_effect("fog", syn, d, ref["params"])
        split = error_split(e, e_gt, reference, metrics=("psnr", "ssim"), extra_references=extra)
        row = dict(reference=ref["id"], method=m, bad2=disparity_metrics(d, syn.disparity)["bad-2"])
        row.update({f"{part} PSNR": v["psnr"] for part, v in split.items()})
        rows.append(row)
syn_table = table(rows)
'''),
    code(r'''
ref0 = fog_refs[0]
e_gt, _ = run_effect("fog", syn, g, ref0["params"])
e_best, _ = run_effect("fog", syn, syn_disp[syn_methods[2]], ref0["params"])
grid([syn.left, read_exr(syn.path / ref0["file"]), e_gt, e_best],
     ["synthetic input", "path-traced fog", "ours, GT depth", f"ours, {syn_methods[2]} depth"], cols=4, width=3.0)
summary = syn_table.groupby("method")["depth PSNR"].mean().sort_values(ascending=False)
print("depth part (higher is better), mean over references:")
print(summary.round(2).to_string())
print("model-analytic PSNR (formula check):", syn_table["model-analytic PSNR"].round(1).unique()
      if "model-analytic PSNR" in syn_table else "no twin")
'''),
    md(r'''
## What was found

* **Refinement vs fog (Figs. 4.13–4.15).** As in the thesis, the strategies differ most at
  silhouettes: the Gaussian fill smears the foreground's depth into the background (highest
  `edge_bleed`, a visible halo of too-thin fog around the motorcycle), the joint bilateral
  filter keeps edges better, and the segment-constrained median keeps them best of the
  thesis' three. Unlike the thesis we can rank them by numbers — the tables above give the
  disparity errors and the fog PSNR against fog from ground truth; the order of the
  edge-aware methods can change with the input size (the small test run is a smoke test at
  185×125, where segments are a few pixels wide).
* **Density tools (Figs. 4.7–4.9)** behave as described: the texture modulates the
  density, the depth-aware brush paints only the surface it starts on (the floor) and the
  arc removes fog near the camera and caps it far away.
* **Ground truth.** On ground-truth depth our fog equals the analytic twin (a very high
  *model-analytic* PSNR): the closed form with ray distances is right — the thesis' z-depth
  (`distance="z"`) would not be. Against the path-traced medium the *model* PSNR is much
  lower: the thesis' model (one fog colour plus a blurred image) cannot express sunlight
  scattered unevenly in the medium or volumetric shadows. Where this differs from the
  thesis: it had no ground truth, so it could not separate the model's error from the depth
  error; here the model error dominates for good refinements, and depth errors matter mostly
  at silhouettes.
* **Differences from the thesis, and why:** linear-light mixing (thesis: gamma-encoded,
  `gamma_space=True` reproduces it), ray distance instead of z-depth (`distance="z"`), and an
  explicit sky (`depth = +inf` → pure fog colour). See `docs/fog.md`.
'''),
    code(END),
]

# ======================================================================================
NOTEBOOKS = {"fog": FOG}


def build(name: str) -> nbformat.NotebookNode:
    nb = new_notebook(cells=NOTEBOOKS[name])
    nb.metadata["kernelspec"] = {"name": "python3", "display_name": "Python 3", "language": "python"}
    nb.metadata["language_info"] = {"name": "python"}
    return nb


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("names", nargs="*", default=list(NOTEBOOKS), help="notebooks to write (default: all)")
    ap.add_argument("--execute", action="store_true", help="execute each notebook in place after writing it")
    ap.add_argument("--timeout", type=int, default=3600, help="per-cell timeout when executing (s)")
    args = ap.parse_args(argv)
    for name in args.names:
        nb = build(name)
        path = HERE / f"{name}.ipynb"
        if args.execute:
            import time

            from nbclient import NotebookClient

            import tempfile

            t = time.perf_counter()
            with tempfile.TemporaryDirectory() as cwd:  # small runs write their renders here
                NotebookClient(nb, timeout=args.timeout, kernel_name="python3",
                               resources={"metadata": {"path": cwd}}).execute()
            print(f"{name}: executed in {time.perf_counter() - t:.0f} s", file=sys.stderr)
        nbformat.write(nb, path)
        print(path)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
