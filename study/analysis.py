"""Analysis of 2AFC studies: the thesis' tests (SPEC.md §8, thesis §7.3) and what a study needs beyond them.

Two kinds of input:

* **responses** (one row per answer, as the server stores and exports them): columns
  ``participant, part, item, kind, left_cond, right_cond, chosen_side, chosen_cond, rt_ms``;
* **vote tables** (accumulated, like the thesis' Table 7.1): columns
  ``part, item, cond_a, cond_b, votes_a, votes_b``.

From either: the per-item table (x, y, Δ = x − y, eq. (7.2)), the thesis' one-sample one-sided
t-test on the ten Δ of each part (H0: µ ≤ 0 — the thesis' "µ ≥ 0 … accept" is an erratum —
sample standard deviation, ddof = 1; eq. (7.4)), the "participant as a sample" view (each of the
n decisions on an item a ±1 sample), exact binomial tests per item with Holm correction,
sign and Wilcoxon signed-rank tests on Δ, Wilson score intervals, and Bradley–Terry and
Thurstone (Case V) scales with bootstrap intervals. From responses only: a mixed-effects
logistic model with crossed random participant and item effects, side bias, fast responders,
inconsistent participants (repeats with sides swapped) and catch-trial failures.
:func:`power_binomial` and :func:`power_items` plan sample sizes.

References
----------
Wilson, E. B. (1927). Probable inference, the law of succession, and statistical inference. JASA 22.
Holm, S. (1979). A simple sequentially rejective multiple test procedure. Scand. J. Statist. 6.
Bradley, R. A., Terry, M. E. (1952). Rank analysis of incomplete block designs. Biometrika 39.
Hunter, D. R. (2004). MM algorithms for generalized Bradley–Terry models. Ann. Statist. 32.
Thurstone, L. L. (1927). A law of comparative judgment. Psychol. Rev. 34; Mosteller, F. (1951), Psychometrika 16.
"""

from __future__ import annotations

import io
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd
from scipy import stats

from reference.errors import StereofxError

RESPONSE_REQUIRED = ("participant", "part", "item", "left_cond", "right_cond", "chosen_side", "chosen_cond")
VOTE_COLUMNS = ("part", "item", "cond_a", "cond_b", "votes_a", "votes_b")
THESIS_TABLE = Path(__file__).with_name("data") / "thesis_table_7_1.csv"


# --------------------------------------------------------------------------- loading
def read_table(path: str | Path) -> pd.DataFrame:
    """Read a responses CSV or a vote-table CSV (``#`` lines are comments)."""
    path = Path(path)
    if not path.is_file():
        raise StereofxError(f"no such file: {path}")
    try:
        df = pd.read_csv(path, comment="#", dtype={"item": str, "participant": str})
    except (pd.errors.ParserError, UnicodeDecodeError, pd.errors.EmptyDataError) as exc:
        raise StereofxError(f"{path} is not a readable CSV: {exc}") from None
    if not (set(VOTE_COLUMNS) <= set(df.columns) or set(RESPONSE_REQUIRED) <= set(df.columns)):
        raise StereofxError(f"{path} has columns {list(df.columns)}; expected a vote table "
                            f"({', '.join(VOTE_COLUMNS)}) or responses ({', '.join(RESPONSE_REQUIRED)})")
    return df


def is_responses(df: pd.DataFrame) -> bool:
    return set(RESPONSE_REQUIRED) <= set(df.columns)


def thesis_table() -> pd.DataFrame:
    """The thesis' Table 7.1 as a vote table (59 participants; parts bokeh, fog, star)."""
    return read_table(THESIS_TABLE)


def responses_frame(rows: list[dict]) -> pd.DataFrame:
    """Responses as exported by the server (list of dicts) → DataFrame."""
    if not rows:
        raise StereofxError("the database holds no responses yet")
    df = pd.DataFrame(rows)
    df["item"] = df["item"].astype(str)
    return df


