"""Objective metrics against votes: which image metric predicts what people call natural.

Every image of an item is scored against the item's reference — the physical reference
(condition ``reference``) where the item has one, else the effect from ground-truth depth
(``gt-depth``), else the condition named by ``reference=`` — with the metrics of
:mod:`evaluation.image_metrics` (PSNR, SSIM, CIEDE2000, FLIP), on the images exactly as
the participants see them (the stimulus files). ``scores.json`` in the study folder keeps
them with each file's SHA-256, by which a simulated observer recognises a served image.

A metric is turned into a **quality** (higher = better): PSNR and SSIM as they are, CIEDE2000
and FLIP negated. An image identical to its reference has an infinite PSNR; it is capped at
the PSNR of 8-bit quantisation noise, ``10 log10(12 · 255²) ≈ 58.9 dB``: the stimuli are
8-bit files, so no displayed difference is smaller.

:func:`metric_vs_votes` takes, for every pair shown, the quality difference of each metric,
the share of votes for the first condition and the JOD difference of the item's scale
(:mod:`study.scaling`), and reports Spearman rank correlations with bootstrap percentile
intervals (participants and items resampled): **within items** (the mean over items of the
correlation across an item's pairs — does the metric order the renderings of one scene as
people do? metric differences of different scenes are not on one scale) and **pooled** over
all pairs. The metric with the highest within-item correlation with the vote share *predicts
best*.

ColorVideoVDP (PyPI ``cvvdp``) is not used: it needs PyTorch, which the project does not
install (checked December 2026); :data:`METRICS` lists what is scored.
"""

from __future__ import annotations

import hashlib
import json
import math
from pathlib import Path

import numpy as np
import pandas as pd
from scipy import stats

from reference.errors import StereofxError

METRICS = ("psnr", "ssim", "ciede2000", "flip")
HIGHER_IS_BETTER = {"psnr": True, "ssim": True, "ciede2000": False, "flip": False}
SCORES = "scores.json"
PSNR_CAP_DB = float(10 * math.log10(12 * 255.0**2))
REFERENCE_ORDER = ("reference", "gt-depth")


