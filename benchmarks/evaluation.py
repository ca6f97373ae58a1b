"""Speed of every stage next to its peers (OpenCV SGBM and ximgproc filters, a 2-D scatter
bokeh, the thesis' times), measured in one run; writes benchmarks/results/perf.md.

    .venv/bin/python benchmarks/evaluation.py            # full 741×500 Motorcycle
    .venv/bin/python benchmarks/evaluation.py --quick    # half size
    .venv/bin/python benchmarks/evaluation.py --screenshot out/quick/report.html   # docs/img/report*.png

Same as ``stereofx bench --perf``. ``--screenshot`` opens a benchmark report in headless
Chromium (Debian's, through Playwright) and saves its top — the excluded-pairs warning and
the answer table — as ``docs/img/report-answer.png``, the page's first screen as
``docs/img/report.png`` and the first image grid (with its error maps) as
``docs/img/report-grid.png``.
"""

import argparse
import sys
from pathlib import Path

# this file is named like the package it benchmarks: keep its folder off the import path
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != Path(__file__).resolve().parent]

from evaluation.perf import run_perf  # noqa: E402

CHROMIUM_ARGS = ["--no-sandbox", "--disable-gpu", "--disable-background-networking", "--no-first-run"]


def screenshot(report: Path, out: Path) -> list[Path]:
    """Screenshots of a report page (module doc)."""
    import shutil

    from playwright.sync_api import sync_playwright

    chromium = shutil.which("chromium")
    if not chromium:
        raise SystemExit("Debian's chromium is needed (scripts/setup.sh installs it)")
    out.mkdir(parents=True, exist_ok=True)
    done = []
    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=chromium, args=CHROMIUM_ARGS, headless=True)
        try:
            page = browser.new_page(viewport={"width": 1280, "height": 900})
            page.goto(Path(report).resolve().as_uri())
            page.screenshot(path=str(out / "report.png"))
            done.append(out / "report.png")
            # the warning (if any) and the answer table with its note
            top = page.locator("h2#answer")
            box = top.bounding_box()
            first = page.locator("div.warn").first
            y0 = first.bounding_box()["y"] if first.count() else box["y"]
            table = page.locator("table.answer")
            tb = table.bounding_box()
            note = page.locator("table.answer + p").bounding_box()
            y1 = (note or tb)["y"] + (note or tb)["height"]
            page.screenshot(path=str(out / "report-answer.png"), full_page=True,
                            clip={"x": 0, "y": max(0, y0 - 8), "width": 1280, "height": y1 - y0 + 16})
            done.append(out / "report-answer.png")
            grid = page.locator("table.grid").first
            if grid.count():
                grid.screenshot(path=str(out / "report-grid.png"))
                done.append(out / "report-grid.png")
        finally:
            browser.close()
    return done


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="half-size pair")
    ap.add_argument("--repeat", type=int, default=3, help="timed runs per stage after a warm-up (best is kept)")
    ap.add_argument("--screenshot", metavar="REPORT", help="screenshot this report.html into --img instead")
    ap.add_argument("--img", default=str(Path(__file__).resolve().parents[1] / "docs" / "img"),
                    help="folder for --screenshot's PNGs (default docs/img)")
    a = ap.parse_args()
    if a.screenshot:
        for p in screenshot(Path(a.screenshot), Path(a.img)):
            print(p)
    else:
        print(run_perf(quick=a.quick, repeat=a.repeat, write_repo_copy=True))
