"""The depth-aware brush and eraser for the fog mask M (thesis §4.4)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from reference.errors import StereofxError
from reference.fog import Stroke, fog, paint_mask


@pytest.fixture
def two_planes():
    """Near plane (2 m) on the left half, far plane (5 m) on the right."""
    depth = np.full((48, 80), 2.0, np.float32)
    depth[:, 40:] = 5.0
    return depth


def test_brush_paints_only_the_surface_it_started_on(two_planes):
    stroke = Stroke([(6, 24), (74, 24)], radius_px=10, feather=0.3)
    m = paint_mask(two_planes.shape, two_planes, [stroke])
    assert m[24, 6:38].min() == pytest.approx(1.0)  # along the stroke on the near plane
    assert m[:, 40:].max() < 1e-6  # the far plane is untouched though the stroke crosses it
    # Started on the far plane, it paints the far plane only.
    back = paint_mask(two_planes.shape, two_planes, [Stroke([(74, 24), (6, 24)], radius_px=10, feather=0.3)])
    assert back[24, 42:74].min() == pytest.approx(1.0)
    assert back[:, :40].max() < 1e-6
    # A depth-blind brush paints both.
    blind = paint_mask(two_planes.shape, two_planes, [stroke], depth_aware=False)
    assert blind[24, 6:74].min() == pytest.approx(1.0)


def test_brush_fades_across_a_soft_depth_edge():
    depth = np.tile(np.linspace(2.0, 4.0, 80, dtype=np.float32), (20, 1))
    depth[:, :20] = 2.0
    m = paint_mask(depth.shape, depth, [Stroke([(2, 10)], radius_px=200, feather=0.0, depth_tolerance=0.05)])
    row = m[10]
    assert row[:20].min() == pytest.approx(1.0)
    assert np.all(np.diff(row[20:]) <= 1e-7)  # fades monotonically with the depth difference
    assert row[-1] < 1e-3


def test_brush_follows_a_receding_surface():
    # A ground plane: depth grows steadily with the column, 10x over the stroke's length.
    depth = np.tile(np.geomspace(1.0, 10.0, 200, dtype=np.float32), (30, 1))
    m = paint_mask(depth.shape, depth, [Stroke([(3, 15), (196, 15)], radius_px=8, depth_tolerance=0.1)])
    assert m[15, 3:197].min() > 0.99  # one surface all the way, although its depth changes 10x


def test_feather_strength_and_eraser(two_planes):
    hard = paint_mask(two_planes.shape, two_planes, [Stroke([(20, 24)], radius_px=8, feather=0.0)])
    soft = paint_mask(two_planes.shape, two_planes, [Stroke([(20, 24)], radius_px=8, feather=1.0)])
    assert hard[24, 20] == soft[24, 20] == 1.0
    assert hard[24, 26] == 1.0 and 0 < soft[24, 26] < 1  # inside the radius: soft edge fades
    assert hard[24, 29] == 0 and soft[24, 29] == 0  # beyond the radius: nothing
    half = paint_mask(two_planes.shape, two_planes, [Stroke([(20, 24)], radius_px=8, strength=0.5, feather=0)])
    assert half[24, 20] == pytest.approx(0.5)
    twice = paint_mask(half, two_planes, [Stroke([(20, 24)], radius_px=8, strength=0.5, feather=0)])
    assert twice[24, 20] == pytest.approx(0.75)  # over-compositing
    erased = paint_mask(np.ones(two_planes.shape, np.float32), two_planes,
                        [Stroke([(20, 10), (20, 40)], radius_px=6, erase=True)])
    assert erased[24, 20] == 0 and erased[24, 60] == 1 and erased[24, 45] == 1


def test_sky_is_one_surface_and_invalid_depth_is_never_painted():
    depth = np.full((30, 40), 3.0, np.float32)
    depth[:10] = np.inf
    depth[20:, :5] = np.nan
    m = paint_mask(depth.shape, depth, [Stroke([(2, 2), (38, 2)], radius_px=30, feather=0)])
    assert m[:10].min() == 1.0 and m[10:].max() == 0.0
    m = paint_mask(depth.shape, depth, [Stroke([(20, 25)], radius_px=60, feather=0)])
    assert m[:10].max() == 0.0 and m[20:, :5].max() == 0.0 and m[20:, 10:].min() == 1.0


def test_reproducible_and_json_recipe(two_planes):
    strokes = [Stroke([(5, 5), (30, 40), (60, 10)], radius_px=7, strength=0.8, feather=0.6),
               Stroke([(50, 20)], radius_px=12, erase=True, strength=0.5)]
    a = paint_mask(two_planes.shape, two_planes, strokes)
    recipe = json.loads(json.dumps([s.to_dict() for s in strokes]))
    b = paint_mask(two_planes.shape, two_planes, recipe)
    np.testing.assert_array_equal(a, b)
    assert [Stroke.from_dict(d) for d in recipe] == strokes


def test_painted_mask_drives_the_fog(two_planes):
    rng = np.random.default_rng(0)
    img = rng.random(two_planes.shape + (3,), dtype=np.float32)
    m = paint_mask(two_planes.shape, two_planes, [Stroke([(6, 24), (74, 24)], radius_px=50, feather=0)])
    out = fog(img, two_planes, density_per_m=2.0, mask=m, omega=0.0)
    np.testing.assert_array_equal(out[:, 40:], img[:, 40:])  # unpainted far plane: no fog
    assert np.abs(out[:, :40] - img[:, :40]).min() > 0


@pytest.mark.parametrize("kwargs, match", [
    (dict(points=[], radius_px=3), "non-empty"),
    (dict(points=[(1, 2, 3)], radius_px=3), r"\(x, y\)"),
    (dict(points=[(1, 2)], radius_px=0), "radius_px"),
    (dict(points=[(1, 2)], radius_px=3, strength=2), "strength"),
    (dict(points=[(1, 2)], radius_px=3, feather=-0.1), "feather"),
    (dict(points=[(1, float("inf"))], radius_px=3), "finite"),
    (dict(points=[(1, 2)], radius_px=3, depth_tolerance=0), "depth_tolerance"),
])
def test_bad_strokes_raise(kwargs, match):
    with pytest.raises(StereofxError, match=match):
        Stroke(**kwargs)


def test_bad_recipes_raise(two_planes):
    with pytest.raises(StereofxError, match="no field"):
        paint_mask(two_planes.shape, two_planes, [{"points": [[1, 2]], "radius_px": 3, "colour": 1}])
    with pytest.raises(StereofxError, match="depth has shape"):
        paint_mask((10, 10), two_planes, [Stroke([(1, 2)], radius_px=3)])
