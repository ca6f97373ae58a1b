"""Default reference lists shared by the families (ids follow ``<effect>_<k>``)."""

from reference.params import BokehParams, default_of

#: the bokeh references' lens: the effect's default f-number (reference.params)
F_NUMBER = default_of(BokehParams, "f_number")

FOG_HOMOGENEOUS = {"id": "fog_0", "effect": "fog", "params": {}}
FOG_HEIGHT = {"id": "fog_1", "effect": "fog", "params": {"height_falloff_per_m": 0.08, "fog_base_height_m": 0.0}}
BOKEH_CIRCLE = {"id": "bokeh_0", "effect": "bokeh", "params": {"f_number": F_NUMBER, "aperture": "circle"}}
BOKEH_BLADES = {"id": "bokeh_1", "effect": "bokeh", "params": {"f_number": F_NUMBER, "aperture": "blades:6"}}
BOKEH_CATEYE = {"id": "bokeh_2", "effect": "bokeh",
                "params": {"f_number": F_NUMBER, "aperture": "circle",
                           "cat_eye": {"stop_distance_mm": 40.0, "secondary_scale": 1.25}}}
STAR_6 = {"id": "star_0", "effect": "star", "params": {"blades": 6, "f_number": 22.0, "rotation_deg": 0.0}}
STAR_5 = {"id": "star_1", "effect": "star", "params": {"blades": 5, "f_number": 22.0, "rotation_deg": 15.0}}
