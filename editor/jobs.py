"""Background jobs of the editor: a stage message and a fraction done for the page's progress bar,
at most :data:`MAX_CONCURRENT_JOBS` computing at once."""

from __future__ import annotations

import threading
import time

from reference.errors import StereofxError

#: Background computations running at once (matching, matting, bokeh, export); more wait their turn.
MAX_CONCURRENT_JOBS = 2
_JOB_SLOTS = threading.BoundedSemaphore(MAX_CONCURRENT_JOBS)


class Job:
    """A background computation with a stage message and a fraction done (for the page's progress bar)."""

    def __init__(self, name: str):
        self.name = name
        self.state = "idle"  # idle | running | done | error
        self.message = ""
        self.fraction = 0.0
        self.error = None
        self.result = None
        self.started = None
        self.finished = None
        self.generation = 0
        self._thread = None
        self._lock = threading.Lock()

    def status(self) -> dict:
        elapsed = None
        if self.started is not None:
            elapsed = (self.finished or time.monotonic()) - self.started
        return {"name": self.name, "state": self.state, "message": self.message, "fraction": round(self.fraction, 3),
                "error": self.error, "generation": self.generation,
                "elapsed_s": None if elapsed is None else round(elapsed, 2),
                "result": self.result if isinstance(self.result, (dict, type(None))) else None}

    def report(self, fraction: float, message: str) -> None:
        self.fraction = float(fraction)
        self.message = message

    def start(self, fn) -> int:
        """Run ``fn(job)`` in a thread; a newer start supersedes an older run's result."""
        with self._lock:
            self.generation += 1
            gen = self.generation
            self.state, self.error, self.fraction, self.message = "running", None, 0.0, "starting"
            self.started, self.finished = time.monotonic(), None

        def target():
            try:
                if not _JOB_SLOTS.acquire(blocking=False):
                    self.message = f"waiting: {MAX_CONCURRENT_JOBS} other computations are running"
                    _JOB_SLOTS.acquire()
                try:
                    if gen != self.generation:  # superseded while it waited: nothing to do
                        return
                    result = fn(self)
                finally:
                    _JOB_SLOTS.release()
            except StereofxError as exc:
                with self._lock:
                    if gen == self.generation:
                        self.state, self.error, self.finished = "error", str(exc), time.monotonic()
                return
            except Exception as exc:  # reported to the page, never a traceback
                with self._lock:
                    if gen == self.generation:
                        self.state, self.error = "error", f"{type(exc).__name__}: {str(exc)[:300]}"
                        self.finished = time.monotonic()
                return
            with self._lock:
                if gen == self.generation:
                    self.state, self.result, self.fraction, self.message = "done", result, 1.0, "done"
                    self.finished = time.monotonic()

        t = threading.Thread(target=target, name=f"stereofx-edit-{self.name}", daemon=True)
        self._thread = t
        t.start()
        return gen

    def wait(self, timeout: float | None = None) -> None:
        t = self._thread
        if t is not None:
            t.join(timeout)
