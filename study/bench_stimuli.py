"""A study from a benchmark run: the votes rank refinement strategies on the images the metrics scored.

``stereofx bench`` keeps, under ``RUN_DIR/cache/<scene key>/``, every effect it scored as a
display image: ``effect__<effect>_<job>__<matcher>__<refiner>.png`` (the effect from that
strategy's refined disparity) and ``effect__<effect>_<job>__gt.png`` (from ground-truth depth);
``RUN_DIR/run.json`` names the scenes, matchers, refiners and effects. The physical reference
of a job (synthetic scenes: ``gt/<effect>_<id>.exr``) is found as the benchmark finds it
(:func:`evaluation.effects.effect_jobs`). Nothing is re-rendered, so the stimuli are exactly
the images behind the benchmark's numbers.

One study part per effect; one item per (scene, reference job); its conditions are the
refiners (by name), ``gt-depth`` and, where the scene has one, ``reference``. Every pair of
an item's conditions is shown (:func:`study.design.trial_plan`). ``scores.json`` beside
``study.json`` holds each image's metrics against the item's reference (see
:mod:`study.metrics`).
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np

from reference.errors import StereofxError

GT_CONDITION = "gt-depth"
REFERENCE_CONDITION = "reference"


def _safe(name: str) -> str:
    from evaluation.benchmark import _safe as bench_safe

    return bench_safe(name)


def read_run(run_dir: str | Path) -> dict:
    """``run.json`` of a benchmark run folder, checked."""
    run_dir = Path(run_dir)
    f = run_dir / "run.json"
    if not f.is_file() or not (run_dir / "cache").is_dir():
        raise StereofxError(f"--from-bench {run_dir} is not a benchmark run folder (needs run.json and cache/; "
                            "make one with 'stereofx bench --data DIR --out RUN_DIR')")
    try:
        run = json.loads(f.read_text())
    except json.JSONDecodeError as exc:
        raise StereofxError(f"{f} is not valid JSON: {exc}") from None
    for k in ("scenes", "matchers", "refiners", "effects"):
        if k not in run:
            raise StereofxError(f"{f} has no {k!r}; rerun the benchmark")
    return run


def make_bench_study(run_dir: str | Path, out_dir: str | Path, *, effects=None, refiners=None, matcher=None,
                     max_scenes: int | None = None, metrics=None, **options) -> Path:
    """Write a study whose conditions are one benchmark run's effect images.

    Parameters
    ----------
    run_dir : path
        A ``stereofx bench`` output folder.
    out_dir : path
        The study folder to write (``study.json``, ``scores.json``, images).
    effects : sequence of str, optional
        Parts, in this order (default: the run's effects).
    refiners : sequence of str, optional
        Strategies to compare (default: every refiner of the run but ``none``, which has no effect images).
    matcher : str, optional
        Whose disparities (default: the run's first matcher).
    max_scenes : int, optional
        Use the first N scenes of the run.
    metrics : sequence of str, optional
        Metrics written to ``scores.json`` (default: :data:`study.metrics.METRICS`).
    **options
        Further manifest options (``catch_trials``, ``repeats``, ``viewing``, ...).
    """
    from evaluation.benchmark import SceneRef, load_scene
    from evaluation.effects import effect_jobs
    from reference.io import read_image, write_image
    from study.design import write_manifest
    from study.metrics import write_scores

    run_dir, out = Path(run_dir), Path(out_dir)
    run = read_run(run_dir)
    effects = list(effects or run["effects"])
    bad = [e for e in effects if e not in run["effects"]]
    if bad:
        raise StereofxError(f"effect(s) {bad} not in the run; it scored {run['effects']}")
    matcher = matcher or run["matchers"][0]
    if matcher not in run["matchers"]:
        raise StereofxError(f"matcher {matcher!r} not in the run; it ran {run['matchers']}")
    avail = [r for r in run["refiners"] if r != "none"]
    refiners = list(refiners or avail)
    bad = [r for r in refiners if r not in avail]
    if bad:
        raise StereofxError(f"refiner(s) {bad} have no effect images in the run; choose from {avail}")
    if len(refiners) + 1 < 2:
        raise StereofxError("a study needs at least two conditions; give more refiners")
    scenes = run["scenes"][:max_scenes] if max_scenes else run["scenes"]
    if not scenes:
        raise StereofxError(f"{run_dir}/run.json lists no scenes")
    out.mkdir(parents=True, exist_ok=True)
    parts, missing = [], []
    for effect in effects:
        items = []
        for si, s in enumerate(scenes):
            ref = SceneRef(s["dataset"], s["name"], s["path"], float(s.get("scale", 1.0)))
            cdir = run_dir / "cache" / s["key"]
            if not Path(ref.path).is_dir():
                raise StereofxError(f"scene folder {ref.path} of the run is gone; the study needs its references")
            scene = load_scene(ref)
            for job in effect_jobs(scene, [effect]):
                stem = f"effect__{_safe(effect)}_{_safe(job.id)}"
                files = {r: cdir / f"{stem}__{_safe(matcher)}__{_safe(r)}.png" for r in refiners}
                files[GT_CONDITION] = cdir / f"{stem}__gt.png"
                absent = [str(p) for p in files.values() if not p.is_file()]
                if absent:
                    missing += absent
                    continue
                iid = f"{si}-{_safe(job.id)}"
                sub = out / effect
                sub.mkdir(exist_ok=True)
                conds = {}
                shape = None
                for cond, src in files.items():
                    rel = f"{effect}/{iid}_{_safe(s['name'])}_{_safe(cond)}.png"
                    shutil.copyfile(src, out / rel)  # the benchmark's own image, byte for byte
                    conds[cond] = rel
                    shape = shape or read_image(src).shape
                if job.reference_path:
                    r_img = read_image(job.reference_path)
                    if r_img.shape[:2] != shape[:2]:
                        import cv2

                        r_img = cv2.resize(r_img, (shape[1], shape[0]), interpolation=cv2.INTER_AREA)
                    rel = f"{effect}/{iid}_{_safe(s['name'])}_{REFERENCE_CONDITION}.png"
                    write_image(out / rel, np.clip(r_img, 0.0, 1.0).astype(np.float32))
                    conds[REFERENCE_CONDITION] = rel
                items.append({"id": iid, "conditions": conds})
        if items:
            parts.append({"name": effect, "items": items})
    if not parts:
        raise StereofxError(f"the run has no effect images for matcher {matcher!r} and refiners {refiners} "
                            f"(missing e.g. {missing[:2]}); was it run with --effects?")
    manifest = {"title": "Which rendering looks more natural?", "method": None, "parts": parts, **options}
    write_manifest(out, manifest)
    write_scores(out, metrics=metrics)
    return out
