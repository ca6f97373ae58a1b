"""Realism against physics: every effect's models scored against Mitsuba references (issue 11).

One command, ``stereofx bench --realism [--out DIR] [--count N] [--size WxH] [--spp S]``,
renders (or reuses) held-out synthetic scenes with :mod:`synth` and runs every registered
**study** on the scenes of its families, then writes the before/after table
``benchmarks/results/realism.md`` (and ``realism.csv``) — the thesis model always in the
row beside the new one.

Registry API (for the effect engineers — plug a study in with three lines)
--------------------------------------------------------------------------
::

    from evaluation.realism import register, Row

    @register("bokeh", families=("portrait", "night_street"), order=20)
    def bokeh_study(scene, ctx):            # scene: reference.io.Scene of one synth folder
        ...                                  # ctx: RealismContext (below)
        return [Row(effect="bokeh", family=ctx.family, scene=scene.name, reference="bokeh_0",
                    model="thesis", part="overall", psnr_db=..., noise_floor_db=...), ...]

* a study is ``func(scene, ctx) -> list[Row | dict]``; it is called once per scene folder
  whose ``meta.json`` family is in ``families``; raise :class:`StereofxError` (or any
  exception) and the runner records one ``status="error"`` row instead of stopping;
* ``ctx`` gives ``family``, ``meta`` (the scene's ``meta.json``), ``folder`` (Path),
  ``exposure``, ``clear_hdr()`` (exposed linear HDR left image, the exact input),
  ``gt_depth()``, ``estimated_depth(dense=True)`` (default matcher on the 8-bit pair, cached), ``reference(id)`` (exposed linear reference image), ``ref_meta(id)`` and
  ``desc()`` (the scene description rebuilt from the seed: sun, sky, lamps — no render);
* module :mod:`evaluation.realism.fog` registers itself on import; add your module name to
  :data:`STUDY_MODULES` (``evaluation.realism.bokeh`` etc. are already listed and skipped
  when missing) — that is the only edit this file needs;
* helpers: :func:`psnr_8bit` (PSNR on the 8-bit sRGB output, ``mask`` for a band),
  :func:`corrected_psnr` (the PSNR against the noise-free reference estimated from the
  reference's two-halves noise floor, see below).

Rows (:class:`Row`): ``effect, family, scene, reference, model, part`` (``overall``,
``band`` …), ``split`` (``model`` = effect on exact depth vs reference; ``depth`` and
``total`` when an estimated depth is used), ``psnr_db``, ``noise_floor_db`` (PSNR of the
reference's two half-spp renders), ``psnr_vs_clean_db`` (noise-corrected), ``metric`` /
``value`` for a non-PSNR score (e.g. ``spearman``), ``default`` (the model the library
uses by default), ``note``, ``status``.

Noise-corrected PSNR: the reference ``R = (A + B)/2`` of two independent half renders has
noise variance ``≈ MSE(A, B)/4``; for a model image ``E`` independent of that noise,
``MSE(E, R) = MSE(E, R_clean) + MSE(A, B)/4``, so ``MSE(E, R_clean)`` is estimated by the
difference (reported as ``inf`` when the difference is not positive, i.e. the model is
within the reference's noise). Both numbers are in the table.
"""

from __future__ import annotations

import dataclasses
import importlib
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from reference.errors import StereofxError

from ..report import machine_text

__all__ = ["Row", "Study", "STUDIES", "STUDY_MODULES", "register", "RealismContext", "psnr_8bit", "corrected_psnr",
           "run_realism", "write_tables", "realism_scenes", "scenes_text", "DEFAULT_FAMILIES", "FAMILY_OPTIONS",
           "FAMILY_SPP_FACTOR"]

#: modules that register studies when imported (missing ones are skipped with a note)
STUDY_MODULES = ("evaluation.realism.fog", "evaluation.realism.bokeh", "evaluation.realism.highlights",
                 "evaluation.realism.star", "evaluation.realism.photo")
