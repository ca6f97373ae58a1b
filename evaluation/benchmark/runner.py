"""Running a benchmark: the plan, its run-time estimate, Dask (or serial) execution and the results table."""

from __future__ import annotations

import json
import os
import time
from pathlib import Path

import numpy as np

from reference.errors import StereofxError

from .methods import RAW, _select, available_matchers, available_refiners
from .scenes import SceneRef, discover_scenes
from .tasks import COLUMNS, _fail_note, _row, _safe, _save_json, evaluate_task, match_task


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
    from ..effects import EFFECTS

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
