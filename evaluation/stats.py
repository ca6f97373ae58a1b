"""Statistics over the benchmark table: bootstrap summaries, paired tests, rankings.

Scenes are the samples. A comparison of refinement strategies is *paired*: each block is
one (data set, scene, matcher, effect reference), and every strategy is scored on the
same blocks; blocks where a strategy has no value are dropped for the pairs involving it.

* :func:`summary` — per method mean, median and a percentile bootstrap confidence interval
  of the mean (Efron & Tibshirani 1993), resampling blocks.
* :func:`paired_comparisons` — every pair of strategies: mean paired difference, Wilcoxon
  signed-rank test (Wilcoxon 1945; zero differences dropped, Wilcoxon's convention) and
  paired t-test, both two-sided, p-values Holm-corrected (Holm 1979) over all pairs of the
  family.
* :func:`ranking` — strategies ordered by their mean rank within blocks (then mean), each with the strategies it beats
  significantly (Holm-corrected Wilcoxon ``p < alpha``) and a *tier*: a strategy starts a
  new tier when the tier's leader is significantly better than it.

PSNR values of ``inf`` (identical images) are capped at :data:`PSNR_CAP` dB before
averaging.
"""

from __future__ import annotations

import warnings

import numpy as np

from reference.errors import StereofxError

__all__ = ["PSNR_CAP", "higher_is_better", "blocks", "bootstrap_ci", "summary", "paired_comparisons", "ranking",
           "primary_rankings"]

PSNR_CAP = 100.0
BLOCK = ["dataset", "scene", "matcher", "refiner", "reference"]


def higher_is_better(metric: str) -> bool:
    """PSNR and SSIM grow with quality; every other metric (errors, bad fractions) shrinks."""
    return metric in ("psnr", "ssim")


def _values(df):
    v = df["value"].astype(float).to_numpy()
    if "metric" in df and (df["metric"] == "psnr").any():
        v = np.where(df["metric"].to_numpy() == "psnr", np.minimum(v, PSNR_CAP), v)
    return v


def _subset(df, *, kind, metric, effect="", part="", region=""):
    q = (df["kind"] == kind) & (df["metric"] == metric) & (df["status"] == "ok")
    if effect:
        q &= df["effect"] == effect
    if part:
        q &= df["part"] == part
    if region:
        q &= df["region"] == region
    sub = df[q].copy()
    sub["value"] = _values(sub)
    return sub[np.isfinite(sub["value"])]


def blocks(df, *, kind, metric, effect="", part="", region="", method="refiner"):
    """Wide table: one row per block, one column per method.

    A block is (data set, scene, matcher, refiner, reference) without the ``method``
    column: comparing refiners pairs them on the same scene *and matcher*; comparing
    matchers, on the same scene and refiner.
    """
    sub = _subset(df, kind=kind, metric=metric, effect=effect, part=part, region=region)
    if sub.empty:
        import pandas as pd

        return pd.DataFrame()
    idx = [c for c in BLOCK if c != method]
    return sub.pivot_table(index=idx, columns=method, values="value", aggfunc="mean")


def bootstrap_ci(values, *, n_boot: int = 2000, ci: float = 0.95, seed: int = 0) -> tuple[float, float]:
    """Percentile bootstrap confidence interval of the mean of ``values`` (NaN dropped)."""
    v = np.asarray(values, dtype=np.float64)
    v = v[np.isfinite(v)]
    if v.size == 0:
        return float("nan"), float("nan")
    if v.size == 1:
        return float(v[0]), float(v[0])
    rng = np.random.default_rng(seed)
    means = v[rng.integers(0, v.size, (int(n_boot), v.size))].mean(axis=1)
    a = (1.0 - ci) / 2.0
    lo, hi = np.quantile(means, [a, 1.0 - a])
    return float(lo), float(hi)


def summary(df, *, kind="disparity", metric="total_bad-2", effect="", part="", region="", method="refiner",
            n_boot: int = 2000, ci: float = 0.95, seed: int = 0):
    """Per-method summary: ``n``, ``mean``, ``median``, ``ci_low``, ``ci_high`` (bootstrap over blocks)."""
    import pandas as pd

    wide = blocks(df, kind=kind, metric=metric, effect=effect, part=part, region=region, method=method)
    rows = []
    for m in wide.columns:
        v = wide[m].dropna().to_numpy()
        lo, hi = bootstrap_ci(v, n_boot=n_boot, ci=ci, seed=seed)
        rows.append({method: m, "n": int(v.size), "mean": float(v.mean()) if v.size else float("nan"),
                     "median": float(np.median(v)) if v.size else float("nan"), "ci_low": lo, "ci_high": hi})
    return pd.DataFrame(rows, columns=[method, "n", "mean", "median", "ci_low", "ci_high"])


def _tests(a, b):
    from scipy import stats

    d = a - b
    n = int(d.size)
    if n < 2:
        return float("nan"), float("nan")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        if np.all(d == 0):
            p_w = 1.0
        else:
            p_w = float(stats.wilcoxon(a, b, zero_method="wilcox", alternative="two-sided").pvalue)
        if np.std(d) == 0:
            p_t = 1.0 if np.all(d == 0) else 0.0
        else:
            p_t = float(stats.ttest_rel(a, b, alternative="two-sided").pvalue)
    return p_w, p_t


