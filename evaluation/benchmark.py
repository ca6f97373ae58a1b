"""Benchmark runner: data sets × matchers × refinement strategies × effects → one tidy table.

A *data set* is a folder of scene folders (DESIGN.md's format; real Middlebury scenes as
distributed load unchanged, synthetic ones from ``stereofx synth`` carry extra ground
truth); a folder that is itself a scene counts as a data set of one.

Work is split into tasks that Dask distributed runs in parallel (a local cluster of
``workers`` processes by default, an existing scheduler with ``scheduler=``, or in this
process with ``workers=0``):

* ``match`` (scene, matcher) → raw disparity (cached as PFM),
* ``evaluate`` (scene, matcher, refiner) → refined disparity, its disparity metrics over the
  ``all``/``nonocc``/``disc`` regions plus edge metrics, and for every effect the error
  split of :mod:`evaluation.effects` — as rows of the table.

Every task's result is cached under ``OUT/cache`` keyed by scene content, method names and
:data:`CACHE_VERSION`, so an interrupted run resumes where it stopped and a rerun only
computes what is new. A method that fails on a scene is recorded in the table
(``status="error"`` with the message in ``note``); one that cannot run for lack of input
(a :class:`~reference.errors.StereofxError`, e.g. no scribbles for matting) is recorded as
``status="skipped"``. Nothing crashes the run.

The table (long/tidy: one value per row) has the columns of :data:`COLUMNS` and is
written as ``results.csv`` and ``results.parquet``.
"""

from __future__ import annotations

import hashlib
import json
import os
import time
import traceback
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from reference.errors import StereofxError

__all__ = [
    "COLUMNS",
    "CACHE_VERSION",
    "SceneRef",
    "discover_scenes",
    "describe_layouts",
    "estimate_seconds",
    "plan_names",
    "available_matchers",
    "available_refiners",
    "load_scene",
    "match_task",
    "evaluate_task",
    "run_benchmark",
    "changed_fraction",
    "CHANGE_PART",
    "write_table",
    "read_table",
]

CACHE_VERSION = "2"  # 2: rows record the effect's changed fraction; star strength per scene
COLUMNS = ["kind", "dataset", "scene", "matcher", "refiner", "effect", "reference", "region", "part", "metric",
           "value", "noise_floor_db", "status", "note"]
RAW = "none"  # the refiner name for "raw matcher output, unrefined"


# ----------------------------------------------------------------------------- scenes
@dataclass(frozen=True)
class SceneRef:
    """Where a scene lives and how to load it (``scale`` resizes on load).

    ``layout`` is one of :data:`evaluation.datasets.LAYOUTS` (``frame``: the KITTI frame);
    ``effects``, when not empty, limits the effects the scene is scored on (the quick set
    scores each scene only on effects that change it).
    """

    dataset: str
    name: str
    path: str
    scale: float = 1.0
    layout: str = "middlebury-2014"
    frame: str = ""
    effects: tuple = ()

    @property
    def key(self) -> str:
        from .datasets import layout_files

        stamp = []
        for q in layout_files(self.path, self.layout, self.frame):
            st = q.stat()
            stamp.append(f"{q.name}:{st.st_size}:{int(st.st_mtime)}")
        p = Path(self.path)
        h = hashlib.sha1(("|".join([CACHE_VERSION, str(p.resolve()), self.frame, str(self.scale), *stamp])).encode()
                         ).hexdigest()[:10]
        return f"{self.dataset}__{self.name}__{h}"


def discover_scenes(data, *, scale: float = 1.0) -> list[SceneRef]:
    """Scenes in each data-set folder of ``data`` (a path or a list of paths), in any layout
    of :data:`evaluation.datasets.LAYOUTS`.

    A data-set folder may be a scene itself (or a KITTI ``training`` folder), hold scene
    folders, or hold data-set folders (two levels: ``data/middlebury/Motorcycle``). Sorted
    by data set, then name.
    """
    from .datasets import LAYOUTS, find_scenes

    roots = [data] if isinstance(data, (str, os.PathLike)) else list(data)
    found: list[SceneRef] = []
    for root in roots:
        got = find_scenes(root)
        if not got:
            raise StereofxError(f"{root}: no scene folders found (recognised layouts: "
                                f"{'; '.join(LAYOUTS.values())})")
        found += [SceneRef(f.dataset, f.name, f.path, scale, f.layout, f.frame) for f in got]
    return found