def votes_from_responses(df: pd.DataFrame, *, method: str | None = None) -> pd.DataFrame:
    """Accumulate main-trial responses into a vote table (``method`` first in each pair when present)."""
    d = df[df["kind"] == "main"] if "kind" in df.columns else df
    if d.empty:
        raise StereofxError("no main-trial responses to analyse")
    rows = {}
    for r in d.itertuples(index=False):
        a, b = _orient(r.left_cond, r.right_cond, method)
        key = (r.part, str(r.item), a, b)
        va, vb = rows.get(key, (0, 0))
        rows[key] = (va + (r.chosen_cond == a), vb + (r.chosen_cond == b))
    out = pd.DataFrame([(*k, v[0], v[1]) for k, v in rows.items()], columns=list(VOTE_COLUMNS))
    order = {p: i for i, p in enumerate(dict.fromkeys(d["part"]))}
    out["_o"] = out["part"].map(order)
    out["_i"] = pd.to_numeric(out["item"], errors="coerce")
    return out.sort_values(["_o", "_i", "item", "cond_a", "cond_b"]).drop(columns=["_o", "_i"]).reset_index(drop=True)


def _orient(a: str, b: str, method: str | None) -> tuple[str, str]:
    if method is not None and b == method:
        return b, a
    if method is not None and a == method:
        return a, b
    return (a, b) if a <= b else (b, a)


# --------------------------------------------------------------------------- statistics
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


def bradley_terry(wins: np.ndarray, *, iterations: int = 1000, tol: float = 1e-10, prior: float = 0.5) -> np.ndarray:
    """Bradley–Terry strengths by Hunter's (2004) MM algorithm; returns log-strengths, mean 0.

    Parameters
    ----------
    wins : (K, K) array
        ``wins[i, j]`` = times condition i was chosen over j.
    prior : float
        Pseudo-wins added in both directions of every compared pair (0 = plain maximum likelihood,
        which diverges when a condition always wins).
    """
    w = np.asarray(wins, dtype=float).copy()
    k = w.shape[0]
    compared = (w + w.T) > 0
    np.fill_diagonal(compared, False)
    w[compared] += prior  # a symmetric pseudo-count keeps a never-beaten condition finite
    n = w + w.T
    total = w.sum(axis=1)
    p = np.ones(k)
    for _ in range(iterations):
        den = (n / (p[:, None] + p[None, :]) * compared).sum(axis=1)
        new = np.where(den > 0, total / np.where(den > 0, den, 1), p)
        new /= np.exp(np.mean(np.log(new)))
        if np.max(np.abs(new - p)) < tol:
            p = new
            break
        p = new
    lg = np.log(p)
    return lg - lg.mean()


def thurstone(wins: np.ndarray) -> np.ndarray:
    """Thurstone Case V scale by Mosteller's method: mean of probit(P[i beats j]); mean 0."""
    w = np.asarray(wins, dtype=float)
    n = w + w.T
    with np.errstate(invalid="ignore", divide="ignore"):
        p = np.where(n > 0, (w + 0.5) / (n + 1.0), 0.5)
    np.fill_diagonal(p, 0.5)
    z = stats.norm.ppf(p)
    s = z.mean(axis=1)
    return s - s.mean()


def _vote_wins(g: pd.DataFrame) -> tuple[list[str], list[tuple[int, int, int, int]], np.ndarray]:
    """A vote table's conditions, its pairs as ``(i, j, votes_i, votes_j)`` and the win matrix
    (``wins[i, j]``: times ``i`` was chosen over ``j``)."""
    conds = sorted(set(g["cond_a"]) | set(g["cond_b"]))
    ix = {c: i for i, c in enumerate(conds)}
    pairs = [(ix[a], ix[b], int(va), int(vb)) for a, b, va, vb in
             zip(g["cond_a"], g["cond_b"], g["votes_a"], g["votes_b"])]
    wins = np.zeros((len(conds), len(conds)))
    for i, j, va, vb in pairs:
        wins[i, j] += va
        wins[j, i] += vb
    return conds, pairs, wins


def _resampled_wins(pairs, n: int, rng: np.random.Generator) -> np.ndarray:
    """One bootstrap draw of a vote table's win matrix: each pair's votes resampled binomially
    (a vote table has no observers to resample)."""
    w = np.zeros((n, n))
    for i, j, va, vb in pairs:
        k = rng.binomial(va + vb, va / (va + vb)) if va + vb else 0
        w[i, j] += k
        w[j, i] += va + vb - k
    return w


