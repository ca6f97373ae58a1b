"""The thesis' tests (SPEC.md §8, thesis §7.3) and their companions: the per-item table, the one-
sided t-test per part, the participant-as-sample view, exact binomial tests with Holm correction,
Wilson intervals and a mixed-effects logistic model."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from scipy import stats
import numpy as np
import pandas as pd

from reference.errors import StereofxError


def wilson_interval(k, n, *, confidence: float = 0.95) -> tuple[np.ndarray, np.ndarray]:
    """Wilson score interval for a binomial proportion k/n (Wilson 1927); arrays broadcast."""
    k = np.asarray(k, dtype=float)
    n = np.asarray(n, dtype=float)
    z = stats.norm.ppf(0.5 + confidence / 2)
    with np.errstate(invalid="ignore", divide="ignore"):
        p = k / n
        den = 1 + z * z / n
        centre = (p + z * z / (2 * n)) / den
        half = z * np.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / den
    return centre - half, centre + half


def holm(pvalues) -> np.ndarray:
    """Holm–Bonferroni adjusted p-values (Holm 1979), in the input order."""
    p = np.asarray(pvalues, dtype=float)
    m = p.size
    order = np.argsort(p)
    adj = np.empty(m)
    running = 0.0
    for rank, i in enumerate(order):
        running = max(running, (m - rank) * p[i])
        adj[i] = min(1.0, running)
    return adj


def item_table(votes: pd.DataFrame, *, confidence: float = 0.95) -> pd.DataFrame:
    """Per-item table of Table 7.1 plus exact tests.

    Columns: part, item, cond_a, cond_b, x (votes for cond_a), y, n, delta (= x − y, eq. 7.2),
    share_a, wilson_lo, wilson_hi, p_binom (exact, two-sided, H0: share 0.5),
    p_holm (Holm over all items), t_decisions and p_decisions (the thesis' "participant as a
    sample" view: the n decisions as ±1 samples, one-sided one-sample t-test), verdict.
    """
    v = votes.copy()
    v["x"] = v["votes_a"].astype(int)
    v["y"] = v["votes_b"].astype(int)
    v["n"] = v["x"] + v["y"]
    if (v["n"] <= 0).any():
        raise StereofxError("every item needs at least one vote")
    v["delta"] = v["x"] - v["y"]
    v["share_a"] = v["x"] / v["n"]
    lo, hi = wilson_interval(v["x"], v["n"], confidence=confidence)
    v["wilson_lo"], v["wilson_hi"] = lo, hi
    v["p_binom"] = [stats.binomtest(int(x), int(n), 0.5, alternative="two-sided").pvalue for x, n in zip(v["x"], v["n"])]
    v["p_holm"] = holm(v["p_binom"].to_numpy())
    t_dec, p_dec = [], []
    for x, y in zip(v["x"], v["y"]):
        t, p = decisions_t(int(x), int(y))
        t_dec.append(t)
        p_dec.append(p)
    v["t_decisions"], v["p_decisions"] = t_dec, p_dec
    alpha = 1 - confidence
    v["verdict"] = np.where(v["p_holm"] >= alpha, "n.s.",
                            np.where(v["delta"] > 0, "cond_a better", "cond_a WORSE"))
    return v.drop(columns=["votes_a", "votes_b"])[
        ["part", "item", "cond_a", "cond_b", "x", "y", "n", "delta", "share_a", "wilson_lo", "wilson_hi",
         "p_binom", "p_holm", "t_decisions", "p_decisions", "verdict"]]


def decisions_t(x: int, y: int) -> tuple[float, float]:
    """One item, each decision a sample (+1 for cond_a, −1 for cond_b): one-sided one-sample t."""
    n = x + y
    if n < 2:
        return float("nan"), float("nan")
    mean = (x - y) / n
    var = (x * (1 - mean) ** 2 + y * (-1 - mean) ** 2) / (n - 1)
    if var == 0:
        return (math.inf if mean > 0 else -math.inf), (0.0 if mean > 0 else 1.0)
    t = mean / math.sqrt(var / n)
    return t, float(stats.t.sf(t, n - 1))


@dataclass
class _Const:
    """A t-test result for data without variance."""

    statistic: float
    pvalue: float


@dataclass
class PartTest:
    """The thesis' test on the Δ of one part, with sign and Wilcoxon tests beside it."""

    part: str
    n_items: int
    mean_delta: float
    sd_delta: float
    t: float
    df: int
    p_one_sided: float
    t_critical: float
    alpha: float
    reject: bool
    t_population_sd: float
    sign_p: float
    wilcoxon_p: float
    extra: dict = field(default_factory=dict)


def part_tests(items: pd.DataFrame, *, alpha: float = 0.005) -> list[PartTest]:
    """One-sample one-sided t-test per part on Δ (H0: µ ≤ 0; ddof = 1; thesis eq. 7.3–7.4).

    ``t_population_sd`` uses ddof = 0 (what a population standard deviation gives, 10.48,
    5.10, 4.68 on Table 7.1) to show which one the thesis used. Only pairs ``cond_a`` vs
    ``cond_b`` that are the same two conditions across the part are pooled.
    """
    out = []
    for part, g in items.groupby("part", sort=False):
        for (a, b), gg in g.groupby(["cond_a", "cond_b"], sort=False):
            d = gg["delta"].to_numpy(dtype=float)
            n = d.size
            if n < 2:
                continue
            mean, sd = float(d.mean()), float(d.std(ddof=1))
            if np.ptp(d) == 0:  # identical deltas (several conditions, few items): no variance to test against
                t_c = math.copysign(math.inf, mean) if mean else math.nan
                res = _Const(t_c, 0.0 if mean > 0 else (1.0 if mean < 0 else math.nan))
            else:
                res = stats.ttest_1samp(d, 0.0, alternative="greater")
            sd0 = float(d.std(ddof=0))
            t0 = mean / (sd0 / math.sqrt(n)) if sd0 > 0 else math.inf
            nz = d[d != 0]
            sign_p = float(stats.binomtest(int((nz > 0).sum()), int(nz.size), 0.5, alternative="greater").pvalue) \
                if nz.size else 1.0
            wil_p = float(stats.wilcoxon(d, alternative="greater", zero_method="wilcox").pvalue) \
                if nz.size and np.ptp(d) > 0 else sign_p
            name = part if g[["cond_a", "cond_b"]].drop_duplicates().shape[0] == 1 else f"{part} ({a} vs {b})"
            out.append(PartTest(part=name, n_items=n, mean_delta=mean, sd_delta=sd, t=float(res.statistic), df=n - 1,
                                p_one_sided=float(res.pvalue), t_critical=float(stats.t.ppf(1 - alpha, n - 1)),
                                alpha=alpha, reject=bool(res.statistic > stats.t.ppf(1 - alpha, n - 1)),
                                t_population_sd=float(t0), sign_p=sign_p, wilcoxon_p=wil_p,
                                extra={"cond_a": a, "cond_b": b}))
    return out


def participant_view(responses: pd.DataFrame, *, method: str, alpha: float = 0.005) -> pd.DataFrame:
    """Each participant as a sample: their share of method choices per part, one-sided t-test vs 0.5."""
    d = responses[(responses.get("kind", "main") == "main") if "kind" in responses else slice(None)]
    d = d[(d["left_cond"] == method) | (d["right_cond"] == method)]
    rows = []
    for part, g in d.groupby("part", sort=False):
        share = g.assign(m=(g["chosen_cond"] == method).astype(float)).groupby("participant")["m"].mean()
        n = share.size
        if n < 2:
            rows.append({"part": part, "participants": n, "mean_share": float(share.mean()), "t": np.nan, "p_one_sided": np.nan})
            continue
        if np.ptp(share.to_numpy()) == 0:
            m0 = float(share.iloc[0]) - 0.5
            res = _Const(math.copysign(math.inf, m0) if m0 else math.nan, 0.0 if m0 > 0 else (1.0 if m0 < 0 else math.nan))
        else:
            res = stats.ttest_1samp(share.to_numpy(), 0.5, alternative="greater")
        rows.append({"part": part, "participants": n, "mean_share": float(share.mean()),
                     "sd_share": float(share.std(ddof=1)), "t": float(res.statistic), "df": n - 1,
                     "p_one_sided": float(res.pvalue), "reject": bool(res.pvalue < alpha)})
    return pd.DataFrame(rows)


def mixed_logit(responses: pd.DataFrame, *, method: str, seed: int = 0) -> pd.DataFrame:
    """Mixed-effects logistic model per part: logit P(choose method) = β0 + u_participant + v_item.

    Fitted with statsmodels' ``BinomialBayesMixedGLM`` (variational Bayes, ``fit_vb``) with
    crossed random intercepts for participants and items. Reported: the posterior mean and
    SD of β0, the odds ratio exp(β0), a 95 % interval, and the random-effect SDs.
    """
    from statsmodels.genmod.bayes_mixed_glm import BinomialBayesMixedGLM

    d = responses[(responses["kind"] == "main")] if "kind" in responses else responses
    d = d[(d["left_cond"] == method) | (d["right_cond"] == method)].copy()
    d["y"] = (d["chosen_cond"] == method).astype(float)
    rows = []
    for part, g in d.groupby("part", sort=False):
        g = g.reset_index(drop=True)
        if g["participant"].nunique() < 2 or g["item"].nunique() < 2 or g["y"].nunique() < 2:
            continue  # a unanimous part (e.g. a reference everybody prefers) has no logit to fit
        np.random.seed(seed)  # fit_vb starts from fixed values; keep any internal draws reproducible
        model = BinomialBayesMixedGLM.from_formula(
            "y ~ 1", {"participant": "0 + C(participant)", "item": "0 + C(item)"}, g)
        fit = model.fit_vb()
        b, sd = float(fit.fe_mean[0]), float(fit.fe_sd[0])
        vc = np.exp(fit.vcp_mean)
        names = list(model.vcp_names)
        rows.append({"part": part, "responses": len(g), "beta0": b, "beta0_sd": sd, "odds_ratio": math.exp(b),
                     "or_lo": math.exp(b - 1.96 * sd), "or_hi": math.exp(b + 1.96 * sd),
                     "p_method": 1 / (1 + math.exp(-b)),
                     "sd_participant": float(vc[names.index("participant")]), "sd_item": float(vc[names.index("item")])})
    return pd.DataFrame(rows)
