"""Edit recipes (reference/recipe.py) and the editor session without a browser: validation with
clear messages, replay through ``stereofx fog --recipe`` to the same pixels as the session's
export, undo/redo, preview size."""

from __future__ import annotations

import json

import numpy as np
import pytest

from reference import io
from reference.errors import StereofxError
from reference.recipe import (default_recipe, read_recipe, scribble_image, validate_recipe, write_recipe)
from stereofx.cli import main


def _pair(d, w=64, h=40):
    rng = np.random.default_rng(3)
    left = (rng.random((h, w, 3)) * 0.5 + 0.2).astype(np.float32)
    disp = np.full((h, w), 3.0, np.float32)
    disp[:, : w // 2] = 12.0
    io.write_image(d / "L.png", left)
    io.write_image(d / "R.png", left)
    io.write_disparity(d / "d.pfm", disp)
    return left, disp


@pytest.mark.parametrize("change, words", [
    (lambda r: r.__setitem__("stereofx_recipe", 2), "version 1"),
    (lambda r: r.__setitem__("colour", 1), "unknown key"),
    (lambda r: r["fog"].__setitem__("density", 1), "fog has unknown key"),
    (lambda r: r["fog"].__setitem__("omega", "a lot"), "fog.omega must be a finite number"),
    (lambda r: r["fog"].__setitem__("air", [1, 1]), "fog.air must be [r, g, b]"),
    (lambda r: r["fog"].__setitem__("distance", "far"), "fog.distance must be one of ray, z"),
    (lambda r: r["fog"].__setitem__("strokes", [{"points": [[1, 2]]}]), "radius_px"),
    (lambda r: r["bokeh"].__setitem__("scribbles", [{"points": [[1, 2]], "radius_px": 2, "label": "x"}]), "label"),
    (lambda r: r["star"].__setitem__("variations", 1.5), "star.variations must be an integer"),
    (lambda r: r["depth"].__setitem__("max_disparity", 0), "depth.max_disparity must be in"),
])
def test_validation_names_the_problem(change, words):
    r = default_recipe()
    change(r)
    with pytest.raises(StereofxError) as exc:
        validate_recipe(r)
    assert words in str(exc.value)


def test_partial_recipe_gets_defaults_and_round_trips(tmp_path):
    r = validate_recipe({"stereofx_recipe": 1, "fog": {"density_per_m": 0.5}})
    assert r["fog"]["omega"] == 0.3 and r["fog"]["density_per_m"] == 0.5 and r["effect"] == "fog"
    write_recipe(tmp_path / "e.json", r)
    back, folder = read_recipe(tmp_path / "e.json")
    assert back == r and folder == tmp_path.resolve()


def test_scribble_image_format():
    img = scribble_image((20, 30), [{"points": [[5, 5], [20, 5]], "radius_px": 2, "label": "fg"},
                                    {"points": [[10, 15]], "radius_px": 3, "label": "bg"}])
    assert img.dtype == np.uint8 and set(np.unique(img)) == {0, 128, 255}
    assert img[5, 12] == 255 and img[15, 10] == 0 and img[0, 29] == 128


def test_session_export_replays_to_identical_pixels(tmp_path, capsys):
    from study.editor.session import EditSession

    _pair(tmp_path)
    s = EditSession(tmp_path / "L.png", tmp_path / "R.png", out_dir=tmp_path / "out", disparity=tmp_path / "d.pfm",
                    refine=None, max_preview_px=1000)
    assert s.preview_size[0] * s.preview_size[1] <= 1000 and s.scale < 1
    s.start_depth()
    s.jobs["depth"].wait(60)
    assert s.ready, s.jobs["depth"].status()
    s.set_section("fog", {"density_per_m": 2.0, "omega": 0.5, "air": [0.9, 0.8, 0.7],
                          "arc": {"points": [[0, 0.1], [0.2, 0.3], [0.5, 0.9], [0.9, 1]]}}, commit=True)
    s.add_stroke({"points": [[5, 20], [60, 20]], "radius_px": 6})
    assert s.render_fog_preview()[0][:2] == b"\xff\xd8"  # a JPEG
    # undo/redo walk the history; a new change after an undo drops the redo branch
    assert s.undo() and s.recipe["fog"]["strokes"] == []
    assert s.redo() and len(s.recipe["fog"]["strokes"]) == 1
    s.undo()
    s.add_stroke({"points": [[5, 30], [60, 30]], "radius_px": 4, "erase": False})
    assert not s.redo() and s.recipe["fog"]["strokes"][0]["points"][0] == [5.0, 30.0]
    s.start_export("fog")
    s.jobs["export"].wait(60)
    assert s.jobs["export"].state == "done", s.jobs["export"].status()
    rec = json.loads((tmp_path / "out" / "edit.json").read_text())
    assert rec["size"] == [64, 40] and rec["depth"]["disparity"] == str((tmp_path / "d.pfm").resolve())
    code = main(["fog", str(tmp_path / "L.png"), str(tmp_path / "R.png"), "--recipe", str(tmp_path / "out" / "edit.json"),
                 "-o", str(tmp_path / "replay.png")])
    assert code == 0
    a = io.read_image(tmp_path / "out" / "fog.png", linear=False)
    b = io.read_image(tmp_path / "replay.png", linear=False)
    assert np.array_equal(a, b)
    assert not np.array_equal(a, io.read_image(tmp_path / "L.png", linear=False))
    # a recipe for another image size is refused with one line and exit status 2
    rec["size"] = [10, 10]
    (tmp_path / "bad.json").write_text(json.dumps(rec))
    capsys.readouterr()
    code = main(["fog", str(tmp_path / "L.png"), str(tmp_path / "R.png"), "--recipe", str(tmp_path / "bad.json"),
                 "-o", str(tmp_path / "x.png")])
    assert code == 2 and "10×10" in capsys.readouterr().err and not (tmp_path / "x.png").exists()
