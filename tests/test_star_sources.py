"""Which clipped pixels carry a star's light (issue 17): lamps, not the lit spots and patches that clip with them.

Tiny synthetic night frames: a dark wall, a clipped lamp, a one-pixel lit spot on a bright patch (a surface just
above the clip level: its neighbours are near the clip too) and a large clipped lit patch."""

from __future__ import annotations

import numpy as np

from reference.camera import StereoCamera
from reference.highlights_energy import NONE, SOURCE, lamp_sources, planar_share, region_labels
from reference.star import star
from reference.star_physical import physical_star

H, W = 64, 128
CAM = StereoCamera(focal_px=300.0, baseline_m=0.1, cx=W / 2 - 0.5, cy=H / 2 - 0.5, width=W, height=H,
                   sensor_width_mm=W * 2.2e-3)
LAMP, SPOT, PATCH = (20, 30), (45, 100), (slice(30, 60), slice(10, 50))


def frame():
    rng = np.random.default_rng(3)
    img = (0.01 + 0.02 * rng.random((H, W, 3))).astype(np.float32)
    z = np.full((H, W), 15.0, np.float32)
    img[LAMP[0] - 1:LAMP[0] + 2, LAMP[1] - 1:LAMP[1] + 2] = 1.0  # 3×3 lamp globe at 8 m
    z[LAMP[0] - 1:LAMP[0] + 2, LAMP[1] - 1:LAMP[1] + 2] = 8.0
    img[SPOT[0] - 3:SPOT[0] + 4, SPOT[1] - 3:SPOT[1] + 4] = 0.7  # a bright, lit patch of wall ...
    img[SPOT] = 1.0  # ... whose brightest pixel just clips
    img[PATCH] = 1.0  # a lit wall clipped over 30×40 px
    return img, z


def test_a_lit_spot_gets_no_default_star_a_lamp_does():
    img, z = frame()
    disp = CAM.disparity(z).astype(np.float32)
    out, hs = star(img, disp, texture="blades:6", tone="none", return_highlights=True)
    near = [(round(h.y), round(h.x)) for h in hs]
    assert LAMP in near and SPOT not in near


def test_lamp_sources_with_trusted_and_with_noisy_depth():
    img, z = frame()
    labels = region_labels(img)
    n, lab = labels
    for depth in (z, (z * (1 + 0.05 * np.random.default_rng(0).standard_normal(z.shape))).astype(np.float32)):
        kinds = lamp_sources(img, depth, focal_px=CAM.focal_px, labels=labels)
        assert kinds[LAMP] == SOURCE  # the lamp emits
        assert kinds[SPOT] == NONE  # the lit spot keeps its clipped value
        # the clipped patch: at most one lamp's worth of source (0.25 m at its depth), never all of it
        r = CAM.focal_px * 0.25 / 15.0 * 1.2  # noisy depth: the median moves a little
        assert (kinds[PATCH] == SOURCE).sum() <= np.pi * r * r + 4 * r + 1
    assert planar_share(img, z) > 0.9 > planar_share(img, depth)


def test_physical_star_spreads_light_from_the_lamp_not_the_spot():
    img, z = frame()
    noisy = (z * (1 + 0.05 * np.random.default_rng(1).standard_normal(z.shape))).astype(np.float32)

    def ring_gain(o, y, x):
        yy, xx = np.mgrid[:H, :W]
        ring = ((yy - y) ** 2 + (xx - x) ** 2 > 4) & ((yy - y) ** 2 + (xx - x) ** 2 <= 25)
        return float((o - img)[ring].mean())

    for depth in (z, noisy):
        out = physical_star(img, depth=depth, camera=CAM, f_number=16.0, psf_size=31)
        assert ring_gain(out, *LAMP) > 0.01  # the lamp's star
        assert abs(ring_gain(out, *SPOT)) < 1e-3  # no star on the lit spot
    # with the noisy depth the per-pixel test alone calls much of the clipped patch source
    old = physical_star(img, depth=noisy, camera=CAM, f_number=16.0, psf_size=31, supported=False)
    new = physical_star(img, depth=noisy, camera=CAM, f_number=16.0, psf_size=31)
    assert float((new - img)[PATCH].sum()) < 0.5 * float((old - img)[PATCH].sum())
