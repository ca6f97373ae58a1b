"""Writing an effect's result: output-path checks made before long work, and the one writer.

Library functions (no command line here): the CLI (:mod:`reference.cli.common`), recipe
replays and the editor's export all call them, so a result is written the same way by
every front end.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .errors import StereofxError

__all__ = ["IMAGE_OUTPUTS", "check_output_path", "check_image_output", "write_result"]

#: Extensions an effect's result can be written as (what :func:`reference.io.write_image` takes).
IMAGE_OUTPUTS = (".png", ".jpg", ".jpeg", ".tif", ".tiff", ".exr", ".pfm", ".bmp", ".ppm", ".pgm")


def check_output_path(path) -> Path:
    """Fail early (before long work) if the output cannot be written."""
    p = Path(path)
    if p.exists() and p.is_dir():
        raise StereofxError(f"output {p} is a folder; give a file name")
    if not p.parent.exists():
        raise StereofxError(f"output folder {p.parent} does not exist")
    return p


def check_image_output(path, name: str = "output") -> Path:
    """:func:`check_output_path` plus an image extension the writers know — before any work."""
    p = check_output_path(path)
    if p.suffix.lower() not in IMAGE_OUTPUTS:
        raise StereofxError(f"{name} {p.name} must end in one of {', '.join(IMAGE_OUTPUTS)} "
                            f"(got {p.suffix or 'no extension'!r})")
    return p


def write_result(path, image, *, tone: str = "clip") -> Path:
    """Write an effect's linear result: ``tone`` "clip" (default) or "reinhard" for HDR output."""
    from . import io

    img = np.asarray(image, dtype=np.float32)
    if tone == "reinhard" and Path(path).suffix.lower() not in (".exr", ".pfm"):
        img = img / (1.0 + img)
    elif tone not in ("clip", "reinhard"):
        raise StereofxError(f"tone must be 'clip' or 'reinhard', got {tone!r}")
    return io.write_image(path, img)
