"""`stereofx study stimuli`: ours vs the depth-free baseline for every input scene, on real data."""

from __future__ import annotations

import json

import numpy as np

from reference.data import write_motorcycle
from reference.io import read_image, write_scene
from stereofx.cli import main
from study.design import load_study, trial_plan


def _with_lamps(scene, folder):
    """The Motorcycle pair with three clipped lamps painted at their true disparity (stars need highlights)."""
    left, right = scene.left.copy(), scene.right.copy()
    h, w = left.shape[:2]
    yy, xx = np.mgrid[0:h, 0:w]
    for x, y in ((0.3 * w, 0.2 * h), (0.6 * w, 0.25 * h), (0.8 * w, 0.15 * h)):
        d = float(np.nanmedian(scene.disparity[int(y) - 3:int(y) + 3, int(x) - 3:int(x) + 3]))
        left[(xx - x) ** 2 + (yy - y) ** 2 < 36] = 1.0
        right[(xx - (x - d)) ** 2 + (yy - y) ** 2 < 36] = 1.0
    write_scene(folder, left=left, right=right, camera=scene.camera, ndisp=int(scene.calib.get("ndisp", 128)),
                disparity=scene.disparity)


def test_stimuli_from_real_scene_folders(tmp_path, capsys, motorcycle):
    inputs = tmp_path / "inputs"
    write_motorcycle(inputs / "motorcycle")
    _with_lamps(motorcycle, inputs / "motorcycle-lamps")
    out = tmp_path / "study"
    assert main(["study", "stimuli", "--effect", "bokeh", "--effect", "fog", "--effect", "star", "--inputs",
                 str(inputs), "--out", str(out), "--max-size", "160", "--catch-trials", "1"]) == 0
    study = load_study(out)
    m = study.manifest
    assert [p["name"] for p in m["parts"]] == ["bokeh", "fog", "star"]
    assert m["question"] == "Which photo is more natural-looking? Click on it!" and m["method"] == "ours"
    for part in m["parts"]:
        assert len(part["items"]) == 2
        ours, base = (read_image(out / part["items"][1]["conditions"][c]) for c in ("ours", "baseline"))
        assert ours.shape == base.shape and max(ours.shape[:2]) == 160
        assert np.abs(ours - base).max() > 0.02  # the two renderings differ
    plan = trial_plan(study, seed=5)
    assert {t["kind"] for t in plan} == {"main", "catch"} and len(plan) == 9


def test_stimuli_errors_are_one_line(tmp_path, capsys):
    (tmp_path / "empty").mkdir()
    assert main(["study", "stimuli", "--effect", "fog", "--inputs", str(tmp_path / "empty"),
                 "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "no scene folders" in err and "Traceback" not in err


def test_bench_study_and_simulate_errors_are_one_line(tmp_path, capsys):
    (tmp_path / "notarun").mkdir()
    assert main(["study", "stimuli", "--from-bench", str(tmp_path / "notarun"), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "not a benchmark run folder" in err and "Traceback" not in err and not (tmp_path / "o").exists()
    assert main(["study", "stimuli", "--from-bench", str(tmp_path / "notarun"), "--inputs", str(tmp_path),
                 "--out", str(tmp_path / "o")]) == 2
    assert "exactly one of --inputs" in capsys.readouterr().err
    (tmp_path / "scores.json").write_text('{"metrics": ["psnr"], "images": []}')
    assert main(["study", "simulate", "http://127.0.0.1:9", "--observer", "psnr", "--participants", "1",
                 "--scores", str(tmp_path)]) == 2
    assert "scores no images" in capsys.readouterr().err
    (tmp_path / "scores.json").write_text(json.dumps({"metrics": ["psnr"], "images": [
        {"part": "fog", "item": "0", "condition": c, "image": f"{c}.png", "sha256": c * 8, "psnr": v}
        for c, v in (("a", 20.0), ("b", 30.0))]}))
    for url in ("http://example.org:8000", "https://127.0.0.1:8000", "http://10.0.0.1/"):
        assert main(["study", "simulate", url, "--observer", "psnr", "--participants", "1",
                     "--scores", str(tmp_path)]) == 2
        assert "loopback" in capsys.readouterr().err
    assert main(["study", "simulate", "http://127.0.0.1:9", "--observer", "vmaf", "--participants", "1",
                 "--scores", str(tmp_path)]) == 2
    assert "--observer must be a scored metric" in capsys.readouterr().err