def describe_layouts(scenes) -> list[str]:
    """One line per data set: which layout(s) were recognised, how many scenes."""
    from .datasets import LAYOUTS

    by: dict = {}
    for s in scenes:
        by.setdefault(s.dataset, {}).setdefault(s.layout, []).append(s.name)
    lines = []
    for ds, lay in by.items():
        for name, names in lay.items():
            lines.append(f"{ds}: {len(names)} scene(s) in layout {name} — {LAYOUTS.get(name, name)}")
    return lines


def load_scene(ref: SceneRef):
    """Read the scene, resized by ``ref.scale`` (area for images, nearest for maps)."""
    from .datasets import read_layout_scene

    s = read_layout_scene(ref.path, ref.layout, ref.frame, name=ref.name)
    s.name = ref.name
    if ref.scale == 1.0:
        return s
    import cv2

    h, w = s.left.shape[:2]
    nw, nh = max(8, round(w * ref.scale)), max(8, round(h * ref.scale))
    area = lambda a: cv2.resize(a, (nw, nh), interpolation=cv2.INTER_AREA)  # noqa: E731
    near = lambda a: cv2.resize(a, (nw, nh), interpolation=cv2.INTER_NEAREST)  # noqa: E731
    fx = nw / w
    s.left, s.right = area(s.left), area(s.right)
    for name in ("hdr_left", "hdr_right"):
        if getattr(s, name) is not None:
            setattr(s, name, area(getattr(s, name)))
    for name in ("disparity", "disparity_right"):
        if getattr(s, name) is not None:
            setattr(s, name, (near(getattr(s, name)) * fx).astype(np.float32))
    for name in ("mask_nocc", "alpha", "scribbles", "depth"):
        if getattr(s, name) is not None:
            setattr(s, name, near(getattr(s, name)))
    s.camera = s.camera.scaled(fx)
    s.calib = {**s.calib, "ndisp": int(np.ceil(int(s.calib.get("ndisp", 0)) * fx)) if s.calib.get("ndisp") else 0}
    return s


# ----------------------------------------------------------------------------- registries
def _fallback_match(left, right, *, max_disparity: int, **_):
    """OpenCV SGBM (Hirschmüller 2008) with its usual settings: used only while
    :mod:`reference.stereo` has no matcher registry."""
    import cv2

    from reference.color import linear_to_srgb

    g = lambda im: (np.clip(linear_to_srgb(im.mean(axis=2)), 0, 1) * 255).astype(np.uint8)  # noqa: E731
    nd = int(np.ceil(max(16, max_disparity) / 16.0) * 16)
    sg = cv2.StereoSGBM_create(minDisparity=0, numDisparities=nd, blockSize=5, P1=8 * 25, P2=32 * 25,
                               uniquenessRatio=10, disp12MaxDiff=1, mode=cv2.STEREO_SGBM_MODE_SGBM)
    d = sg.compute(g(left), g(right)).astype(np.float32) / 16.0
    d[d < 0] = np.nan
    return d


def available_matchers() -> dict:
    """``{name: callable(left, right, *, max_disparity)}``: the registry of :mod:`reference.stereo`,
    or an OpenCV SGBM fallback named ``opencv-sgbm`` while that registry does not exist."""
    try:
        from reference.stereo import MATCHERS, match  # noqa: F401
    except ImportError:
        return {"opencv-sgbm": _fallback_match}
    out, seen = {}, []
    for name, fn in MATCHERS.items():
        if any(fn is f for f in seen):
            continue  # an alias ("default" = the default matcher): run it once, under its own name
        seen.append(fn)
        out[name] = (lambda n: (lambda left, right, *, max_disparity, **kw: match(left, right, method=n,
                                                                                  max_disparity=max_disparity, **kw)))(name)
    return out


