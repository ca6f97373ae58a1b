"""Argument checks and the root command: clear errors, lazy subcommands."""

import subprocess
import sys

import numpy as np
import pytest

from reference.errors import StereofxError
from reference.validation import as_disparity, as_image, as_mask, check_same_size


def test_as_image_converts_and_refuses():
    a = as_image(np.full((2, 3), 255, np.uint8))
    assert a.shape == (2, 3, 3) and a.dtype == np.float32 and a.max() == 1.0
    with pytest.raises(StereofxError, match="NaN"):
        as_image(np.full((2, 2, 3), np.nan))
    with pytest.raises(StereofxError, match="shape"):
        as_image(np.zeros((2, 2, 5)))
    with pytest.raises(StereofxError, match="numeric"):
        as_image(np.array([["a"]]))
    with pytest.raises(StereofxError, match="negative"):
        as_image(-np.ones((2, 2, 3)))


def test_as_disparity_and_mask():
    d = as_disparity(np.array([[np.inf, 1]]))
    assert np.isnan(d[0, 0]) and d.dtype == np.float32
    with pytest.raises(StereofxError, match="is 2×1 but the image is 3×1"):
        as_disparity(np.zeros((1, 2)), shape=(1, 3, 3))
    assert as_mask(np.array([[0, 65535]], np.uint16)).tolist() == [[0.0, 1.0]]
    with pytest.raises(StereofxError, match="right image is 641×480 but left image is 640×480"):
        check_same_size(np.zeros((480, 640)), np.zeros((480, 641)))


def _run(*args):
    return subprocess.run([sys.executable, "-m", "stereofx", *args], capture_output=True, text=True)


def test_root_help_and_unknown_command():
    r = _run("--help")
    assert r.returncode == 0 and "depth" in r.stdout and "bench" in r.stdout
    r = _run("nonsense")
    assert r.returncode == 2 and "nonsense" in r.stderr


HEAVY = ("mitsuba", "drjit", "starlette", "uvicorn", "fastapi", "dask", "pandas", "matplotlib")


def test_subcommands_load_lazily(tmp_path):
    from conftest import make_planes_pair
    from reference import io

    left, right, _, _ = make_planes_pair(width=64, height=48)
    io.write_image(tmp_path / "left.png", left)
    io.write_image(tmp_path / "right.png", right)
    out, loaded = tmp_path / "d.pfm", tmp_path / "modules.txt"
    # The real entry point (python -m stereofx) in a fresh interpreter; the modules it
    # loaded are written at exit, after the command has run to completion.
    driver = ("import atexit, runpy, sys\n"
              f"atexit.register(lambda: open({str(loaded)!r}, 'w').write('\\n'.join(sorted(sys.modules))))\n"
              f"sys.argv = ['stereofx', 'depth', {str(tmp_path / 'left.png')!r}, {str(tmp_path / 'right.png')!r},"
              f" '-o', {str(out)!r}, '--max-disparity', '8', '--quiet']\n"
              "runpy.run_module('stereofx', run_name='__main__', alter_sys=True)\n")
    r = subprocess.run([sys.executable, "-c", driver], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert io.read_disparity(out).shape == (48, 64)
    modules = set(loaded.read_text().split())
    assert "reference.stereo" in modules  # the dump really comes from a process that matched
    heavy = sorted(m for m in modules if m.split(".")[0] in HEAVY)
    assert heavy == []
    # The root command alone (help, dispatch table) loads none of them either.
    code = ("import sys; from stereofx import cli; cli.SUBCOMMANDS;"
            f"heavy=[m for m in {HEAVY!r} if m in sys.modules];"
            "print(heavy)")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert r.returncode == 0 and r.stdout.strip() == "[]"
