"""The whole analysis of a study (:func:`analyze` → :class:`Analysis`) and its text and JSON forms."""

from __future__ import annotations

import io
import math
from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from .quality import participation_summary, quality
from .scales import jod_analysis, scaling
from .tables import VOTE_COLUMNS, is_responses, votes_from_responses
from .thesis_tests import PartTest, item_table, mixed_logit, part_tests, participant_view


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
