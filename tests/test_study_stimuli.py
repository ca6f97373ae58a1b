"""`stereofx study stimuli`: ours vs the depth-free baseline for every input scene, on real data."""

from __future__ import annotations

import numpy as np

from reference.data import write_motorcycle
from reference.io import read_image
from stereofx.cli import main
from study.design import load_study, trial_plan


def test_stimuli_from_real_scene_folders(tmp_path, capsys):
    inputs = tmp_path / "inputs"
    write_motorcycle(inputs / "motorcycle")
    out = tmp_path / "study"
    assert main(["study", "stimuli", "--effect", "bokeh", "--effect", "fog", "--effect", "star", "--inputs",
                 str(inputs), "--out", str(out), "--max-size", "160", "--catch-trials", "1"]) == 0
    study = load_study(out)
    m = study.manifest
    assert [p["name"] for p in m["parts"]] == ["bokeh", "fog", "star"]
    assert m["question"] == "Which photo is more natural-looking? Click on it!" and m["method"] == "ours"
    for part in m["parts"]:
        (item,) = part["items"]
        ours, base = (read_image(out / item["conditions"][c]) for c in ("ours", "baseline"))
        assert ours.shape == base.shape and max(ours.shape[:2]) == 160
        assert np.abs(ours - base).max() > 0.02  # the two renderings differ
    plan = trial_plan(study, seed=5)
    assert {t["kind"] for t in plan} == {"main", "catch"} and len(plan) == 6


def test_stimuli_errors_are_one_line(tmp_path, capsys):
    (tmp_path / "empty").mkdir()
    assert main(["study", "stimuli", "--effect", "fog", "--inputs", str(tmp_path / "empty"),
                 "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "no scene folders" in err and "Traceback" not in err