#: families rendered by ``stereofx bench --realism`` unless told otherwise
DEFAULT_FAMILIES = ("landscape", "portrait", "night_street")
#: held-out seeds start here: no seed ≥ this was used to fit or tune anything
HELD_OUT_SEED = 1000
#: builder options per family for the realism scenes: the night street through an 85 mm f/1.4
#: lens, so its lamps blur into discs (at 35 mm and 320 px they stay below a pixel and clipping
#: would cost nothing measurable)
FAMILY_OPTIONS = {"night_street": {"lens": "tele"}}
#: spp multiplier per family: a street lit by ~15 small lamps needs more paths for the same noise
FAMILY_SPP_FACTOR = {"night_street": 2}


@dataclass
class Row:
    effect: str
    family: str
    scene: str
    reference: str
    model: str
    part: str = "overall"
    split: str = "model"
    psnr_db: float = float("nan")
    noise_floor_db: float = float("nan")
    psnr_vs_clean_db: float = float("nan")
    metric: str = ""
    value: float = float("nan")
    default: bool = False
    note: str = ""
    status: str = "ok"

    def as_dict(self) -> dict:
        return dataclasses.asdict(self)


COLUMNS = [f.name for f in dataclasses.fields(Row)]


@dataclass
class Study:
    effect: str
    families: tuple
    func: Callable
    order: int = 50
    description: str = ""


#: effect name → its study (one per effect; registering again replaces it)
STUDIES: dict[str, Study] = {}


def register(effect: str, *, families, order: int = 50, description: str = ""):
    """Decorator: register ``func(scene, ctx) -> list[Row | dict]`` as the study of ``effect``."""
    def deco(func):
        STUDIES[effect] = Study(effect, tuple(families), func, int(order), description or (func.__doc__ or "").strip())
        return func
    return deco


def load_studies() -> list[str]:
    """Import :data:`STUDY_MODULES`; returns notes for the ones that are missing."""
    notes = []
    for mod in STUDY_MODULES:
        try:
            importlib.import_module(mod)
        except ModuleNotFoundError as exc:
            if exc.name and mod.startswith(exc.name) or exc.name == mod:
                notes.append(f"{mod} not present: its rows are missing")
            else:
                raise
    return notes


# ----------------------------------------------------------------------------- metrics
# One definition of the 8-bit comparison (reference.quality); the realism rows and synth's noise floor share it.
from reference.quality import mse_8bit as _mse8  # noqa: E402
from reference.quality import psnr_8bit  # noqa: E402,F401  (re-exported: the studies import it from here)
from reference.quality import psnr_of_mse as _db  # noqa: E402


def corrected_psnr(reference, image, noise_floor_db, mask=None) -> float:
    """PSNR against the noise-free reference, estimated with the reference's noise floor (module doc)."""
    if noise_floor_db is None or not np.isfinite(noise_floor_db):
        return float("nan")
    noise = 10.0 ** (-float(noise_floor_db) / 10.0) / 4.0
    return _db(max(_mse8(reference, image, mask) - noise, 0.0))


