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

The modules: :mod:`~evaluation.benchmark.scenes` (finding and loading scenes),
:mod:`~evaluation.benchmark.methods` (matchers and refiners), :mod:`~evaluation.benchmark.tasks`
(the two tasks, their cache and rows) and :mod:`~evaluation.benchmark.runner` (plan, estimate,
execution, table); everything is importable from here.

The table (long/tidy: one value per row) has the columns of :data:`COLUMNS` and is
written as ``results.csv`` and ``results.parquet``.
"""

from .methods import RAW, available_matchers, available_refiners
from .runner import estimate_seconds, plan_names, quiet_inner, read_table, run_benchmark, write_table
from .scenes import CACHE_VERSION, SceneRef, describe_layouts, discover_scenes, load_scene
from .tasks import _safe, CHANGE_PART, COLUMNS, changed_fraction, evaluate_task, match_task  # _safe: study's cache names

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
    "quiet_inner",
    "RAW",
]