def available_refiners() -> list[str]:
    """Names of :data:`reference.refine.REFINERS` (``none``, the raw disparity, comes first)."""
    try:
        from reference.refine import REFINERS
    except ImportError:
        return [RAW]
    return [RAW] + [n for n in REFINERS if n != RAW]


def _select(requested, available, what):
    if requested is None or list(requested) == ["all"]:
        return list(available)
    bad = [r for r in requested if r not in available]
    if bad:
        raise StereofxError(f"unknown {what} {bad[0]!r}; choose from {', '.join(available)}")
    return list(requested)


# ----------------------------------------------------------------------------- rows
def _row(**kw) -> dict:
    r = {c: "" for c in COLUMNS}
    r.update(value=float("nan"), noise_floor_db=float("nan"), status="ok")
    r.update(kw)
    return r


def _fail_note(exc: BaseException) -> tuple[str, str]:
    if isinstance(exc, StereofxError):
        return "skipped", str(exc)
    tb = traceback.extract_tb(exc.__traceback__)
    where = f" at {Path(tb[-1].filename).name}:{tb[-1].lineno}" if tb else ""
    return "error", f"{type(exc).__name__}: {exc}{where}"


def _cache_dir(cache: str | Path, ref: SceneRef) -> Path:
    d = Path(cache) / ref.key
    d.mkdir(parents=True, exist_ok=True)
    return d


def _safe(name: str) -> str:
    return "".join(c if c.isalnum() or c in "-_." else "_" for c in name)


def _save_json(path: Path, data) -> None:
    from reference.io import write_json

    write_json(path, data)


# ----------------------------------------------------------------------------- tasks
def match_task(ref: SceneRef, matcher: str, cache: str) -> dict:
    """Run one matcher on one scene; cache the raw disparity. Returns ``{"path", "seconds"}``
    or ``{"error", "status"}``."""
    from reference.io import read_disparity, write_disparity

    d = _cache_dir(cache, ref)
    pfm, info = d / f"raw__{_safe(matcher)}.pfm", d / f"raw__{_safe(matcher)}.json"
    if info.exists():
        meta = json.loads(info.read_text())
        if "error" in meta or pfm.exists():
            return meta
    try:
        s = load_scene(ref)
        fn = available_matchers()[matcher]
        t0, c0 = time.perf_counter(), time.process_time()
        raw = fn(s.left, s.right, max_disparity=min(s.max_disparity(), s.left.shape[1] - 1))
        if isinstance(raw, tuple):
            raw = raw[0]
        sec, cpu = time.perf_counter() - t0, time.process_time() - c0
        raw = np.asarray(raw, dtype=np.float32)
        if raw.shape != s.left.shape[:2]:
            raise RuntimeError(f"matcher returned shape {raw.shape}, expected {s.left.shape[:2]}")
        write_disparity(pfm, raw)
        read_disparity(pfm)
        meta = {"path": str(pfm), "seconds": sec, "cpu_seconds": cpu}
    except Exception as exc:  # a failing matcher is recorded, not fatal
        status, note = _fail_note(exc)
        meta = {"error": note, "status": status}
    _save_json(info, meta)
    return meta


def _disparity_rows(base: dict, disp, scene, regions) -> list[dict]:
    from .disparity_metrics import disparity_metrics, edge_metrics

    rows = []
    for region, mask in regions.items():
        m = disparity_metrics(disp, scene.disparity, mask=mask, d1=True)
        for k, v in m.items():
            rows.append(_row(**base, kind="disparity", region=region, metric=k, value=float(v)))
    e = edge_metrics(disp, scene.disparity, band=regions["disc"])
    for k, v in e.items():
        rows.append(_row(**base, kind="disparity", region="disc", metric=k, value=float(v)))
    return rows


def _preview(path: Path, image) -> None:
    from reference.io import write_image

    write_image(path, np.clip(image, 0, 1))


def _effect_gt(cdir: Path, scene, job, seed: int):
    """E(gt) for a job, cached as EXR (shared by every matcher/refiner of the scene)."""
    from reference.io import read_exr, write_exr

    from .effects import gt_disparity, run_effect

    p = cdir / f"effect__{_safe(job.effect)}_{_safe(job.id)}__gt.exr"
    if p.exists():
        return read_exr(p), []
    img, notes = run_effect(job.effect, scene, gt_disparity(scene), job.params, seed=seed)
    write_exr(p, img)
    _preview(p.with_suffix(".png"), img)
    return img, notes


