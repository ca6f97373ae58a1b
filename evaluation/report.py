"""One self-contained HTML page from a benchmark run: tables, plots and image grids.

Everything (plots from matplotlib, image thumbnails) is embedded as base64 PNG, so the
page is one file that opens anywhere without a network. Sections:

0. a warning counting the scene/effect pairs the effect left unchanged (excluded from every
   ranking below), then **the answer** (:func:`evaluation.answer.answer_table`): per effect ×
   scene family the recommended strategies (tier 1), the margins over the thesis' choice and
   the runner-up with CIs, and the smallest difference the references' noise floor resolves;
1. what was run (data sets, scenes, methods, machine) and how to read the page;
2. rankings per effect and for disparity, with bootstrap CIs and significance tiers
   (:func:`evaluation.stats.ranking`), bars sorted by the mean they show;
3. the effect error split (depth / model / total) per refinement, with the references'
   noise floor beside every PSNR;
4. disparity metrics per refinement over all / non-occluded / discontinuity regions;
5. image grids like the thesis' Figs. 4.13–4.15, 5.13–5.15 and 6.11: for a scene and a
   matcher, the raw disparity, every refinement, its signed disparity error, the effect
   each produces and its error against the effect from ground truth (as the Middlebury
   SDK's error maps), next to the ground truth and the physical reference;
6. timings, and every skipped or failed combination with its note.
"""

from __future__ import annotations

import base64
import html
import io as _io
import json
import time
from pathlib import Path

import numpy as np

from reference.errors import StereofxError

__all__ = ["write_report", "machine_text", "disparity_png", "image_png", "signed_error_png", "effect_error_png"]


# ----------------------------------------------------------------------------- helpers
def machine_text() -> str:
    """The machine in one line, without the load (callers add it): :func:`evaluation.machine.machine_text`."""
    from .machine import machine_text as describe

    return describe(load=False)


def _b64(png: bytes) -> str:
    return "data:image/png;base64," + base64.b64encode(png).decode()


def _encode(rgb8: np.ndarray) -> bytes:
    import cv2

    ok, buf = cv2.imencode(".png", np.ascontiguousarray(rgb8[..., ::-1]))
    if not ok:
        raise StereofxError("could not encode a PNG for the report")
    return buf.tobytes()


def _thumb(rgb8: np.ndarray, width: int) -> np.ndarray:
    import cv2

    h, w = rgb8.shape[:2]
    if w <= width:
        return rgb8
    return cv2.resize(rgb8, (width, max(1, round(h * width / w))), interpolation=cv2.INTER_AREA)


def disparity_png(disparity, *, vmin: float, vmax: float, width: int = 240) -> bytes:
    """A disparity map as a colour PNG (viridis; invalid = black)."""
    from matplotlib import colormaps

    d = np.asarray(disparity, dtype=np.float32)
    t = np.clip((d - vmin) / max(vmax - vmin, 1e-6), 0, 1)
    rgb = colormaps["viridis"](np.nan_to_num(t))[..., :3]
    rgb[~np.isfinite(d)] = 0
    return _encode(_thumb((rgb * 255 + 0.5).astype(np.uint8), width))


def image_png(image, *, width: int = 240) -> bytes:
    """A linear image as a displayable sRGB PNG thumbnail."""
    from reference.color import linear_to_srgb

    rgb = np.clip(linear_to_srgb(np.clip(np.asarray(image, np.float32), 0, 1)), 0, 1)
    return _encode(_thumb((rgb * 255 + 0.5).astype(np.uint8), width))


#: the signed disparity error map's colour scale (px): ±4 px, Middlebury's coarsest bad-pixel threshold
ERROR_LIMIT_PX = 4.0
#: the effect error map's colour scale: 0 to a quarter of the display range (64 of 255 levels)
EFFECT_ERROR_LIMIT = 64.0


