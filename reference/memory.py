"""Memory guard: estimate a step's peak before the big allocation and refuse in one line.

A 12-megapixel pair is the normal case (DESIGN.md, convention 10), so a step that would
need more memory than the machine has free (``MemAvailable``), or than the user allowed
(``--max-memory``), raises :class:`~reference.errors.StereofxError` *before* allocating —
never a ``MemoryError`` traceback or the kernel's OOM killer. The message names the size
and the ways out (``--scale``, ``--max-memory``).

The user's limit is held in a context variable (like :func:`numpy.errstate`), so the
library functions that allocate need no extra argument threaded through every call::

    >>> from reference import memory
    >>> with memory.limit("2G"):
    ...     memory.require(10 * 2**20, "a small buffer")   # fine: 10 MiB
    >>> memory.parse_size("1.5G") == int(1.5 * 2**30)
    True
"""

from __future__ import annotations

import contextvars
import os
import re
from contextlib import contextmanager

from .errors import StereofxError

__all__ = ["parse_size", "format_size", "available_bytes", "rss_bytes", "limit", "current_limit", "require",
           "budget_bytes"]

_LIMIT: contextvars.ContextVar[int | None] = contextvars.ContextVar("stereofx_max_memory", default=None)

_UNITS = {"": 1, "b": 1, "k": 2**10, "kb": 2**10, "kib": 2**10, "m": 2**20, "mb": 2**20, "mib": 2**20,
          "g": 2**30, "gb": 2**30, "gib": 2**30, "t": 2**40, "tb": 2**40, "tib": 2**40}


def parse_size(text) -> int:
    """``"2G"``, ``"1.5GB"``, ``"800M"``, ``"512MiB"`` or a byte count → bytes (binary units)."""
    if isinstance(text, (int, float)) and not isinstance(text, bool):
        value, unit = float(text), ""
    else:
        m = re.fullmatch(r"\s*([0-9]*\.?[0-9]+)\s*([A-Za-z]*)\s*", str(text))
        if not m or m.group(2).lower() not in _UNITS:
            raise StereofxError(f"memory size must be a number with an optional unit (K, M, G, T), e.g. 2G; "
                                f"got {text!r}")
        value, unit = float(m.group(1)), m.group(2).lower()
    nbytes = int(value * _UNITS[unit])
    if nbytes <= 0:
        raise StereofxError(f"memory size must be > 0, got {text!r}")
    return nbytes


def format_size(nbytes: float) -> str:
    """Bytes as a short human size: ``"1.3 GB"``, ``"640 MB"`` (binary units)."""
    n = float(nbytes)
    if n >= 2**30:
        return f"{n / 2**30:.1f} GB"
    if n >= 2**20:
        return f"{n / 2**20:.0f} MB"
    return f"{n / 2**10:.0f} KB"


def available_bytes() -> int:
    """Memory the machine can still give without swapping (``MemAvailable``; psutil if present)."""
    try:
        import psutil

        return int(psutil.virtual_memory().available)
    except ImportError:  # pragma: no cover - psutil is a dependency; /proc is the fallback
        pass
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    return 2**62  # unknown: do not refuse on a guess


def rss_bytes() -> int:
    """This process's resident memory now."""
    try:
        import psutil

        return int(psutil.Process(os.getpid()).memory_info().rss)
    except ImportError:  # pragma: no cover
        with open("/proc/self/statm") as f:
            return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")


@contextmanager
def limit(max_memory):
    """Within the block, :func:`require` also refuses when the process would exceed ``max_memory``
    (bytes or a size text; ``None`` = only the machine's available memory)."""
    token = _LIMIT.set(None if max_memory is None else parse_size(max_memory))
    try:
        yield
    finally:
        _LIMIT.reset(token)


def current_limit() -> int | None:
    """The ``max_memory`` of the innermost :func:`limit` block (bytes), or None."""
    return _LIMIT.get()


def budget_bytes() -> int:
    """How many more bytes this process may allocate now: the smaller of the machine's
    available memory and ``max_memory − current RSS``."""
    free = available_bytes()
    cap = _LIMIT.get()
    if cap is not None:
        free = min(free, cap - rss_bytes())
    return free


def require(nbytes: float, what: str, *, hint: str = "match at a lower resolution with --scale 0.5") -> None:
    """Refuse (:class:`StereofxError`, one line) if ``nbytes`` more would not fit.

    Parameters
    ----------
    nbytes : float
        Estimated extra peak of the coming step, bytes.
    what : str
        The step and its size, e.g. ``"matching 4000×2761 with 401 disparities"``.
    hint : str
        The first way out named in the message (``--max-memory`` is always named).
    """
    need = float(nbytes)
    cap = _LIMIT.get()
    free = available_bytes()
    used = rss_bytes() if cap is not None else 0
    if cap is not None and used + need > cap:
        raise StereofxError(f"{what} needs about {format_size(need)} on top of the {format_size(used)} in use, "
                            f"more than --max-memory {format_size(cap)}; {hint}, or raise --max-memory")
    if need > free:
        raise StereofxError(f"{what} needs about {format_size(need)} but only {format_size(free)} of memory is "
                            f"available; {hint}, or free memory (--max-memory sets a lower limit)")
