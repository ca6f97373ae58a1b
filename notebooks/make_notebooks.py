"""Write the experiment notebooks (fog, bokeh, star, study) from the cell lists below.

    .venv/bin/python notebooks/make_notebooks.py            # write the four .ipynb (no outputs)
    .venv/bin/python notebooks/make_notebooks.py --execute  # … and run them at full size in place
    .venv/bin/python notebooks/make_notebooks.py --update-text   # new markdown, outputs kept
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
fog where τ > 0.6, i.e. nearer than −ln 0.6 / ρ, and at most 20 % fog far away: τ̂ ≥ 0.8).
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
  silhouettes. On full-size Motorcycle the Gaussian fill and the joint bilateral filter give
  in-between depths to about 40–50 % of the silhouette pixels (`edge_bleed` 0.48 / 0.41: the
  halo of too-thin fog around the motorcycle in the figure), the thesis' segment-constrained
  median to 8 %, like the weighted median. **But fog hardly cares indoors:** every strategy's
  fog is within 36–38 dB of the fog from ground truth, and the ranking by fog PSNR is not the
  ranking by disparity error (the segment median is last by a fraction of a dB): fog is a
  smooth function of depth, so a few pixels of wrong depth at an edge cost little — what the
  thesis judged by eye as a visible halo is a small error in numbers.
* **Outdoors the sky rule decides.** On the synthetic landscape every strategy without the
  thesis' sky rule (4.1) leaves the sky at some finite disparity (`bad-2` ≈ 0.35); the
  segment median sets it to infinity (`bad-2` 0.05) and its fog is 33 dB from the fog on
  ground truth against 17–26 dB for the others — the largest effect of a refinement on fog in
  this notebook, and one the thesis did not measure.
* **Density tools (Figs. 4.7–4.9)** behave as described: the texture modulates the
  density, the depth-aware brush paints only the surface it starts on (the floor) and the
  arc removes fog near the camera and caps it far away.
* **Ground truth.** On ground-truth depth our fog agrees with the analytic twin to 36–37 dB
  (*model-analytic*); `docs/fog.md` shows it is exact on surfaces — the residual is the sky
  (the twin ends at the medium box, ours puts the sky at infinity) and the clipped pixels
  of the 8-bit input (the twin fogs the HDR image). Against the path-traced medium
  (*model*) it is 18 dB (homogeneous) and 23 dB (height fog): the thesis' model, one fog
  colour plus a blurred image, cannot express sunlight scattered unevenly in the medium or
  volumetric shadows. Note that *total* against the path-traced render does not rank the
  refinements the way *depth* does (the sky-less strategies score higher there because their
  errors happen to cancel the model's in the sky); the analytic *total* does. The thesis had
  no ground truth, so it could not separate these two error sources.
* **Differences from the thesis, and why:** linear-light mixing (thesis: gamma-encoded,
  `gamma_space=True` reproduces it), ray distance instead of z-depth (`distance="z"`), and an
  explicit sky (`depth = +inf` → pure fog colour). See `docs/fog.md`.
'''),
    code(END),
]

# ======================================================================================
BOKEH = [
    md(r'''
# Depth-aware bokeh — thesis chapter 5

Reproduces the bokeh experiments of the thesis with the public API:

* **depth vs no depth** (Fig. 5.12): our depth-aware lens blur against the depth-free
  baseline (the matted object pasted over one uniform blur);
* **refinement** (Figs. 5.13–5.15): bokeh from a matched depth refined by each strategy,
  scored against bokeh from the ground-truth depth, and the thesis' `matting-layered`
  strategy on a synthetic scene with scribbles;
* **highlights** (Fig. 5.16), **apertures** (Fig. 5.17), **swirly bokeh** (Fig. 5.18);
* **the circle-of-confusion formula (5.20) checked against thin-lens renders**: the blur
  diameter fitted to a Mitsuba thin-lens reference on each plane of a synthetic scene,
  against `coc_diameter_px`.

Inputs: Motorcycle (Middlebury, real, with ground-truth disparity) and a synthetic
`planes` scene rendered here (three textured planes at 2, 4 and 8 m, focus on the nearest).
Small inputs (`STEREOFX_NOTEBOOK_SMALL=1`, the test suite): Motorcycle at ¼ size, the
synthetic scene at 160×120 and 16 spp. Full size: Motorcycle 741×500, the scene at 320×240
and 64 spp — a few minutes on 2 cores.
'''),
    code(SETUP),
    md(r'''
## 1. Depth vs no depth (Fig. 5.12)

Motorcycle with its ground-truth disparity (holes filled by the `scanline` refinement), its
calibrated field of view on a 36 mm sensor, f/1.0, focus on the engine. The depth-free
baseline needs the main object: here the ground-truth depth nearer than 1.25× the focus
distance.
'''),
    code(r'''
from reference.data import motorcycle
from reference.refine import refine
from reference.bokeh import bokeh, render_bokeh, coc_diameter_px
from reference.baselines.bokeh import baseline
from evaluation.image_metrics import psnr, ssim

K = 4 if SMALL else 1
scene = shrink(motorcycle(), K)
cam, L = scene.camera, scene.left
gt = refine(scene.disparity, L, method="scanline")
depth = cam.depth(gt)
lens = dict(camera=cam, sensor_width_mm=36.0, focus_point=(330 // K, 250 // K), seed=0)
res = render_bokeh(L, depth, f_number=1.0, **lens)
matte = (depth < 1.25 * res.focus_depth_m).astype(np.float32)
background_coc = float(np.median(res.coc_px[matte < 0.5]))
flat = baseline(L, method="depth-free", alpha=matte, coc_px=background_coc, aperture="circle")
print(f"focus {res.focus_depth_m:.2f} m, CoC up to {res.coc_px.max():.1f} px, baseline blur {background_coc:.1f} px")
grid([L, res.image, flat, res.coc_px], ["input", "ours, f/1.0 (depth-aware)", "depth-free baseline", "CoC (px)"],
     cols=4, width=3.0)
'''),
    md(r'''
## 2. Refinement (Figs. 5.13–5.15)

The same lens on the *matched* depth (census SGM) after each refinement, against the bokeh
from ground truth. Errors show at the silhouettes: a background pixel given the
foreground's depth stays sharp, a foreground pixel given the background's is blurred away.
'''),
    code(r'''
from reference.stereo import match
from evaluation.disparity_metrics import disparity_metrics, edge_metrics

raw = match(L, scene.right, max_disparity=int(np.ceil(scene.max_disparity() / K)))
methods = ["gaussian", "joint-bilateral", "segment-median", "weighted-median", "bilateral-solver", "scanline"]
outs, rows = {}, []
for m in methods:
    d = refine(raw, L, method=m)
    outs[m] = bokeh(L, cam.depth(d), f_number=1.0, focus_depth_m=res.focus_depth_m, **{k: v for k, v in lens.items() if k != "focus_point"})
    rows.append(dict(method=m, bad2=disparity_metrics(d, scene.disparity)["bad-2"],
                     edge_bleed=edge_metrics(d, scene.disparity)["edge_bleed"],
                     psnr_vs_bokeh_from_gt=psnr(res.image, outs[m]), ssim=ssim(res.image, outs[m])))
import pandas as pd
ref_table = table(pd.DataFrame(rows).sort_values("psnr_vs_bokeh_from_gt", ascending=False))
grid([outs[m] for m in ["gaussian", "joint-bilateral", "segment-median"]] + [res.image],
     ["gaussian", "joint-bilateral", "segment-median", "from ground truth"], cols=4, width=3.0)
'''),
    md(r'''
## 3. Highlights (Fig. 5.16), apertures (Fig. 5.17), swirl (Fig. 5.18)

Motorcycle is a daylight photo, so highlights are tested on a night version: pixels ≥ ½ in
every channel are clipped to 1 (as a camera stores an over-exposed lamp), the rest darkened
×0.08. Focus is moved to the back so the glints are out of focus. Clipped highlights are
restored to HDR values (SPEC §4) before blurring, which turns grey, dim spots into bright
coloured discs of the aperture's shape.
'''),
    code(r'''
night = np.where((L >= 0.5).all(axis=2, keepdims=True), 1.0, 0.08 * L).astype(np.float32)
far = dict(camera=cam, sensor_width_mm=54.0, focus_depth_m=float(np.percentile(depth, 95)), seed=0)
off = bokeh(night, depth, f_number=1.0, highlights=False, **far)
on = render_bokeh(night, depth, f_number=1.0, highlight_strength=0.3, disparity=gt, **far)
heart = bokeh(night, depth, f_number=1.0, highlight_strength=0.3, disparity=gt, aperture="heart", **far)
print(f"{len(on.highlights)} highlights restored; brightest output value off/on: {off.max():.2f} / {on.image.max():.2f}")
grid([night, off, on.image, heart], ["night input", "highlights off", "highlights on", "… through a heart"],
     cols=4, width=3.0)
shapes = ["circle", "blades:6", "heart", "star"]
grid([bokeh(night, depth, f_number=1.0, highlight_strength=0.3, disparity=gt, aperture=a, **far) for a in shapes],
     shapes, cols=4, width=3.0)
swirl = bokeh(L, depth, f_number=1.0, swirl=0.7, **lens)
grid([res.image, swirl], ["circle", "swirl 0.7 (cat's eyes towards the corners)"], cols=2, width=4.5)
'''),
    md(r'''
## 4. The CoC formula against thin-lens renders

`synth` renders a physical thin lens (Mitsuba, exact disc sampling of the pupil) focused on
the nearest of three planes. For each farther plane we fit the diameter of the disc blur
that best turns the sharp image into the render (inside the plane, away from its edges) and
compare it with `coc_diameter_px` — the thesis' (5.20) with the corrected sensor term.
'''),
    code(r'''
import cv2
from reference.aperture import get_aperture, scale_to_coc
from reference.io import read_exr
from evaluation.effects import run_effect, gt_disparity

W, H, SPP = (160, 120, 16) if SMALL else (320, 240, 64)
F_NUMBER = 1.0
syn = synthetic(f"bokeh-planes-{W}", "planes", width=W, height=H, spp=SPP, depths=[8.0, 4.0, 2.0],
                references=[{"id": "bokeh_0", "effect": "bokeh", "params": {"f_number": F_NUMBER, "aperture": "circle"}}])
ref = syn.meta["references"][0]
reference = read_exr(syn.path / ref["file"])
sharp = syn.left
zgt = syn.depth if syn.depth is not None else syn.camera.depth(syn.disparity)
p = ref["params"]
disc = get_aperture("circle", 129)
rows = []
for z_plane in syn.meta.get("plane_depths_m", [8.0, 4.0, 2.0]):
    region = np.abs(zgt - z_plane) < 0.01 * z_plane
    predicted = float(coc_diameter_px(np.float32(z_plane), f_number=p["f_number"], focus_depth_m=p["focus_depth_m"],
                                      width_px=W, focal_length_mm=p["focal_length_mm"], sensor_width_mm=p["sensor_width_mm"]))
    inner = cv2.erode(region.astype(np.uint8), np.ones((3, 3), np.uint8), iterations=int(2 * predicted) + 4) > 0
    if inner.sum() < 30:
        continue
    trial = np.arange(0.0, 2.5 * predicted + 2, 0.25)
    err = [np.mean((cv2.filter2D(sharp, -1, scale_to_coc(disc, c), borderType=cv2.BORDER_REFLECT) - reference)[inner] ** 2)
           for c in trial]
    rows.append(dict(plane_m=z_plane, pixels=int(inner.sum()), coc_formula_px=predicted, coc_fitted_px=float(trial[np.argmin(err)])))
coc_table = table(rows)
'''),
    code(r'''
ours_gt, _ = run_effect("bokeh", syn, gt_disparity(syn), p)
flat_syn = baseline(sharp, method="depth-free", alpha=(syn.alpha / np.iinfo(syn.alpha.dtype).max).astype(np.float32),
                    coc_px=float(coc_table["coc_formula_px"].max()) if len(coc_table) else 4.0, aperture="circle")
# the thesis' pipeline for bokeh: match, refine with matting-layered from the scribbles
from reference.stereo import match as match_pair
syn_raw = match_pair(syn.left, syn.right, max_disparity=syn.max_disparity())
pipe_d = refine(syn_raw, syn.left, method="matting-layered", scribbles=syn.scribbles)
pipe, _ = run_effect("bokeh", syn, pipe_d, p)
jbf, _ = run_effect("bokeh", syn, refine(syn_raw, syn.left, method="joint-bilateral"), p)
scores = table([dict(image=n, psnr_vs_thin_lens=psnr(reference, im), ssim=ssim(reference, im))
                for n, im in [("sharp input", sharp), ("depth-free baseline", flat_syn), ("ours, GT depth", ours_gt),
                              ("ours, matched + matting-layered", pipe), ("ours, matched + joint-bilateral", jbf)]])
grid([sharp, reference, ours_gt, pipe], ["sharp input", "thin-lens render", "ours, GT depth", "ours, matting-layered"],
     cols=4, width=3.0)
'''),
    md(r'''
## What was found

* **Depth vs no depth (Fig. 5.12).** As in the thesis, the depth-free baseline blurs the
  whole background by one amount, so the floor right behind the motorcycle is as blurred
  as the far shelves; ours grows the blur with distance from the focus plane.
* **Refinement (Figs. 5.13–5.15).** On full-size Motorcycle all strategies' bokeh lies within
  34–35.5 dB of the bokeh from ground truth, and as for fog the order is not the order of
  silhouette errors (`edge_bleed` 0.08 for the medians, 0.41–0.48 for the Gaussian and joint
  bilateral fills, yet the simple `scanline` fill scores best): at f/1.0 and CoC ≤ 11 px a
  wrong depth at an edge moves a few pixels of blur. On the synthetic planes the thesis'
  `matting-layered` strategy (from scribbles) comes 0.5 dB closer to the thin-lens render
  than the joint bilateral filter (34.7 vs 34.2 dB), and 1.4 dB short of ground-truth depth.
* **Highlights (Fig. 5.16)** turn clipped spots into bright discs (output values well above 1
  before tone mapping), **apertures (Fig. 5.17)** change the disc's shape and **swirl
  (Fig. 5.18)** squeezes discs into cat's eyes towards the corners, as in the thesis.
* **CoC formula.** On the defocused planes the fitted blur diameter agrees with
  `coc_diameter_px` to within the fit's 0.25 px grid (full size: 8.50 vs 8.55 px at 8 m,
  5.75 vs 5.70 px at 4 m; the 4 m plane shows only a narrow strip). The in-focus plane (formula ≈ 0.2 px)
  fits about 2 px: its texture is magnified so much at 2 m that blurs below ~2 px barely
  change it, and the render's Monte-Carlo noise then favours a little blur — that row does
  not measure the formula. Against the thin-lens render, ours (ground-truth depth, and the
  matched depth refined by `matting-layered`) scores well above the sharp input (36.2 and
  34.7 vs 29.5 dB at full size); the margin over the depth-free baseline (34.6 dB) is 1.6 dB
  with ground-truth depth and vanishes with matched depth on this scene: its background is
  two flat planes, nearly the one-blur case the baseline assumes (on Motorcycle, whose depth
  varies continuously, section 1 shows the difference).
* **Differences from the thesis, and why:** the printed CoC has `w_SS²` where the
  derivation gives `w_SS` (SPEC erratum; `thesis_form=True` reproduces the print); we blur
  in linear light (`gamma_space=True` for the thesis); the occlusion rule keeps only the
  fraction of the last layer needed (`occlusion="thesis"` for (5.25)) and pushes hidden
  background behind blurred foreground edges (`hidden=False` for the thesis). See
  `docs/bokeh.md`.
'''),
    code(END),
]

# ======================================================================================
STAR = [
    md(r'''
# Depth-aware diffraction stars — thesis chapter 6

Reproduces the star experiments of the thesis with the public API:

* **strengths, textures and variations** (Figs. 6.9–6.10, 6.13): `C_star`/strength, physical
  n-blade, star-filter and non-realistic textures, seeded rotated copies (6.8);
* **uniform vs random vs depth-aware** (Figs. 6.11–6.12): the depth-free baselines against
  stars sized by the recovered luminance `V_S ∝ d²` (5.32);
* **physical star textures vs f-number**: the Fraunhofer pattern of the aperture
  (`reference.diffraction.star_psf`) measured against `λN/p`, and its spike counts;
* **ground truth**: highlights registered on a synthetic night street against its true
  lamps (`lights.json`), and our stars next to the physically rendered reference.

Inputs: a night version of Motorcycle (spots that clip when the exposure is doubled set to
1.0, the rest ×0.08) with its ground-truth disparity, and a synthetic `night_street` scene.
Small inputs (test suite): Motorcycle at ½ size, the night street at 160×120, 4 spp.
Full size: Motorcycle 741×500, the night street at 480×320, 32 spp (a few minutes).
'''),
    code(SETUP),
    md(r'''
## 1. Strengths, textures, variations (Figs. 6.9, 6.10, 6.13)
'''),
    code(r'''
from reference.data import motorcycle
from reference.star import star, get_texture
from reference.highlights import find_highlights, estimate_luminance

K = 2 if SMALL else 1
scene = shrink(motorcycle(), K)
L, disp = scene.left, scene.disparity
night = np.where((2 * L >= 1).all(axis=2, keepdims=True), 1.0, 0.08 * L).astype(np.float32)
hs = estimate_luminance(find_highlights(night), disp)
print(f"{len(hs)} highlights registered; own depth for {sum(h.depth_source == 'region' for h in hs)}, "
      f"fallback for {sum(h.depth_source == 'fallback' for h in hs)}")
table([dict(x=h.x, y=h.y, radius_px=h.radius_px, color=h.color_class, disparity=h.disparity, luminance=h.luminance)
       for h in sorted(hs, key=lambda h: -h.luminance)[:8]])
strengths = [0.5, 2.0, 8.0]
grid([night] + [star(night, disp, texture="blades:6", strength=s) for s in strengths],
     ["night input"] + [f"blades:6, strength {s}" for s in strengths], cols=4, width=3.0)
textures = ["blades:6", "blades:7", "filter:4", "snowflake"]
grid([star(night, disp, texture=t, strength=2.0) for t in textures], textures, cols=4, width=3.0)
grid([get_texture(t, size=127) for t in textures], [f"texture {t}" for t in textures], cols=4, width=2.2)
grid([star(night, disp, texture="filter:4", strength=2.0, variations=v, seed=1) for v in (0, 3)],
     ["filter:4", "filter:4 + 3 seeded rotated copies (6.8)"], cols=2, width=4.5)
'''),
    md(r'''
## 2. Uniform vs random vs depth-aware (Figs. 6.11, 6.12)

The depth-free baselines of SPEC §7: `uniform` puts one white star of one size on every
clipped region (no shape filter, no colour), `random` draws sizes at random for the
registered highlights. Ours sizes each star by its disparity: nearer lamps, bigger stars.
'''),
    code(r'''
from reference.baselines.star import baseline
from scipy.stats import spearmanr

ours, hs2 = star(night, disp, texture="blades:6", strength=2.0, return_highlights=True)
grid([baseline(night, method="uniform"), baseline(night, method="random", seed=2), ours],
     ["baseline: uniform", "baseline: random sizes", "ours: depth-aware"], cols=3, width=4.0)
d = np.array([h.disparity for h in hs2]); v = np.array([h.luminance for h in hs2])
ok = np.isfinite(d) & np.isfinite(v)
if ok.sum() > 2:
    rho = spearmanr(d[ok], v[ok])[0]
    print(f"Spearman(disparity, luminance V_S) over {ok.sum()} highlights = {rho:.2f} "
          "(within a colour class V_S ∝ d², so nearer lamps get bigger stars)")
'''),
    md(r'''
## 3. Physical star textures vs f-number

The star texture is the Fraunhofer pattern of the aperture, `I(u) ∝ |F{P}(u/λf)|²`, computed
per wavelength with a matrix Fourier transform, so the angular scale is exact: one `λ/D`
spans `λN/p` pixels. The pattern must therefore grow linearly with the f-number `N` — checked
below on the radius holding half the energy, and on the first dark ring of a circular
aperture (1.22 λ/D).
'''),
    code(r'''
from reference.diffraction import star_psf, pixels_per_lambda_over_d

SIZE = 127 if SMALL else 255
PITCH = 1.0   # µm: a fine pixel pitch so the pattern spans many pixels and can be measured
yy, xx = np.indices((SIZE, SIZE)) - SIZE // 2
rr = np.hypot(xx, yy).ravel()
order = np.argsort(rr)
def r50(psf):
    """Radius (px) holding half of the energy, interpolated between pixel centres."""
    c = np.cumsum(psf.sum(axis=2).ravel()[order]); c /= c[-1]
    return float(np.interp(0.5, c, rr[order]))
rows, psfs = [], []
for N in (4, 8, 16, 22):
    psf = star_psf("blades:6", size=SIZE, f_number=N, pixel_pitch_um=PITCH, spectral="scaled")
    psfs.append(psf)
    rows.append(dict(f_number=N, lambda_N_over_p_px=pixels_per_lambda_over_d(550, N, PITCH), r50_px=r50(psf)))
import pandas as pd
fn = pd.DataFrame(rows)
fn["r50 / (λN/p)"] = fn.r50_px / fn.lambda_N_over_p_px
display(fn.round(3))
grid([p / p.max() ** 0.6 for p in psfs], [f"blades:6, f/{N}" for N in (4, 8, 16, 22)], cols=4, width=2.6)

airy = star_psf("circle", size=SIZE, f_number=8, pixel_pitch_um=PITCH, wavelengths_nm=(550.0,))[..., 1]
profile = airy[SIZE // 2, SIZE // 2:]
first_zero = int(np.argmax((profile[1:-1] < profile[:-2]) & (profile[1:-1] <= profile[2:]))) + 1
print(f"circle, 550 nm, f/8, {PITCH} µm pixels: first dark ring at {first_zero} px; theory 1.22·λN/p = "
      f"{1.22 * pixels_per_lambda_over_d(550, 8, PITCH):.2f} px")
'''),
    md(r'''
## 4. Ground truth: a synthetic night street

`synth` knows every lamp (`lights.json`: projected centre, depth, radiance, visibility). We
count how many visible lamps the thesis' registration (5.26–5.32) finds within 3 px, whether
its luminance order follows the lamps' true irradiance, and compare our stars with the
physically rendered reference (the emitters convolved with the aperture's diffraction PSF).
'''),
    code(r'''
from reference.io import read_exr
from evaluation.image_metrics import psnr

W, H, SPP = (160, 120, 4) if SMALL else (480, 320, 32)
syn = synthetic(f"star-night-{W}", "night_street", width=W, height=H, spp=SPP,
                references=[{"id": "star_0", "effect": "star", "params": {"blades": 6, "f_number": 22.0, "rotation_deg": 0.0}}])
lamps = [l for l in (syn.lights or []) if l.get("visible") and l.get("in_frame")]
found = estimate_luminance(find_highlights(syn.left), syn.disparity)
pairs = []
for l in lamps:
    cx, cy = l["centroid_px"]
    dist = [np.hypot(h.x - cx, h.y - cy) for h in found]
    if dist and min(dist) <= 3.0:
        pairs.append((l, found[int(np.argmin(dist))]))
print(f"{len(lamps)} visible lamps, {len(found)} highlights registered, {len(pairs)} lamps matched within 3 px")
if len(pairs) > 2:
    true_irr = [np.mean(l["radiance"]) * l["radius_m"] ** 2 / l["depth_m"] ** 2 for l, _ in pairs]
    print(f"Spearman(true irradiance, V_S) over matched lamps = {spearmanr(true_irr, [h.luminance for _, h in pairs])[0]:.2f}")
table([dict(lamp_color=l.get("color_name"), depth_m=l["depth_m"], radius_px=l["radius_px"],
            class_found=h.color_class, disparity=h.disparity) for l, h in pairs])
ref = syn.meta["references"][0]
reference = read_exr(syn.path / ref["file"])
ours_syn = star(syn.left, syn.disparity, texture="blades:6", strength=2.0)
print(f"PSNR vs physical reference: input {psnr(reference, syn.left):.2f} dB, ours {psnr(reference, ours_syn):.2f} dB, "
      f"uniform baseline {psnr(reference, baseline(syn.left, method='uniform')):.2f} dB")
grid([syn.left, reference, ours_syn], ["synthetic night street", "physical reference (6 blades, f/22)", "ours, blades:6"],
     cols=3, width=4.0)
'''),
    md(r'''
## What was found

* **Strengths, textures, variations** behave as in the thesis: strength scales every star
  by `sqrt`, the physical 6-blade aperture gives 6 spikes and the 7-blade one 14 (odd blade
  counts double), star-filter and non-realistic textures are pasted the same way, and
  variations add seeded rotated copies.
* **Depth-aware vs baselines.** The uniform baseline stars every clipped region, including
  elongated reflections the shape filter rejects, all in white and at one size; random sizes
  ignore depth. Ours follows disparity (the Spearman correlation printed above is high but
  not 1: `V_S` also depends on the colour class, 5.32).
* **f-number.** The half-energy radius grows linearly with `N`: its ratio to `λN/p` stays
  near ½ for every f-number (the ±10 % drift is pixel sampling of the smallest patterns) and the first dark ring of the circular aperture falls at
  1.22 λN/p (to the pixel, on a 1 µm pixel pitch chosen so the pattern spans several pixels): the physical texture has the right angular scale for any lens.
* **Ground truth.** Against the true lamps the registration finds only part of them (full
  size, 480×320: 5 of 14 visible lamps matched within 3 px, 8 highlights registered):
  distant lamps are too small for the shape filter (`R_S > 2`), and lamps whose clipped area
  merges with a neighbour are rejected as elongated; at the test size (160×120) almost nothing
  is large enough. The colour class is right for only some of the matched lamps (the rule
  takes the most saturated neighbour, which on a noisy render can be a noise pixel), and the
  luminance order follows the lamps' true irradiance only partly (Spearman ≈ 0.6) — the thesis
  assumes lamps of one colour are equally strong. The scene's disparities are 0.5–2.3 px, so
  its stars stay a few pixels wide and the PSNR against the physical reference barely moves,
  while the uniform baseline loses 15 dB by starring every clipped spot. These are the
  thesis' rules measured, not tuned.
* **Differences from the thesis, and why:** light is added in linear RGB (thesis: sRGB,
  `gamma_space=True`), highlights without valid disparity take the surrounding depth
  (`fallback="none"` is the thesis' "no depth, no star"), the centroid erratum `µ01/µ00` is
  fixed, and textures are physical diffraction patterns instead of loaded images.
'''),
    code(END),
]

# ======================================================================================
STUDY = [
    md(r'''
# The perceptual study — thesis chapter 7

Reproduces the thesis' analysis of its two-alternative forced-choice study (59 participants,
3 parts × 10 image pairs, "Which photo is more natural-looking?") from its published vote
counts, Table 7.1, with `study.analysis`:

1. **Table 7.1 and its t-tests** (one-sample, one-sided, on the per-item vote differences
   Δ = x − y, α = 0.005);
2. **the modern analysis of the same data**: exact binomial tests per item with Holm
   correction, Wilson intervals, sign and Wilcoxon tests, Bradley–Terry and Thurstone scales
   with bootstrap intervals — and, on simulated per-participant data shaped like the
   thesis' study, what the vote table cannot give (participants as samples, a mixed-effects
   logistic model, side bias and fast responders);
3. **a power analysis** for a follow-up study.

No rendering here; small inputs (`STEREOFX_NOTEBOOK_SMALL=1`) only reduce the bootstrap
and the number of simulated participants. Full size: about a minute.
'''),
    code(SETUP),
    md(r'''
## 1. Table 7.1 and the thesis' t-tests
'''),
    code(r'''
import pandas as pd
from study.analysis import thesis_table, item_table, part_tests, analyze, format_text, power_binomial, power_items

votes = thesis_table()
items = item_table(votes)
table(items[["part", "item", "x", "y", "delta"]].pivot(index="item", columns="part", values="delta")
      .rename(columns=lambda c: f"Δ {c}"))
tests = part_tests(items, alpha=0.005)
thesis_tests = table([dict(part=t.part, n=t.n_items, mean_delta=t.mean_delta, sd=t.sd_delta, t=t.t, df=t.df, p_one_sided=t.p_one_sided,
            t_crit=t.t_critical, H0_mu_le_0="rejected" if t.reject else "kept", t_population_sd=t.t_population_sd)
       for t in tests])
'''),
    md(r'''
The thesis reports t = 9.93 (fog), 4.83 (bokeh), 4.43 (star): the same values truncated
(SPEC §8), all above t_crit(9) = 3.25, so "the method is preferred" holds for every part. The
thesis writes H0 as µ ≥ 0 and says it is accepted; the test actually done is H0: µ ≤ 0,
which is *rejected* (erratum).

## 2. The modern analysis of the same data
'''),
    code(r'''
B = 200 if SMALL else 2000
a = analyze(votes, bootstrap=B, seed=0)
print(format_text(a))
'''),
    code(r'''
sc = a.scaling
fig, ax = plt.subplots(figsize=(6, 2.6))
ours = sc[sc.condition == "ours"].reset_index(drop=True)
ax.errorbar(ours.bt_log_strength, range(len(ours)), xerr=[ours.bt_log_strength - ours.bt_lo, ours.bt_hi - ours.bt_log_strength],
            fmt="o", capsize=4)
ax.set_yticks(range(len(ours)), ours.part); ax.axvline(0, color="gray", lw=0.8)
ax.set_xlabel(f"Bradley–Terry log-strength of 'ours' (95 % bootstrap, {B} resamples)"); plt.tight_layout(); plt.show()
worse = a.items[a.items.verdict.str.contains("WORSE")]
ns = a.items[a.items.verdict == "n.s."]
print(f"{(a.items.p_holm < 0.05).sum()} of {len(a.items)} items significant after Holm; "
      f"{len(ns)} not significant; significantly worse for the method: {list(zip(worse.part, worse.item))}")
'''),
    md(r'''
The vote table has lost who voted what, so per-participant analyses need the responses. The
kit's server stores them; here we simulate a study of the thesis' shape (3 parts, 10 items,
59 participants; fewer under small inputs) with a known preference for the method, two
participants who always click the left image and two who answer in ~200 ms, and check that
the analysis finds them.
'''),
    code(r'''
from study.stimuli import make_demo_study
from study.design import load_study
from study.testing import simulate_responses

n_items, n_people = (4, 16) if SMALL else (10, 59)
folder = make_demo_study(WORK / "demo-study", items=n_items, width=64)
st = load_study(folder)
resp = pd.DataFrame(simulate_responses(st, n_people, preference={"ours": 0.8}, seed=3, side_bias={1: 1.0, 2: 1.0}, fast={3, 4}))
sim = analyze(resp, method="ours", bootstrap=B // 4, seed=0)
table(sim.parts and [dict(part=t.part, mean_delta=t.mean_delta, t=t.t, p=t.p_one_sided) for t in sim.parts])
if sim.mixed is not None:
    table(sim.mixed)
if sim.participants is not None:
    table(sim.participants.head(6))
for k, v in (sim.quality or {}).items():
    if isinstance(v, pd.DataFrame):
        print(f"{k}:"); table(v)
    else:
        print(f"{k}: {v}")
'''),
    md(r'''
## 3. Power for a follow-up study

Two questions: how many votes does one *item* need to show a preference of share `p` with an
exact binomial test (5 %, power 80 %), and how many *items* per part does the thesis' t-test
need for a given standardised effect `d = mean(Δ)/sd(Δ)` at its α = 0.005?
'''),
    code(r'''
table([dict(share_for_method=p, votes_per_item=power_binomial(p, alpha=0.05, power=0.8)) for p in (0.55, 0.6, 0.65, 0.7, 0.8)])
observed = {t.part: t.mean_delta / t.sd_delta for t in tests}
table([dict(part=k, observed_d=v, items_needed=power_items(v, alpha=0.005, power=0.8)) for k, v in observed.items()] +
      [dict(part="smaller effect", observed_d=d, items_needed=power_items(d, alpha=0.005, power=0.8)) for d in (0.5, 1.0)])
# a Monte-Carlo check of the binomial power at p = 0.65
from scipy.stats import binomtest
rng = np.random.default_rng(0)
n = power_binomial(0.65, alpha=0.05, power=0.8)
sims = 400 if SMALL else 4000
hits = np.mean([binomtest(int(k), n, 0.5).pvalue < 0.05 for k in rng.binomial(n, 0.65, sims)])
print(f"n = {n} votes at p = 0.65: simulated power {hits:.3f} ({sims} simulated items)")
'''),
    md(r'''
## What was found

* **Table 7.1 reproduces**: the part means, standard deviations and t statistics are the
  thesis' (its 9.93/4.83 are 9.94/4.84 truncated), and every part rejects H0: µ ≤ 0 at
  α = 0.005. The thesis' wording (H0: µ ≥ 0 "accepted") is an erratum.
* **The modern analysis changes the story at the item level**: after Holm correction 20 of
  the 30 items favour the method, 9 are not significant (fog 3, 7, 8; star 3, 5–9), and bokeh
  item 0 is significantly *worse* for the method (15 : 44) — a t-test on the part's mean hides
  it. Bradley–Terry and Thurstone scales order the parts bokeh > fog > star with bootstrap
  intervals clear of 0. A t-test over 10 items treats items as the sample; with 59 voters per
  item the binomial per-item view is the natural one.
* **Per-participant data** (simulated here, stored by the kit's server in a real study)
  allows the analyses the vote table cannot support: a mixed-effects model with participant
  and item effects, participants as samples, and quality flags; the simulated side-biased and
  fast participants are flagged (a per-participant side test at p ≈ 0.005 can also flag an
  ordinary participant by chance among dozens — read the flags with the number of tests in
  mind).
* **Power**: with an exact binomial test per item (5 %, power 80 %) a follow-up needs about
  200 votes per item to detect a 60 % preference, 90 for 65 % and 49 for 70 % (the Monte-Carlo
  check agrees) — the thesis' 59 votes per item could only show shares of about 70 % or more,
  which is why 9 of its items are not significant. Its parts had large standardised effects
  (d ≈ 1.4–3.1), so 5–10 items suffice for its t-test at α = 0.005; a smaller effect (d = 0.5)
  would need about 50 items per part.
'''),
    code(END),
]

# ======================================================================================
NOTEBOOKS = {"fog": FOG, "bokeh": BOKEH, "star": STAR, "study": STUDY}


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
    ap.add_argument("--update-text", action="store_true",
                    help="only replace the markdown cells of the existing (executed) notebooks, keeping their outputs")
    args = ap.parse_args(argv)
    for name in args.names:
        nb = build(name)
        path = HERE / f"{name}.ipynb"
        if args.update_text:
            old = nbformat.read(path, as_version=4)
            if [c.cell_type for c in old.cells] != [c.cell_type for c in nb.cells] or any(
                    a.source != b.source for a, b in zip(old.cells, nb.cells) if a.cell_type == "code"):
                raise SystemExit(f"{path}: code cells changed; execute it again instead")
            for a, b in zip(old.cells, nb.cells):
                a.source = b.source
            nbformat.write(old, path)
            print(path)
            continue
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