def signed_error_png(error, *, limit: float = ERROR_LIMIT_PX, width: int = 240) -> bytes:
    """Signed disparity error (estimate − ground truth, px) as a diverging-colour PNG, as the
    Middlebury SDK shows it: blue = too far, red = too near, white = right, black = invalid
    estimate or unknown ground truth; clipped at ``±limit``."""
    from matplotlib import colormaps

    e = np.asarray(error, dtype=np.float32)
    t = np.clip(np.nan_to_num(e) / float(limit), -1, 1) * 0.5 + 0.5
    rgb = colormaps["RdBu_r"](t)[..., :3]
    rgb[~np.isfinite(e)] = 0
    return _encode(_thumb((rgb * 255 + 0.5).astype(np.uint8), width))


def effect_error_png(a_rgb8, b_rgb8, *, limit: float = EFFECT_ERROR_LIMIT, width: int = 240) -> bytes:
    """Absolute difference of two displayed (8-bit) images, max over channels, as a heat map
    (black = identical, bright = ``limit`` levels or more)."""
    from matplotlib import colormaps

    d = np.abs(a_rgb8.astype(np.float32) - b_rgb8.astype(np.float32)).max(axis=2)
    rgb = colormaps["magma"](np.clip(d / float(limit), 0, 1))[..., :3]
    return _encode(_thumb((rgb * 255 + 0.5).astype(np.uint8), width))


def _rgb8_file(path: Path):
    import cv2

    if not path.exists():
        return None
    a = cv2.imread(str(path), cv2.IMREAD_COLOR)
    return None if a is None else a[..., ::-1]


def _png_file(path: Path, width: int) -> bytes | None:
    import cv2

    if not path.exists():
        return None
    a = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if a is None:
        return None
    return _encode(_thumb(a[..., ::-1], width))


def _fig_png(fig) -> bytes:
    buf = _io.BytesIO()
    fig.savefig(buf, format="png", dpi=100, bbox_inches="tight")
    import matplotlib.pyplot as plt

    plt.close(fig)
    return buf.getvalue()


def _table(df, *, floatfmt="{:.4g}", max_rows: int = 400) -> str:
    if df is None or len(df) == 0:
        return "<p class=muted>(nothing to show)</p>"
    cols = list(df.columns)
    out = ["<table><thead><tr>" + "".join(f"<th>{html.escape(str(c))}</th>" for c in cols) + "</tr></thead><tbody>"]
    for _, r in df.head(max_rows).iterrows():
        cells = []
        for c in cols:
            v = r[c]
            if isinstance(v, (float, np.floating)):
                s = "–" if not np.isfinite(v) else floatfmt.format(v)
                cells.append(f"<td class=num>{s}</td>")
            else:
                cells.append(f"<td>{html.escape(str(v))}</td>")
        out.append("<tr>" + "".join(cells) + "</tr>")
    out.append("</tbody></table>")
    if len(df) > max_rows:
        out.append(f"<p class=muted>… {len(df) - max_rows} more rows in results.csv</p>")
    return "".join(out)


_CSS = """
body{font:14px/1.45 system-ui,-apple-system,Segoe UI,Helvetica,Arial,sans-serif;margin:24px auto;max-width:1240px;
color:#222;padding:0 16px}
h1{font-size:26px;margin-bottom:4px} h2{margin-top:36px;border-bottom:2px solid #ddd;padding-bottom:4px}
h3{margin-top:22px} table{border-collapse:collapse;margin:8px 0 16px;font-size:13px}
th,td{border:1px solid #ddd;padding:3px 7px;text-align:left;vertical-align:top} th{background:#f3f3f3}
td.num{text-align:right;font-variant-numeric:tabular-nums} .muted{color:#777} .box{background:#f7f9fc;
border:1px solid #dde4ee;padding:10px 14px;border-radius:6px} .grid td,.grid th{text-align:center;font-size:11px;padding:2px}
.grid img{display:block;margin:auto} tr.tier1 td{background:#eef8ee} code{background:#f3f3f3;padding:0 3px}
.win{font-weight:600} .warn{background:#fff4e5;border:1px solid #f0b35a;padding:8px 14px;border-radius:6px;
margin:12px 0} .floor{color:#b35c00} table.answer td{font-size:13px}
"""


