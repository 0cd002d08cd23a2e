"""Vectorised geometry of round solids for :mod:`cbfinc.scene.primitives`: ray intervals of a
ball, an infinite cylinder and a slab, and uniform samples on a sphere and a cylinder's side.

Rays are rows o + t d (N, 3) in the solid's frame; an interval (t_in, t_out) with t_in > t_out
means the ray misses.
"""

from __future__ import annotations

import math

import numpy as np

from cbfinc.scene.box import FloatArray

_INF = math.inf


def _unit_rows(d: FloatArray) -> tuple[FloatArray, FloatArray]:
    """(N, 3) directions scaled to unit length where non-zero, and their (N,) norms."""
    norm = np.linalg.norm(d, axis=1)
    safe = np.where(norm > 0.0, norm, 1.0)
    return d / safe[:, None], norm


def _quadratic(a: FloatArray, b: FloatArray, c: FloatArray) -> tuple[FloatArray, FloatArray]:
    """The roots t1 <= t2 of a t² + b t + c (a > 0), nan where there are none."""
    disc = b * b - 4.0 * a * c
    with np.errstate(invalid="ignore", divide="ignore"):
        root = np.sqrt(disc)
        # the numerically stable pair: q = -(b + sign(b) root) / 2, t = q / a and c / q
        q = -0.5 * (b + np.where(b >= 0.0, root, -root))
        t1 = q / a
        t2 = np.where(q != 0.0, c / q, t1)
    lo, hi = np.minimum(t1, t2), np.maximum(t1, t2)
    none = ~(disc >= 0.0)
    return np.where(none, np.nan, lo), np.where(none, np.nan, hi)


def _sphere_interval(o: FloatArray, d: FloatArray, r: float) -> tuple[FloatArray, FloatArray]:
    """(t_in, t_out) of rays o + t d (N, 3) inside the ball of radius r at the origin (t_in >
    t_out: no intersection)."""
    a = np.einsum("ij,ij->i", d, d)
    b = 2.0 * np.einsum("ij,ij->i", o, d)
    c = np.einsum("ij,ij->i", o, o) - r * r
    lo, hi = _quadratic(a, b, c)
    miss = np.isnan(lo)
    return np.where(miss, _INF, lo), np.where(miss, -_INF, hi)


def _disc_interval(o: FloatArray, d: FloatArray, r: float) -> tuple[FloatArray, FloatArray]:
    """(t_in, t_out) of rays inside the infinite cylinder x² + y² <= r²."""
    a = d[:, 0] ** 2 + d[:, 1] ** 2
    b = 2.0 * (o[:, 0] * d[:, 0] + o[:, 1] * d[:, 1])
    c = o[:, 0] ** 2 + o[:, 1] ** 2 - r * r
    parallel = a == 0.0  # a ray along the axis: inside for every t, or for none
    lo, hi = _quadratic(np.where(parallel, 1.0, a), b, c)
    miss = np.isnan(lo)
    t_in = np.where(parallel, np.where(c <= 0.0, -_INF, _INF), np.where(miss, _INF, lo))
    t_out = np.where(parallel, np.where(c <= 0.0, _INF, -_INF), np.where(miss, -_INF, hi))
    return t_in, t_out


def _slab_interval(o: FloatArray, d: FloatArray, h: float) -> tuple[FloatArray, FloatArray]:
    """(t_in, t_out) of rays inside the slab |z| <= h."""
    oz, dz = o[:, 2], d[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        t1 = (-h - oz) / dz
        t2 = (h - oz) / dz
    parallel = dz == 0.0
    inside = np.abs(oz) <= h
    t_in = np.where(parallel, np.where(inside, -_INF, _INF), np.minimum(t1, t2))
    t_out = np.where(parallel, np.where(inside, _INF, -_INF), np.maximum(t1, t2))
    return t_in, t_out


def _on_sphere(n: int, rng: np.random.Generator) -> FloatArray:
    """(n, 3) unit vectors uniform on the sphere (normalised Gaussians)."""
    g = rng.standard_normal((n, 3))
    norm = np.linalg.norm(g, axis=1)
    while np.any(norm == 0.0):  # probability zero; redraw rather than divide by it
        bad = norm == 0.0
        g[bad] = rng.standard_normal((int(bad.sum()), 3))
        norm = np.linalg.norm(g, axis=1)
    return g / norm[:, None]


def _side_samples(n: int, r: float, h: float, rng: np.random.Generator
                  ) -> tuple[FloatArray, FloatArray]:
    """(n, 3) points uniform on the side x² + y² = r², |z| <= h, and their radial normals."""
    theta = rng.uniform(0.0, 2.0 * math.pi, n)
    z = rng.uniform(-h, h, n)
    normals = np.column_stack([np.cos(theta), np.sin(theta), np.zeros(n)])
    points = normals * r
    points[:, 2] = z
    return points, normals


def lathe(profile: FloatArray, segments: int) -> tuple[FloatArray, np.ndarray]:
    """The surface of revolution of ``profile`` (P, 2) (ρ, z) [m], from the bottom pole to the
    top one, turned about z in ``segments`` steps: (V, 3) vertices and (F, 3) int faces,
    counter-clockwise seen from outside (a pole, ρ = 0, is one vertex)."""
    theta = np.linspace(0.0, 2.0 * math.pi, segments, endpoint=False)
    verts: list[list[float]] = []
    ring: list[list[int]] = []
    for rho, z in profile.tolist():
        if rho == 0.0:  # a pole: one vertex
            ring.append([len(verts)] * segments)
            verts.append([0.0, 0.0, z])
            continue
        ring.append(list(range(len(verts), len(verts) + segments)))
        verts.extend([rho * math.cos(a), rho * math.sin(a), z] for a in theta.tolist())
    faces = []
    for i in range(len(profile) - 1):
        for j in range(segments):
            k = (j + 1) % segments
            a, b, c, d = ring[i][j], ring[i][k], ring[i + 1][k], ring[i + 1][j]
            for tri in ((a, b, c), (a, c, d)):
                if len(set(tri)) == 3:  # not at a pole
                    faces.append(tri)
    return np.array(verts), np.array(faces, dtype=np.int64)
