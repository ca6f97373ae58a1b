"""A self-contained HTML report of a study analysis: tables and plots (matplotlib, embedded as PNG).

The file has no external references (plots are ``data:`` URLs, no scripts), so it can be
mailed or archived as it is.
"""

from __future__ import annotations

import base64
import html
import io
from pathlib import Path

import numpy as np
import pandas as pd

from study.analysis import Analysis, _fmt_p


def _png(fig) -> str:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110, bbox_inches="tight")
    import matplotlib.pyplot as plt

    plt.close(fig)
    return "data:image/png;base64," + base64.b64encode(buf.getvalue()).decode()


def _items_plot(a: Analysis) -> str:
    import matplotlib.pyplot as plt

    parts = list(dict.fromkeys(a.items["part"]))
    fig, axes = plt.subplots(1, len(parts), figsize=(4.2 * len(parts), 3.4), squeeze=False, sharey=True)
    for ax, part in zip(axes[0], parts):
        g = a.items[a.items["part"] == part]
        x = np.arange(len(g))
        share = g["share_a"].to_numpy()
        err = np.vstack([share - g["wilson_lo"].to_numpy(), g["wilson_hi"].to_numpy() - share])
        colours = ["#c0392b" if v == "cond_a WORSE" else ("#2a6ebb" if v == "cond_a better" else "#999999")
                   for v in g["verdict"]]
        ax.bar(x, share, color=colours)
        ax.errorbar(x, share, yerr=err, fmt="none", ecolor="black", capsize=2, lw=0.8)
        ax.axhline(0.5, color="black", lw=0.8, ls="--")
        pairs = g[["cond_a", "cond_b"]].drop_duplicates()
        if len(pairs) == 1:
            ax.set_xticks(x, [str(i) for i in g["item"]], fontsize=8)
            ax.set_title(f"{part}: share choosing {g['cond_a'].iloc[0]}")
        else:  # several conditions: one bar per (item, pair), the share of the first of the pair
            ax.set_xticks(x, [f"{i} {a}>{b}" for i, a, b in zip(g["item"], g["cond_a"], g["cond_b"])], fontsize=6,
                          rotation=90)
            ax.set_title(f"{part}: share choosing the first of each pair")
        ax.set_ylim(0, 1)
        ax.set_xlabel("item")
    axes[0][0].set_ylabel("share (Wilson 95 %)")
    return _png(fig)


def _rt_plot(responses: pd.DataFrame) -> str:
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5, 3))
    rt = responses["rt_ms"].to_numpy(dtype=float) / 1000.0
    ax.hist(np.clip(rt, 0, np.percentile(rt, 99)), bins=40, color="#2a6ebb")
    ax.set_xlabel("response time (s)")
    ax.set_ylabel("responses")
    return _png(fig)


def _scaling_plot(s: pd.DataFrame) -> str:
    import matplotlib.pyplot as plt

    parts = list(dict.fromkeys(s["part"]))
    fig, axes = plt.subplots(1, len(parts), figsize=(3.6 * len(parts), 2.8), squeeze=False)
    for ax, part in zip(axes[0], parts):
        g = s[s["part"] == part].sort_values("bt_log_strength")
        y = np.arange(len(g))
        ax.plot(g["bt_log_strength"], y, "o", color="#2a6ebb")
        if "bt_lo" in g:
            ax.hlines(y, g["bt_lo"], g["bt_hi"], color="#2a6ebb")
        ax.set_yticks(y, list(g["condition"]))
        ax.set_title(f"{part}: Bradley-Terry")
        ax.set_xlabel("log-strength (95 % bootstrap)")
    return _png(fig)


def _table(df: pd.DataFrame | None) -> str:
    if df is None or len(df) == 0:
        return "<p>(none)</p>"
    return df.to_html(index=False, escape=True, float_format=lambda v: f"{v:.4g}", border=0, classes="t")