# ----------------------------------------------------------------------------- context
@dataclass
class RealismContext:
    folder: Path
    meta: dict
    family: str
    scene: object = None
    _desc: dict | None = field(default=None, repr=False)

    @property
    def exposure(self) -> float:
        return float(self.meta["camera"]["exposure"])

    def clear_hdr(self) -> np.ndarray:
        """Exposed linear left image from ``hdr0.exr`` (unclipped; 1.0 = white clip)."""
        if self.scene.hdr_left is None:
            raise StereofxError(f"{self.folder.name}: no hdr0.exr")
        return (self.exposure * np.asarray(self.scene.hdr_left, np.float32)[..., :3]).astype(np.float32)

    def gt_depth(self) -> np.ndarray:
        from ..effects import gt_depth

        return gt_depth(self.scene)

    def ref_meta(self, rid: str) -> dict:
        for r in self.meta.get("references", []):
            if r.get("id") == rid:
                return r
        raise StereofxError(f"{self.folder.name}: no reference {rid!r}")

    def references(self, effect: str) -> list[dict]:
        return [r for r in self.meta.get("references", []) if r.get("effect") == effect]

    def reference(self, rid: str) -> np.ndarray:
        from reference.io import read_exr

        return np.asarray(read_exr(self.folder / self.ref_meta(rid)["file"]), np.float32)[..., :3]

    def estimated_depth(self, *, dense: bool = True, refine: str | None = None,
                        refine_options: dict | None = None) -> np.ndarray:
        """Depth (m) from the scene's 8-bit pair with the library's default matcher, cached per scene.

        ``dense=True`` fills the matcher's holes as KITTI does (background interpolation of
        the disparity), since most effects need a dense map; the sky stays ``+inf``.
        ``refine`` (a :data:`reference.refine.REFINERS` name, with ``refine_options``) refines
        the same raw disparity as an effect command would instead (cached per name and options; a
        strategy that takes the right image, as an effect command gives it, gets the scene's)."""
        cache = self.__dict__.setdefault("_est", {})
        if refine is not None:
            key = ("refine", refine, repr(sorted((refine_options or {}).items())))
            if key not in cache:
                from reference.refine import options_of, refine as run_refine

                cam = self.scene.camera
                raw = self.estimated_depth(dense=False)
                extra = {"right": np.asarray(self.scene.right, np.float32)} if "right" in options_of(refine) else {}
                d = run_refine(cam.disparity(raw), np.asarray(self.scene.left, np.float32), method=refine,
                               **extra, **(refine_options or {}))
                z = cam.depth(np.asarray(d, np.float32))
                cache[key] = np.where(np.isfinite(z), z, np.inf).astype(np.float32)
            return cache[key]
        key = "dense" if dense else "raw"
        if key not in cache:
            if "raw" not in cache:
                from reference.pipeline import depth_from_pair

                res = depth_from_pair(np.asarray(self.scene.left, np.float32), np.asarray(self.scene.right, np.float32),
                                      camera=self.scene.camera)
                cache["raw"] = np.asarray(res.depth, np.float32)
            if dense:
                from ..disparity_metrics import interpolate_background

                cam = self.scene.camera
                d = cam.disparity(np.where(np.isnan(cache["raw"]), np.nan, cache["raw"]))
                d = interpolate_background(np.where(np.isfinite(d), d, np.nan).astype(np.float32))
                z = cam.depth(np.maximum(d, 0.0))
                cache["dense"] = np.where(np.isfinite(z), z, np.inf).astype(np.float32)
        return cache[key]

    def desc(self) -> dict:
        """The scene description rebuilt from family and seed (lights, sun, sky; nothing rendered)."""
        if self._desc is None:
            from synth.scenes import build_scene

            w, h = self.meta["size"]
            self._desc = build_scene(self.family, seed=int(self.meta["seed"]), width=int(w), height=int(h),
                                     **self.meta.get("scene_options", {}))
        return self._desc


# ----------------------------------------------------------------------------- runner
def realism_scenes(out: Path, *, families=DEFAULT_FAMILIES, count: int = 6, size=(320, 240), spp: int = 512,
                   seed: int = HELD_OUT_SEED, workers: int = 1) -> list[Path]:
    """Render (or reuse: complete folders are skipped) ``count`` held-out scenes into ``out/scenes``."""
    from synth.dataset import generate

    sdir = Path(out) / "scenes"
    res = generate(sdir, families=list(families), count=int(count), width=int(size[0]), height=int(size[1]),
                   spp=int(spp), seed=int(seed), workers=int(workers),
                   scene_options={f: FAMILY_OPTIONS[f] for f in families if f in FAMILY_OPTIONS},
                   family_spp={f: int(spp) * FAMILY_SPP_FACTOR[f] for f in families if f in FAMILY_SPP_FACTOR})
    return [Path(r["folder"]) for r in res]


