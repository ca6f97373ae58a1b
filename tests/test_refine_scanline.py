import numpy as np
import pytest

from reference.errors import StereofxError
from reference.refine import REFINERS, refine
from reference.refine.scanline import scanline_fill

nan = np.nan


def test_runs_take_the_farther_neighbour():
    d = np.array([[nan, 5, nan, nan, 2, nan],
                  [1, nan, 3, 3, nan, 7]], np.float32)
    out = scanline_fill(d)
    np.testing.assert_array_equal(out, [[5, 5, 2, 2, 2, 2], [1, 1, 3, 3, 3, 7]])
    assert out.dtype == np.float32


def test_empty_rows_take_the_global_median_and_all_nan_gives_zero():
    d = np.array([[nan, nan, nan], [1, 2, 9], [nan, nan, nan]], np.float32)
    np.testing.assert_array_equal(scanline_fill(d), [[2, 2, 2], [1, 2, 9], [2, 2, 2]])
    np.testing.assert_array_equal(scanline_fill(np.full((2, 3), nan)), np.zeros((2, 3)))


def test_dense_input_unchanged_and_inf_is_missing():
    d = np.arange(12, dtype=np.float32).reshape(3, 4)
    np.testing.assert_array_equal(scanline_fill(d), d)
    d2 = d.copy()
    d2[1, 1] = np.inf
    assert scanline_fill(d2)[1, 1] == 4  # min(4, 6)
    assert np.isinf(d2[1, 1])  # input untouched


@pytest.mark.parametrize("shape", [(1, 1), (1, 5), (5, 1)])
def test_tiny(shape):
    d = np.full(shape, nan, np.float32)
    d.flat[0] = 3
    out = scanline_fill(d)
    assert out.shape == shape and np.isfinite(out).all()


def test_dispatcher(planes_pair):
    left, _, gt, occ = planes_pair
    raw = gt.copy()
    raw[occ] = nan
    out = refine(raw, left, method="scanline", scribbles=None)
    assert np.isfinite(out).all()
    # occluded pixels at a depth edge take the background disparity
    assert np.all(out[occ] == 4.0)
    assert "scanline" in REFINERS
    np.testing.assert_array_equal(REFINERS["scanline"](raw, left), out)
    with pytest.raises(StereofxError, match="choose from .*scanline"):
        refine(raw, left, method="nope")
    with pytest.raises(StereofxError, match="no option 'k'"):
        refine(raw, left, method="scanline", k=3)
