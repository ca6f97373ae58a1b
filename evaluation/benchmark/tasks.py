"""The benchmark's two tasks (``match`` and ``evaluate``), their cache and the rows they produce."""

from __future__ import annotations

import json
import time
import traceback
from pathlib import Path

import numpy as np

from reference.errors import StereofxError

from .methods import RAW, available_matchers
from .scenes import SceneRef, load_scene


COLUMNS = ["kind", "dataset", "scene", "matcher", "refiner", "effect", "reference", "region", "part", "metric",
           "value", "noise_floor_db", "status", "note"]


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
    from ..disparity_metrics import disparity_metrics, edge_metrics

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

    from ..effects import gt_disparity, run_effect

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
    from ..image_metrics import IMAGE_METRICS, image_metrics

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
        from ..disparity_metrics import region_masks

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
    from ..effects import available_effects, effect_jobs, run_effect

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
