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
    from editor.session import EditSession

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


def test_bokeh_and_star_exports_replay_to_identical_pixels(tmp_path):
    from editor.session import EditSession

    left, _ = _pair(tmp_path, w=200, h=100)
    img = left.copy()
    img[20:25, 150:155] = 1.0  # two clipped highlights
    img[70:75, 30:35] = 1.0
    io.write_image(tmp_path / "L.png", img)
    from reference.camera import StereoCamera

    cam = StereoCamera(focal_px=200.0, baseline_m=0.05, cx=99.5, cy=49.5, width=200, height=100)
    io.write_calib(tmp_path / "calib.txt", io.calib_from_camera(cam, ndisp=32))  # metric depth: 0.8 m and 3.3 m
    s = EditSession(tmp_path / "L.png", tmp_path / "R.png", out_dir=tmp_path / "out", disparity=tmp_path / "d.pfm",
                    refine=None)
    s.start_depth()
    s.jobs["depth"].wait(60)
    assert s.ready and len(s.highlights) == 2, s.jobs["depth"].status()
    s.add_scribble({"points": [[10, 50], [80, 50]], "radius_px": 2, "label": "fg"})
    s.add_scribble({"points": [[130, 50], [190, 50]], "radius_px": 2, "label": "bg"})
    s.set_section("bokeh", {"f_number": 1.2, "aperture": "blades:6"}, commit=True)
    s.set_section("star", {"strength": 3.0, "disabled": [1]}, commit=True)  # the near, bright one
    for effect in ("bokeh", "star"):
        s.start_export(effect)
        s.jobs["export"].wait(120)
        assert s.jobs["export"].state == "done", s.jobs["export"].status()
        code = main([effect, str(tmp_path / "L.png"), str(tmp_path / "R.png"), "--recipe",
                     str(tmp_path / "out" / "edit.json"), "-o", str(tmp_path / f"replay_{effect}.png")])
        assert code == 0
        a = io.read_image(tmp_path / "out" / f"{effect}.png", linear=False)
        b = io.read_image(tmp_path / f"replay_{effect}.png", linear=False)
        assert np.array_equal(a, b), effect
        if effect == "bokeh":
            assert not np.array_equal(a, io.read_image(tmp_path / "L.png", linear=False))
    # the switched-off highlight got no star, the other one did
    out = io.read_image(tmp_path / "out" / "star.png", linear=False)
    src = io.read_image(tmp_path / "L.png", linear=False)

    def ring(h):
        y, x = int(round(h.y)), int(round(h.x))
        return (slice(max(0, y - 12), y + 13), slice(max(0, x - 12), x + 13))

    on, off = s.highlights[0], s.highlights[1]
    assert off.x < 100 and off.depth_source == "unset"  # index 1: the near lamp (the brighter star)
    assert np.abs(out[ring(off)] - src[ring(off)]).max() == 0
    # switched back on, the near lamp gets its star
    s.set_section("star", {"disabled": []}, commit=True)
    s.start_export("star")
    s.jobs["export"].wait(120)
    out2 = io.read_image(tmp_path / "out" / "star.png", linear=False)
    assert np.abs(out2[ring(off)] - src[ring(off)]).max() > 0.05
    assert np.array_equal(out2[ring(on)], out[ring(on)])


def test_edit_command_refuses_a_taken_port(tmp_path, capsys):
    import socket

    _pair(tmp_path)
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        sock.listen(1)
        port = sock.getsockname()[1]
        code = main(["edit", str(tmp_path / "L.png"), str(tmp_path / "R.png"), "--disparity", str(tmp_path / "d.pfm"),
                     "--refine", "none", "--port", str(port), "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err
    assert code == 2 and f"cannot listen on 127.0.0.1:{port}" in err and "Traceback" not in err