def render_report(a: Analysis, *, title: str = "2AFC study report") -> str:
    """The report as one HTML string."""
    import matplotlib

    matplotlib.use("Agg", force=False)  # no display needed
    parts_rows = pd.DataFrame([{
        "part": t.part, "items": t.n_items, "mean delta": t.mean_delta, "sd (ddof=1)": t.sd_delta, "t": round(t.t, 2),
        "df": t.df, "p one-sided": _fmt_p(t.p_one_sided), "t critical": round(t.t_critical, 2),
        "H0 mu<=0": "rejected" if t.reject else "kept", "t (ddof=0)": round(t.t_population_sd, 2),
        "sign test p": _fmt_p(t.sign_p), "Wilcoxon p": _fmt_p(t.wilcoxon_p)} for t in a.parts])
    items = a.items.copy()
    for c in ("p_binom", "p_holm", "p_decisions"):
        items[c] = items[c].map(_fmt_p)
    worse = a.items[a.items["verdict"] == "cond_a WORSE"]
    sections = [
        f"<h1>{html.escape(title)}</h1>",
        f"<p>Method condition: <b>{html.escape(str(a.method))}</b>. Tests as in thesis §7.3 (SPEC.md §8): "
        "one-sample one-sided t-test on delta = x - y per part (H0: mu &le; 0, sample SD), plus exact binomial "
        "tests per item with Holm correction, sign and Wilcoxon tests, Wilson intervals.</p>",
        "<h2>Per part</h2>", _table(parts_rows),
        "<h2>Per item</h2>",
        f'<img alt="per-item shares" src="{_items_plot(a)}">',
    ]
    if len(worse):
        sections.append("<p class='warn'>Significantly worse for the method (Holm): " + html.escape(", ".join(
            f"{r.part} item {r.item} ({r.x}:{r.y})" for r in worse.itertuples())) + "</p>")
    sections += [_table(items), "<h2>Scaling</h2>"]
    if len(a.scaling):
        sections += [f'<img alt="scaling" src="{_scaling_plot(a.scaling)}">', _table(a.scaling)]
    if a.jod is not None and len(a.jod):
        sections += ["<h2>JOD scale</h2>",
                     "<p>Thurstone Case V by maximum likelihood in pwcmp's units (1 JOD = 75 % of observers prefer), "
                     "first condition of each part at 0, after pwcmp's observer screening (leave-one-out "
                     "log-likelihood more than 3 IQR below the first quartile by default); bootstrap 95 % interval over "
                     "observers.</p>", _table(a.jod)]
        if a.observers is not None and len(a.observers):
            sections += ["<h3>Outlier observers</h3>", _table(a.observers[a.observers["outlier"]])]
    if a.metrics is not None:
        from study.metrics import plot_metric_vs_votes

        fig = plot_metric_vs_votes(a.metrics)
        sections += ["<h2>Metrics against votes</h2>",
                     f"<p>For every pair shown: each metric's quality difference (first − second, against the item's "
                     f"reference) against the share of votes for the first and its JOD difference; Spearman rank "
                     f"correlations with bootstrap 95 % intervals (participants and pairs resampled). Best predictor: "
                     f"<b>{html.escape(a.metrics['best'])}</b>.</p>",
                     f'<img alt="metric vs votes" src="{_png(fig)}">', _table(a.metrics["metrics"]),
                     "<h3>Pairs</h3>", _table(a.metrics["pairs"])]
    if a.participation is not None:
        p = a.participation
        rows = pd.DataFrame([{"started": p["started"], "complete": p["complete"], "incomplete": p["incomplete"],
                              "returned": p["returned"], "excluded": p["excluded"],
                              "excluded by rule": ", ".join(f"{k}: {v}" for k, v in p["excluded_by_rule"].items())}])
        sections += ["<h2>Participation and viewing conditions</h2>", _table(rows)]
        if "viewing" in p:
            sections.append(f"<p>{html.escape(str(p['viewing']))}</p>")
    if a.participants is not None:
        sections += ["<h2>Participant as a sample</h2>", _table(a.participants)]
    if a.mixed is not None:
        sections += ["<h2>Mixed-effects logistic model</h2>",
                     "<p>statsmodels BinomialBayesMixedGLM (variational Bayes), random intercepts for "
                     "participants and items.</p>", _table(a.mixed)]
    if a.quality is not None:
        q = a.quality
        sections += ["<h2>Data quality</h2>",
                     f"<p>Left choices: {q['side']['left_share']:.3f} of {q['side']['responses']} "
                     f"(p = {_fmt_p(q['side']['p'])}).</p>", "<h3>Side-biased participants</h3>",
                     _table(q["side_biased"])]
        if "fast" in q:
            sections += ["<h3>Fast responders</h3>", _table(q["fast"]),
                         f'<img alt="response times" src="{_rt_plot(a.responses)}">']
        if "inconsistent" in q:
            sections += [f"<h3>Inconsistent participants (consistency {q['consistency']:.3f})</h3>",
                         _table(q["inconsistent"])]
        if "catch_failed" in q:
            sections += [f"<h3>Catch trials failed (pass rate {q['catch_pass_rate']:.3f})</h3>", _table(q["catch_failed"])]
    for n in a.notes:
        sections.append(f"<p class='note'>Note: {html.escape(n)}</p>")
    style = ("body{font-family:system-ui,sans-serif;max-width:70rem;margin:2rem auto;color:#222}"
             "table.t{border-collapse:collapse;font-size:0.85rem}table.t td,table.t th{padding:2px 8px;"
             "border-bottom:1px solid #ddd;text-align:right;white-space:nowrap}.warn{color:#c0392b;font-weight:bold}img{max-width:100%}")
    return (f"<!doctype html><html lang='en'><head><meta charset='utf-8'><title>{html.escape(title)}</title>"
            f"<style>{style}</style></head><body>" + "\n".join(sections) + "</body></html>\n")


def write_report(a: Analysis, path: str | Path, *, title: str = "2AFC study report") -> Path:
    """Write :func:`render_report` atomically to ``path``."""
    from reference.io import atomic_path

    path = Path(path)
    text = render_report(a, title=title)
    with atomic_path(path) as tmp:
        Path(tmp).write_text(text, encoding="utf-8")
    return path
