"""Every notebook in notebooks/ executes top to bottom (small inputs, public API only)."""

from pathlib import Path

import numpy as np
import pytest

NOTEBOOKS = sorted((Path(__file__).resolve().parent.parent / "notebooks").glob("*.ipynb"))


def test_there_are_notebooks():
    names = {p.stem for p in NOTEBOOKS}
    assert {"fog", "bokeh", "star", "study"} <= names, names


@pytest.mark.slow
@pytest.mark.filterwarnings("ignore::DeprecationWarning")
@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.stem for p in NOTEBOOKS])
def test_notebook_executes(path, tmp_path, monkeypatch):
    import nbformat
    from nbclient import NotebookClient

    monkeypatch.setenv("STEREOFX_QUIET", "1")
    monkeypatch.setenv("STEREOFX_NOTEBOOK_SMALL", "1")  # notebooks shrink their inputs under test
    monkeypatch.setenv("MPLBACKEND", "Agg")
    nb = nbformat.read(path, as_version=4)
    client = NotebookClient(nb, timeout=600, kernel_name="python3", resources={"metadata": {"path": str(tmp_path)}})
    client.execute()
    errors = [o for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", []) if o.output_type == "error"]
    assert not errors
    assert any(c.cell_type == "code" and c.get("outputs") for c in nb.cells), "the notebook produced no output"


ROOT = Path(__file__).resolve().parent.parent


def test_readme_gallery_is_produced_by_its_command(tmp_path):
    """benchmarks/gallery.py writes the strips the README shows (here into a temporary folder)."""
    import json
    import os
    import re
    import subprocess
    import sys

    from reference.io import read_image

    env = dict(os.environ, STEREOFX_QUIET="1")
    subprocess.run([sys.executable, str(ROOT / "benchmarks" / "gallery.py"), "--out", str(tmp_path), "--width", "160"],
                   check=True, env=env, capture_output=True, timeout=300)
    meta = json.loads((tmp_path / "gallery.json").read_text())
    readme = (ROOT / "README.md").read_text()
    shown = re.findall(r"docs/img/gallery/(\w+)\.png", readme)
    assert {"fog", "bokeh", "star"} <= set(shown)
    assert "benchmarks/gallery.py" in readme
    for name in ("fog", "bokeh", "star"):
        strip = read_image(tmp_path / f"{name}.png")
        assert strip.shape[1] > 2 * 160 and strip.shape[0] > 50, strip.shape
        before, after = strip[:, :160], strip[:, -160:]
        assert np.abs(before - after).max() > 0.2, name  # the effect changed the image visibly
        assert (ROOT / "docs" / "img" / "gallery" / f"{name}.png").exists()
        assert name in meta
