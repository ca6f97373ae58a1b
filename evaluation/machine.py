"""The machine a benchmark ran on, described one way for every benchmark script.

Timings on a shared machine mean little without the CPU, the core count and the load at
the time; each recorded result carries :func:`machine_text` (or :func:`machine_info`).
"""

from __future__ import annotations

import os
import platform
from pathlib import Path

__all__ = ["cpu_model", "load_average", "machine_info", "machine_text"]


def cpu_model() -> str:
    """The CPU's model name from /proc/cpuinfo (else what :mod:`platform` knows)."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.lower().startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown CPU"


def load_average() -> tuple[float, float, float]:
    """1, 5 and 15 minute load averages (NaN where the system has none)."""
    try:
        return tuple(float(v) for v in os.getloadavg())
    except (OSError, AttributeError):
        return (float("nan"),) * 3


def _usable_cpus() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:
        return os.cpu_count() or 1


def machine_info() -> dict:
    """``nproc`` (CPUs this process may use), ``cpus`` (all), ``cpu``, ``os``, ``python``, ``numpy``,
    ``memory_gb`` (NaN without psutil) and ``load`` (1-minute load average, now)."""
    import numpy as np

    try:
        import psutil

        mem = psutil.virtual_memory().total / 2**30
    except ImportError:
        mem = float("nan")
    return {"nproc": _usable_cpus(), "cpus": os.cpu_count(), "cpu": cpu_model(),
            "os": f"{platform.system()} {platform.release()}", "python": platform.python_version(),
            "numpy": np.__version__, "memory_gb": round(mem, 1), "load": load_average()[0]}


def machine_text(*, load: bool = True) -> str:
    """One line: ``"<n> × <model> (<nproc> usable), <GB> GB RAM, <OS>, Python <v>, NumPy <v>; load average a / b / c"``."""
    m = machine_info()
    mem = "" if m["memory_gb"] != m["memory_gb"] else f", {m['memory_gb']:.0f} GB RAM"
    text = (f"{m['cpus']} × {m['cpu']} ({m['nproc']} usable){mem}, {m['os']}, Python {m['python']}, "
            f"NumPy {m['numpy']}")
    if load:
        text += "; load average " + " / ".join(f"{v:.1f}" for v in load_average())
    return text