def scaling(df: pd.DataFrame, *, bootstrap: int = 1000, seed: int = 0, confidence: float = 0.95) -> pd.DataFrame:
    """Bradley–Terry and Thurstone scales per part with bootstrap percentile intervals.

    ``df`` is responses (bootstrap resamples participants) or a vote table (bootstrap
    resamples each pair's votes binomially).
    """
    rng = np.random.default_rng(seed)
    rows = []
    if is_responses(df):
        d = df[df["kind"] == "main"] if "kind" in df.columns else df
        groups = d.groupby("part", sort=False)
    else:
        groups = df.groupby("part", sort=False)
    for part, g in groups:
        if is_responses(df):
            conds = sorted(set(g["left_cond"]) | set(g["right_cond"]))
            ix = {c: i for i, c in enumerate(conds)}
            loser = np.where(g["chosen_cond"] == g["left_cond"], g["right_cond"], g["left_cond"])
            wi = g["chosen_cond"].map(ix).to_numpy()
            li = pd.Series(loser).map(ix).to_numpy()
            parts = g["participant"].to_numpy()
            uniq, inv = np.unique(parts, return_inverse=True)
            per = np.zeros((uniq.size, len(conds), len(conds)))
            np.add.at(per, (inv, wi, li), 1)
            wins = per.sum(axis=0)

            def draw():
                return per[rng.integers(0, uniq.size, uniq.size)].sum(axis=0)
        else:
            conds, pairs, wins = _vote_wins(g)

            def draw():
                return _resampled_wins(pairs, len(conds), rng)
        bt, th = bradley_terry(wins), thurstone(wins)
        boots_bt = np.array([bradley_terry(draw(), iterations=200, tol=1e-8) for _ in range(bootstrap)]) if bootstrap else None
        q = [(1 - confidence) / 2 * 100, (1 + confidence) / 2 * 100]
        for i, c in enumerate(conds):
            row = {"part": part, "condition": c, "bt_log_strength": bt[i], "thurstone": th[i]}
            if boots_bt is not None:
                lo, hi = np.percentile(boots_bt[:, i], q)
                row.update({"bt_lo": lo, "bt_hi": hi})
            rows.append(row)
    return pd.DataFrame(rows)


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


def _per_observer(g: pd.DataFrame, conds: list[str], observers: list[str]) -> np.ndarray:
    """(P, K, K) counts: ``[p, i, j]`` = times observer p chose condition i over j in ``g``."""
    ix = {c: i for i, c in enumerate(conds)}
    ox = {o: i for i, o in enumerate(observers)}
    per = np.zeros((len(observers), len(conds), len(conds)))
    loser = np.where(g["chosen_cond"] == g["left_cond"], g["right_cond"], g["left_cond"])
    np.add.at(per, (g["participant"].map(ox).to_numpy(), g["chosen_cond"].map(ix).to_numpy(),
                    pd.Series(loser).map(ix).to_numpy()), 1)
    return per


def jod_analysis(df: pd.DataFrame, *, bootstrap: int = 1000, seed: int = 0, confidence: float = 0.95,
                 screen: bool = True, outlier_iqr: float | None = None) -> tuple[pd.DataFrame, pd.DataFrame | None]:
    """JOD scale per part (conditions pooled over items) with observer screening and bootstrap intervals.

    From responses: pwcmp's outlier analysis (:func:`study.scaling.screen_observers`, the
    part's items as scenes) flags observers; the scale is fitted on the others, with percentile
    intervals over resampled observers. From a vote table: no screening; each pair's votes
    are resampled binomially. Returns ``(jod, observers)``: columns part, condition, jod, jod_lo,
    jod_hi, observers, outliers_removed; and per participant and part their mean log-likelihood,
    distance and outlier flag (None for a vote table).
    """
    from study.scaling import jod_bootstrap, jod_scale, screen_observers

    rng = np.random.default_rng(seed)
    rows, obs_rows = [], []
    q = [(1 - confidence) / 2 * 100, (1 + confidence) / 2 * 100]
    resp = is_responses(df)
    d = (df[df["kind"] == "main"] if "kind" in df.columns else df) if resp else df
    for part, g in d.groupby("part", sort=False):
        if resp:
            conds = sorted(set(g["left_cond"]) | set(g["right_cond"]))
            observers = sorted(g["participant"].unique())
            per = _per_observer(g, conds, observers)
            keep = np.ones(len(observers), bool)
            if screen and len(observers) >= 3:
                scenes = [_per_observer(gi, conds, observers) for _, gi in g.groupby("item", sort=False)]
                scr = screen_observers(scenes) if outlier_iqr is None else screen_observers(scenes,
                                                                                             threshold=outlier_iqr)
                keep = ~scr["outlier"]
                obs_rows += [{"part": part, "participant": o, "loglik_per_comparison": scr["loglik"][i],
                              "dist_iqr": scr["dist"][i], "outlier": bool(scr["outlier"][i])}
                             for i, o in enumerate(observers)]
            try:
                res = jod_bootstrap(per[keep], bootstrap=bootstrap, seed=rng, confidence=confidence)
            except StereofxError:
                continue
            lo, hi = res.get("lo"), res.get("hi")
            n_obs, removed = int(keep.sum()), int((~keep).sum())
        else:
            conds, pairs, wins = _vote_wins(g)
            res = {"jod": jod_scale(wins)}
            lo = hi = None
            if bootstrap:
                samples = [jod_scale(_resampled_wins(pairs, len(conds), rng)) for _ in range(bootstrap)]
                lo, hi = np.percentile(samples, q[0], axis=0), np.percentile(samples, q[1], axis=0)
            n_obs, removed = None, 0
        for c, i in zip(conds, range(len(conds))):
            rows.append({"part": part, "condition": c, "jod": float(res["jod"][i]),
                         "jod_lo": float(lo[i]) if lo is not None else np.nan,
                         "jod_hi": float(hi[i]) if hi is not None else np.nan,
                         "observers": n_obs, "outliers_removed": removed})
    return pd.DataFrame(rows), (pd.DataFrame(obs_rows) if resp and obs_rows else None)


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


