"""The one progress facility: a small stderr progress bar, silent when asked.

Quiet when ``STEREOFX_QUIET`` is set (the tests and ``--quiet`` set it) or after
:func:`set_quiet`. On a terminal it redraws one line; elsewhere (logs, CI) it prints a
line at most every 10 % so logs stay short.

Example
-------
>>> from reference.progress import progress
>>> with progress(3, "matching") as bar:
...     for _ in range(3):
...         bar.update()
"""

from __future__ import annotations

import os
import sys
import time

__all__ = ["progress", "set_quiet", "is_quiet", "Progress"]

_quiet_override: bool | None = None


def set_quiet(quiet: bool = True) -> None:
    """Silence (or re-enable) all progress output in this process."""
    global _quiet_override
    _quiet_override = bool(quiet)
    if quiet:
        os.environ["STEREOFX_QUIET"] = "1"


def is_quiet() -> bool:
    if _quiet_override is not None:
        return _quiet_override
    return os.environ.get("STEREOFX_QUIET", "") not in ("", "0")


class Progress:
    """Counts ``update()`` calls towards ``total`` and reports to stderr."""

    def __init__(self, total: int, desc: str):
        self.total = max(int(total), 1)
        self.desc = desc
        self.done = 0
        self._t0 = time.perf_counter()
        self._last_tenth = -1
        self._tty = sys.stderr.isatty()
        self._quiet = is_quiet()

    def update(self, n: int = 1, note: str = "") -> None:
        self.done = min(self.done + n, self.total)
        if self._quiet:
            return
        frac = self.done / self.total
        elapsed = time.perf_counter() - self._t0
        text = f"{self.desc}: {self.done}/{self.total} ({100 * frac:.0f}%) {elapsed:.1f}s {note}".rstrip()
        if self._tty:
            sys.stderr.write("\r" + text.ljust(70))
            sys.stderr.flush()
        else:
            tenth = int(frac * 10)
            if tenth != self._last_tenth:
                self._last_tenth = tenth
                sys.stderr.write(text + "\n")

    def close(self) -> None:
        if not self._quiet and self._tty:
            sys.stderr.write("\n")
            sys.stderr.flush()

    def __enter__(self) -> "Progress":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def progress(total: int, desc: str) -> Progress:
    """Create a :class:`Progress`; use it as a context manager."""
    return Progress(total, desc)
