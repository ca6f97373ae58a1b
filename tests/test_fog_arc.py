"""The Bézier tone arc f_α (thesis (4.10), Fig. 4.8)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from reference.errors import StereofxError
from reference.fog import BezierArc


def test_identity_is_exact():
    arc = BezierArc.identity()
    x = np.linspace(0, 1, 1001)
    np.testing.assert_allclose(arc(x), x, atol=1e-12)
    assert arc.is_identity and arc.monotone


def test_curve_points_are_on_the_function():
    arc = BezierArc((0.1, 0.2), (0.2, 0.9), (0.5, 0.3), (0.95, 1.0))
    t = np.linspace(0, 1, 57)
    x, y = arc.curve(t)
    np.testing.assert_allclose(arc(x), y, atol=1e-10)
    # The end points are interpolated exactly.
    assert arc(0.1) == pytest.approx(0.2) and arc(0.95) == pytest.approx(1.0)


def test_horizontal_end_segments():
    arc = BezierArc((0.2, 0.3), (0.4, 0.3), (0.6, 1.0), (0.8, 1.0))
    np.testing.assert_array_equal(arc(np.array([0.0, 0.1, 0.2])), [0.3, 0.3, 0.3])
    np.testing.assert_array_equal(arc(np.array([0.8, 0.9, 1.0])), [1.0, 1.0, 1.0])
    with pytest.raises(StereofxError, match="without a horizontal segment"):
        BezierArc((0.2, 0.3), (0.4, 0.3), (0.6, 1.0), (0.8, 1.0), extend=False)
    with pytest.raises(StereofxError, match="tau=0.8 < 1"):
        BezierArc((0.0, 0.3), (0.4, 0.3), (0.6, 1.0), (0.8, 1.0), extend=(False, False))
    # Without segments an arc spanning the whole square is fine.
    BezierArc((0.0, 0.0), (0.4, 0.3), (0.6, 1.0), (1.0, 1.0), extend=False)


def test_monotone_when_the_control_points_allow():
    ordered = BezierArc((0, 0.1), (0.3, 0.2), (0.6, 0.7), (1, 1))
    assert ordered.monotone
    x = np.linspace(0, 1, 2001)
    assert np.all(np.diff(ordered(x)) >= -1e-12)
    wavy = BezierArc((0, 0.5), (0.3, 1.0), (0.6, 0.0), (1, 0.6))
    assert not wavy.monotone
    assert np.any(np.diff(wavy(x)) < 0)
    with pytest.raises(StereofxError, match="not monotone"):
        BezierArc((0, 0.5), (0.3, 1.0), (0.6, 0.0), (1, 0.6), require_monotone=True)


@pytest.mark.parametrize("points, match", [
    (((0.3, 0), (1.0, 0.2), (0.0, 0.9), (0.7, 1)), "not a function of tau"),  # control points cross: an S
    (((0.2, 0), (0.0, 0.2), (0.7, 0.9), (1, 1)), "not a function of tau"),  # first control point behind the start
    (((0.5, 0), (0.6, 0.2), (0.7, 0.9), (0.4, 1)), "x0 < x3"),
    (((0, 0), (0.3, 1.2), (0.6, 0.9), (1, 1)), "unit square"),
    (((0, 0), (0.3, float("nan")), (0.6, 0.9), (1, 1)), "unit square"),
    (((0, 0), (0.3,), (0.6, 0.9), (1, 1)), "pair"),
])
def test_bad_arcs_raise(points, match):
    with pytest.raises(StereofxError, match=match):
        BezierArc(*points)


def test_lut_matches_exact_evaluation():
    arc = BezierArc((0.05, 0.2), (0.3, 0.2), (0.6, 1.0), (0.8, 1.0))
    lut = arc.lut(4096)
    assert lut.dtype == np.float32 and lut.shape == (4096,)
    x = np.linspace(0, 1, 20001)
    approx = np.interp(x, np.linspace(0, 1, 4096), lut)
    assert np.abs(approx - arc(x)).max() < 1e-4
    assert arc.lut(4096) is lut  # cached


def test_json_round_trip():
    arc = BezierArc((0.1, 0.2), (0.3, 0.25), (0.6, 0.9), (0.9, 1.0), extend=(True, True))
    again = BezierArc.from_dict(json.loads(json.dumps(arc.to_dict())))
    assert again == arc
    assert BezierArc.from_flat([0.1, 0.2, 0.3, 0.25, 0.6, 0.9, 0.9, 1.0]) == arc
    with pytest.raises(StereofxError, match="8 numbers"):
        BezierArc.from_flat([1, 2, 3])
    with pytest.raises(StereofxError, match="arc recipe"):
        BezierArc.from_dict({"pts": []})
