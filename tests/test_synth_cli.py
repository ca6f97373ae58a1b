"""``stereofx synth`` end to end, and its folders as input to the other commands, unchanged."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = pytest.mark.slow


def _stereofx(*args, cwd=None):
    env = dict(os.environ, STEREOFX_QUIET="1")
    return subprocess.run([sys.executable, "-m", "stereofx", *map(str, args)], capture_output=True, text=True,
                          env=env, cwd=cwd, timeout=600)


@pytest.fixture(scope="module")
def synth_out(tmp_path_factory):
    out = tmp_path_factory.mktemp("synth_cli")
    r = _stereofx("synth", "--families", "night_street", "--count", "1", "--seed", "1", "--size", "64x48",
                  "--spp", "2", "--out", out, "--quiet")
    assert r.returncode == 0, r.stderr
    assert "1 rendered, 0 skipped" in r.stdout and "_ad_rgb" in r.stdout
    return out


def test_synth_cli_writes_folders_and_resumes(synth_out):
    assert sorted(p.name for p in synth_out.iterdir()) == ["night_street-00001"]
    r = _stereofx("synth", "--families", "night_street", "--count", "1", "--seed", "1", "--size", "64x48",
                  "--spp", "2", "--out", synth_out, "--quiet")
    assert r.returncode == 0 and "0 rendered, 1 skipped" in r.stdout


@pytest.mark.parametrize("args, message", [
    (["--families", "castle"], "unknown scene family 'castle'"),
    (["--size", "64by48"], "--size must be WxH"),
    (["--spp", "0"], "--spp must be"),
    (["--scene-option", "night_street-lens"], "FAMILY:KEY=VALUE"),
    (["--scene-option", "castle:lens=tele"], "unknown family 'castle'"),
    (["--scene-option", "night_street:lens=fisheye"], "lens must be 'wide' or 'tele'"),
    (["--scene-option", "portrait:lens=tele"], "does not take ['lens']"),
])
def test_synth_cli_user_errors_are_one_line(tmp_path, args, message):
    r = _stereofx("synth", "--out", tmp_path / "x", *args)
    assert r.returncode == 2
    assert message in r.stderr and "Traceback" not in r.stderr and len(r.stderr.strip().splitlines()) == 1


def test_folders_feed_fog_bokeh_and_star_unchanged(synth_out, tmp_path):
    from reference.io import read_image

    portrait = night = synth_out / "night_street-00001"  # night street: lamps, and a car as the subject
    runs = {
        # ground-truth disparity as it is stored
        "fog_gt.png": ["fog", portrait / "im0.png", portrait / "im1.png", "--disparity", portrait / "disp0GT.pfm"],
        "bokeh_gt.png": ["bokeh", portrait / "im0.png", portrait / "im1.png", "--disparity", portrait / "disp0GT.pfm",
                         "--alpha", portrait / "alpha0.png", "--f-number", "2"],
        # at 64 px the thesis' highlight rule 2 < R < 0.03·Ncols admits no region (checked below), so the
        # folder feeds the depth-free star baseline here; the depth-aware star is run at larger sizes elsewhere
        "star_uniform.png": ["star", night / "im0.png", night / "im1.png", "--baseline", "uniform"],
        # depth estimated from the pair (calib.txt beside im0) and refined, as for a real photo pair
        "bokeh_est.png": ["bokeh", portrait / "im0.png", portrait / "im1.png", "--scribbles",
                          portrait / "scribbles0.png", "--f-number", "2", "--max-disparity", "32"],
    }
    for name, args in runs.items():
        r = _stereofx(*args, "-o", tmp_path / name, "--quiet")
        assert r.returncode == 0, (name, r.stderr)
        img = read_image(tmp_path / name)
        assert img.shape == (48, 64, 3)
    # with the thesis' detection rule the depth-aware star reads the folder and says clearly that
    # it has nothing to work on ...
    r = _stereofx("star", night / "im0.png", night / "im1.png", "--disparity", night / "disp0GT.pfm",
                  "--luminance", "thesis", "-o", tmp_path / "star_gt.png", "--quiet")
    assert r.returncode == 2 and "nothing to put stars on" in r.stderr and len(r.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "star_gt.png").exists()
    # ... while the default registers every clipped spot from one pixel up and stars them
    r = _stereofx("star", night / "im0.png", night / "im1.png", "--disparity", night / "disp0GT.pfm",
                  "-o", tmp_path / "star_gt.png", "--quiet")
    assert r.returncode == 0, r.stderr
    assert read_image(tmp_path / "star_gt.png").shape == (48, 64, 3)


def test_folders_feed_depth_and_refine_unchanged(synth_out, tmp_path):
    """``stereofx depth`` on the folder as written (calib.txt beside im0 gives the range):
    its disparity is close to the ground truth on most non-occluded pixels; ``stereofx refine``
    takes it with the folder's image, scribbles and matte."""
    import numpy as np

    from reference.io import read_disparity, read_scene

    folder = synth_out / "night_street-00001"
    r = _stereofx("depth", folder / "im0.png", folder / "im1.png", "-o", tmp_path / "d.pfm", "--quiet")
    assert r.returncode == 0, r.stderr
    est = read_disparity(tmp_path / "d.pfm")
    s = read_scene(folder)
    assert est.shape == s.disparity.shape
    ok = np.isfinite(est) & (s.mask_nocc == 255)
    assert ok.mean() > 0.3
    assert np.median(np.abs(est[ok] - s.disparity[ok])) < 2.0

    for method, extra in (("segment-median", []), ("matting-layered", ["--scribbles", folder / "scribbles0.png"]),
                          ("wls", ["--alpha", folder / "alpha0.png", "--disparity-right", folder / "disp1GT.pfm"])):
        out = tmp_path / f"r_{method}.pfm"
        r = _stereofx("refine", tmp_path / "d.pfm", folder / "im0.png", "-o", out, "--method", method, *extra,
                      "--quiet")
        assert r.returncode == 0, (method, r.stderr)
        ref = read_disparity(out)
        assert ref.shape == est.shape and np.isfinite(ref).mean() > 0.9, method


def test_synth_cli_scene_option_reaches_the_builder(tmp_path):
    import json

    r = _stereofx("synth", "--families", "night_street", "--count", "1", "--seed", "2", "--size", "32x24",
                  "--spp", "1", "--no-noise-floor", "--scene-option", "night_street:lens=tele", "--out", tmp_path,
                  "--quiet")
    assert r.returncode == 0, r.stderr
    meta = json.loads((tmp_path / "night_street-00002" / "meta.json").read_text())
    assert meta["scene_options"] == {"lens": "tele"} and meta["camera"]["focal_length_mm"] == 85.0