def _reference_image(job, shape, path=None):
    from reference.io import read_image

    path = job.reference_path if path is None else path
    if path is None:
        return None
    r = read_image(path)
    if r.shape[:2] != tuple(shape[:2]):
        import cv2

        r = cv2.resize(r, (shape[1], shape[0]), interpolation=cv2.INTER_AREA)
    return r


def _split_cached(cdir: Path, scene, job, e_ref, e_gt) -> dict:
    """The error split; the ``model`` parts (E(gt) vs references) do not depend on the
    matcher or refiner and are computed once per scene and job (cached as JSON). The
    noise-free extra references are scored without FLIP (its cost dominates a task)."""
    from .image_metrics import IMAGE_METRICS, image_metrics

    cheap = tuple(m for m in IMAGE_METRICS if m != "flip")
    out = {"depth": image_metrics(e_gt, e_ref)}
    refs = {"": (job.reference_path, IMAGE_METRICS)}
    refs.update({f"-{k}": (p, cheap) for k, p in job.extra_references.items()})
    for suffix, (path, metrics) in refs.items():
        if path is None:
            continue
        r_img = _reference_image(job, scene.left.shape, path)
        mpath = cdir / f"effect__{_safe(job.effect)}_{_safe(job.id)}__model{suffix}.json"
        if mpath.exists():
            model = json.loads(mpath.read_text())
        else:
            model = image_metrics(r_img, e_gt, metrics=metrics)
            _save_json(mpath, model)
        out[f"model{suffix}"] = model
        out[f"total{suffix}"] = image_metrics(r_img, e_ref, metrics=metrics)
    return out


def evaluate_task(ref: SceneRef, matcher: str, refiner: str, raw: dict, effects: tuple, cache: str,
                  seed: int = 0) -> list[dict]:
    """Refine one raw disparity, score it and every effect; return (and cache) the rows."""
    from reference.io import read_disparity, write_disparity

    if ref.effects:
        effects = tuple(e for e in effects if e in ref.effects)
    d = _cache_dir(cache, ref)
    tag = f"{_safe(matcher)}__{_safe(refiner)}"
    rows_path = d / f"rows__{tag}__{_safe('+'.join(effects))}.json"
    if rows_path.exists():
        return json.loads(rows_path.read_text())
    base = dict(dataset=ref.dataset, scene=ref.name, matcher=matcher, refiner=refiner)
    rows: list[dict] = []
    t_task, c_task = time.perf_counter(), time.process_time()
    if "error" in raw:
        rows.append(_row(**base, kind="disparity", metric="error", status=raw.get("status", "error"),
                         note=f"matcher failed: {raw['error']}"))
        _save_json(rows_path, rows)
        return rows
    try:
        scene = load_scene(ref)
        disp_raw = read_disparity(raw["path"])
        if refiner == RAW:
            disp, sec = disp_raw, float(raw.get("seconds", np.nan))
            rows.append(_row(**base, kind="time", metric="seconds_match", value=sec))
            rows.append(_row(**base, kind="time", metric="cpu_seconds_match", value=float(raw.get("cpu_seconds", np.nan))))
        else:
            from reference.refine import refine

            extras = {}
            if scene.scribbles is not None:
                extras["scribbles"] = scene.scribbles
            if scene.alpha is not None:
                extras["alpha"] = scene.alpha.astype(np.float32) / float(np.iinfo(scene.alpha.dtype).max) \
                    if scene.alpha.dtype.kind == "u" else scene.alpha
            t0 = time.perf_counter()
            disp = np.asarray(refine(disp_raw, scene.left, method=refiner, **extras), dtype=np.float32)
            sec = time.perf_counter() - t0
            rows.append(_row(**base, kind="time", metric="seconds_refine", value=sec))
        write_disparity(d / f"disp__{tag}.pfm", disp)
    except Exception as exc:
        status, note = _fail_note(exc)
        rows.append(_row(**base, kind="disparity", metric="error", status=status, note=f"refine failed: {note}"))
        _save_json(rows_path, rows)
        return rows

    if scene.disparity is None:
        rows.append(_row(**base, kind="disparity", metric="error", status="skipped",
                         note="no ground-truth disparity (disp0GT.pfm): disparity metrics not scored"))
    else:
        from .disparity_metrics import region_masks

        try:
            regions = region_masks(scene.disparity, mask_nocc=scene.mask_nocc)
            rows += _disparity_rows(base, disp, scene, regions)
        except Exception as exc:
            status, note = _fail_note(exc)
            rows.append(_row(**base, kind="disparity", metric="error", status=status, note=f"scoring failed: {note}"))
        if scene.mask_nocc is None:
            rows.append(_row(**base, kind="note", metric="note", status="ok",
                             note="no mask0nocc.png: nonocc region = all known pixels"))

    if refiner != RAW and effects:
        try:
            rows += _effect_rows(base, scene, disp, effects, d, tag, seed)
        except Exception as exc:  # a bug in scoring must not stop the run either
            status, note = _fail_note(exc)
            rows.append(_row(**base, kind="effect", metric="error", status="error", note=f"effects failed: {note}"))
    rows.append(_row(**base, kind="time", metric="seconds_task", value=time.perf_counter() - t_task,
                     note=f"{scene.left.shape[1]}x{scene.left.shape[0]}"))
    # the worker's CPU time (all its threads): what the task costs on a quiet machine, where wall ≈ CPU / threads
    rows.append(_row(**base, kind="time", metric="cpu_seconds_task", value=time.process_time() - c_task,
                     note=f"{scene.left.shape[1]}x{scene.left.shape[0]}"))
    _save_json(rows_path, rows)
    return rows