# ----------------------------------------------------------------------------- plots
def _plot_ranking(title, rank_df, metric, method="refiner") -> bytes:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from .stats import higher_is_better

    # bars sorted by their length (the mean they show), best at the top; the table keeps the rank order
    r = rank_df.sort_values("mean", ascending=higher_is_better(metric), kind="stable")
    fig, ax = plt.subplots(figsize=(6.2, 0.32 * len(r) + 1.0))
    y = np.arange(len(r))
    lo = (r["mean"] - r["ci_low"]).clip(lower=0)
    hi = (r["ci_high"] - r["mean"]).clip(lower=0)
    colors = ["#3a7d44" if t == 1 else "#7a8da6" for t in r["tier"]]
    ax.barh(y, r["mean"], xerr=[lo, hi], color=colors, capsize=3)
    ax.set_yticks(y, r[method])
    ax.set_xlabel(f"mean {metric} (95% bootstrap CI), sorted by it; green = top tier")
    ax.set_title(title, fontsize=11)
    ax.grid(axis="x", alpha=0.3)
    return _fig_png(fig)


def _plot_split(effect, split_df) -> bytes:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7.5, 3.2))
    parts = [p for p in ("depth", "model", "total") if p in split_df.columns]
    x = np.arange(len(split_df))
    w = 0.8 / max(len(parts), 1)
    for i, p in enumerate(parts):
        ax.bar(x + i * w - 0.4 + w / 2, split_df[p], w, label=f"{p} error")
    if "noise_floor_db" in split_df and np.isfinite(split_df["noise_floor_db"]).any():
        ax.axhline(float(np.nanmean(split_df["noise_floor_db"])), color="k", ls="--", lw=1,
                   label="reference noise floor")
    vals = split_df[parts].to_numpy(dtype=float)
    if np.isfinite(vals).any():
        ax.set_ylim(max(0.0, float(np.nanmin(vals)) - 3.0), float(np.nanmax(vals)) + 2.0)
    ax.set_xticks(x, split_df.index, rotation=35, ha="right")
    ax.set_ylabel("PSNR (dB), higher = closer")
    ax.set_title(f"{effect}: error split per refinement (mean over scenes and matchers)", fontsize=11)
    ax.legend(fontsize=8, ncol=4)
    ax.grid(axis="y", alpha=0.3)
    return _fig_png(fig)


# ----------------------------------------------------------------------------- sections
def _fmt_margin(v, lo, hi, unit, below):
    if not np.isfinite(v):
        return "–"
    txt = f"{v:+.2f} {unit} [{lo:+.2f}, {hi:+.2f}]" if unit == "dB" else f"{v:+.4f} [{lo:+.4f}, {hi:+.4f}]"
    return txt + (" <span class=floor title='below the noise floor'>(below floor)</span>" if below else "")


