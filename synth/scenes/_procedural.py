"""Shared procedural helpers for the scene families: noise, textures, meshes, shape records.

Everything here is numpy only (no Mitsuba): a scene family returns a *plain dict* (the
scene description, see :mod:`synth.scenes`) and :mod:`synth.render` turns it into a
Mitsuba scene. Meshes are ``(vertices (V, 3) float32, faces (F, 3) uint32, uv (V, 2)
float32 or None)`` triples in world metres.
"""

from __future__ import annotations

import numpy as np

__all__ = ["fbm", "noise_texture", "grid_mesh", "quad_mesh", "box_mesh", "tube_mesh", "merge_meshes",
           "diffuse", "textured", "mesh_shape", "sphere_shape", "light_record", "frustum_x"]


# ----------------------------------------------------------------------------- noise
def fbm(shape, rng: np.random.Generator, *, cells: int = 4, octaves: int = 5, gain: float = 0.5) -> np.ndarray:
    """Fractal value noise in ``[0, 1]``, ``shape = (M, N)``: ``octaves`` bilinearly upsampled
    random lattices of ``cells·2^k`` cells, amplitudes ``gain^k``."""
    import cv2

    h, w = int(shape[0]), int(shape[1])
    out = np.zeros((h, w), np.float64)
    amp, total = 1.0, 0.0
    for k in range(int(octaves)):
        c = cells * 2**k
        lat = rng.random((c + 1, c + 1))
        out += amp * cv2.resize(lat, (w, h), interpolation=cv2.INTER_CUBIC if c > 2 else cv2.INTER_LINEAR)
        total += amp
        amp *= gain
    out /= total
    lo, hi = out.min(), out.max()
    return ((out - lo) / (hi - lo + 1e-12)).astype(np.float32)


def noise_texture(rng: np.random.Generator, *, size: int = 256, colors=((0.2, 0.2, 0.2), (0.8, 0.8, 0.8)),
                  cells: int = 8, octaves: int = 5, contrast: float = 1.0) -> np.ndarray:
    """A colour texture ``(size, size, 3)`` float32 linear reflectance in ``(0, 1)``: fBm noise
    mapped through a palette (linear interpolation between ``colors``)."""
    n = fbm((size, size), rng, cells=cells, octaves=octaves)
    n = np.clip(0.5 + (n - 0.5) * contrast, 0, 1)
    pal = np.asarray(colors, np.float32)
    t = n * (len(pal) - 1)
    i = np.minimum(t.astype(int), len(pal) - 2)
    f = (t - i)[..., None]
    return np.clip(pal[i] * (1 - f) + pal[i + 1] * f, 0.005, 0.95).astype(np.float32)


# ----------------------------------------------------------------------------- meshes
def grid_mesh(xs, ys, z) -> tuple:
    """A height field over the grid ``xs × ys`` (1-D arrays), ``z`` of shape ``(len(ys), len(xs))``.
    UVs are world ``(x, y)`` metres (textures repeat)."""
    X, Y = np.meshgrid(xs, ys)
    V = np.stack([X, Y, z], axis=-1).reshape(-1, 3).astype(np.float32)
    nx, ny = len(xs), len(ys)
    idx = np.arange(nx * ny).reshape(ny, nx)
    a, b, c, d = idx[:-1, :-1], idx[:-1, 1:], idx[1:, 1:], idx[1:, :-1]
    F = np.concatenate([np.stack([a, b, c], -1).reshape(-1, 3), np.stack([a, c, d], -1).reshape(-1, 3)])
    UV = np.stack([X, Y], axis=-1).reshape(-1, 2).astype(np.float32)
    return V, F.astype(np.uint32), UV


def quad_mesh(center, u_half, v_half, *, uv_scale=(1.0, 1.0)) -> tuple:
    """A rectangle ``center ± u_half ± v_half`` (two triangles), UV in ``[0, uv_scale]``."""
    c, u, v = (np.asarray(a, np.float64) for a in (center, u_half, v_half))
    V = np.array([c - u - v, c + u - v, c + u + v, c - u + v], np.float32)
    F = np.array([[0, 1, 2], [0, 2, 3]], np.uint32)
    su, sv = uv_scale
    UV = np.array([[0, 0], [su, 0], [su, sv], [0, sv]], np.float32)
    return V, F, UV