def _effect_rows(base, scene, disp, effects, cdir, tag, seed) -> list[dict]:
    from .effects import available_effects, effect_jobs, run_effect

    rows = []
    avail = available_effects()
    if scene.disparity is None and scene.depth is None:
        for e in effects:
            rows.append(_row(**base, kind="effect", effect=e, metric="error", status="skipped",
                             note="no ground-truth depth: effect not scored"))
        return rows
    runnable = [e for e in effects if not avail.get(e)]
    for e in effects:
        if avail.get(e):
            rows.append(_row(**base, kind="effect", effect=e, metric="error", status="skipped", note=avail[e]))
    for job in effect_jobs(scene, runnable):
        eb = dict(base, kind="effect", effect=job.effect, reference=job.id)
        try:
            e_gt, notes_gt = _effect_gt(cdir, scene, job, seed)
            t0 = time.perf_counter()
            e_ref, notes = run_effect(job.effect, scene, disp, job.params, seed=seed)
            sec = time.perf_counter() - t0
            _preview(cdir / f"effect__{_safe(job.effect)}_{_safe(job.id)}__{tag}.png", e_ref)
            split = _split_cached(cdir, scene, job, e_ref, e_gt)
        except Exception as exc:
            status, note = _fail_note(exc)
            rows.append(_row(**eb, metric="error", status=status, note=f"{job.effect} failed: {note}"))
            continue
        rows.append(_row(**{**eb, "kind": "time"}, metric=f"seconds_{job.effect}", value=sec))
        for part, vals in split.items():
            for k, v in vals.items():
                rows.append(_row(**eb, part=part, metric=k, value=float(v), noise_floor_db=job.noise_floor_db))
        # how much of the image the effect changes at all (as displayed): a pair it leaves
        # unchanged cannot rank refinements and is excluded from the rankings (evaluation.answer)
        changed = changed_fraction(e_gt, scene.left)
        rows.append(_row(**eb, part=CHANGE_PART, metric="changed_fraction", value=changed))
        if changed == 0.0:
            notes.append(f"{job.effect} from ground truth left the image unchanged (nothing to apply it to, e.g. "
                         "no highlight passed the size rule)")
        for note in sorted(set(job.notes + notes_gt + notes)):
            rows.append(_row(**{**eb, "kind": "note"}, metric="note", note=note))
    return rows


