"""Landscape: rolling terrain, trees with thin branches, sky and sun — the fog family.

Terrain is a sum of seeded sinusoids whose amplitude grows with distance (flat near the
camera, hills on the horizon), on a grid that is dense near the camera and coarse far
away. Trees are recursive branch tubes (four levels, the last ~1 cm thick) with optional
leaf clusters; the nearest tree is the subject (matte, focus). Fog defaults: homogeneous
``σt`` 0.01–0.02 /m, albedo 0.9, in a 60 m deep layer over the whole terrain.
"""

from __future__ import annotations

import math

import numpy as np

from ..rig import Rig
from ._defaults import BOKEH_CIRCLE, FOG_HEIGHT, FOG_HOMOGENEOUS
from ._procedural import diffuse, frustum_x, grid_mesh, merge_meshes, mesh_shape, noise_texture, quad_mesh, textured, \
    tube_mesh


class _Terrain:
    def __init__(self, rng):
        k = 7
        self.wl = rng.uniform(25, 400, k)
        self.theta = rng.uniform(0, 2 * np.pi, k)
        self.phase = rng.uniform(0, 2 * np.pi, k)
        self.amp = self.wl / self.wl.sum()

    def __call__(self, x, y):
        x, y = np.asarray(x, np.float64), np.asarray(y, np.float64)
        s = np.zeros(np.broadcast(x, y).shape)
        for wl, th, ph, a in zip(self.wl, self.theta, self.phase, self.amp):
            s += a * np.sin(2 * np.pi / wl * (x * math.cos(th) + y * math.sin(th)) + ph)
        r = np.hypot(x, y)
        return (0.25 + 0.05 * np.minimum(r, 600.0)) * s


def _branch(rng, p0, direction, length, radius, level, tubes, tips):
    d = np.asarray(direction, np.float64)
    d /= np.linalg.norm(d)
    pts = [np.asarray(p0, np.float64)]
    bend = rng.normal(0, 0.15, 3)
    for i in range(4):
        dd = d + bend * (i / 4)
        dd /= np.linalg.norm(dd)
        pts.append(pts[-1] + dd * length / 4)
    pts = np.array(pts)
    radii = np.linspace(radius, radius * 0.6, len(pts))
    tubes.append(tube_mesh(pts, radii, sides=7 if level == 0 else 5))
    if level >= 4:
        tips.append(pts[-1])
        return
    n_child = int(rng.integers(2, 5))
    end_dir = pts[-1] - pts[-2]
    end_dir /= np.linalg.norm(end_dir)
    for c in range(n_child):
        t = rng.uniform(0.55, 1.0) if c else 1.0
        start = pts[0] + (pts[-1] - pts[0]) * t
        ref = np.array([0, 0, 1.0]) if abs(end_dir[2]) < 0.9 else np.array([1.0, 0, 0])
        a = np.cross(end_dir, ref)
        a /= np.linalg.norm(a)
        b = np.cross(end_dir, a)
        ang = math.radians(rng.uniform(25, 50))
        az = rng.uniform(0, 2 * np.pi)
        nd = math.cos(ang) * end_dir + math.sin(ang) * (math.cos(az) * a + math.sin(az) * b)
        nd[2] += 0.15  # branches tend upwards
        _branch(rng, start, nd, length * rng.uniform(0.6, 0.75), radius * 0.55, level + 1, tubes, tips)


def _tree(rng, base, height):
    tubes, tips = [], []
    _branch(rng, base, (rng.normal(0, 0.05), rng.normal(0, 0.05), 1.0), height * 0.45, height * 0.022, 0, tubes, tips)
    leaves = []
    if rng.random() < 0.5:
        for tip in tips:
            for _ in range(4):
                c = tip + rng.normal(0, 0.12, 3)
                u = rng.normal(0, 1, 3)
                u = u / np.linalg.norm(u) * 0.05
                v = np.cross(u, rng.normal(0, 1, 3))
                v = v / (np.linalg.norm(v) + 1e-9) * 0.035
                leaves.append(quad_mesh(c, u, v))
    return merge_meshes(tubes), (merge_meshes(leaves) if leaves else None)


def build(*, seed: int, width: int, height: int, n_trees: int | None = None) -> dict:
    rng = np.random.default_rng(seed)
    terrain = _Terrain(rng)
    z0 = float(terrain(0.0, 0.0))
    rig = Rig(width=width, height=height, focal_length_mm=35.0, sensor_width_mm=36.0, baseline_m=0.3,
              position=(0.0, 0.0, z0 + 1.7))
    t = np.linspace(-1, 1, 121)
    xs = np.sign(t) * 650.0 * np.abs(t) ** 2
    ys = -15.0 + 815.0 * np.linspace(0, 1, 161) ** 2
    X, Y = np.meshgrid(xs, ys)
    V, F, UV = grid_mesh(xs, ys, terrain(X, Y))
    UV = UV / 3.0
    grass = noise_texture(rng, size=256, colors=[(0.05, 0.09, 0.02), (0.12, 0.2, 0.05), (0.25, 0.24, 0.1),
                                                 (0.18, 0.15, 0.08)], cells=8, octaves=5, contrast=1.3)
    shapes = [mesh_shape("terrain", (V, F, UV), textured(grass))]
    bark = noise_texture(rng, size=64, colors=[(0.06, 0.04, 0.03), (0.2, 0.14, 0.09)], cells=8, octaves=3)
    n = int(rng.integers(6, 12)) if n_trees is None else int(n_trees)
    placed = []
    for i in range(n):
        y = float(rng.uniform(6, 70)) if i else float(rng.uniform(7, 11))
        x = float(rng.uniform(-0.8, 0.8) * frustum_x(rig, y)) if i else float(rng.uniform(-0.3, 0.3) * frustum_x(rig, y))
        placed.append((x, y))
    placed.sort(key=lambda p: p[1])
    for i, (x, y) in enumerate(placed):
        h = float(rng.uniform(3.0, 7.0)) if i else float(rng.uniform(3.5, 5.0))
        trunk, leaves = _tree(rng, (x, y, float(terrain(x, y)) - 0.1), h)
        shapes.append(mesh_shape(f"tree{i}", trunk, textured(bark), subject=(i == 0)))
        if leaves is not None:
            col = (rng.uniform(0.05, 0.2), rng.uniform(0.15, 0.35), rng.uniform(0.02, 0.08))
            shapes.append(mesh_shape(f"leaves{i}", leaves, diffuse(col), subject=(i == 0)))
    el, az = math.radians(rng.uniform(25, 50)), rng.uniform(-1.2, 1.2)
    sun_dir = [-math.cos(el) * math.sin(az), -math.cos(el) * math.cos(az), -math.sin(el)]
    fog = {"density_per_m": float(rng.uniform(0.01, 0.02)), "albedo": 0.9, "height_falloff_per_m": 0.0,
           "fog_base_height_m": z0, "box": [[-700.0, -20.0, -40.0], [700.0, 850.0, 60.0]]}
    fh = dict(FOG_HEIGHT, params=dict(FOG_HEIGHT["params"], fog_base_height_m=z0,
                                      density_per_m=2.0 * fog["density_per_m"]))
    return {"family": "landscape", "seed": seed, "rig": rig.to_dict(), "shapes": shapes,
            "environment": [0.45, 0.6, 0.9], "sun": {"direction": sun_dir, "irradiance": [2.6, 2.45, 2.2]},
            "lights": [], "fog": fog,
            "references": [FOG_HOMOGENEOUS, fh, dict(BOKEH_CIRCLE, params={"f_number": 2.8, "aperture": "circle"})]}
