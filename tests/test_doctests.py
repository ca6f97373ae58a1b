"""Every docstring example in the packages runs as part of the suite.

Modules are found by scanning the source for ``>>> `` so that modules without examples
(notably the Mitsuba-backed synth renderer and the web servers) are never imported here.
Each module runs in this process with ``doctest.testmod``; the examples are tiny.
"""

from __future__ import annotations

import doctest
import importlib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("reference", "synth", "evaluation", "study", "editor", "webapp", "stereofx", "benchmarks")


def _modules_with_examples() -> list[str]:
    names = []
    for package in PACKAGES:
        for path in sorted((ROOT / package).rglob("*.py")):
            if ">>> " not in path.read_text(encoding="utf-8"):
                continue
            parts = path.relative_to(ROOT).with_suffix("").parts
            if parts[-1] == "__init__":
                parts = parts[:-1]
            names.append(".".join(parts))
    return names


MODULES = _modules_with_examples()


def test_discovery_finds_the_documented_modules():
    # A broken scan would silently run nothing; these modules are known to carry examples.
    assert len(MODULES) >= 20
    for name in ("reference.diffraction", "reference.fog.model", "reference.stereo.costs",
                 "evaluation.disparity_metrics", "study.storage"):
        assert name in MODULES


@pytest.mark.parametrize("name", MODULES)
def test_module_doctests(name):
    module = importlib.import_module(name)
    result = doctest.testmod(module, optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE)
    assert result.failed == 0
    assert result.attempted > 0, f"{name} has '>>> ' in its source but no example ran"


def test_running_the_examples_loads_no_renderer_or_web_stack():
    # Importing every documented module (what the tests above do) must not pull in Mitsuba,
    # Dr.Jit or the web framework: those stay behind the modules that need them.
    import subprocess
    import sys

    code = ("import importlib, sys\n"
            f"for m in {MODULES!r}: importlib.import_module(m)\n"
            "print(sorted({m.split('.')[0] for m in sys.modules} & {'mitsuba', 'drjit', 'starlette', 'uvicorn'}))")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == "[]"