def _holm(p):
    p = np.asarray(p, dtype=np.float64)
    out = np.full(p.shape, np.nan)
    ok = np.isfinite(p)
    if ok.any():
        from statsmodels.stats.multitest import multipletests

        out[ok] = multipletests(p[ok], method="holm")[1]
    return out


def paired_comparisons(df, *, kind="disparity", metric="total_bad-2", effect="", part="", region="",
                       method="refiner", alpha: float = 0.05):
    """All pairs of methods on shared blocks: mean difference (a − b), Wilcoxon and paired t
    p-values (raw and Holm-corrected), and whether ``a`` is significantly better."""
    import pandas as pd

    wide = blocks(df, kind=kind, metric=metric, effect=effect, part=part, region=region, method=method)
    hib = higher_is_better(metric)
    rows = []
    cols = list(wide.columns)
    for i, a in enumerate(cols):
        for b in cols[i + 1:]:
            pair = wide[[a, b]].dropna()
            va, vb = pair[a].to_numpy(), pair[b].to_numpy()
            p_w, p_t = _tests(va, vb)
            rows.append({"a": a, "b": b, "n": int(len(pair)), "mean_diff": float((va - vb).mean()) if len(pair) else
                         float("nan"), "p_wilcoxon": p_w, "p_ttest": p_t})
    res = pd.DataFrame(rows, columns=["a", "b", "n", "mean_diff", "p_wilcoxon", "p_ttest"])
    res["p_wilcoxon_holm"] = _holm(res["p_wilcoxon"]) if len(res) else []
    res["p_ttest_holm"] = _holm(res["p_ttest"]) if len(res) else []
    sig = res["p_wilcoxon_holm"] < alpha
    better_a = (res["mean_diff"] > 0) if hib else (res["mean_diff"] < 0)
    res["significant"] = sig
    res["winner"] = np.where(sig, np.where(better_a, res["a"], res["b"]), "")
    return res


def ranking(df, *, kind="disparity", metric="total_bad-2", effect="", part="", region="", method="refiner",
            alpha: float = 0.05, n_boot: int = 2000, seed: int = 0):
    """Methods ordered best first, with bootstrap CIs, mean rank per block, whom each beats
    significantly, and tiers (see module doc)."""
    summ = summary(df, kind=kind, metric=metric, effect=effect, part=part, region=region, method=method,
                   n_boot=n_boot, seed=seed)
    if summ.empty:
        return summ.assign(rank=[], mean_rank=[], beats=[], tier=[])
    hib = higher_is_better(metric)
    wide = blocks(df, kind=kind, metric=metric, effect=effect, part=part, region=region, method=method)
    ranks = (-wide if hib else wide).rank(axis=1, method="average")
    summ["mean_rank"] = [float(ranks[m].mean()) for m in summ[method]]
    # order by mean rank within blocks (consistent with the paired tests when some methods
    # miss some blocks), then by mean
    summ["_key"] = -summ["mean"] if hib else summ["mean"]
    summ = summ.sort_values(["mean_rank", "_key"]).drop(columns="_key").reset_index(drop=True)
    comp = paired_comparisons(df, kind=kind, metric=metric, effect=effect, part=part, region=region,
                              method=method, alpha=alpha)
    beats = {m: [] for m in summ[method]}
    for _, r in comp.iterrows():
        if r["winner"]:
            loser = r["b"] if r["winner"] == r["a"] else r["a"]
            beats[r["winner"]].append(loser)
    wins = {(r["winner"], r["b"] if r["winner"] == r["a"] else r["a"]) for _, r in comp.iterrows() if r["winner"]}
    tiers, tier, leader = [], 1, None
    for m in summ[method]:
        if leader is None:
            leader = m
        elif (leader, m) in wins:
            tier += 1
            leader = m
        tiers.append(tier)
    order = list(summ[method])
    summ["rank"] = np.arange(1, len(summ) + 1)
    summ["beats"] = [", ".join(sorted(beats[m], key=order.index)) for m in summ[method]]
    summ["tier"] = tiers
    return summ[["rank", method, "n", "mean", "ci_low", "ci_high", "median", "mean_rank", "tier", "beats"]]


def primary_rankings(df, *, effect_metric: str = "flip", disparity_metric: str = "total_bad-2",
                     disparity_region: str = "nonocc", alpha: float = 0.05, seed: int = 0) -> dict:
    """The rankings the report leads with: disparity (``disparity_metric`` over
    ``disparity_region``), and per effect the ``depth`` and ``total`` parts of ``effect_metric``.

    Returns ``{title: DataFrame}``; titles name the metric and the part.
    """
    if "kind" not in df:
        raise StereofxError("not a benchmark table: no 'kind' column")
    out = {}
    r = ranking(df, kind="disparity", metric=disparity_metric, region=disparity_region, alpha=alpha, seed=seed)
    if len(r):
        out[f"disparity — {disparity_metric} ({disparity_region})"] = r
    for effect in sorted(set(df.loc[df["kind"] == "effect", "effect"]) - {""}):
        for part in ("total", "depth"):
            r = ranking(df, kind="effect", metric=effect_metric, effect=effect, part=part, alpha=alpha, seed=seed)
            if len(r):
                out[f"{effect} — {effect_metric}, {part} error"] = r
    return out