def box_mesh(lo, hi) -> tuple:
    """An axis-aligned box (12 triangles), UV per face in metres."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    c, h = (lo + hi) / 2, (hi - lo) / 2
    faces = []
    for axis in range(3):
        for s in (-1, 1):
            n = np.zeros(3)
            n[axis] = s * h[axis]
            a1, a2 = [(axis + 1) % 3, (axis + 2) % 3][:: s]
            u = np.zeros(3)
            u[a1] = h[a1]
            v = np.zeros(3)
            v[a2] = h[a2]
            faces.append(quad_mesh(c + n, u, v, uv_scale=(2 * h[a1], 2 * h[a2])))
    return merge_meshes(faces)


def tube_mesh(points, radii, *, sides: int = 5) -> tuple:
    """A generalised cylinder along the polyline ``points (n, 3)`` with radius ``radii (n,)``,
    ``sides``-gon cross-section, open ends (used for trunks, branches and hair strands)."""
    P = np.asarray(points, np.float64)
    r = np.broadcast_to(np.asarray(radii, np.float64), (len(P),))
    t = np.gradient(P, axis=0)
    t /= np.linalg.norm(t, axis=1, keepdims=True) + 1e-12
    ref = np.where(np.abs(t[:, 2:3]) < 0.9, np.array([[0, 0, 1.0]]), np.array([[1.0, 0, 0]]))
    n1 = np.cross(t, ref)
    n1 /= np.linalg.norm(n1, axis=1, keepdims=True) + 1e-12
    n2 = np.cross(t, n1)
    ang = 2 * np.pi * np.arange(sides) / sides
    ring = np.cos(ang)[None, :, None] * n1[:, None, :] + np.sin(ang)[None, :, None] * n2[:, None, :]
    V = (P[:, None, :] + r[:, None, None] * ring).reshape(-1, 3)
    n = len(P)
    i = np.arange(n - 1)[:, None]
    j = np.arange(sides)[None, :]
    a = i * sides + j
    b = i * sides + (j + 1) % sides
    c = b + sides
    d = a + sides
    F = np.concatenate([np.stack([a, b, c], -1).reshape(-1, 3), np.stack([a, c, d], -1).reshape(-1, 3)])
    UV = np.stack([np.repeat(np.arange(n), sides) * 0.1, np.tile(np.arange(sides), n) / sides], -1)
    return V.astype(np.float32), F.astype(np.uint32), UV.astype(np.float32)


def merge_meshes(meshes) -> tuple:
    """Concatenate ``(V, F, UV)`` triples into one mesh."""
    Vs, Fs, UVs, off = [], [], [], 0
    for V, F, UV in meshes:
        Vs.append(V)
        Fs.append(F + off)
        UVs.append(UV if UV is not None else np.zeros((len(V), 2), np.float32))
        off += len(V)
    return (np.concatenate(Vs).astype(np.float32), np.concatenate(Fs).astype(np.uint32),
            np.concatenate(UVs).astype(np.float32))


# ----------------------------------------------------------------------------- records
def diffuse(color) -> dict:
    """A Lambertian material of constant linear RGB reflectance."""
    return {"type": "diffuse", "color": [float(c) for c in color]}


def textured(texture: np.ndarray) -> dict:
    """A Lambertian material with a (repeating) reflectance texture ``(h, w, 3)``."""
    return {"type": "diffuse", "texture": np.asarray(texture, np.float32)}


def mesh_shape(name: str, mesh: tuple, material: dict, *, emission=None, subject: bool = False) -> dict:
    V, F, UV = mesh
    return {"name": name, "kind": "mesh", "vertices": V, "faces": F, "uv": UV, "material": material,
            "emission": emission, "subject": bool(subject)}


def sphere_shape(name: str, center, radius: float, material: dict, *, emission=None, subject: bool = False) -> dict:
    return {"name": name, "kind": "sphere", "center": [float(c) for c in center], "radius": float(radius),
            "material": material, "emission": None if emission is None else [float(c) for c in emission],
            "subject": bool(subject)}


def light_record(name: str, center, radius: float, radiance, color_name: str) -> dict:
    """A spherical lamp: the shape is added separately; this goes to ``lights.json``."""
    return {"name": name, "center": [float(c) for c in center], "radius_m": float(radius),
            "radiance": [float(c) for c in radiance], "color_name": color_name}


def frustum_x(rig, y: float, *, margin: float = 1.0) -> float:
    """Half-width (m) of the left camera's view at distance ``y`` ahead, times ``margin``."""
    return margin * (y * rig.width / (2 * rig.focal_px) + rig.baseline_m)
