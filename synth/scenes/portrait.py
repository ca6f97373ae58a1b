"""Portrait: a figure with fine hair in front of a textured background far away — bokeh and matting.

The subject (head sphere, neck, elliptic torso, several hundred hair strands 0.6–1.6 mm
thick — well below a pixel at the default size — plus flyaway strands) stands 1.8–2.6 m
from an 85 mm camera; behind it a textured wall at 7–12 m, boxes at mid depths and a
ground plane. The subject is the matte's foreground and the default focus.
"""

from __future__ import annotations

import math

import numpy as np

from ..rig import Rig
from ._defaults import BOKEH_BLADES, BOKEH_CATEYE, BOKEH_CIRCLE, FOG_HOMOGENEOUS
from ._procedural import box_mesh, diffuse, frustum_x, merge_meshes, mesh_shape, noise_texture, quad_mesh, \
    sphere_shape, textured, tube_mesh

HAIR = [(0.05, 0.03, 0.015), (0.25, 0.15, 0.06), (0.6, 0.45, 0.2), (0.35, 0.08, 0.03), (0.02, 0.02, 0.02)]


def _hair(rng, centre, r, n_strands):
    strands = []
    c = np.asarray(centre, np.float64)
    k = 0
    while k < n_strands:
        nrm = rng.normal(0, 1, 3)
        nrm /= np.linalg.norm(nrm)
        if nrm[2] < -0.2 or (nrm[1] < -0.35 and nrm[2] < 0.55):  # not under the chin, not over the face
            continue
        k += 1
        fly = rng.random() < 0.08
        length = rng.uniform(0.15, 0.3) if fly else rng.uniform(0.06, 0.3)
        p = c + nrm * r * 0.98
        d = nrm * (1.0 if fly else 0.5) + rng.normal(0, 0.25, 3)
        pts = [p]
        for _ in range(8):
            d = d / np.linalg.norm(d)
            pts.append(pts[-1] + d * length / 8)
            if not fly:
                d = d + np.array([0, 0.08, -0.35]) + rng.normal(0, 0.12, 3)
            else:
                d = d + rng.normal(0, 0.08, 3)
            q = pts[-1] - c  # keep strands outside the head
            if np.linalg.norm(q) < r * 1.01:
                pts[-1] = c + q / np.linalg.norm(q) * r * 1.01
        rad = rng.uniform(0.0003, 0.0008)
        strands.append(tube_mesh(np.array(pts), np.linspace(rad, rad * 0.5, len(pts)), sides=3))
    return merge_meshes(strands)


def build(*, seed: int, width: int, height: int, n_strands: int = 700) -> dict:
    rng = np.random.default_rng(seed)
    rig = Rig(width=width, height=height, focal_length_mm=85.0, sensor_width_mm=36.0, baseline_m=0.065,
              position=(0.0, 0.0, 1.6))
    D = float(rng.uniform(1.8, 2.6))
    xs = float(rng.uniform(-0.1, 0.1))
    head = (xs, D, 1.52)
    r = 0.11
    skin = tuple(rng.uniform([0.35, 0.2, 0.12], [0.7, 0.45, 0.32]))
    cloth = noise_texture(rng, size=128, colors=[tuple(rng.uniform(0.05, 0.6, 3)) for _ in range(3)], cells=10)
    shapes = [sphere_shape("head", head, r, diffuse(skin), subject=True)]
    neck = tube_mesh(np.array([[xs, D, 1.44], [xs, D, 1.30]]), [0.05, 0.055], sides=16)
    shapes.append(mesh_shape("neck", neck, diffuse(skin), subject=True))
    zs = np.linspace(1.33, 0.5, 8)
    torso_r = np.array([0.06, 0.15, 0.17, 0.17, 0.16, 0.15, 0.15, 0.15])
    V, F, UV = tube_mesh(np.stack([np.full(8, xs), np.full(8, D + 0.02), zs], -1), torso_r, sides=24)
    V[:, 0] = xs + (V[:, 0] - xs) * 1.45
    V[:, 1] = D + 0.02 + (V[:, 1] - D - 0.02) * 0.7
    shapes.append(mesh_shape("torso", (V, F, UV * 4), textured(cloth), subject=True))
    shapes.append(mesh_shape("hair", _hair(rng, head, r, n_strands), diffuse(HAIR[int(rng.integers(len(HAIR)))]),
                             subject=True))
    Db = float(rng.uniform(7.0, 12.0))
    hw = frustum_x(rig, Db, margin=1.6)
    hh = hw * height / width * 1.6
    wall = noise_texture(rng, size=256, colors=[tuple(rng.uniform(0.05, 0.8, 3)) for _ in range(4)], cells=12,
                         octaves=5, contrast=1.5)
    shapes.append(mesh_shape("wall", quad_mesh([0, Db, 1.6], [hw, 0, 0], [0, 0, hh + 1.6], uv_scale=(hw, hh)),
                             textured(wall)))
    ground = noise_texture(rng, size=256, colors=[(0.1, 0.09, 0.08), (0.3, 0.28, 0.25)], cells=16, octaves=4)
    shapes.append(mesh_shape("ground", quad_mesh([0, Db / 2, 0], [hw, 0, 0], [0, Db / 2 + 1, 0], uv_scale=(hw, Db)),
                             textured(ground)))
    for i in range(int(rng.integers(2, 5))):
        y = float(rng.uniform(3.5, Db - 1.0))
        x = float(rng.choice([-1, 1]) * rng.uniform(0.25, 0.9) * frustum_x(rig, y))
        s = rng.uniform(0.3, 0.9, 3)
        tex = noise_texture(rng, size=64, colors=[tuple(rng.uniform(0.05, 0.8, 3)) for _ in range(2)], cells=6)
        shapes.append(mesh_shape(f"box{i}", box_mesh([x - s[0] / 2, y - s[1] / 2, 0], [x + s[0] / 2, y + s[1] / 2, s[2] * 2]),
                                 textured(tex)))
    el, az = math.radians(rng.uniform(30, 55)), rng.uniform(-0.8, 0.8)
    sun_dir = [-math.cos(el) * math.sin(az), math.cos(el) * math.cos(az) * 0.3 - 0.5, -math.sin(el)]
    fog = {"density_per_m": 0.06, "albedo": 0.85, "height_falloff_per_m": 0.0, "fog_base_height_m": 0.0,
           "box": [[-40.0, -5.0, -5.0], [40.0, 60.0, 25.0]]}
    return {"family": "portrait", "seed": seed, "rig": rig.to_dict(), "shapes": shapes,
            "environment": [0.55, 0.6, 0.7], "sun": {"direction": sun_dir, "irradiance": [2.2, 2.1, 1.9]},
            "lights": [], "fog": fog, "references": [BOKEH_CIRCLE, BOKEH_BLADES, BOKEH_CATEYE, FOG_HOMOGENEOUS]}
