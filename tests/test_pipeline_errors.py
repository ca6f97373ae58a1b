"""Degenerate inputs to the shared depth pipeline and the effect commands: one line, exit 2, no file."""

import numpy as np
import pytest

from reference import io
from reference.errors import StereofxError
from reference.pipeline import depth_from_pair
from stereofx.cli import main


def test_all_invalid_disparity_is_refused(planes_pair):
    left, right, disp, _ = planes_pair
    with pytest.raises(StereofxError, match="no valid"):
        depth_from_pair(left, right, disparity=np.full(disp.shape, np.nan, np.float32), refine="scanline")
    r = depth_from_pair(left, right, disparity=disp, refine="scanline")
    assert np.array_equal(r.disparity, disp) and np.isfinite(r.depth).all()


def _one_line_exit_2(argv, capsys, out):
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "error:" in err
    assert not out.exists()
    return err


def test_star_without_highlights_is_an_error(tmp_path, capsys):
    dark = io.write_image(tmp_path / "dark.png", np.full((40, 60, 3), 0.2, np.float32))
    d = io.write_disparity(tmp_path / "d.pfm", np.full((40, 60), 3.0, np.float32))
    out = tmp_path / "out.png"
    assert "nothing to put stars on" in _one_line_exit_2(["star", str(dark), str(dark), "-o", str(out), "--disparity", str(d)], capsys, out)
    assert "nothing to put stars on" in _one_line_exit_2(["star", str(dark), str(dark), "-o", str(out), "--baseline", "uniform"], capsys, out)


def test_effect_with_all_nan_disparity_is_an_error(tmp_path, capsys, planes_pair):
    left, right, disp, _ = planes_pair
    l = io.write_image(tmp_path / "l.png", left)
    r = io.write_image(tmp_path / "r.png", right)
    d = io.write_disparity(tmp_path / "d.pfm", np.full(disp.shape, np.nan, np.float32))
    out = tmp_path / "fog.png"
    assert "no valid" in _one_line_exit_2(["fog", str(l), str(r), "-o", str(out), "--disparity", str(d)], capsys, out)


def test_unreachable_database_is_one_line(tmp_path, capsys):
    # port 1 on loopback: nothing listens there
    assert main(["study", "analyze", "--db", "postgresql://127.0.0.1:1/none"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "PostgreSQL" in err