def _answer_html(table) -> str:
    """The answer table (evaluation.answer), first on the page."""
    from .answer import answer_table

    a = answer_table(table)
    out = ["<h2 id=answer>Answer: which refinement for which effect</h2>"]
    if not len(a):
        out.append("<p class=muted>(no effect changed any scene: nothing to recommend)</p>")
        return "".join(out)
    out.append("<table class=answer><thead><tr><th>effect</th><th>scene family</th><th>scenes</th>"
               "<th>recommended (tier 1)</th><th>margin of the leader over the thesis' choice</th>"
               "<th>margin over the runner-up</th><th>noise floor / resolvable</th></tr></thead><tbody>")
    for _, r in a.iterrows():
        below = set(str(r["below_floor"]).split(", ")) if r["below_floor"] else set()
        rec = ("<b>no measurable difference</b> (tier 1 holds all)" if r["verdict"] == "no measurable difference"
               else "<b>" + html.escape(r["recommended"]) + "</b>")
        if r["thesis_choice"]:
            tt = r["thesis_tier"]
            thesis = (f"<code>{html.escape(r['thesis_choice'])}</code> (tier {int(tt)}): "
                      if np.isfinite(tt) else f"<code>{html.escape(r['thesis_choice'])}</code> not run")
        else:
            thesis = "–"
        if r["leader"] == r["thesis_choice"]:
            vs_t = thesis + "the leader itself"
        elif not np.isfinite(r["thesis_tier"]):
            vs_t = thesis
        else:
            vs_t = thesis + _fmt_margin(r["vs_thesis"], r["vs_thesis_ci_low"], r["vs_thesis_ci_high"], r["unit"],
                                        "thesis" in below)
            if np.isfinite(r["vs_thesis_flip"]):
                vs_t += f"; FLIP {r['vs_thesis_flip']:+.4f}"
        vs_r = (f"<code>{html.escape(r['runner_up'])}</code>: "
                + _fmt_margin(r["vs_runner_up"], r["vs_runner_up_ci_low"], r["vs_runner_up_ci_high"], r["unit"],
                              "runner-up" in below)) if r["runner_up"] else "–"
        if r["runner_up"] and np.isfinite(r["vs_runner_up_flip"]):
            vs_r += f"; FLIP {r['vs_runner_up_flip']:+.4f}"
        floor = (f"{r['noise_floor_db']:.1f} dB / ≥ {r['resolvable_db']:.2f} dB" if np.isfinite(r["resolvable_db"])
                 else "no noise floor recorded (real scene or deterministic reference)")
        out.append(f"<tr><td>{html.escape(r['effect'])}</td><td>{html.escape(r['family'])}</td>"
                   f"<td class=num>{int(r['scenes'])}</td><td>{rec}<br><span class=muted>leader "
                   f"<code>{html.escape(r['leader'])}</code>, {r['leader_mean']:.1f} dB</span></td><td>{vs_t}</td>"
                   f"<td>{vs_r}</td><td>{floor}</td></tr>")
    out.append("</tbody></table>")
    out.append("<p class=muted>Computed from this run's results table (<code>evaluation.answer.answer_table</code>): "
               "strategies ranked on the effect's <i>depth</i> part (effect from the refined depth vs from ground "
               "truth, PSNR), tier 1 = not significantly worse than the leader (Wilcoxon, Holm, p&lt;0.05). Margins: "
               "mean paired difference of the leader over the strategy named, positive = the leader is better, "
               "[95% bootstrap CI over blocks], in dB and in FLIP units. <i>Resolvable</i>: the smallest PSNR "
               "difference the references' noise floor can resolve at the leader's level; margins below it are "
               "marked (below floor). Only scene/effect pairs the effect changed are ranked.</p>")
    return "".join(out)


def _excluded_html(excluded, table=None) -> str:
    """The warning about scene/effect pairs the effect left unchanged (shown at the top)."""
    if not len(excluded):
        if table is None:
            return ""
        ch = table[(table["kind"] == "effect") & (table["metric"] == "changed_fraction")]
        n = len(ch[["dataset", "scene", "effect", "reference"]].drop_duplicates())
        return (f"<p class=muted>Every scored scene/effect pair ({n}) is changed by its effect: none is excluded "
                "from the rankings.</p>") if n else ""
    by = excluded.groupby("effect").agg(n=("scene", "size"), scenes=("scene", lambda s: ", ".join(sorted(set(s)))))
    items = "".join(f"<li><b>{html.escape(e)}</b>: {int(r['n'])} pair(s) — {html.escape(r['scenes'])}</li>"
                    for e, r in by.iterrows())
    return (f"<div class=warn><b>Warning: {len(excluded)} scene/effect pair(s) excluded from every ranking</b> — "
            f"the effect, rendered from ground-truth depth, changed no displayed pixel of the input, so every "
            f"strategy would tie there:<ul>{items}</ul></div>")