def _scene_folders(dirs) -> list[Path]:
    found = []
    for d in dirs:
        d = Path(d)
        if (d / "meta.json").exists():
            found.append(d)
        elif d.is_dir():
            found += sorted(p.parent for p in d.glob("*/meta.json"))
    return found


def run_realism(scene_dirs, *, effects=None) -> tuple[list[dict], list[str]]:
    """Run the registered studies on scene folders (or folders of them). Returns ``(rows, notes)``."""
    import json

    from reference.io import read_scene
    from reference.progress import progress

    notes = load_studies()
    studies = sorted(STUDIES.values(), key=lambda s: (s.order, s.effect))
    if effects:
        unknown = set(effects) - set(STUDIES)
        if unknown:
            raise StereofxError(f"unknown realism effect(s) {sorted(unknown)}; registered: {', '.join(STUDIES)}")
        studies = [s for s in studies if s.effect in effects]
    folders = _scene_folders(scene_dirs)
    if not folders:
        raise StereofxError(f"no scene folders (with meta.json) under {[str(d) for d in scene_dirs]}")
    rows: list[dict] = []
    jobs = []
    for f in folders:
        meta = json.loads((f / "meta.json").read_text())
        for st in studies:
            if meta.get("family") in st.families:
                jobs.append((f, meta, st))
    with progress(max(1, len(jobs)), "realism") as bar:
        for f, meta, st in jobs:
            t0 = time.perf_counter()
            ctx = RealismContext(folder=f, meta=meta, family=meta.get("family", ""))
            try:
                ctx.scene = read_scene(f)
                got = st.func(ctx.scene, ctx)
                for r in got:
                    d = r.as_dict() if isinstance(r, Row) else {**Row("", "", "", "", "").as_dict(), **r}
                    rows.append(d)
            except Exception as exc:  # one failing study must not hide the others' rows
                rows.append(Row(effect=st.effect, family=ctx.family, scene=f.name, reference="", model="",
                                status="error", note=f"{type(exc).__name__}: {exc}").as_dict())
            bar.update(1, f"{st.effect} {f.name} {time.perf_counter() - t0:.0f}s")
    return rows, notes


def _fmt(v) -> str:
    if isinstance(v, float):
        if math.isnan(v):
            return "–"
        if math.isinf(v):
            return "∞"
        return f"{v:.2f}"
    return str(v)


def summary_table(rows: list[dict]) -> str:
    """Markdown: per effect, family, reference, part and split, each model's mean PSNR over the scenes."""
    import pandas as pd

    df = pd.DataFrame([r for r in rows if r.get("status") == "ok"])
    if df.empty:
        return "(no rows)\n"
    out = []
    keys = ["effect", "family", "reference", "part", "split", "metric"]
    for key, g in df.groupby(keys, sort=False):
        eff, fam, ref, part, split, metric = key
        for model, gm in g.groupby("model", sort=False):
            val = gm["value"].mean() if metric else gm["psnr_db"].mean()
            out.append({"effect": eff, "family": fam, "reference": ref, "part": part, "split": split,
                        "model": model + (" (default)" if bool(gm["default"].any()) else ""),
                        "metric": metric or "PSNR dB", "value": float(val),
                        "vs clean ref": float(gm["psnr_vs_clean_db"].replace([np.inf], 99.0).mean())
                        if not metric else float("nan"),
                        "noise floor dB": float(gm["noise_floor_db"].mean()), "scenes": int(len(gm))})
    cols = list(out[0].keys())
    lines = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    for o in out:
        lines.append("| " + " | ".join(_fmt(o[c]) for c in cols) + " |")
    return "\n".join(lines) + "\n"