#: the ``part`` of the row recording how much of the image the effect (from ground truth) changed
CHANGE_PART = "gt-vs-input"


def changed_fraction(effect_image, image) -> float:
    """Fraction of pixels whose displayed 8-bit sRGB value (any channel) the effect changed."""
    from reference.color import linear_to_srgb

    def q(a):
        return np.round(np.clip(linear_to_srgb(np.clip(np.asarray(a, np.float32), 0, 1)), 0, 1) * 255)

    return float((q(effect_image) != q(image)).any(axis=2).mean())


# ----------------------------------------------------------------------------- running
class quiet_inner:
    """Silence the progress bars of the stages called inside a run (bars already open keep
    reporting): the runner's own bar is the one progress display."""

    def __enter__(self):
        from reference import progress as _p

        self._saved = (_p._quiet_override, os.environ.get("STEREOFX_QUIET"))
        _p._quiet_override = True
        return self

    def __exit__(self, *exc):
        from reference import progress as _p

        _p._quiet_override = self._saved[0]
        if self._saved[1] is None:
            os.environ.pop("STEREOFX_QUIET", None)
        else:
            os.environ["STEREOFX_QUIET"] = self._saved[1]
        return False


#: CPU seconds per megapixel of one task on one worker: ``match`` per matcher, ``eval``
#: (refine + disparity metrics + every effect job with its scores) per refinement and effect
#: job. From the worker CPU times (``cpu_seconds_*`` rows) of the two-scene 450×375 run in
#: ``benchmarks/results/bench_data.md`` (2026-12-20); the OpenCV HH/3-way modes and matting
#: (no scribbles there) scaled from ``perf.md``. On a quiet 2-core machine wall ≈ CPU / 2;
#: under load it is longer (the run prints the ratio). A run's own cache refines them.
RATES_S_PER_MP = {
    "match": {"sgm": 8.3, "sgm4": 7.7, "isgm": 4.1, "opencv-sgbm": 1.2, "opencv-sgbm-3way": 0.8, "opencv-hh": 1.4,
              "opencv-hh4": 2.0},
    "refine": {"none": 0.0, "gaussian": 0.5, "joint-bilateral": 6.0, "segment-median": 13.0, "matting-layered": 49.0,
               "weighted-median": 9.5, "wls": 26.0, "guided": 3.6, "bilateral-solver": 11.0, "scanline": 7.7},
    "score": 1.8,  # loading the scene and the disparity metrics of one task
    "effect_job": 10.0,  # one effect job: E(refined), its preview and the scores (fog and FLIP dominate)
}


def _learned_rates(cache: Path) -> dict:
    """Per-refiner seconds per megapixel of whole evaluate tasks in an earlier run's cache."""
    import re

    acc: dict = {}
    if not cache.is_dir():
        return {}
    for p in cache.glob("*/rows__*.json"):
        try:
            rows = json.loads(p.read_text())
        except (OSError, ValueError):
            continue
        jobs = len({(r.get("effect"), r.get("reference")) for r in rows if r.get("kind") == "effect"
                    and r.get("status") == "ok" and r.get("metric") == "psnr"})
        for r in rows:
            if r.get("metric") == "seconds_task" and re.fullmatch(r"\d+x\d+", str(r.get("note", ""))):
                w, h = (int(v) for v in r["note"].split("x"))
                acc.setdefault((r["refiner"], jobs), []).append(float(r["value"]) / (w * h / 1e6))
    return {k: float(np.median(v)) for k, v in acc.items()}


