"""Same-run A/B of the effect commands between two git revisions, whole process.

A refactor that should not change speed (issue 20's effect contract) is checked by running
the commands a user runs — ``stereofx fog``, ``bokeh`` and ``star`` on Motorcycle with its
ground-truth disparity given, so no matching — from revision A and from revision B,
interleaved (A, B, A, B, …) in one run, so the shared machine's load hits both alike; the
fastest run of each is the least loaded one, so its ratio is reported beside the medians'. Each
revision runs from its own ``git worktree`` with this checkout's virtual environment; the
outputs of the two are compared too (they should be the same image).

    .venv/bin/python benchmarks/ab.py --a cc9290e~1 --b HEAD
"""

from __future__ import annotations

import argparse
import datetime as _dt
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

#: the commands compared (arguments after the pair; ``{d}`` the disparity, ``{o}`` the output)
COMMANDS = {
    "fog": ["fog", "--disparity", "{d}", "-o", "{o}"],
    "bokeh": ["bokeh", "--disparity", "{d}", "--f-number", "1.4", "-o", "{o}"],
    "star": ["star", "--disparity", "{d}", "-o", "{o}"],
}


def _worktree(rev: str, into: Path) -> Path:
    path = into / rev.replace("/", "_").replace("~", "-")
    subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "--detach", str(path), rev], check=True,
                   stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    return path


def _run(tree: Path, args: list[str]) -> tuple[float, int]:
    env = {**os.environ, "PYTHONPATH": str(tree), "STEREOFX_QUIET": "1"}
    t0 = time.perf_counter()
    p = subprocess.run([sys.executable, "-m", "stereofx", *args], cwd=tree, env=env, capture_output=True, text=True)
    secs = time.perf_counter() - t0
    if p.returncode != 0:
        raise SystemExit(f"{tree.name}: stereofx {' '.join(args)} failed: {p.stderr.strip()[-300:]}")
    return secs, p.returncode


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--a", required=True, help="revision A (before)")
    ap.add_argument("--b", default="HEAD", help="revision B (after)")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--warmup", type=int, default=1,
                    help="uncounted runs of each command per revision first (each worktree compiles its own JIT cache)")
    ap.add_argument("--results", default=str(ROOT / "benchmarks" / "results" / "contract_ab.md"))
    args = ap.parse_args(argv)
    from evaluation.machine import machine_text
    from reference import io
    from reference.data import motorcycle

    work = Path(tempfile.mkdtemp(prefix="stereofx-ab-"))
    s = motorcycle()
    left, right, disp = work / "L.png", work / "R.png", work / "d.pfm"
    io.write_image(left, s.left)
    io.write_image(right, s.right)
    filled = np.where(np.isfinite(s.disparity), s.disparity, np.nanmin(s.disparity)).astype(np.float32)
    io.write_disparity(disp, filled)
    revs = {"A": args.a, "B": args.b}
    shas = {k: subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--short", v], capture_output=True, text=True,
                              check=True).stdout.strip() for k, v in revs.items()}
    trees = {k: _worktree(v, work) for k, v in revs.items()}
    load0 = os.getloadavg()
    times = {(c, k): [] for c in COMMANDS for k in revs}
    same = {}
    try:
        for c, tmpl in COMMANDS.items():
            for r in range(-args.warmup * 2, args.repeats):
                for k in ("A", "B") if r % 2 == 0 else ("B", "A"):
                    out = work / f"{c}_{k}.png"
                    a = [x.format(d=disp, o=out) for x in tmpl]
                    secs, _ = _run(trees[k], [a[0], str(left), str(right), *a[1:]])
                    if r >= 0:
                        times[(c, k)].append(secs)
            ia, ib = io.read_image(work / f"{c}_A.png", linear=False), io.read_image(work / f"{c}_B.png", linear=False)
            same[c] = float(np.abs(ia - ib).max() * 255.0)
            print(f"{c}: A {np.median(times[(c, 'A')]):.2f} s, B {np.median(times[(c, 'B')]):.2f} s", flush=True)
    finally:
        for t in trees.values():
            subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force", str(t)], check=False,
                           stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    load1 = os.getloadavg()
    now = _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    cmd = "python benchmarks/ab.py " + " ".join(argv if argv is not None else sys.argv[1:])
    lines = ["# Same-run A/B of the effect commands (issue 20: the effect contract)", "",
             f"- command: `{cmd.strip()}`", f"- date: {now}", f"- machine: {machine_text(load=False)}",
             f"- load average (1/5/15 min) at the start {load0[0]:.1f}/{load0[1]:.1f}/{load0[2]:.1f}, at the end "
             f"{load1[0]:.1f}/{load1[1]:.1f}/{load1[2]:.1f} (a shared machine: compare the ratio, not the seconds)",
             f"- A = `{args.a}` ({shas['A']}), B = `{args.b}` ({shas['B']}); each from its own git worktree with "
             "this checkout's virtual environment, interleaved A/B then B/A, "
             f"{args.repeats} counted runs each after {args.warmup} uncounted one(s); Motorcycle 741×500 with its ground-truth disparity given (holes filled), "
             "whole process (`python -m stereofx …`: start-up, imports, JIT cache, I/O, the effect)", "",
             "| command | A median (s) | B median (s) | B ÷ A (medians) | B ÷ A (fastest runs) | runs A | runs B | "
             "largest output difference (8-bit levels) |",
             "| --- | ---: | ---: | ---: | ---: | --- | --- | ---: |"]
    for c, tmpl in COMMANDS.items():
        ma, mb = np.median(times[(c, "A")]), np.median(times[(c, "B")])
        fmt = lambda v: ", ".join(f"{x:.2f}" for x in v)  # noqa: E731
        shown = " ".join(tmpl).replace("{d}", "d.pfm").replace("{o}", "out.png").split(" ", 1)
        lines.append(f"| `stereofx {shown[0]} L.png R.png {shown[1]}` | {ma:.2f} | "
                     f"{mb:.2f} | {mb / ma:.2f} | {min(times[(c, 'B')]) / min(times[(c, 'A')]):.2f} | {fmt(times[(c, 'A')])} | {fmt(times[(c, 'B')])} | {same[c]:.0f} |")
    Path(args.results).write_text("\n".join(lines) + "\n", encoding="utf-8")
    print(f"wrote {args.results}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
