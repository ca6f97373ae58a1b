"""Night street: lamps of several colours at several depths that clip in the camera image.

A street between two façades with street lamps (sodium, white, cool), a traffic light,
car tail lights and coloured signs, spread from ~8 m to ~100 m; a dim night sky. Lamp
radiances are thousands of times the lit surfaces, so they clip (R = G = B = 1) at the
automatic exposure — the input of the star and highlight-bokeh effects. The nearest car
is the subject (focus, matte).
"""

from __future__ import annotations

import numpy as np

from ..rig import Rig
from ._defaults import BOKEH_BLADES, BOKEH_CIRCLE, FOG_HOMOGENEOUS, STAR_5, STAR_6
from ._procedural import box_mesh, diffuse, light_record, mesh_shape, noise_texture, quad_mesh, sphere_shape, \
    textured, tube_mesh

COLOURS = {
    "sodium": (1.0, 0.5, 0.15), "white": (1.0, 0.95, 0.85), "cool": (0.75, 0.85, 1.0), "red": (1.0, 0.12, 0.08),
    "green": (0.15, 1.0, 0.35), "amber": (1.0, 0.7, 0.1), "blue": (0.2, 0.35, 1.0), "magenta": (1.0, 0.2, 0.8),
}


#: the ``lens="tele"`` option: an 85 mm view at f/1.4 on a car 5–6 m away, to one side of the
#: frame — the night-bokeh
#: photograph, where street lamps behind the subject turn into discs of ~4 % of the image
#: width (at 35 mm and f/2 on a car 7–10 m away they stay below a pixel at 320 px)
TELE = {"focal_length_mm": 85.0, "f_number": 1.4, "car_distance_m": (5.0, 6.0)}


def build(*, seed: int, width: int, height: int, lens: str = "wide") -> dict:
    """``lens``: ``"wide"`` (35 mm, default) or ``"tele"`` (:data:`TELE`)."""
    if lens not in ("wide", "tele"):
        from reference.errors import StereofxError

        raise StereofxError(f"night_street lens must be 'wide' or 'tele', got {lens!r}")
    rng = np.random.default_rng(seed)
    tele = lens == "tele"
    rig = Rig(width=width, height=height, focal_length_mm=TELE["focal_length_mm"] if tele else 35.0,
              sensor_width_mm=36.0, baseline_m=0.12, position=(float(rng.uniform(-1.0, 1.0)), 0.0, 1.6))
    shapes, lights = [], []

    def lamp(name, centre, radius, colour, power):
        rad = [power * c for c in COLOURS[colour]]
        shapes.append(sphere_shape(name, centre, radius, diffuse((0, 0, 0)), emission=rad))
        lights.append(light_record(name, centre, radius, rad, colour))

    asphalt = noise_texture(rng, size=256, colors=[(0.02, 0.02, 0.022), (0.09, 0.09, 0.1)], cells=32, octaves=4)
    shapes.append(mesh_shape("road", quad_mesh([0, 95, 0], [7, 0, 0], [0, 100, 0], uv_scale=(14, 200)), textured(asphalt)))
    for side in (-1, 1):
        kerb = box_mesh([side * 7 if side < 0 else 5, -5, 0], [-5 if side < 0 else 7, 195, 0.15])
        shapes.append(mesh_shape(f"kerb{side}", kerb, diffuse((0.12, 0.12, 0.12))))
        facade = noise_texture(rng, size=256, colors=[tuple(rng.uniform(0.05, 0.4, 3)) for _ in range(3)], cells=20,
                               octaves=4, contrast=1.6)
        shapes.append(mesh_shape(f"facade{side}", quad_mesh([side * 7, 95, 8], [0, 100, 0], [0, 0, 8],
                                                             uv_scale=(50, 4)), textured(facade)))
    y = float(rng.uniform(8, 14))
    i = 0
    while y < 110:
        side = -1 if i % 2 == 0 else 1
        colour = ["sodium", "white", "cool"][int(rng.integers(3))]
        x = side * 5.6
        shapes.append(mesh_shape(f"pole{i}", tube_mesh(np.array([[x, y, 0], [x, y, 4.6]]), [0.07, 0.05], sides=8),
                                 diffuse((0.08, 0.08, 0.08))))
        lamp(f"lamp{i}", (x - side * 0.7, y, 4.7), float(rng.uniform(0.15, 0.25)), colour, float(rng.uniform(2500, 5000)))
        y += float(rng.uniform(10, 18))
        i += 1
    # a traffic light: one lit, two dark
    yt = float(rng.uniform(22, 40))
    shapes.append(mesh_shape("signal_pole", tube_mesh(np.array([[4.4, yt, 0], [4.4, yt, 3.2]]), [0.06, 0.06], sides=8),
                             diffuse((0.05, 0.05, 0.05))))
    lit = ["red", "amber", "green"][int(rng.integers(3))]
    for k, col in enumerate(["red", "amber", "green"]):
        c = (4.4, yt - 0.15, 3.0 - 0.25 * k)
        if col == lit:
            lamp(f"signal_{col}", c, 0.09, col, 6000.0)
        else:
            shapes.append(sphere_shape(f"signal_{col}", c, 0.09, diffuse([0.04 * v for v in COLOURS[col]])))
    # cars with tail lights; the nearest is the subject
    for k in range(2):
        near = TELE["car_distance_m"] if tele else (7, 10)
        yc = float(rng.uniform(*near)) if k == 0 else float(rng.uniform(18, 35))
        xc = float(rng.uniform(-2.5, 2.5))
        if tele and k == 0:  # to one side, so the lamps down the street stay in view
            xc = rig.position[0] + float(rng.choice([-1, 1]) * rng.uniform(0.7, 1.0))
        body = noise_texture(rng, size=32, colors=[tuple(rng.uniform(0.02, 0.5, 3)) for _ in range(2)], cells=4)
        shapes.append(mesh_shape(f"car{k}", box_mesh([xc - 0.9, yc, 0.25], [xc + 0.9, yc + 4.2, 1.4]),
                                 textured(body), subject=(k == 0)))
        if tele and k == 0:  # the subject is parked: its tail lights are off
            continue
        for s in (-1, 1):
            lamp(f"tail{k}_{'l' if s < 0 else 'r'}", (xc + s * 0.7, yc - 0.06, 0.95), 0.06, "red", 6000.0)
    for k in range(int(rng.integers(1, 3))):  # shop signs
        side = int(rng.choice([-1, 1]))
        lamp(f"sign{k}", (side * 6.7, float(rng.uniform(12, 45)), float(rng.uniform(2.5, 4.0))), 0.12,
             ["blue", "magenta", "green"][int(rng.integers(3))], 5000.0)
    fog = {"density_per_m": 0.03, "albedo": 0.9, "height_falloff_per_m": 0.0, "fog_base_height_m": 0.0,
           "box": [[-30.0, -5.0, -5.0], [30.0, 200.0, 40.0]]}
    bokeh = [BOKEH_CIRCLE, BOKEH_BLADES]
    if tele:
        bokeh = [{**b, "params": {**b["params"], "f_number": TELE["f_number"]}} for b in bokeh]
    return {"family": "night_street", "seed": seed, "rig": rig.to_dict(), "shapes": shapes,
            "environment": [0.004, 0.005, 0.012], "sun": None, "lights": lights, "fog": fog,
            "exposure": {"rule": "key", "key": 0.1},
            "references": [STAR_6, STAR_5] + bokeh + [FOG_HOMOGENEOUS]}
