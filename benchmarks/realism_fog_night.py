"""Fresh lamp-lit night streets for the fog realism study (issue 23, ninth pass).

    python benchmarks/realism_fog_night.py [--seed 2000] [--count 6] [--spp 512] [--out DIR] [--tables FILE.md]

Renders ``count`` tele night streets (85 mm, 160×120) from ``seed`` with their fog references only
(Mitsuba volpath at ``spp``, two half-spp renders for the noise floor), then runs the realism study's
fog rows on them and writes its tables (markdown and csv beside it). The seventh–ninth passes' dev
scenes were seeds 20–25; the ninth pass' fresh held-out set is seeds 2000–2005 (≈ 60 s per scene to
render and ≈ 55 s per scene to score on 2 cores). At 64 spp the references are noisy enough that
the 8-bit clip favours a darker model (docs/fog.md): use ≥ 256.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def main(argv=None) -> int:
    from evaluation.realism import run_realism, write_tables
    from reference.errors import StereofxError
    from synth.dataset import generate_scene
    from synth.scenes import build_scene

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seed", type=int, default=2000)
    ap.add_argument("--count", type=int, default=6)
    ap.add_argument("--spp", type=int, default=512)
    ap.add_argument("--out", type=Path, default=Path("out/realism_night"))
    ap.add_argument("--tables", type=Path, default=None, help="where the tables go (default OUT/realism.md)")
    a = ap.parse_args(argv)
    try:
        if a.count < 1 or a.spp < 2:
            raise StereofxError(f"--count must be ≥ 1 and --spp ≥ 2, got {a.count} and {a.spp}")
        opt = {"lens": "tele"}
        folders = []
        for seed in range(a.seed, a.seed + a.count):
            folder = a.out / f"night_street-{seed:05d}"
            folders.append(folder)
            if (folder / "meta.json").exists():
                continue  # rendered by an earlier run
            t = time.perf_counter()
            refs = [r for r in build_scene("night_street", seed=seed, width=160, height=120, **opt)["references"]
                    if r["effect"] == "fog"]
            generate_scene(folder, family="night_street", seed=seed, width=160, height=120, spp=a.spp,
                           scene_options=opt, references=refs)
            print(f"rendered {folder.name} in {time.perf_counter() - t:.0f} s", flush=True)
        rows, notes = run_realism(folders, effects=["fog"])
        out = a.tables or a.out / "realism.md"
        write_tables(rows, out, notes=notes)
        print(f"wrote {out} and {out.with_suffix('.csv')}")
    except StereofxError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
