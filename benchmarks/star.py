"""Star-effect speed: highlight registration, star rendering and physical textures, with peers.

Run:  .venv/bin/python benchmarks/star.py [--width 3000 --height 2000 --lights 400 --repeat 5]

Goal (issue 6): ≤ 0.3 s at 3000×2000 for registration + rendering (depth excluded; the
thesis needed ~3 s for everything), ≤ 0.5 s to generate a physical texture. Peers, timed
in the same run on the same input:

- registration: scikit-image's ``label`` (4-connectivity) + ``regionprops`` (bbox,
  centroid, coordinates) with the same shape filter — the standard Python way;
- rendering: one ``scipy.signal.fftconvolve`` of the HDR point image with a single star
  texture (what a uniform-size, filter-like star needs; it cannot vary size per star);
- texture: zero-padded ``numpy.fft.fft2`` per wavelength (the textbook |FFT(pupil)|²),
  with the padding that gives the same angular scale, vs our matrix Fourier transform.

Writes ``benchmarks/results/star.md``.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from datetime import datetime, timezone
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
os.environ.setdefault("STEREOFX_QUIET", "1")


def night_scene(width: int, height: int, lights: int, seed: int = 0):
    """A synthetic night street: dark noisy background, clipped lamps of several colours and
    radii with coloured fringes, some large clipped windows, and a disparity map falling
    with height (ground plane) plus nearer blocks."""
    rng = np.random.default_rng(seed)
    img = (0.01 + 0.02 * rng.random((height, width, 3))).astype(np.float32)
    disp = np.linspace(5.0, 0.08 * width, height, dtype=np.float32)[:, None].repeat(width, axis=1)
    palette = [(1.0, 0.55, 0.1), (1.0, 0.1, 0.05), (0.1, 1.0, 0.3), (0.6, 0.7, 1.0), (1.0, 0.85, 0.5)]
    r_max = 0.03 * width
    for _ in range(lights):
        r = rng.uniform(2.5, min(r_max * 0.9, 12.0))
        x, y = rng.uniform(r + 3, width - r - 3), rng.uniform(r + 3, height - r - 3)
        x0, x1, y0, y1 = int(x - r - 3), int(x + r + 4), int(y - r - 3), int(y + r + 4)
        yy, xx = np.mgrid[y0:y1, x0:x1]
        d2 = (xx - x) ** 2 + (yy - y) ** 2
        sub = img[y0:y1, x0:x1]
        sub[(d2 > r * r) & (d2 <= (r + 2) ** 2)] = palette[rng.integers(len(palette))]
        sub[d2 <= r * r] = 1.0
    for _ in range(lights // 20):  # big clipped areas (lit windows) the shape filter rejects
        w, h = rng.integers(60, 200, 2)
        x, y = rng.integers(0, width - w), rng.integers(0, height - h)
        img[y:y + h, x:x + w] = 1.0
    return img, disp


CPU = {}  # id(fn result) → median process CPU seconds, filled by timeit


def timeit(fn, repeat: int, key: str | None = None):
    """Median wall time (and, under ``key``, median process CPU time) of ``repeat`` calls.

    On a shared machine other jobs stretch the wall time; the CPU time of this process is
    what the code itself costs (an upper bound of the idle wall time for single-threaded
    code; OpenCV may use a second thread)."""
    times, cpu = [], []
    out = None
    for _ in range(repeat):
        c = time.process_time()
        t = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t)
        cpu.append(time.process_time() - c)
    if key:
        CPU[key] = statistics.median(cpu)
    return statistics.median(times), out


def peer_registration(img, max_aspect=1.5, min_r=2.0, max_frac=0.03):
    from skimage.measure import label, regionprops

    mask = (img >= 1.0).all(axis=2)
    lab = label(mask, connectivity=1)
    keep = []
    for rp in regionprops(lab):
        y0, x0, y1, x1 = rp.bbox
        h, w = y1 - y0, x1 - x0
        if max(h, w) / min(h, w) >= max_aspect:
            continue
        cy, cx = rp.centroid
        r = float(np.sqrt(((rp.coords - [cy, cx]) ** 2).sum(axis=1).max())) + 0.5
        if min_r < r < max_frac * img.shape[1]:
            keep.append((cx, cy, r))
    return keep


def peer_render(img, hs, texture):
    from scipy.signal import fftconvolve

    pts = np.zeros(img.shape[:2], np.float32)
    for h in hs:
        pts[int(round(h.y)), int(round(h.x))] = 1.0
    out = img.copy()
    lum = texture.mean(axis=2)
    out += fftconvolve(pts, lum, mode="same")[..., None].astype(np.float32)
    return out


def peer_texture_fft(spec, size, wavelengths, px_per_ld_550):
    """|FFT(zero-padded pupil)|² per wavelength, padding chosen for the same angular scale."""
    from reference.aperture import get_aperture

    m = 256
    pup = get_aperture(spec, m)
    acc = np.zeros((size, size))
    for lam in wavelengths:
        n_fft = int(round(m * px_per_ld_550 * lam / 550.0))
        n_fft = max(n_fft, size)
        f = np.fft.fft2(pup, s=(n_fft, n_fft))
        i = np.fft.fftshift(np.abs(f) ** 2)
        c = n_fft // 2
        acc += i[c - size // 2:c - size // 2 + size, c - size // 2:c - size // 2 + size] / i.sum()
    return acc


def machine() -> str:
    """The machine, described as every benchmark describes it (:mod:`evaluation.machine`)."""
    from evaluation.machine import machine_text

    return machine_text() + " at the end (the machine is shared: other jobs inflate the times)"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--width", type=int, default=3000)
    ap.add_argument("--height", type=int, default=2000)
    ap.add_argument("--lights", type=int, default=400)
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--output", default=str(ROOT / "benchmarks" / "results" / "star.md"))
    args = ap.parse_args(argv)

    import reference.diffraction as diff
    from reference.diffraction import DEFAULT_WAVELENGTHS_NM, star_psf, star_texture
    from reference.highlights import estimate_luminance, find_highlights
    from reference.star import get_texture, render_stars, star

    img, disp = night_scene(args.width, args.height, args.lights)
    tex = get_texture("blades:6")  # warm-up: imports, texture cache
    hs = estimate_luminance(find_highlights(img), disp, strength=4.0)
    render_stars(img, hs, tex)
    peer_registration(img[:200, :300])  # warm the peers too (imports, first-call costs)
    peer_render(img[:200, :300], [], tex)
    peer_texture_fft("blades:6", 63, (550.0,), 2.0)
    rows = []

    t_reg, hs = timeit(lambda: estimate_luminance(find_highlights(img), disp, strength=4.0), args.repeat, "reg")
    t_reg_peer, peer_hs = timeit(lambda: peer_registration(img), max(1, args.repeat // 2), "reg_peer")
    assert len(peer_hs) == len(hs), (len(peer_hs), len(hs))
    sizes = [np.sqrt(h.luminance) for h in hs]
    t_ren, _ = timeit(lambda: render_stars(img, hs, tex), args.repeat, "ren")
    t_ren_var, _ = timeit(lambda: render_stars(img, hs, tex, variations=2, rng=np.random.default_rng(0)),
                          args.repeat, "ren_var")
    t_ren_peer, _ = timeit(lambda: peer_render(img, hs, tex), max(1, args.repeat // 2), "ren_peer")
    t_all, _ = timeit(lambda: star(img, disp, texture=tex, strength=4.0), args.repeat, "all")

    def cold_texture():
        diff._cached_texture.cache_clear()
        return star_texture("blades:6", size=255)

    t_tex, _ = timeit(cold_texture, args.repeat, "tex")
    px_per_ld = (255 / 2.0) / 25.0
    t_tex_peer, _ = timeit(lambda: peer_texture_fft("blades:6", 511, DEFAULT_WAVELENGTHS_NM, 2 * px_per_ld),
                           max(1, args.repeat // 2), "tex_peer")
    t_psf, _ = timeit(lambda: star_psf("blades:6", size=255, f_number=8.0, pixel_pitch_um=2.0), 3, "psf")
    t_psf_scaled, _ = timeit(lambda: star_psf("blades:6", size=255, f_number=8.0, pixel_pitch_um=2.0,
                                              spectral="scaled"), 3, "psf_scaled")

    size_txt = f"{args.width}×{args.height}"
    rows.append(("registration (find + luminance, 5.26–5.32)", size_txt, t_reg, "reg",
                 "skimage label+regionprops", t_reg_peer, "reg_peer"))
    rows.append(("rendering (6.6–6.7), physical blades:6", size_txt, t_ren, "ren",
                 "one fftconvolve, fixed size", t_ren_peer, "ren_peer"))
    rows.append(("rendering with 2 variations (6.8)", size_txt, t_ren_var, "ren_var", "", None, None))
    rows.append(("star() end to end (depth given)", size_txt, t_all, "all", "thesis (incl. depth), 3 s", 3.0, None))
    rows.append(("physical texture blades:6, 255², 16 λ (cold)", "255×255", t_tex, "tex",
                 "numpy FFT per λ, same scale", t_tex_peer, "tex_peer"))
    rows.append(("star_psf exact (16 MFTs), 255²", "255×255", t_psf, "psf", "", None, None))
    rows.append(("star_psf spectral='scaled', 255²", "255×255", t_psf_scaled, "psf_scaled", "", None, None))

    lines = [
        "# Star effect: speed",
        "",
        f"- date: {datetime.now(timezone.utc).strftime('%Y-%m-%d %H:%M UTC')}",
        f"- machine: {machine()}",
        f"- command: `.venv/bin/python benchmarks/star.py {' '.join(argv if argv is not None else sys.argv[1:])}`".rstrip(),
        f"- input: synthetic night scene {size_txt}, {args.lights} lamps + {args.lights // 20} clipped windows; "
        f"{len(hs)} highlights registered, star sizes {min(sizes):.0f}–{max(sizes):.0f} px; "
        f"median of {args.repeat} runs (peers: of {max(1, args.repeat // 2)})",
        "- goals: registration + rendering ≤ 0.3 s at 3000×2000; physical texture ≤ 0.5 s",
        "",
        "| step | size | ours wall (s) | ours CPU (s) | peer | peer wall (s) | peer CPU (s) | peer / ours (wall) |",
        "| --- | --- | ---: | ---: | --- | ---: | ---: | ---: |",
    ]
    for name, sz, ours, key, peer, peer_t, peer_key in rows:
        ratio = f"{peer_t / ours:.1f}×" if peer_t else ""
        peer_s = f"{peer_t:.3f}" if peer_t else ""
        peer_c = f"{CPU[peer_key]:.3f}" if peer_key else ""
        lines.append(f"| {name} | {sz} | {ours:.3f} | {CPU[key]:.3f} | {peer} | {peer_s} | {peer_c} | {ratio} |")
    lines += ["", f"Registration + rendering: **{t_reg + t_ren:.3f} s wall, {CPU['reg'] + CPU['ren']:.3f} s CPU** "
                  f"(goal ≤ 0.3 s); physical texture: **{t_tex:.3f} s wall, {CPU['tex']:.3f} s CPU** (goal ≤ 0.5 s).",
              ""]
    text = "\n".join(lines)
    print(text)
    out = Path(args.output)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
