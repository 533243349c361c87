"""Icosphere meshes for soft balls, generated in code and written as OBJ files."""
from __future__ import annotations

from pathlib import Path

import numpy as np


def icosphere(subdivisions: int = 2, radius: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """Vertices ``(V, 3)`` and triangles ``(F, 3)`` of an icosphere (12, 42, 162, 642 ... vertices)."""
    t = (1.0 + 5.0**0.5) / 2.0
    verts = [(-1, t, 0), (1, t, 0), (-1, -t, 0), (1, -t, 0), (0, -1, t), (0, 1, t),
             (0, -1, -t), (0, 1, -t), (t, 0, -1), (t, 0, 1), (-t, 0, -1), (-t, 0, 1)]
    faces = [(0, 11, 5), (0, 5, 1), (0, 1, 7), (0, 7, 10), (0, 10, 11), (1, 5, 9), (5, 11, 4),
             (11, 10, 2), (10, 7, 6), (7, 1, 8), (3, 9, 4), (3, 4, 2), (3, 2, 6), (3, 6, 8),
             (3, 8, 9), (4, 9, 5), (2, 4, 11), (6, 2, 10), (8, 6, 7), (9, 8, 1)]
    v = [np.asarray(p, dtype=float) / np.linalg.norm(p) for p in verts]
    for _ in range(subdivisions):
        cache: dict[tuple[int, int], int] = {}

        def mid(a: int, b: int) -> int:
            key = (min(a, b), max(a, b))
            if key not in cache:
                m = v[a] + v[b]
                v.append(m / np.linalg.norm(m))
                cache[key] = len(v) - 1
            return cache[key]

        new = []
        for a, b, c in faces:
            ab, bc, ca = mid(a, b), mid(b, c), mid(c, a)
            new += [(a, ab, ca), (b, bc, ab), (c, ca, bc), (ab, bc, ca)]
        faces = new
    return radius * np.asarray(v), np.asarray(faces, dtype=int)


def geodesic_frequency(vertices: int) -> int:
    """The frequency ``f`` of the geodesic sphere with ``vertices = 10 f^2 + 2`` vertices."""
    f = int(round(np.sqrt((vertices - 2) / 10)))
    if f < 1 or 10 * f * f + 2 != vertices:
        raise ValueError(f"no geodesic sphere has {vertices} vertices (10 f^2 + 2: 12, 42, 92, 162, ...)")
    return f


def geodesic_sphere(frequency: int = 3, radius: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """Geodesic sphere: every icosahedron face split into ``frequency^2`` triangles.

    ``10 f^2 + 2`` vertices (f = 1: 12, 2: 42, 3: 92, 4: 162, 5: 252).
    """
    base_v, base_f = icosphere(0, 1.0)
    index: dict[tuple[int, int, int], int] = {}
    verts: list[np.ndarray] = []
    faces: list[tuple[int, int, int]] = []
    n = frequency

    def vid(p: np.ndarray) -> int:
        p = p / np.linalg.norm(p)
        key = tuple(np.round(p * 1e6).astype(int))
        if key not in index:
            index[key] = len(verts)
            verts.append(p)
        return index[key]

    for a, b, c in base_f:
        A, B, C = base_v[a], base_v[b], base_v[c]
        grid = {}
        for i in range(n + 1):
            for j in range(n + 1 - i):
                grid[i, j] = vid(A + (B - A) * i / n + (C - A) * j / n)
        for i in range(n):
            for j in range(n - i):
                faces.append((grid[i, j], grid[i + 1, j], grid[i, j + 1]))
                if i + j < n - 1:
                    faces.append((grid[i + 1, j], grid[i + 1, j + 1], grid[i, j + 1]))
    return radius * np.asarray(verts), np.asarray(faces, dtype=int)


def write_obj(path: str | Path, vertices: np.ndarray, faces: np.ndarray) -> Path:
    """Write a triangle mesh as a Wavefront OBJ (1-based indices)."""
    path = Path(path)
    lines = [f"v {x:.9f} {y:.9f} {z:.9f}" for x, y, z in vertices]
    lines += [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in faces]
    path.write_text("\n".join(lines) + "\n")
    return path