def _split_table(df, effect):
    from .stats import PSNR_CAP

    sub = df[(df["kind"] == "effect") & (df["effect"] == effect) & (df["status"] == "ok")]
    if sub.empty:
        return None, None
    tables = {}
    for metric in ("psnr", "flip"):
        s = sub[sub["metric"] == metric].copy()
        if s.empty:
            continue
        if metric == "psnr":
            s["value"] = s["value"].clip(upper=PSNR_CAP)
        t = s.pivot_table(index="refiner", columns="part", values="value", aggfunc="mean")
        if metric == "psnr":
            t["noise_floor_db"] = s.groupby("refiner")["noise_floor_db"].mean()
        tables[metric] = t
    return tables.get("psnr"), tables.get("flip")


def _disparity_table(df):
    sub = df[(df["kind"] == "disparity") & (df["status"] == "ok")]
    keep = {("nonocc", "total_bad-2"), ("nonocc", "bad-2"), ("nonocc", "invalid"), ("all", "avgerr"),
            ("all", "rms"), ("all", "A90"), ("all", "D1"), ("disc", "total_bad-2"), ("disc", "edge_bleed"),
            ("disc", "soft_edge")}
    sub = sub[[(r, m) in keep for r, m in zip(sub["region"], sub["metric"])]]
    if sub.empty:
        return None
    t = sub.pivot_table(index="refiner", columns=["region", "metric"], values="value", aggfunc="mean")
    t.columns = [f"{m} ({r})" for r, m in t.columns]
    return t.reset_index()