def estimate_seconds(scenes, matchers, refiners, effects, *, workers: int, cache=None) -> dict:
    """Wall time the run should take: task costs (:data:`RATES_S_PER_MP`, or the same refiner's
    median from ``cache`` when it holds earlier tasks) × pixels, minus what is cached, spread
    over the workers. Returns ``{"seconds", "tasks", "cached", "source"}``."""
    import cv2

    learned = _learned_rates(Path(cache)) if cache else {}
    total, n, cached = 0.0, 0, 0
    for ref in scenes:
        files = [q for q in Path(ref.path).iterdir() if q.suffix.lower() in (".png", ".ppm", ".jpg")] \
            if ref.layout != "middlebury-2014" or not (Path(ref.path) / "im0.png").exists() else [Path(ref.path) / "im0.png"]
        im = cv2.imread(str(files[0]), cv2.IMREAD_UNCHANGED) if files else None
        mp = (im.shape[0] * im.shape[1] / 1e6 if im is not None else 0.2) * ref.scale ** 2
        eff = [e for e in effects if not ref.effects or e in ref.effects]
        jobs = len(eff)
        meta = Path(ref.path) / "meta.json"
        if meta.exists():
            try:
                refs = json.loads(meta.read_text()).get("references") or []
                jobs = sum(1 for r in refs if r.get("effect") in eff) or jobs
            except ValueError:
                pass
        cdir = Path(cache) / ref.key if cache else None
        for m in matchers:
            n += 1
            if cdir is not None and (cdir / f"raw__{_safe(m)}.json").exists():
                cached += 1
            else:
                total += RATES_S_PER_MP["match"].get(m, 2.0) * mp
            for r in refiners:
                n += 1
                if cdir is not None and list(cdir.glob(f"rows__{_safe(m)}__{_safe(r)}__*.json")):
                    cached += 1
                    continue
                k = (r, jobs if r != RAW else 0)
                if k in learned:
                    total += learned[k] * mp
                else:
                    total += (RATES_S_PER_MP["refine"].get(r, 5.0) + RATES_S_PER_MP["score"]
                              + (RATES_S_PER_MP["effect_job"] * jobs if r != RAW else 0.0)) * mp
    par = max(1, int(workers))
    return {"seconds": total / par, "tasks": n, "cached": cached,
            "source": "this folder's cached task times" if learned else "built-in rates (RATES_S_PER_MP)"}


def _client(scheduler: str | None, workers: int):
    import logging

    from distributed import Client, LocalCluster

    if scheduler:
        return Client(scheduler), None
    # Workers inherit the environment: only the runner reports progress, and each worker's
    # native thread pools (OpenMP in FLIP and OpenCV, numba) get their share of the cores.
    threads = str(max(1, (os.cpu_count() or 1) // max(1, workers)))
    env = {"STEREOFX_QUIET": "1", "OMP_NUM_THREADS": threads, "NUMBA_NUM_THREADS": threads}
    old = {k: os.environ.get(k) for k in env}
    os.environ.update(env)
    try:
        cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=":0",
                               silence_logs=logging.ERROR)
    finally:
        for k, v in old.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
    return Client(cluster), cluster


def run_benchmark(data, *, out, matchers=None, refiners=None, effects=None, scheduler: str | None = None,
                  workers: int = 2, scale: float = 1.0, seed: int = 0, fresh: bool = False):
    """Run the grid and return the tidy table (a :class:`pandas.DataFrame`).

    Parameters
    ----------
    data : path or list of paths
        Data-set folders (see :func:`discover_scenes`) or a list of :class:`SceneRef`.
    out : path
        Output folder: ``results.csv``, ``results.parquet`` and ``cache/`` go here.
    matchers, refiners, effects : list of str, optional
        Subsets of the registries (default: everything registered; ``refiners`` always
        includes ``none``, the raw disparity).
    scheduler : str, optional
        Address of a running Dask scheduler; default: a local cluster of ``workers``
        processes, or in this process when ``workers=0``.
    scale : float
        Resize scenes on load (e.g. 0.25 for full-size Middlebury on a laptop).
    seed : int
        Seed passed to effects with randomness.
    fresh : bool
        Ignore (and overwrite) cached results.
    """
    import shutil

    from reference.progress import progress

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    cache = out / "cache"
    if fresh and cache.exists():
        shutil.rmtree(cache)
    cache.mkdir(exist_ok=True)
    scenes = list(data) if data and isinstance(data, list) and isinstance(data[0], SceneRef) else \
        discover_scenes(data, scale=scale)
    mnames, rnames, enames = plan_names(matchers, refiners, effects)
    n_eval = len(scenes) * len(mnames) * len(rnames)
    rows: list[dict] = []
    with progress(len(scenes) * len(mnames) + n_eval, "bench") as bar:
        if workers == 0 and not scheduler:
            with quiet_inner():
                _run_serial(scenes, mnames, rnames, enames, cache, seed, rows, bar)
        else:
            from distributed import as_completed

            client, cluster = _client(scheduler, workers)
            try:
                futs, what = [], {}
                for ref in scenes:
                    for m in mnames:
                        fm = client.submit(match_task, ref, m, str(cache), key=f"match-{ref.key}-{m}", pure=False)
                        futs.append(fm)
                        for r in rnames:
                            fe = client.submit(evaluate_task, ref, m, r, fm, enames, str(cache), seed,
                                               key=f"eval-{ref.key}-{m}-{r}", pure=False)
                            futs.append(fe)
                            what[fe.key] = (ref, m, r)
                for fut in as_completed(futs):
                    try:
                        res = fut.result()
                    except Exception as exc:  # a worker died (crash, memory): record it, go on
                        res = None
                        if fut.key in what:
                            ref, m, r = what[fut.key]
                            status, note = _fail_note(exc)
                            rows.append(_row(kind="disparity", dataset=ref.dataset, scene=ref.name, matcher=m,
                                             refiner=r, metric="error", status="error",
                                             note=f"task failed on the worker: {note}"))
                    if isinstance(res, list):
                        rows += res
                    bar.update(note=f"{fut.key}"[:60])
            finally:
                client.close()
                if cluster is not None:
                    cluster.close()
    df = _frame(rows)
    write_table(df, out)
    _save_json(out / "run.json", {"scenes": [{**vars(s), "key": s.key} for s in scenes], "matchers": mnames, "refiners": rnames,
                                  "effects": list(enames), "seed": seed, "scale": scale,
                                  "finished": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())})
    return df


