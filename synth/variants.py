"""Choosing the Mitsuba 3 variant: ``cuda_ad_rgb``, else ``llvm_ad_rgb``, else ``scalar_rgb``.

The LLVM variants need libLLVM ≥ 16 (with LLVM 15 drjit aborts with "Cannot select …
fminimum"). :func:`ensure_libllvm` finds a suitable library (Debian's ``libllvm19``) and
sets ``DRJIT_LIBLLVM_PATH`` before drjit is first imported, so ``stereofx synth`` also works
outside ``scripts/setup.sh``.
"""

from __future__ import annotations

import glob
import os
import re

from reference.errors import StereofxError

__all__ = ["PREFERENCE", "find_libllvm", "ensure_libllvm", "choose_variant", "current_variant"]

#: Variants tried in order by :func:`choose_variant`.
PREFERENCE = ("cuda_ad_rgb", "llvm_ad_rgb", "scalar_rgb")

_PATTERNS = (
    "/usr/lib/x86_64-linux-gnu/libLLVM-{v}.so*",
    "/usr/lib/aarch64-linux-gnu/libLLVM-{v}.so*",
    "/usr/lib/*/libLLVM.so.{v}*",
    "/usr/lib/llvm-{v}/lib/libLLVM*.so*",
    "/usr/local/opt/llvm@{v}/lib/libLLVM*.dylib",
    "/opt/homebrew/opt/llvm@{v}/lib/libLLVM*.dylib",
)
_chosen: str | None = None


def _llvm_major(path: str) -> int | None:
    m = re.search(r"LLVM[-.]?(?:so\.)?(\d+)", os.path.basename(path)) or re.search(r"llvm[-@](\d+)", path)
    return int(m.group(1)) if m else None


def find_libllvm(min_version: int = 16) -> str | None:
    """Path of the newest libLLVM with major version ≥ ``min_version``, or ``None``."""
    found = []
    for v in range(30, min_version - 1, -1):
        for pat in _PATTERNS:
            for p in sorted(glob.glob(pat.format(v=v))):
                if os.path.isfile(p) and (_llvm_major(p) or v) >= min_version:
                    found.append((v, p))
        if found:
            return found[0][1]
    return None


def ensure_libllvm() -> str | None:
    """Set ``DRJIT_LIBLLVM_PATH`` to a libLLVM ≥ 16 if it is unset; return the path in use."""
    cur = os.environ.get("DRJIT_LIBLLVM_PATH")
    if cur and os.path.exists(cur):
        return cur
    path = find_libllvm()
    if path:
        os.environ["DRJIT_LIBLLVM_PATH"] = path
    return path


def choose_variant(preference=PREFERENCE) -> str:
    """Activate and return the first Mitsuba variant of ``preference`` that works.

    A variant "works" when it can be set and can build and trace a one-sphere scene
    (a CUDA variant without a GPU, or an LLVM variant without a usable libLLVM, fails
    there and the next one is tried). The choice is cached for the process.

    Returns
    -------
    str
        The active variant name, e.g. ``"llvm_ad_rgb"``.
    """
    global _chosen
    if _chosen is not None:
        return _chosen
    ensure_libllvm()
    import mitsuba as mi

    errors = []
    for name in preference:
        if name not in mi.variants():
            errors.append(f"{name}: not compiled in")
            continue
        try:
            mi.set_variant(name)
            scene = mi.load_dict({"type": "scene", "s": {"type": "sphere"}})
            ray = mi.Ray3f(mi.Point3f(0, 0, -5), mi.Vector3f(0, 0, 1))
            si = scene.ray_intersect(ray)
            if not bool(si.is_valid()[0] if hasattr(si.is_valid(), "__len__") else si.is_valid()):
                raise RuntimeError("test ray missed")
        except Exception as exc:  # noqa: BLE001 - any failure means "try the next variant"
            errors.append(f"{name}: {exc.__class__.__name__}: {str(exc).splitlines()[0] if str(exc) else ''}")
            continue
        _chosen = name
        return name
    raise StereofxError("no usable Mitsuba variant among " + ", ".join(preference) + " (" + "; ".join(errors) + ")")


def current_variant() -> str | None:
    """The variant chosen by :func:`choose_variant` in this process, or ``None``."""
    return _chosen
