"""The two kinds of input of a 2AFC analysis — responses (one row per answer) and vote tables (like
the thesis' Table 7.1) — reading them and turning responses into votes."""

from __future__ import annotations

from pathlib import Path

import pandas as pd

from reference.errors import StereofxError


RESPONSE_REQUIRED = ("participant", "part", "item", "left_cond", "right_cond", "chosen_side", "chosen_cond")


VOTE_COLUMNS = ("part", "item", "cond_a", "cond_b", "votes_a", "votes_b")


THESIS_TABLE = Path(__file__).resolve().parents[1] / "data" / "thesis_table_7_1.csv"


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
