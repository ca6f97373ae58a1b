"""Writing files safely and reading JSON: the temporary-name-then-rename rule every writer follows."""

from __future__ import annotations

import json
import os
import tempfile
from contextlib import contextmanager
from pathlib import Path

import numpy as np

from ..errors import StereofxError


@contextmanager
def atomic_path(path):
    """Yield a temporary path beside ``path``; rename it to ``path`` only on success."""
    path = Path(path)
    if path.parent and not path.parent.exists():
        raise StereofxError(f"output folder {path.parent} does not exist")
    fd, tmp = tempfile.mkstemp(prefix=f".{path.stem}.", suffix=path.suffix, dir=path.parent or ".")
    os.close(fd)
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp, 0o666 & ~umask)  # mkstemp makes 0600; a finished file gets the usual permissions
    try:
        yield Path(tmp)
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise


def _existing(path) -> Path:
    p = Path(path)
    if not p.exists():
        raise StereofxError(f"file not found: {p}")
    if p.is_dir():
        raise StereofxError(f"expected a file but {p} is a folder")
    return p




def read_json(path):
    p = _existing(path)
    try:
        return json.loads(p.read_text())
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise StereofxError(f"{p.name}: not valid JSON ({exc})") from None


def write_json(path, data) -> Path:
    def default(o):
        if isinstance(o, np.ndarray):
            return o.tolist()
        if isinstance(o, np.generic):
            return o.item()
        if isinstance(o, Path):
            return str(o)
        raise TypeError(f"cannot write {type(o).__name__} as JSON")

    p = Path(path)
    with atomic_path(p) as tmp:
        tmp.write_text(json.dumps(data, indent=2, default=default, allow_nan=True) + "\n")
    return p


def write_text(path, text: str, *, parents: bool = False) -> Path:
    """Write ``text`` (UTF-8) atomically; ``parents=True`` creates the missing folders first."""
    path = Path(path)
    if parents:
        path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(path) as tmp:
        tmp.write_text(text, encoding="utf-8")
    return path
