"""The physical fog's error with estimated depth, split into its terms (issue 23).

    python benchmarks/fog_terms.py SCENE_DIR [SCENE_DIR ...] [--refine NAME] [--light] [--out FILE.md]

Each SCENE_DIR is a synth scene folder (``stereofx synth``) with fog references, or a folder of
them. For every fog reference: the physical fog on the exact depth and on the depth its command
computes, and the PSNR after putting each term of one render into the other
(:mod:`evaluation.realism.fog_terms`). Prints a markdown table (per scene, then the mean per family).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def main(argv=None) -> int:
    import numpy as np

    from evaluation.realism import _scene_folders
    from evaluation.realism.fog_terms import LIGHT_ROWS, TERM_ROWS, physical_term_split
    from reference.errors import StereofxError

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("scenes", nargs="+", type=Path, help="synth scene folders (or folders of them)")
    ap.add_argument("--refine", help="the estimated depth's refinement (default: the physical fog command's)")
    ap.add_argument("--light", action="store_true",
                    help="also the exact depth with the sun, the sky or both estimated from the image")
    ap.add_argument("--out", type=Path, help="also write the table to this file")
    a = ap.parse_args(argv)
    from reference.refine import REFINERS

    if a.refine is not None and a.refine not in REFINERS:
        print(f"error: unknown refinement {a.refine!r}; choose from {', '.join(sorted(REFINERS))}", file=sys.stderr)
        return 2
    try:
        folders = _scene_folders(a.scenes)
    except StereofxError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    if not folders:
        print("error: no scene folder (meta.json) found under " + ", ".join(map(str, a.scenes)), file=sys.stderr)
        return 2
    t0 = time.perf_counter()
    rows = []
    for i, f in enumerate(folders, 1):
        try:
            got = physical_term_split(f, refine=a.refine, light=a.light)
        except StereofxError as exc:
            print(f"[{i}/{len(folders)}] {f.name}: skipped ({exc})", file=sys.stderr)
            continue
        rows += got
        print(f"[{i}/{len(folders)}] {f.name}: {len(got) // (len(TERM_ROWS) + a.light * len(LIGHT_ROWS))} fog reference(s), "
              f"{time.perf_counter() - t0:.0f} s", file=sys.stderr, flush=True)
    if not rows:
        print("error: no scene had a fog reference and a right image", file=sys.stderr)
        return 2
    names = TERM_ROWS + (LIGHT_ROWS if a.light else ())
    keys = sorted({(r["family"], r["scene"], r["reference"]) for r in rows})
    val = {(r["family"], r["scene"], r["reference"], r["row"]): r["psnr_db"] for r in rows}
    head = "| row | " + " | ".join(f"{s} {ref}" for _, s, ref in keys) + " |"
    lines = [head, "|---|" + "---:|" * len(keys)]
    for row in names:
        lines.append(f"| {row} | " + " | ".join(f"{val[k + (row,)]:.2f}" for k in keys) + " |")
    fams = sorted({k[0] for k in keys})
    lines += ["", "| row | " + " | ".join(f"{f} (mean of {sum(k[0] == f for k in keys)})" for f in fams) + " |",
              "|---|" + "---:|" * len(fams)]
    for row in names:
        lines.append(f"| {row} | " + " | ".join(
            f"{np.mean([val[k + (row,)] for k in keys if k[0] == f]):.2f}" for f in fams) + " |")
    text = "\n".join(lines) + "\n"
    print(text)
    if a.out:
        a.out.write_text(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