# --------------------------------------------------------------------------- one call
@dataclass
class Analysis:
    votes: pd.DataFrame
    items: pd.DataFrame
    parts: list[PartTest]
    scaling: pd.DataFrame
    responses: pd.DataFrame | None = None
    participants: pd.DataFrame | None = None
    mixed: pd.DataFrame | None = None
    quality: dict | None = None
    method: str | None = None
    notes: list[str] = field(default_factory=list)
    jod: pd.DataFrame | None = None
    observers: pd.DataFrame | None = None
    metrics: dict | None = None
    participation: dict | None = None


def analyze(data: pd.DataFrame, *, method: str | None = None, alpha: float = 0.005, bootstrap: int = 1000,
            seed: int = 0, fast_ms: float = 500.0, mixed: bool = True, scores: pd.DataFrame | None = None,
            participation: dict | None = None, screen: bool = True, outlier_iqr: float | None = None) -> Analysis:
    """Run every analysis that the data allows.

    Parameters
    ----------
    data : DataFrame
        Responses or a vote table (see module docstring).
    method : str, optional
        The condition that is "ours" (Δ = votes for it − votes against). Default: the
        study's ``method``, else ``cond_a`` of a vote table, else the most frequent condition.
    alpha : float
        Level of the thesis' one-sided t-test (0.005 in the thesis).
    scores : DataFrame, optional
        :func:`study.metrics.read_scores` of the study: adds the metric-vs-vote analysis.
    participation : dict, optional
        :meth:`study.storage.Storage.participation`: complete, incomplete, returned, excluded.
    screen : bool
        Screen observers (pwcmp's outlier analysis) before the JOD scale.
    outlier_iqr : float, optional
        The screening's threshold (default :data:`study.scaling.OUTLIER_IQR`).
    """
    notes = []
    if is_responses(data):
        responses = data.copy()
        responses["item"] = responses["item"].astype(str)
        if method is None:
            main = responses[responses["kind"] == "main"] if "kind" in responses else responses
            method = pd.concat([main["left_cond"], main["right_cond"]]).value_counts().index[0]
        votes = votes_from_responses(responses, method=method)
    else:
        responses = None
        votes = data[list(VOTE_COLUMNS)].copy()
        votes["item"] = votes["item"].astype(str)
        if method is None:
            method = str(votes["cond_a"].iloc[0])
        flip = (votes["cond_b"] == method).to_numpy()
        if flip.any():
            for a_col, b_col in (("cond_a", "cond_b"), ("votes_a", "votes_b")):
                a_val, b_val = votes[a_col].to_numpy().copy(), votes[b_col].to_numpy().copy()
                votes[a_col] = np.where(flip, b_val, a_val)
                votes[b_col] = np.where(flip, a_val, b_val)
        notes.append("vote table: participant-level analyses (participant view, mixed model, side bias, "
                     "fast and inconsistent responders) need per-response data")
    items = item_table(votes)
    res = Analysis(votes=votes, items=items, parts=part_tests(items, alpha=alpha),
                   scaling=scaling(responses if responses is not None else votes, bootstrap=bootstrap, seed=seed),
                   responses=responses, method=method, notes=notes)
    res.jod, res.observers = jod_analysis(responses if responses is not None else votes, bootstrap=bootstrap,
                                          seed=seed, screen=screen, outlier_iqr=outlier_iqr)
    if scores is not None:
        if responses is None:
            notes.append("metric-vs-vote analysis needs per-response data")
        else:
            from study.metrics import metric_vs_votes

            res.metrics = metric_vs_votes(responses, scores, bootstrap=min(bootstrap, 500), seed=seed)
    if participation is not None:
        res.participation = participation_summary(participation)
    if responses is not None:
        res.participants = participant_view(responses, method=method, alpha=alpha)
        if mixed:
            res.mixed = mixed_logit(responses, method=method, seed=seed)
        res.quality = quality(responses, fast_ms=fast_ms)
    return res


