"""``--recipe``: the effect commands replay an edit exported by the editor (:mod:`reference.recipe`)."""

from __future__ import annotations

from ..errors import StereofxError
from ..recipe import fog_camera, load_depth, read_recipe, render_bokeh_recipe, render_fog, render_star_recipe

__all__ = ["run_fog", "run_bokeh", "run_star"]


def _replay_pair(args):
    from ..output import check_output_path

    check_output_path(args.output)
    recipe, base = read_recipe(args.recipe)
    pair = load_depth(recipe, args.left, args.right, base=base)
    pair.uncalibrated = recipe["depth"]["uncalibrated"]
    h, w = pair.left.shape[:2]
    if recipe["size"] is not None and recipe["size"] != [w, h]:
        raise StereofxError(f"recipe is for a {recipe['size'][0]}×{recipe['size'][1]} image but LEFT is {w}×{h}")
    return recipe, base, pair


def run_bokeh(args) -> int:
    """``stereofx bokeh LEFT RIGHT --recipe edit.json -o OUT``: replay the recipe's bokeh section
    (its scribbles are matted as in the editor's export)."""
    from ..output import write_result

    recipe, _, pair = _replay_pair(args)
    out, _ = render_bokeh_recipe(pair.left, pair.result.depth, recipe, camera=pair.result.camera,
                                 disparity=pair.result.disparity)
    write_result(args.output, out, tone=getattr(args, "tone", "clip"))
    return 0


def run_star(args) -> int:
    """``stereofx star LEFT RIGHT --recipe edit.json -o OUT``: replay the recipe's star section."""
    from ..output import write_result

    recipe, _, pair = _replay_pair(args)
    out, _ = render_star_recipe(pair.left, pair.result.disparity, recipe)
    write_result(args.output, out)
    return 0


def run_fog(args) -> int:
    """``stereofx fog LEFT RIGHT --recipe edit.json -o OUT``: replay an exported edit (the recipe's
    depth settings replace the command line's)."""
    from ..output import write_result

    recipe, base, pair = _replay_pair(args)
    out = render_fog(pair.left, pair.result.depth, recipe, camera=fog_camera(pair), base=base)
    write_result(args.output, out, tone=getattr(args, "tone", "clip"))
    return 0