def sha256_file(path: str | Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def item_reference(conditions: dict, reference: str | None = None) -> str:
    """The condition an item's images are scored against."""
    if reference is not None:
        if reference not in conditions:
            raise StereofxError(f"reference condition {reference!r} is not a condition of the item "
                                f"({', '.join(conditions)})")
        return reference
    for c in REFERENCE_ORDER:
        if c in conditions:
            return c
    raise StereofxError(f"item has no 'reference' or 'gt-depth' condition to score against "
                        f"({', '.join(conditions)}); name one with reference=")


def write_scores(study_dir: str | Path, *, metrics=None, reference: str | None = None) -> Path:
    """Score every image of a study against its item's reference; write ``scores.json``.

    Returns the path written. Image files are read as displayed (8-bit sRGB → linear).
    """
    from evaluation.image_metrics import image_metrics
    from reference.io import read_image, write_json
    from study.design import load_study

    metrics = tuple(metrics or METRICS)
    bad = [m for m in metrics if m not in METRICS]
    if bad:
        raise StereofxError(f"unknown metric(s) {bad}; choose from {', '.join(METRICS)}")
    study = load_study(study_dir)
    images = []
    for part in study.parts:
        for item in part["items"]:
            rc = item_reference(item["conditions"], reference)
            r_img = read_image(study.path / item["conditions"][rc])
            for cond, rel in item["conditions"].items():
                img = read_image(study.path / rel)
                vals = image_metrics(r_img, img, metrics=metrics)
                images.append({"part": part["name"], "item": item["id"], "condition": cond, "image": rel,
                               "sha256": sha256_file(study.path / rel), "reference": rc,
                               **{m: float(v) for m, v in vals.items()}})
    return write_json(Path(study_dir) / SCORES, {"metrics": list(metrics), "psnr_cap_db": PSNR_CAP_DB,
                                                 "images": images})


def read_scores(path: str | Path) -> pd.DataFrame:
    """``scores.json`` (a file or the study folder holding it) as a DataFrame, one row per image."""
    p = Path(path)
    if p.is_dir():
        p = p / SCORES
    if not p.is_file():
        raise StereofxError(f"no scores file {p} (write one with 'stereofx study scores STUDY_DIR')")
    try:
        data = json.loads(p.read_text())
        df = pd.DataFrame(data["images"])
    except (json.JSONDecodeError, KeyError, TypeError) as exc:
        raise StereofxError(f"{p} is not a scores file: {exc}") from None
    need = {"part", "item", "condition", "sha256"}
    if df.empty or not need <= set(df.columns) or not set(METRICS) & set(df.columns):
        raise StereofxError(f"{p} scores no images (needs {sorted(need)} and a metric per image); "
                            "rescore with 'stereofx study scores STUDY_DIR'")
    df["item"] = df["item"].astype(str)
    return df


def quality(values, metric: str) -> np.ndarray:
    """A metric's values as a quality: higher is better, PSNR capped at :data:`PSNR_CAP_DB`."""
    if metric not in HIGHER_IS_BETTER:
        raise StereofxError(f"unknown metric {metric!r}; choose from {', '.join(METRICS)}")
    v = np.asarray(values, dtype=float)
    if metric == "psnr":
        v = np.minimum(v, PSNR_CAP_DB)
    return v if HIGHER_IS_BETTER[metric] else -v


def pair_table(responses: pd.DataFrame, scores: pd.DataFrame) -> tuple[pd.DataFrame, np.ndarray, list]:
    """Every pair shown: votes, vote share, JOD difference and each metric's quality difference.

    Returns ``(table, per_participant_votes, participants)``; ``per_participant_votes[p, r]`` is
    participant p's votes for ``cond_a`` and ``[p, r, 1]`` for ``cond_b`` on pair r (for the bootstrap).
    """
    d = responses[responses["kind"] == "main"] if "kind" in responses.columns else responses
    metrics = [m for m in METRICS if m in scores.columns]
    sc = {(p, str(i), c): row for p, i, c, row in zip(scores["part"], scores["item"], scores["condition"],
                                                       scores[metrics].to_dict("records"))}
    keys = {}
    for r in d.itertuples(index=False):
        a, b = sorted((r.left_cond, r.right_cond))
        keys.setdefault((r.part, str(r.item), a, b), len(keys))
    parts = sorted(d["participant"].unique())
    pix = {p: i for i, p in enumerate(parts)}
    per = np.zeros((len(parts), len(keys), 2))
    for r in d.itertuples(index=False):
        a, b = sorted((r.left_cond, r.right_cond))
        k = keys[(r.part, str(r.item), a, b)]
        per[pix[r.participant], k, 0 if r.chosen_cond == a else 1] += 1
    rows = []
    for (part, item, a, b), k in keys.items():
        row = {"part": part, "item": item, "cond_a": a, "cond_b": b, "votes_a": int(per[:, k, 0].sum()),
               "votes_b": int(per[:, k, 1].sum())}
        for m in metrics:
            try:
                qa, qb = quality([sc[(part, item, a)][m], sc[(part, item, b)][m]], m)
            except KeyError:
                raise StereofxError(f"scores have no {m} for {part}/{item} {a!r} or {b!r}; rescore the study") from None
            row[f"d_{m}"] = float(qa - qb)
        rows.append(row)
    t = pd.DataFrame(rows)
    t["n"] = t["votes_a"] + t["votes_b"]
    t["share_a"] = t["votes_a"] / t["n"]
    t["jod_diff"] = _jod_diffs(t, t["votes_a"].to_numpy(float), t["votes_b"].to_numpy(float))
    return t, per, parts


def _jod_diffs(t: pd.DataFrame, va: np.ndarray, vb: np.ndarray) -> np.ndarray:
    """q_a − q_b of each pair on its item's JOD scale (one scale per part and item)."""
    from study.scaling import jod_scale

    out = np.full(len(t), np.nan)
    for _, g in t.groupby(["part", "item"], sort=False):
        conds = sorted(set(g["cond_a"]) | set(g["cond_b"]))
        ix = {c: i for i, c in enumerate(conds)}
        c = np.zeros((len(conds), len(conds)))
        for r, a, b in zip(g.index, g["cond_a"], g["cond_b"]):
            c[ix[a], ix[b]] += va[r]
            c[ix[b], ix[a]] += vb[r]
        try:
            q = jod_scale(c)
        except StereofxError:
            continue
        for r, a, b in zip(g.index, g["cond_a"], g["cond_b"]):
            out[r] = q[ix[a]] - q[ix[b]]
    return out


def _spearman(x, y) -> float:
    """Spearman's rho (Pearson correlation of average ranks; NaN pairs dropped; NaN if < 3 or constant)."""
    ok = np.isfinite(x) & np.isfinite(y)
    if ok.sum() < 3:
        return float("nan")
    rx, ry = stats.rankdata(x[ok]), stats.rankdata(y[ok])
    rx, ry = rx - rx.mean(), ry - ry.mean()
    den = math.sqrt(float((rx * rx).sum() * (ry * ry).sum()))
    return float((rx * ry).sum() / den) if den > 0 else float("nan")


def _within(x, y, groups) -> float:
    """Mean over groups of the Spearman correlation across each group's pairs (groups with < 3 usable pairs skipped)."""
    r = [_spearman(x[g], y[g]) for g in groups]
    r = [v for v in r if np.isfinite(v)]
    return float(np.mean(r)) if r else float("nan")


def metric_vs_votes(responses: pd.DataFrame, scores: pd.DataFrame, *, bootstrap: int = 500, seed=0,
                    confidence: float = 0.95) -> dict:
    """Rank correlation of each metric's quality difference with vote share and JOD difference.

    Parameters
    ----------
    responses : DataFrame
        Responses as exported (``participant, part, item, kind, left_cond, right_cond, chosen_cond``).
    scores : DataFrame
        :func:`read_scores` of the study.
    bootstrap : int
        Resamples (participants and items, with replacement) for the percentile intervals.

    Returns
    -------
    dict
        ``pairs`` (the :func:`pair_table`), ``metrics`` (DataFrame, best first: metric, rho (within
        items, vs vote share), lo, hi, rho_jod (within items, vs JOD difference), lo_jod, hi_jod,
        rho_pooled (all pairs, vs vote share), p_best (share of resamples in which the metric has the
        highest rho), rank), ``best`` (the metric with the highest rho).
    """
    pairs, per, _ = pair_table(responses, scores)
    metrics = [m for m in METRICS if f"d_{m}" in pairs.columns]
    if len(pairs) < 3:
        raise StereofxError(f"metric-vs-vote correlations need at least 3 distinct pairs, got {len(pairs)}")
    items = [np.flatnonzero(((pairs["part"] == p) & (pairs["item"] == i)).to_numpy())
             for p, i in pairs[["part", "item"]].drop_duplicates().itertuples(index=False)]
    share, jod = pairs["share_a"].to_numpy(), pairs["jod_diff"].to_numpy()
    dm = {m: pairs[f"d_{m}"].to_numpy() for m in metrics}
    rows = {m: {"metric": m, "rho": _within(dm[m], share, items), "rho_jod": _within(dm[m], jod, items),
                "rho_pooled": _spearman(dm[m], share)} for m in metrics}
    if bootstrap:
        rng = np.random.default_rng(seed)
        boots = {m: ([], []) for m in metrics}
        best_count = {m: 0 for m in metrics}
        n_p = per.shape[0]
        for _ in range(bootstrap):
            v = per[rng.integers(0, n_p, n_p)].sum(axis=0)
            n = v[:, 0] + v[:, 1]
            with np.errstate(invalid="ignore", divide="ignore"):
                s = np.where(n > 0, v[:, 0] / n, np.nan)
            j = _jod_diffs(pairs, v[:, 0], v[:, 1])
            groups = [items[k] for k in rng.integers(0, len(items), len(items))]
            r_s = {m: _within(dm[m], s, groups) for m in metrics}
            for m in metrics:
                boots[m][0].append(r_s[m])
                boots[m][1].append(_within(dm[m], j, groups))
            finite = {m: r for m, r in r_s.items() if np.isfinite(r)}
            if finite:
                best_count[max(finite, key=finite.get)] += 1
        a = (1 - confidence) / 2 * 100
        for m in metrics:
            bs, bj = np.array(boots[m][0]), np.array(boots[m][1])
            rows[m].update({"lo": float(np.nanpercentile(bs, a)), "hi": float(np.nanpercentile(bs, 100 - a)),
                            "lo_jod": float(np.nanpercentile(bj, a)), "hi_jod": float(np.nanpercentile(bj, 100 - a)),
                            "p_best": best_count[m] / bootstrap})
    t = pd.DataFrame(list(rows.values()))
    cols = [c for c in ("metric", "rho", "lo", "hi", "rho_jod", "lo_jod", "hi_jod", "rho_pooled", "p_best")
            if c in t.columns]
    t = t[cols].sort_values("rho", ascending=False, na_position="last").reset_index(drop=True)
    t["rank"] = np.arange(1, len(t) + 1)
    return {"pairs": pairs, "metrics": t, "best": str(t["metric"].iloc[0]), "bootstrap": bootstrap}


def plot_metric_vs_votes(result: dict, path=None):
    """Scatter of each metric's quality difference against the vote share (and a PNG at ``path``).

    Returns the matplotlib figure (closed when ``path`` is given).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    pairs, t = result["pairs"], result["metrics"].set_index("metric")
    ms = list(result["metrics"]["metric"])
    fig, axes = plt.subplots(1, len(ms), figsize=(3.3 * len(ms), 3.2), squeeze=False, sharey=True)
    units = {"psnr": "Δ PSNR (dB)", "ssim": "Δ SSIM", "ciede2000": "−Δ CIEDE2000", "flip": "−Δ FLIP"}
    for ax, m in zip(axes[0], ms):
        # differences of different scenes are on different scales: each in units of its item's median |Δ|
        scale = pairs.groupby(["part", "item"])[f"d_{m}"].transform(lambda v: np.median(np.abs(v)) or 1.0)
        x = pairs[f"d_{m}"] / scale
        for part, g in pairs.groupby("part", sort=False):
            ax.scatter(x[g.index], g["share_a"], s=14, label=part, alpha=0.8)
        ax.set_xscale("symlog", linthresh=1.0)
        ax.tick_params(axis="x", labelsize=6)
        ax.axhline(0.5, color="black", lw=0.6, ls="--")
        ax.axvline(0.0, color="black", lw=0.6, ls=":")
        r = t.loc[m]
        ci = f" [{r['lo']:.2f}, {r['hi']:.2f}]" if "lo" in t.columns and np.isfinite(r["lo"]) else ""
        ax.set_title(f"{m}: ρ within items {r['rho']:.2f}{ci}" + ("\n(best)" if m == result["best"] else ""),
                     fontsize=8)
        ax.set_xlabel(units.get(m, m) + " / item's median |Δ|", fontsize=8)
        ax.set_ylim(-0.02, 1.02)
    axes[0][0].set_ylabel("share of votes for the first")
    if pairs["part"].nunique() > 1:
        axes[0][-1].legend(fontsize=7)
    fig.tight_layout()
    if path is not None:
        fig.savefig(path, dpi=110, bbox_inches="tight")
        plt.close(fig)
    return fig