def _fmt_p(p: float) -> str:
    return "nan" if p != p else (f"{p:.2e}" if p < 1e-3 else f"{p:.4f}")


def format_text(a: Analysis) -> str:
    """Plain-text report of an :class:`Analysis` (what ``stereofx study analyze`` prints)."""
    out = io.StringIO()
    w = out.write
    w(f"Method condition: {a.method}\n\n")
    w("Per-item table (Table 7.1): x = votes for cond_a, y = votes for cond_b, delta = x - y (eq. 7.2);\n"
      "exact two-sided binomial test, Holm-corrected over all items; Wilson 95 % interval of x/n;\n"
      "t_dec = each decision as a sample (thesis' alternative viewpoint), one-sided\n\n")
    w(f"{'part':<8}{'item':>5} {'cond_a':>10} {'cond_b':>10}{'x':>5}{'y':>5}{'delta':>7}{'x/n':>7}"
      f"{'wilson95':>15}{'p_binom':>10}{'p_holm':>10}{'t_dec':>8}  verdict\n")
    for r in a.items.itertuples(index=False):
        w(f"{r.part:<8}{r.item:>5} {r.cond_a[:10]:>10} {r.cond_b[:10]:>10}{r.x:>5}{r.y:>5}{r.delta:>7}"
          f"{r.share_a:>7.2f}   [{r.wilson_lo:.2f}, {r.wilson_hi:.2f}]{_fmt_p(r.p_binom):>10}{_fmt_p(r.p_holm):>10}"
          f"{r.t_decisions:>8.2f}  {r.verdict}\n")
    worse = a.items[a.items["verdict"] == "cond_a WORSE"]
    if len(worse):
        w("\nItems significantly WORSE for the method (Holm-corrected): " +
          ", ".join(f"{r.part} item {r.item} ({r.x}:{r.y})" for r in worse.itertuples()) + "\n")
    w("\nPer part: one-sample one-sided t-test on delta (H0: mu <= 0; sample SD, ddof = 1; eq. 7.3-7.4)\n")
    w(f"{'part':<10}{'n':>3}{'mean':>8}{'sd':>8}{'t':>8}{'df':>4}{'p':>10}{'t_crit':>8}  {'H0':<10}"
      f"{'t(ddof=0)':>10}{'sign p':>10}{'wilcoxon p':>12}\n")
    for t in a.parts:
        w(f"{t.part:<10}{t.n_items:>3}{t.mean_delta:>8.1f}{t.sd_delta:>8.2f}{t.t:>8.2f}{t.df:>4}{_fmt_p(t.p_one_sided):>10}"
          f"{t.t_critical:>8.2f}  {'rejected' if t.reject else 'kept':<10}{t.t_population_sd:>10.2f}"
          f"{_fmt_p(t.sign_p):>10}{_fmt_p(t.wilcoxon_p):>12}\n")
    for t in a.parts:
        w(f"t = {t.t:.2f} ({t.part})\n")
    if a.participants is not None and len(a.participants):
        w("\nParticipant as a sample (share of method choices per participant, one-sided t vs 0.5):\n")
        w(a.participants.to_string(index=False, float_format=lambda v: f"{v:.4g}") + "\n")
    if a.mixed is not None and len(a.mixed):
        w("\nMixed-effects logistic model (BinomialBayesMixedGLM, VB; random participant and item intercepts):\n")
        w(a.mixed.to_string(index=False, float_format=lambda v: f"{v:.4g}") + "\n")
    if len(a.scaling):
        w("\nScaling (Bradley-Terry log-strength with bootstrap 95 % interval; Thurstone Case V):\n")
        w(a.scaling.to_string(index=False, float_format=lambda v: f"{v:.3f}") + "\n")
    if a.jod is not None and len(a.jod):
        w("\nJOD scale (Thurstone Case V, 1 JOD = 75 % prefer; pwcmp's units; first condition of each part = 0;"
          " observers screened by pwcmp's outlier analysis; bootstrap 95 % interval):\n")
        w(a.jod.to_string(index=False, float_format=lambda v: f"{v:.3f}") + "\n")
        if a.observers is not None and a.observers["outlier"].any():
            o = a.observers[a.observers["outlier"]]
            w("Outlier observers (removed before the JOD scale): " +
              ", ".join(f"{r.participant} ({r.part}, {r.dist_iqr:.1f} IQR)" for r in o.itertuples()) + "\n")
    if a.metrics is not None:
        w("\nMetrics against votes (every pair shown: quality difference of the metric vs share of votes and JOD "
          "difference; Spearman rho within items (rho, rho_jod) and over all pairs (rho_pooled); bootstrap 95 % "
          "interval over participants and items):\n")
        w(a.metrics["metrics"].to_string(index=False, float_format=lambda v: f"{v:.3f}") + "\n")
        w(f"Best predictor of the votes: {a.metrics['best']} ({len(a.metrics['pairs'])} pairs)\n")
    if a.participation is not None:
        p = a.participation
        w(f"\nParticipation: {p['started']} started, {p['complete']} complete, {p['incomplete']} incomplete, "
          f"{p['returned']} returned; {p['excluded']} excluded by viewing rules"
          + (f" ({', '.join(f'{k}: {v}' for k, v in p['excluded_by_rule'].items())})" if p["excluded_by_rule"] else "")
          + "\n")
        if "viewing" in p:
            v = p["viewing"]
            w(f"Viewing conditions ({v['reported']} reported): input {v['input']}, browsers {v['browser']}, viewport "
              f"width {v['viewport_width_px'][0]}-{v['viewport_width_px'][1]} px, screen width "
              f"{v['screen_width_px'][0]}-{v['screen_width_px'][1]} px, device pixel ratio "
              f"{v['device_pixel_ratio'][0]:g}-{v['device_pixel_ratio'][1]:g}\n")
    if a.quality is not None:
        q = a.quality
        s = q["side"]
        w(f"\nSide bias: {s['left_share']:.3f} of {s['responses']} responses chose the left image (p = {_fmt_p(s['p'])});"
          f" {len(q['side_biased'])} participant(s) side-biased at 1 %\n")
        if "fast" in q:
            w(f"Fast responders (median RT < threshold): {len(q['fast'])}; overall median RT {q['rt_median_ms']:.0f} ms\n")
        if "consistency" in q:
            w(f"Repeats with sides swapped: consistency {q['consistency']:.3f}; inconsistent participants: "
              f"{len(q['inconsistent'])}\n")
        if "catch_pass_rate" in q:
            w(f"Catch trials: pass rate {q['catch_pass_rate']:.3f}; participants who failed one: {len(q['catch_failed'])}\n")
    for n in a.notes:
        w(f"\nnote: {n}\n")
    return out.getvalue()


def _records(df: pd.DataFrame | None) -> list[dict] | None:
    if df is None:
        return None
    out = []
    for rec in df.to_dict(orient="records"):
        out.append({k: (None if isinstance(v, float) and not math.isfinite(v) else
                        (v.item() if isinstance(v, np.generic) else v)) for k, v in rec.items()})
    return out


def to_json(a: Analysis) -> dict:
    """The analysis as plain JSON-able data (NaN/inf become null)."""
    from dataclasses import asdict

    q = None
    if a.quality is not None:
        q = {k: (_records(v) if isinstance(v, pd.DataFrame) else v) for k, v in a.quality.items()}
    parts = [{k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in asdict(t).items()}
             for t in a.parts]
    metrics = None
    if a.metrics is not None:
        metrics = {"best": a.metrics["best"], "metrics": _records(a.metrics["metrics"]),
                   "pairs": _records(a.metrics["pairs"])}
    return {"method": a.method, "items": _records(a.items), "parts": parts, "scaling": _records(a.scaling),
            "participants": _records(a.participants), "mixed": _records(a.mixed), "quality": q, "notes": a.notes,
            "jod": _records(a.jod), "observers": _records(a.observers), "metrics_vs_votes": metrics,
            "participation": a.participation}
