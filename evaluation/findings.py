"""Findings from a benchmark table: which refinement wins for which effect, by how much,
and whether the thesis' claims hold — as Markdown, computed (not typed) from the table.

The thesis' claims checked (its own evidence is visual: Figs. 4.13–4.15, 5.13–5.14, 6.6):

* **C1 fog** (§4.3, Figs. 4.14–4.15): the segment-constrained median gives more natural fog
  than Gaussian filtering or a joint bilateral filter, because fog is sensitive to
  outliers and the median removes them.
* **C2 bokeh** (§5.3, Figs. 5.13–5.14): the matting-guided layered joint bilateral gives a
  better depth map than "simply running a joint bilateral filter", visibly improving bokeh.
* **C3 star** (§6.3): stars need little depth accuracy; a joint bilateral filter suffices
  (the heavier refinements buy nothing).
"""

from __future__ import annotations

import numpy as np

from . import stats

__all__ = ["findings_markdown", "claims", "compare"]


def compare(df, a: str, b: str, *, kind: str, metric: str, effect: str = "", part: str = "", region: str = ""):
    """Paired comparison of refiners ``a`` and ``b``: ``(n, mean a, mean b, mean(a−b), p Wilcoxon, p t)``
    over their shared blocks (unadjusted p-values: a single planned comparison)."""
    wide = stats.blocks(df, kind=kind, metric=metric, effect=effect, part=part, region=region)
    if wide.empty or a not in wide or b not in wide:
        return None
    pair = wide[[a, b]].dropna()
    if len(pair) < 2:
        return None
    pw, pt = stats._tests(pair[a].to_numpy(), pair[b].to_numpy())
    return {"n": len(pair), "a": float(pair[a].mean()), "b": float(pair[b].mean()),
            "diff": float((pair[a] - pair[b]).mean()), "p_w": pw, "p_t": pt}


def _fmt(v, digits=3):
    return "–" if v is None or not np.isfinite(v) else f"{v:.{digits}g}"


def _rank_md(r, method="refiner") -> list[str]:
    out = ["| rank | refinement | n | mean | 95% CI | mean rank | tier | beats (Holm p<0.05) |",
           "|---:|---|---:|---:|---|---:|---:|---|"]
    for _, x in r.iterrows():
        out.append(f"| {x['rank']} | {x[method]} | {x['n']} | {_fmt(x['mean'], 4)} | "
                   f"{_fmt(x['ci_low'], 4)}–{_fmt(x['ci_high'], 4)} | {x['mean_rank']:.2f} | {x['tier']} | "
                   f"{x['beats'] or '–'} |")
    return out


def _claim(df, a, b, *, kind, metric, effect="", part="", region="", better="lower"):
    c = compare(df, a, b, kind=kind, metric=metric, effect=effect, part=part, region=region)
    if c is None:
        return None, f"`{a}` vs `{b}` on {metric}: not enough shared scenes"
    wins = (c["diff"] < 0) if better == "lower" else (c["diff"] > 0)
    sig = c["p_w"] < 0.05
    verdict = ("**holds**" if wins and sig else "**not supported** (the reverse is significant)" if sig
               else "**not shown** (difference not significant)")
    where = f"{effect + ' ' if effect else ''}{part + ' ' if part else ''}{metric}{' (' + region + ')' if region else ''}"
    text = (f"`{a}` {_fmt(c['a'], 4)} vs `{b}` {_fmt(c['b'], 4)} on {where}: mean paired difference "
            f"{_fmt(c['diff'], 3)} over {c['n']} blocks, Wilcoxon p = {_fmt(c['p_w'], 2)}, paired t p = "
            f"{_fmt(c['p_t'], 2)} → {verdict}")
    return wins and sig, text


