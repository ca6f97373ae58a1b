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

The package, by concept: :mod:`~study.analysis.tables` (the two inputs),
:mod:`~study.analysis.thesis_tests` (the thesis' tests and their companions),
:mod:`~study.analysis.scales` (Bradley–Terry, Thurstone, JOD), :mod:`~study.analysis.quality`
(data quality, participation, sample sizes) and :mod:`~study.analysis.report` (the whole
analysis and its text and JSON forms); everything is importable from here.
"""

from .quality import participation_summary, power_binomial, power_items, quality
from .report import Analysis, _fmt_p, analyze, format_text, to_json  # _fmt_p: the study report uses it too
from .scales import bradley_terry, jod_analysis, scaling, thurstone
from .tables import (RESPONSE_REQUIRED, THESIS_TABLE, VOTE_COLUMNS, is_responses, read_table, responses_frame,
                     thesis_table, votes_from_responses)
from .thesis_tests import (PartTest, decisions_t, holm, item_table, mixed_logit, part_tests, participant_view,
                           wilson_interval)
