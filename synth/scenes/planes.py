"""Fronto-parallel textured planes at known depths: the family for exact checks.

A large background plane at ``Z₀`` and ``n_planes − 1`` smaller planes in front of it,
all perpendicular to the optical axis, so the true disparity is exactly ``f·b/Z`` on
each. ``emissive=True`` makes the planes self-lit (radiance = texture, no reflection): the
rendered image is then exactly the texture seen through the lens (noise-free apart from
pixel filtering) and a fog render with ``albedo=0`` measures transmittance directly.
``lights`` adds small emitting spheres ``[(x, y, z, radius, (r, g, b)), …]`` for the
circle-of-confusion check.
"""

from __future__ import annotations

import numpy as np

from ..rig import Rig
from ._defaults import F_NUMBER
from ._procedural import (diffuse, frustum_x, light_record, mesh_shape, noise_texture, quad_mesh, sphere_shape,
                          textured)

DEFAULT_REFERENCES = [  # see also ._defaults
    {"id": "fog_0", "effect": "fog", "params": {"density_per_m": 0.08, "albedo": 0.8}},
    {"id": "bokeh_0", "effect": "bokeh", "params": {"f_number": F_NUMBER, "aperture": "circle"}},
]


def build(*, seed: int, width: int, height: int, n_planes: int = 3, depths=None, emissive: bool = False,
          lights=(), baseline_m: float = 0.1, focal_length_mm: float = 50.0, background_only: bool = False) -> dict:
    rng = np.random.default_rng(seed)
    rig = Rig(width=width, height=height, focal_length_mm=focal_length_mm, sensor_width_mm=36.0,
              baseline_m=baseline_m, position=(0.0, 0.0, 1.5))
    if depths is None:
        far = float(rng.uniform(8.0, 12.0))
        near = np.sort(rng.uniform(2.5, 0.6 * far, size=max(0, n_planes - 1)))[::-1]
        depths = [far, *near.tolist()]
    depths = [float(z) for z in depths][: 1 if background_only else None]
    shapes = []
    c0 = np.asarray(rig.position)
    for k, z in enumerate(depths):
        hw = frustum_x(rig, z, margin=1.3)
        hh = hw * height / width * 1.3
        if k == 0:
            cx, cz, sx, sz = 0.0, c0[2], hw, hh
        else:  # a smaller plane somewhere in the view
            sx = hw * rng.uniform(0.25, 0.45)
            sz = hh * rng.uniform(0.25, 0.45)
            cx = rng.uniform(-hw + sx, hw - sx) * 0.6
            cz = c0[2] + rng.uniform(-hh + sz, hh - sz) * 0.6
        pal = [tuple(rng.uniform(0.05, 0.9, 3)) for _ in range(3)]
        tex = noise_texture(rng, size=128, colors=pal, cells=6, octaves=4, contrast=1.4)
        scale = (2 * sx / 1.0, 2 * sz / 1.0)  # one texture tile per metre
        mesh = quad_mesh([cx, z, cz], [sx, 0, 0], [0, 0, sz], uv_scale=scale)
        # the quad's normal is u × v = -y: facing the camera
        if emissive:
            shapes.append(mesh_shape(f"plane{k}", mesh, diffuse((0, 0, 0)), emission=tex))
        else:
            shapes.append(mesh_shape(f"plane{k}", mesh, textured(tex), subject=(k == len(depths) - 1 and k > 0)))
    lamp_records = []
    for i, (x, y, zz, r, rad) in enumerate(lights):
        shapes.append(sphere_shape(f"lamp{i}", (x, y, zz), r, diffuse((0, 0, 0)), emission=rad))
        lamp_records.append(light_record(f"lamp{i}", (x, y, zz), r, rad, "white"))
    return {
        "family": "planes", "seed": seed, "rig": rig.to_dict(), "shapes": shapes,
        "environment": [0.0, 0.0, 0.0] if (emissive or lights) else [1.0, 1.0, 1.0], "sun": None,
        "lights": lamp_records, "plane_depths_m": depths,
        "fog": {"density_per_m": 0.08, "albedo": 0.8, "height_falloff_per_m": 0.0, "fog_base_height_m": 0.0,
                "box": [[-60.0, -2.0, -30.0], [60.0, 60.0, 30.0]]},
        "references": DEFAULT_REFERENCES,
    }