def _grid_html(run, out: Path, df, *, width: int) -> str:
    """Image grids: one per (scene, effect reference) chosen to cover every effect."""
    from reference.io import read_disparity

    cache = out / "cache"
    scenes = run.get("scenes", [])
    refiners = [r for r in run.get("refiners", []) if r]
    matchers = run.get("matchers", [])
    if not scenes or not matchers:
        return "<p class=muted>(no scenes)</p>"
    ok = df[(df["kind"] == "effect") & (df["status"] == "ok")]
    matcher = matchers[0]
    parts = []
    # choose for each effect up to two scenes (prefer ones with physical references), plus one per data set
    chosen = []
    effects = run.get("effects", [])
    for e in effects:
        cand = ok[ok["effect"] == e][["dataset", "scene", "reference"]].drop_duplicates()
        with_ref = cand[cand["reference"] != "default"]
        pick = (with_ref if len(with_ref) else cand).head(1)
        for _, r in pick.iterrows():
            chosen.append((r["dataset"], r["scene"], e, r["reference"]))
        real = cand[cand["reference"] == "default"].head(1)
        for _, r in real.iterrows():
            if (r["dataset"], r["scene"], e, r["reference"]) not in chosen:
                chosen.append((r["dataset"], r["scene"], e, r["reference"]))
    if not chosen:  # no effect ran: still show the disparity grid for the first scene
        s = scenes[0]
        chosen = [(s["dataset"], s["name"], "", "")]
    from .benchmark import SceneRef, load_scene

    fields = set(SceneRef.__dataclass_fields__)
    for dataset, scene_name, effect, refid in chosen:
        sref = next((s for s in scenes if s["dataset"] == dataset and s["name"] == scene_name), None)
        if sref is None:
            continue
        cdir = cache / sref["key"]
        try:  # the scene as the run saw it (its layout, resized by its scale)
            kw = {k: v for k, v in sref.items() if k in fields}
            kw["effects"] = tuple(kw.get("effects", ()))
            scene = load_scene(SceneRef(**kw))
        except (StereofxError, TypeError):
            continue
        gt = scene.disparity
        fin = gt[np.isfinite(gt)] if gt is not None else np.array([0.0, 1.0])
        vmin, vmax = (float(np.percentile(fin, 1)), float(np.percentile(fin, 99))) if fin.size else (0, 1)
        stem = f"effect__{effect}_{refid}"
        title = f"{html.escape(dataset)} / {html.escape(scene_name)} — matcher <code>{html.escape(matcher)}</code>"
        if effect:
            title += f" — effect <code>{html.escape(effect)}</code> ({html.escape(refid)})"
        # columns: ground truth, then the raw disparity and every refinement (as the thesis' figures);
        # rows: disparity, the effect produced from it, scores
        cols = []  # (header, disparity png, effect png, score html)
        ref_png = None
        if effect and refid != "default":
            for r in (scene.meta or {}).get("references", []):
                if r.get("effect") == effect and str(r.get("id")) == refid and r.get("file"):
                    ref_png = _png_file((scene.path / r["file"]).with_suffix(".png"), width)
        cols.append(("ground truth",
                     disparity_png(gt, vmin=vmin, vmax=vmax, width=width) if gt is not None else None,
                     _png_file(cdir / f"{stem}__gt.png", width) if effect else None,
                     "effect from GT depth" + (" (below: physical reference)" if ref_png else ""), None, None))
        e_gt8 = _rgb8_file(cdir / f"{stem}__gt.png") if effect else None
        for refiner in refiners:
            pfm = cdir / f"disp__{matcher}__{refiner}.pfm"
            if not pfm.exists():
                continue
            d = read_disparity(pfm)
            sel = df[(df["scene"] == scene_name) & (df["dataset"] == dataset) & (df["matcher"] == matcher)
                     & (df["refiner"] == refiner) & (df["status"] == "ok")]
            score = sel[(sel["kind"] == "disparity") & (sel["region"] == "nonocc") & (sel["metric"] == "total_bad-2")]
            txt = f"bad-2 {100 * score['value'].iloc[0]:.1f}%" if len(score) else ""
            if effect:
                es = sel[(sel["kind"] == "effect") & (sel["effect"] == effect) & (sel["reference"] == refid)
                         & (sel["metric"] == "psnr")]
                for part in ("depth", "total"):
                    v = es[es["part"] == part]["value"]
                    if len(v):
                        txt += f"<br>{part} {min(float(v.iloc[0]), 100):.1f} dB"
            derr = signed_error_png(d - gt, width=width) if gt is not None and gt.shape == d.shape else None
            e8 = _rgb8_file(cdir / f"{stem}__{matcher}__{refiner}.png") if effect else None
            eerr = effect_error_png(e8, e_gt8, width=width) if e8 is not None and e_gt8 is not None \
                and e8.shape == e_gt8.shape else None
            cols.append((f"{refiner} (raw)" if refiner == "none" else refiner,
                         disparity_png(d, vmin=vmin, vmax=vmax, width=width),
                         _png_file(cdir / f"{stem}__{matcher}__{refiner}.png", width) if effect else None, txt,
                         derr, eerr))

        def img(png):
            return f"<img src='{_b64(png)}'>" if png else "<span class=muted>–</span>"

        rows = ["<table class=grid><tr><th></th>" + "".join(f"<th>{html.escape(c[0])}</th>" for c in cols) + "</tr>",
                "<tr><th>disparity</th>" + "".join(f"<td>{img(c[1])}</td>" for c in cols) + "</tr>"]
        rows.append(f"<tr><th>disparity error<br><span class=muted>signed, ±{ERROR_LIMIT_PX:g} px</span></th>"
                    + "".join(f"<td>{img(c[4])}</td>" for c in cols) + "</tr>")
        if effect:
            rows.append(f"<tr><th>{html.escape(effect)}</th>" + "".join(f"<td>{img(c[2])}</td>" for c in cols)
                        + "</tr>")
            rows.append(f"<tr><th>{html.escape(effect)} error<br><span class=muted>vs effect from GT, 0–"
                        f"{EFFECT_ERROR_LIMIT:g} levels</span></th>"
                        + "".join(f"<td>{img(c[5])}</td>" for c in cols) + "</tr>")
        rows.append("<tr><th>scores</th>" + "".join(f"<td>{c[3]}</td>" for c in cols) + "</tr>")
        if ref_png:
            rows.append(f"<tr><th>reference</th><td>{img(ref_png)}</td><td colspan={len(cols) - 1} "
                        "class=muted style='text-align:left'>physically rendered reference (Mitsuba 3) with the "
                        "same parameters; <i>total</i> PSNR compares each effect to it, <i>depth</i> PSNR to the "
                        "effect from ground-truth depth</td></tr>")
        rows.append("</table>")
        parts.append(f"<h3>{title}</h3>" + "".join(rows))
    return "".join(parts)


