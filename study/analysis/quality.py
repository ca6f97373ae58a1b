"""Data quality and planning: side bias, fast and inconsistent responders, catch trials,
participation counts, and sample sizes (:func:`power_binomial`, :func:`power_items`)."""

from __future__ import annotations

import math

from scipy import stats
import numpy as np
import pandas as pd

from reference.errors import StereofxError


def quality(responses: pd.DataFrame, *, fast_ms: float = 500.0, alpha: float = 0.01) -> dict:
    """Side bias, fast responders, inconsistent participants and catch-trial failures.

    Returns a dict of DataFrames/values: ``side`` (overall share of left choices with an exact
    binomial p), ``side_biased`` (participants whose left share is significant at ``alpha``),
    ``fast`` (participants with median RT below ``fast_ms``), ``inconsistent`` (share of repeats,
    sides swapped, answered with the other condition; flagged when more than half),
    ``catch_failed`` (participants who chose a degraded catch image).
    """
    d = responses
    n_left = int((d["chosen_side"] == "left").sum())
    side = {"responses": len(d), "left_share": n_left / len(d),
            "p": float(stats.binomtest(n_left, len(d), 0.5).pvalue)}
    rows = []
    for pid, g in d.groupby("participant"):
        k = int((g["chosen_side"] == "left").sum())
        rows.append({"participant": pid, "responses": len(g), "left_share": k / len(g),
                     "p": float(stats.binomtest(k, len(g), 0.5).pvalue)})
    per = pd.DataFrame(rows)
    biased = per[per["p"] < alpha].reset_index(drop=True)
    out = {"side": side, "side_biased": biased}
    if "rt_ms" in d.columns:
        med = d.groupby("participant")["rt_ms"].median().rename("median_rt_ms").reset_index()
        out["fast"] = med[med["median_rt_ms"] < fast_ms].reset_index(drop=True)
        out["rt_median_ms"] = float(d["rt_ms"].median())
    if "kind" in d.columns:
        rep = d[d["kind"] == "repeat"]
        inc = []
        main = d[d["kind"] == "main"].set_index(["participant", "part", "item", "left_cond", "right_cond"])
        for r in rep.itertuples(index=False):
            key = (r.participant, r.part, r.item, r.right_cond, r.left_cond)  # the first showing had sides swapped
            if key in main.index:
                first = main.loc[key, "chosen_cond"]
                first = first.iloc[0] if isinstance(first, pd.Series) else first
                inc.append({"participant": r.participant, "changed": first != r.chosen_cond})
        if inc:
            t = pd.DataFrame(inc).groupby("participant")["changed"].agg(["sum", "count"]).reset_index()
            t.columns = ["participant", "changed", "repeats"]
            t["share"] = t["changed"] / t["repeats"]
            out["inconsistent"] = t[t["share"] > 0.5].reset_index(drop=True)
            out["consistency"] = float(1 - t["changed"].sum() / t["repeats"].sum())
        cat = d[d["kind"] == "catch"]
        if len(cat):
            f = cat.assign(failed=cat["chosen_cond"] == "degraded").groupby("participant")["failed"].sum()
            out["catch_failed"] = f[f > 0].rename("failed").reset_index()
            out["catch_pass_rate"] = float(1 - cat["chosen_cond"].eq("degraded").mean())
    return out


def power_binomial(p1: float, *, alpha: float = 0.05, power: float = 0.8, alternative: str = "two-sided",
                   n_max: int = 100000) -> int:
    """Smallest number of votes on one item for an exact binomial test (H0: share 0.5) to reach ``power``.

    Parameters
    ----------
    p1 : float
        Expected share of votes for the method, in (0, 1), ≠ 0.5.
    alternative : {"two-sided", "greater"}
    """
    if not 0 < p1 < 1 or p1 == 0.5:
        raise StereofxError(f"p1 must be in (0, 1) and not 0.5, got {p1}")
    if not 0 < alpha < 1 or not 0 < power < 1:
        raise StereofxError(f"alpha and power must be in (0, 1), got {alpha}, {power}")
    if alternative not in ("two-sided", "greater"):
        raise StereofxError(f"alternative must be 'two-sided' or 'greater', got {alternative!r}")
    if alternative == "greater" and p1 < 0.5:
        raise StereofxError("alternative 'greater' needs p1 > 0.5")
    for n in range(1, n_max + 1):
        k = np.arange(n + 1)
        if alternative == "greater":
            reject = stats.binom.sf(k - 1, n, 0.5) <= alpha
        else:
            lo = stats.binom.cdf(k, n, 0.5)
            hi = stats.binom.sf(k - 1, n, 0.5)
            reject = np.minimum(1.0, 2 * np.minimum(lo, hi)) <= alpha
        if stats.binom.pmf(k[reject], n, p1).sum() >= power:
            return n
    raise StereofxError(f"power {power} not reached with up to {n_max} votes")


def power_items(effect_size: float, *, alpha: float = 0.005, power: float = 0.8) -> int:
    """Items per part for the thesis' one-sided one-sample t-test on Δ at Cohen's d = ``effect_size``."""
    from statsmodels.stats.power import TTestPower

    if effect_size <= 0:
        raise StereofxError(f"effect_size must be > 0, got {effect_size}")
    n = TTestPower().solve_power(effect_size=effect_size, alpha=alpha, power=power, alternative="larger")
    return int(math.ceil(n))


def participation_summary(participation: dict) -> dict:
    """Counts of complete, incomplete and returned participants and of exclusions (by rule), and
    the viewing conditions of those who took part (from :meth:`study.storage.Storage.participation`)."""
    from study.conditions import rule_name

    p = pd.DataFrame(participation.get("participants") or [])
    e = pd.DataFrame(participation.get("exclusions") or [])
    out = {"started": int(len(p)),
           "complete": int((p["status"] == "complete").sum()) if len(p) else 0,
           "incomplete": int((p["status"] == "incomplete").sum()) if len(p) else 0,
           "returned": int((p["status"] == "returned").sum()) if len(p) else 0,
           "excluded": int(len(e)),
           "excluded_by_rule": (e["reason"].map(rule_name).value_counts().to_dict() if len(e) else {}),
           "return_reasons": (p["return_reason"].dropna().value_counts().to_dict() if len(p) else {})}
    if len(p) and p["viewport_width_px"].notna().any():
        v = p[p["viewport_width_px"].notna()]
        out["viewing"] = {"reported": int(len(v)), "input": v["input"].value_counts().to_dict(),
                          "browser": v["browser"].value_counts().to_dict(),
                          "viewport_width_px": [int(v["viewport_width_px"].min()), int(v["viewport_width_px"].max())],
                          "screen_width_px": [int(v["screen_width_px"].min()), int(v["screen_width_px"].max())],
                          "device_pixel_ratio": [float(v["device_pixel_ratio"].min()),
                                                 float(v["device_pixel_ratio"].max())]}
    return out
