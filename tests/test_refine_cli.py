import subprocess
import sys

import numpy as np
import pytest

from reference import io
from stereofx.cli import main


@pytest.fixture
def scene(tmp_path, planes_pair):
    left, _, gt, occ = planes_pair
    d = gt.copy()
    d[occ] = np.nan
    io.write_disparity(tmp_path / "d.pfm", d)
    io.write_image(tmp_path / "im0.png", left)
    s = np.full(gt.shape, 128, np.uint8)
    s[gt > 8] = 255
    s[:, :3] = 0
    io.write_mask(tmp_path / "s.png", s)
    return tmp_path, gt


def test_refine_command_writes_dense_pfm(scene):
    tmp, gt = scene
    rc = main(["refine", str(tmp / "d.pfm"), str(tmp / "im0.png"), "-o", str(tmp / "o.pfm"), "--refine",
               "segment-median", "--set", "k=2", "--set", "sky=false", "--segments-preview", str(tmp / "seg.png"), "--quiet"])
    assert rc == 0
    out = io.read_disparity(tmp / "o.pfm")
    assert np.isfinite(out).all() and np.mean(np.abs(out - gt) < 1) > 0.9
    assert io.read_image(tmp / "seg.png").shape == gt.shape + (3,)


def test_refine_command_with_scribbles(scene):
    tmp, gt = scene
    rc = main(["refine", str(tmp / "d.pfm"), str(tmp / "im0.png"), "-o", str(tmp / "o.pfm"), "--method",
               "matting-layered", "--scribbles", str(tmp / "s.png"), "--quiet"])
    assert rc == 0 and np.isfinite(io.read_disparity(tmp / "o.pfm")).all()


def test_user_errors_are_one_line_and_exit_2(scene):
    tmp, _ = scene
    for extra in (["--refine", "nope"], ["--refine", "none"], ["--method", "gaussian", "--set", "bogus=1"],
                  ["--refine", "matting-layered"]):
        r = subprocess.run([sys.executable, "-m", "stereofx", "refine", str(tmp / "d.pfm"), str(tmp / "im0.png"),
                            "-o", str(tmp / "x.pfm"), *extra], capture_output=True, text=True)
        assert r.returncode == 2, r.stderr
        assert r.stderr.count("\n") == 1 and "error:" in r.stderr and "Traceback" not in r.stderr
        assert not (tmp / "x.pfm").exists()


def test_refine_and_method_name_the_same_option(scene):
    # one name for the strategy in every command (the effects' --refine); --method still works
    tmp, _ = scene
    outs = []
    for flag in ("--refine", "--method"):
        out = tmp / f"o{flag}.pfm"
        assert main(["refine", str(tmp / "d.pfm"), str(tmp / "im0.png"), "-o", str(out), flag, "scanline",
                     "--quiet"]) == 0
        outs.append(io.read_disparity(out))
    assert np.array_equal(outs[0], outs[1])
