"""Evaluation suite: disparity and image metrics, the effect error split, the benchmark
runner (cached, resumable, on Dask), statistics, the HTML report and ``stereofx bench``.

Submodules are imported on demand (``from evaluation.disparity_metrics import ...``) so
``import evaluation`` stays cheap.
"""

__all__ = ["disparity_metrics", "image_metrics", "effects", "benchmark", "stats", "report", "perf", "cli"]
