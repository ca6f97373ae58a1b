import numpy as np
import pytest

from reference.errors import StereofxError
from reference.refine import segment, segment_preview
from reference.refine.segmentation import BIN_SIZE, lab_features


def test_constants_and_features():
    assert BIN_SIZE == pytest.approx(0.125 * 255 - 1)
    f = lab_features(np.array([[[0, 0, 0], [1, 1, 1]]], np.float32))
    np.testing.assert_allclose(f[0, 0], [0, 128, 128], atol=1e-3)
    np.testing.assert_allclose(f[0, 1], [255, 128, 128], atol=0.05)


def test_disconnected_segment_stays_one():
    img = np.full((6, 9, 3), 0.05, np.float32)
    img[:, 0:3] = [0.7, 0.1, 0.05]
    img[:, 6:9] = [0.7, 0.1, 0.05]   # same red, cut apart by a dark column band
    lab = segment(img)
    assert lab[0, 0] == lab[0, 8] != lab[0, 4]
    assert lab.max() == 1 and lab.dtype == np.int32
    # 0 = largest: the two red parts together (36 px) outnumber the dark band (18 px)
    assert lab[0, 0] == 0


def test_single_segment_and_tiny():
    assert (segment(np.full((3, 3, 3), 0.3, np.float32)) == 0).all()
    assert segment(np.ones((1, 1, 3), np.float32)).shape == (1, 1)


def test_motorcycle_over_segments(motorcycle_half):
    lab = segment(motorcycle_half.left)
    k = lab.max() + 1
    assert 5 <= k <= 200
    sizes = np.bincount(lab.ravel())
    assert (np.diff(sizes) <= 0).all()  # ordered by size
    prev = segment_preview(motorcycle_half.left, lab)
    assert prev.shape == motorcycle_half.left.shape and prev.dtype == np.float32
    # each segment's preview colour is its mean colour
    m = lab == 0
    np.testing.assert_allclose(prev[m][0], motorcycle_half.left[m].mean(axis=0), rtol=1e-4)


def test_bandwidth_controls_granularity(motorcycle_half):
    fine = segment(motorcycle_half.left, bandwidth=10.0).max()
    coarse = segment(motorcycle_half.left, bandwidth=80.0).max()
    assert coarse < fine


def test_errors():
    with pytest.raises(StereofxError, match="bin_size"):
        segment(np.zeros((2, 2, 3)), bin_size=0)
    with pytest.raises(StereofxError, match="labels"):
        segment_preview(np.zeros((2, 2, 3)), np.zeros((3, 3), int))