def plan_names(matchers=None, refiners=None, effects=None) -> tuple[list, list, tuple]:
    """The matcher, refiner (``none`` first) and effect names a run uses."""
    from .effects import EFFECTS

    mnames = _select(matchers, list(available_matchers()), "matcher")
    rnames = _select(refiners, available_refiners(), "refiner")
    if RAW not in rnames:
        rnames = [RAW] + rnames
    return mnames, rnames, tuple(_select(effects, list(EFFECTS), "effect"))


def _run_serial(scenes, mnames, rnames, enames, cache, seed, rows, bar):
    for ref in scenes:
        for m in mnames:
            raw = match_task(ref, m, str(cache))
            bar.update(note=f"{ref.name} {m}")
            for r in rnames:
                rows += evaluate_task(ref, m, r, raw, enames, str(cache), seed)
                bar.update(note=f"{ref.name} {m} {r}")


def _frame(rows):
    import pandas as pd

    df = pd.DataFrame(rows, columns=COLUMNS)
    df["value"] = pd.to_numeric(df["value"], errors="coerce")
    df["noise_floor_db"] = pd.to_numeric(df["noise_floor_db"], errors="coerce")
    for c in COLUMNS:
        if c not in ("value", "noise_floor_db"):
            df[c] = df[c].astype(str)
    return df.sort_values(["kind", "dataset", "scene", "matcher", "refiner", "effect", "reference", "region",
                           "part", "metric"], kind="stable").reset_index(drop=True)


def write_table(df, out) -> tuple[Path, Path]:
    """Write ``results.csv`` and ``results.parquet`` atomically."""
    from reference.io import atomic_path

    out = Path(out)
    csv, pq = out / "results.csv", out / "results.parquet"
    with atomic_path(csv) as tmp:
        df.to_csv(tmp, index=False)
    with atomic_path(pq) as tmp:
        df.to_parquet(tmp, index=False)
    return csv, pq


def read_table(path):
    """Read a results table (CSV or Parquet, or a folder holding ``results.parquet``)."""
    import pandas as pd

    p = Path(path)
    if p.is_dir():
        p = p / "results.parquet"
    if not p.exists():
        raise StereofxError(f"results table not found: {p}")
    return pd.read_parquet(p) if p.suffix == ".parquet" else pd.read_csv(p, keep_default_na=False,
                                                                         na_values=["nan", "NaN", ""])