def findings_markdown(df, *, run: dict | None = None) -> str:
    """The computed part of ``benchmarks/results/findings.md``."""
    run = run or {}
    lines = []
    scenes = run.get("scenes", [])
    if scenes:
        by = {}
        for s in scenes:
            by.setdefault(s["dataset"], []).append(s["name"])
        lines.append("Data: " + "; ".join(f"{k}: {len(v)} scenes ({', '.join(v)})" for k, v in by.items()) + ".")
        lines.append(f"Matchers: {', '.join(run.get('matchers', []))}. Refinements: "
                     f"{', '.join(run.get('refiners', []))}. Effects: {', '.join(run.get('effects', []))}.")
        lines.append("")
    lines.append("## Which refinement wins for which effect")
    lines.append("")
    lines.append("Blocks = scene × matcher × effect reference; ordered by mean rank within blocks; tier 1 = not "
                 "significantly worse than the leader (Wilcoxon signed-rank, Holm over all pairs).")
    for effect in sorted(set(df.loc[(df["kind"] == "effect") & (df["status"] == "ok"), "effect"])):
        for part, metric in (("total", "flip"), ("total", "psnr"), ("depth", "flip"), ("depth", "psnr")):
            r = stats.ranking(df, kind="effect", metric=metric, effect=effect, part=part)
            if not len(r):
                continue
            lines += ["", f"### {effect}: {part} error, {metric.upper()} "
                      f"({'higher' if stats.higher_is_better(metric) else 'lower'} is better)", ""]
            lines += _rank_md(r)
            if part == "total" and metric == "psnr":
                floor = df[(df["kind"] == "effect") & (df["effect"] == effect) & (df["part"] == "total")
                           & (df["metric"] == "psnr")]["noise_floor_db"]
                model = df[(df["kind"] == "effect") & (df["effect"] == effect) & (df["part"] == "model")
                           & (df["metric"] == "psnr") & (df["status"] == "ok")]
                model = model.drop_duplicates(["dataset", "scene", "reference"])["value"].clip(upper=stats.PSNR_CAP)
                lines += ["", f"Model error alone (effect from ground-truth depth vs reference): mean PSNR "
                          f"{_fmt(model.mean(), 4)} dB; reference noise floor: mean {_fmt(floor.mean(), 4)} dB."]
    lines += ["", "## By scene family (means; PSNR capped at 100 dB)", ""]
    fam = df.assign(family=df["scene"].str.replace(r"-\d+$", "", regex=True))
    views = [("fog depth-part PSNR (dB)", dict(kind="effect", effect="fog", part="depth", metric="psnr")),
             ("fog PSNR against the noise-free analytic twin (dB)",
              dict(kind="effect", effect="fog", part="total-analytic", metric="psnr")),
             ("bokeh depth-part PSNR (dB)", dict(kind="effect", effect="bokeh", part="depth", metric="psnr")),
             ("disparity total_bad-2, non-occluded", dict(kind="disparity", region="nonocc", metric="total_bad-2"))]
    for title, q in views:
        sub = fam[(fam["status"] == "ok")]
        for k, v in q.items():
            sub = sub[sub[k] == v]
        if sub.empty:
            continue
        sub = sub.assign(value=sub["value"].clip(upper=stats.PSNR_CAP))
        t = sub.pivot_table(index="family", columns="refiner", values="value", aggfunc="mean")
        lines += [f"### {title}", "", "| family | " + " | ".join(t.columns) + " |",
                  "|---|" + "---:|" * len(t.columns)]
        for f, row in t.iterrows():
            best = row.max() if q["metric"] == "psnr" else row.min()
            cells = [(f"**{_fmt(v, 3)}**" if v == best else _fmt(v, 3)) for v in row]
            lines.append(f"| {f} | " + " | ".join(cells) + " |")
        lines.append("")
    lines += ["## Disparity", ""]
    for metric, region in (("total_bad-2", "nonocc"), ("edge_bleed", "disc"), ("soft_edge", "disc")):
        r = stats.ranking(df, kind="disparity", metric=metric, region=region)
        if len(r):
            lines += [f"### {metric} ({region}), lower is better", ""] + _rank_md(r) + [""]
    lines += ["## The thesis' claims", ""]
    lines += [f"- {c}" for c in claims(df)]
    return "\n".join(lines) + "\n"


def claims(df) -> list[str]:
    """One line per thesis claim C1–C3 with its paired test and verdict."""
    lines = []
    checks = [
        ("C1 fog: segment-median beats Gaussian", "segment-median", "gaussian",
         dict(kind="effect", metric="flip", effect="fog", part="total")),
        ("C1 fog: segment-median beats joint bilateral", "segment-median", "joint-bilateral",
         dict(kind="effect", metric="flip", effect="fog", part="total")),
        ("C1 fog (depth part)", "segment-median", "joint-bilateral",
         dict(kind="effect", metric="flip", effect="fog", part="depth")),
        ("C1 outliers: segment-median has fewer bad pixels than joint bilateral", "segment-median", "joint-bilateral",
         dict(kind="disparity", metric="total_bad-4", region="nonocc")),
        ("C2 bokeh: matting-layered beats joint bilateral", "matting-layered", "joint-bilateral",
         dict(kind="effect", metric="flip", effect="bokeh", part="total")),
        ("C2 bokeh (depth part)", "matting-layered", "joint-bilateral",
         dict(kind="effect", metric="flip", effect="bokeh", part="depth")),
        ("C2 depth map: matting-layered bleeds less at silhouettes", "matting-layered", "joint-bilateral",
         dict(kind="disparity", metric="edge_bleed", region="disc")),
        ("C2 depth map: matting-layered has fewer bad pixels", "matting-layered", "joint-bilateral",
         dict(kind="disparity", metric="total_bad-2", region="nonocc")),
    ]
    for title, a, b, kw in checks:
        _, text = _claim(df, a, b, **kw)
        lines.append(f"{title}: {text}")
    r = stats.ranking(df, kind="effect", metric="psnr", effect="star", part="depth")
    if len(r):
        spread = float(r["mean"].max() - r["mean"].min())
        lines.append(f"C3 star: spread of mean star depth-part PSNR across refinements {_fmt(spread, 3)} dB; "
                     f"tiers {sorted(set(r['tier']))}; joint-bilateral in tier "
                     f"{int(r.loc[r['refiner'] == 'joint-bilateral', 'tier'].iloc[0]) if (r['refiner'] == 'joint-bilateral').any() else '–'}.")
    return lines