def write_tables(rows: list[dict], md_path: Path, *, header: str = "", notes=()) -> Path:
    """Write the summary and per-scene Markdown table to ``md_path`` and all rows to ``.csv`` beside it."""
    import pandas as pd

    from reference.io import atomic_path

    md_path = Path(md_path)
    md_path.parent.mkdir(parents=True, exist_ok=True)
    df = pd.DataFrame(rows, columns=COLUMNS + [c for c in (rows[0] if rows else {}) if c not in COLUMNS])
    with atomic_path(md_path.with_suffix(".csv")) as tmp:
        df.to_csv(tmp, index=False)
    per = ["| " + " | ".join(COLUMNS[:-1]) + " |", "|" + "---|" * (len(COLUMNS) - 1)]
    for r in rows:
        per.append("| " + " | ".join(_fmt(r.get(c, "")) for c in COLUMNS[:-1]) + " |")
    text = (header + "\n## Summary (mean over scenes)\n\n" + summary_table(rows)
            + ("\n## Notes\n\n" + "\n".join(f"- {n}" for n in notes) + "\n" if notes else "")
            + "\n## Every row\n\n" + "\n".join(per) + "\n")
    with atomic_path(md_path) as tmp:
        Path(tmp).write_text(text)
    return md_path


def scenes_text(dirs) -> str:
    """``"landscape 320×240 512 spp ×2, night_street (lens=tele) 320×240 1024 spp ×2"`` from the meta files."""
    import json
    from collections import Counter

    kinds = Counter()
    for f in _scene_folders(dirs):
        m = json.loads((f / "meta.json").read_text())
        opts = "".join(f" ({k}={v})" for k, v in sorted(m.get("scene_options", {}).items()))
        kinds[f"{m['family']}{opts} {m['size'][0]}×{m['size'][1]} {m['spp']} spp"] += 1
    return ", ".join(f"{k} ×{n}" for k, n in sorted(kinds.items()))


def run_cli(args) -> int:
    """``stereofx bench --realism``: render/reuse held-out scenes, run the studies, write the table."""
    import sys

    try:
        w, h = (int(v) for v in str(args.size).lower().split("x"))
    except ValueError:
        raise StereofxError(f"--size must be WxH (e.g. 320x240), got {args.size!r}") from None
    if w < 16 or h < 16:
        raise StereofxError(f"--size must be at least 16x16, got {args.size!r}")
    if args.count < 1:
        raise StereofxError(f"--count must be ≥ 1, got {args.count}")
    out = Path(args.out or "out/realism")
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    dirs = [Path(d) for d in args.data] if args.data else realism_scenes(
        out, count=args.count, size=(w, h), spp=args.spp, workers=max(1, int(args.workers or 1)))
    rows, notes = run_realism(dirs, effects=args.effects)
    cmd = "stereofx " + " ".join(sys.argv[1:]) if sys.argv and "stereofx" in sys.argv[0] else \
        f"stereofx bench --realism --count {args.count} --size {w}x{h} --spp {args.spp}"
    header = (f"# Realism against physics (issue 11)\n\nCommand: `{cmd}`  \nMachine: {machine_text()}  \n"
              f"Date: {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}  \n"
              f"Scenes: {len(_scene_folders(dirs))} held-out synthetic scenes (seeds ≥ {HELD_OUT_SEED}; nothing was "
              f"fitted or tuned on them): {scenes_text(dirs)}; effects on the exact depth and the "
              f"exposed HDR input; PSNR on the 8-bit sRGB output. `vs clean ref` subtracts the reference's own noise "
              f"(module doc of evaluation.realism); `noise floor` = PSNR between the reference's two half-spp renders.\n")
    md = write_tables(rows, out / "realism.md", header=header, notes=notes)
    if getattr(args, "record", True) and Path("benchmarks/results").is_dir() and not args.data:
        md = write_tables(rows, Path("benchmarks/results/realism.md"), header=header, notes=notes)
    print(summary_table(rows))
    for n in notes:
        print(f"bench: note: {n}", file=sys.stderr)
    bad = sum(r.get("status") == "error" for r in rows)
    print(f"bench: realism: {len(rows)} rows ({bad} errors) → {md} (+ .csv) in {time.perf_counter() - t0:.0f} s",
          file=sys.stderr)
    return 0
