"""Speed of every stage next to its peers (OpenCV SGBM and ximgproc filters, a 2-D scatter
bokeh, the thesis' times), measured in one run; writes benchmarks/results/perf.md.

    .venv/bin/python benchmarks/evaluation.py            # full 741×500 Motorcycle
    .venv/bin/python benchmarks/evaluation.py --quick    # half size

Same as ``stereofx bench --perf``.
"""

import argparse
import sys
from pathlib import Path

# this file is named like the package it benchmarks: keep its folder off the import path
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != Path(__file__).resolve().parent]

from evaluation.perf import run_perf  # noqa: E402

if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="half-size pair")
    ap.add_argument("--repeat", type=int, default=3, help="timed runs per stage after a warm-up (best is kept)")
    a = ap.parse_args()
    print(run_perf(quick=a.quick, repeat=a.repeat, write_repo_copy=True))