def write_report(out, *, table=None, title: str = "stereofx benchmark", thumb_width: int = 128,
                 perf_markdown: str | None = None) -> Path:
    """Write ``OUT/report.html`` for the run in ``out`` (its ``results.parquet`` and ``run.json``).

    Returns the report's path.
    """
    import pandas as pd

    from . import stats
    from .benchmark import read_table

    out = Path(out)
    df = read_table(out) if table is None else table
    run = json.loads((out / "run.json").read_text()) if (out / "run.json").exists() else {}
    h = [f"<!doctype html><html><head><meta charset=utf-8><title>{html.escape(title)}</title>"
         f"<style>{_CSS}</style></head><body>"]
    h.append(f"<h1>{html.escape(title)}</h1>")
    scenes = run.get("scenes", [])
    datasets = sorted({s["dataset"] for s in scenes})
    h.append(f"<p class=muted>{len(scenes)} scenes in {len(datasets)} data sets ({html.escape(', '.join(datasets))}); "
             f"matchers: {html.escape(', '.join(run.get('matchers', [])))}; refinements: "
             f"{html.escape(', '.join(run.get('refiners', [])))}; effects: {html.escape(', '.join(run.get('effects', [])))}."
             f"<br>Machine: {html.escape(machine_text())}. Finished {html.escape(run.get('finished', '?'))}; report "
             f"written {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}. Full table: <code>results.csv</code> / "
             f"<code>results.parquet</code> beside this page.</p>")
    from .answer import changed_only

    full = df
    df, excluded = changed_only(full)
    h.append(_excluded_html(excluded, full))
    h.append(_answer_html(full))
    h.append("""<div class=box><b>How to read this page.</b> Each refinement strategy turns a matcher's raw disparity
(holes = invalid) into a dense one; each effect is then rendered from it. <b>Rankings</b> order strategies by their
mean rank within blocks (a block = one scene × matcher × effect reference); the bar is the mean with a 95%
bootstrap confidence interval; a strategy's <i>tier</i> changes
only when the tier's leader beats it significantly (Wilcoxon signed-rank, paired by scene and matcher,
Holm-corrected, p&lt;0.05) — strategies in one tier are not distinguishable on this data. <b>Error split</b>:
<i>depth</i> = effect(refined depth) vs effect(ground-truth depth), what depth errors cost; <i>model</i> =
effect(ground-truth depth) vs the physically rendered reference, what the effect model costs; <i>total</i> =
effect(refined depth) vs the reference. PSNR in dB (higher = closer, capped at 100 for identical images) with the
reference's <i>noise floor</i> (PSNR between two renders with different seeds): numbers near the floor are as good
as the reference can tell. FLIP is 0 for indistinguishable images. Real scenes without a physical reference get only
the depth part. <b>Image grids</b> show, for one matcher, the raw disparity, every refinement and the effect it
produces, next to the ground truth, with two error maps per strategy: the signed disparity error (red = too near,
blue = too far, black = invalid) and the effect's error against the effect from ground-truth depth.</div>""")

    ranks = stats.primary_rankings(df)
    h.append("<h2>Rankings</h2>")
    if not ranks:
        h.append("<p class=muted>(no successful scores to rank)</p>")
    for name, r in ranks.items():
        metric = name.split("—")[1].strip().split(" ")[0].strip(",")
        h.append(f"<h3>{html.escape(name)}</h3>")
        h.append(f"<img src='{_b64(_plot_ranking(name, r, metric))}'>")
        h.append(_table(r))

    from .findings import claims

    h.append("<h2>The thesis' claims, tested</h2><ul>")
    for c in claims(df):
        c = html.escape(c).replace("**", "")
        h.append(f"<li>{c}</li>")
    h.append("</ul><p class=muted>C1: §4.3, Figs. 4.14–4.15; C2: §5.3, Figs. 5.13–5.14; C3: §6.3. Single planned "
             "comparisons, unadjusted p; 'not shown' = not significant at 0.05 on this data.</p>")

    h.append("<h2>Effect error split</h2>")
    effects = [e for e in run.get("effects", []) if ((df["kind"] == "effect") & (df["effect"] == e)
                                                       & (df["status"] == "ok")).any()]
    if not effects:
        h.append("<p class=muted>(no effect was scored; see the notes at the end)</p>")
    for e in effects:
        psnr_t, flip_t = _split_table(df, e)
        h.append(f"<h3>{html.escape(e)}</h3>")
        if psnr_t is not None:
            h.append(f"<img src='{_b64(_plot_split(e, psnr_t))}'>")
            h.append("<p>PSNR (dB), mean over scenes and matchers:</p>" + _table(psnr_t.reset_index()))
        if flip_t is not None:
            h.append("<p>FLIP, mean:</p>" + _table(flip_t.reset_index()))

    h.append("<h2>Disparity metrics</h2><p>Fractions are 0–1 (Middlebury prints percent). "
             "<code>total_bad-2</code> counts invalid pixels as bad; <code>avgerr</code>, <code>rms</code>, "
             "<code>A90</code> are over valid pixels; <code>D1</code> is KITTI's outlier rate after background "
             "filling; <code>edge_bleed</code> and <code>soft_edge</code> score the 9-px band around ground-truth "
             "discontinuities.</p>")
    h.append(_table(_disparity_table(df)))
    rm = stats.ranking(df, kind="disparity", metric="total_bad-2", region="nonocc", method="matcher")
    if len(rm):
        h.append("<h3>Matchers (total_bad-2, non-occluded, over all refinements)</h3>" + _table(rm))

    h.append("<h2>Image grids</h2>")
    h.append(_grid_html(run, out, df, width=thumb_width))

    h.append("<h2>Timings</h2>")
    t = df[(df["kind"] == "time") & (df["status"] == "ok")]
    if len(t):
        tt = t[t["metric"] != "seconds_match"].groupby(["metric", "refiner"])["value"].agg(["count", "mean", "max"])
        tm = t[t["metric"] == "seconds_match"].groupby("matcher")["value"].agg(["count", "mean", "max"])
        h.append("<p>Seconds per call on this machine (matching per matcher; refinement and effects per "
                 "refinement):</p>" + _table(tm.reset_index()) + _table(tt.reset_index()))
    if perf_markdown:
        h.append("<h3>Speed against peers</h3><pre>" + html.escape(perf_markdown) + "</pre>")

    h.append("<h2>Skipped and failed combinations</h2>")
    bad = df[df["status"] != "ok"]
    notes = df[df["kind"] == "note"]
    if len(bad):
        g = bad.groupby(["status", "kind", "effect", "note"]).agg(count=("scene", "size"),
                                                                   scenes=("scene", lambda s: ", ".join(sorted(set(s))[:6])),
                                                                   methods=("refiner", lambda s: ", ".join(sorted(set(s))[:8])))
        h.append(_table(g.reset_index()))
    else:
        h.append("<p>Every combination ran.</p>")
    if len(notes):
        g = notes.groupby(["effect", "note"]).agg(count=("scene", "size"),
                                                   scenes=("scene", lambda s: ", ".join(sorted(set(s))[:6])))
        h.append("<h3>Notes</h3>" + _table(g.reset_index()))
    h.append("</body></html>")
    path = out / "report.html"
    from reference.io import atomic_path

    with atomic_path(path) as tmp:
        tmp.write_text("".join(h), encoding="utf-8")
    _ = pd  # pandas is needed by the table helpers
    return path
