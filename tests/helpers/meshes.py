"""Small closed (or flat) meshes for tests, and the Boolean solid of a mesh."""

from __future__ import annotations

import manifold3d
import numpy as np
import trimesh

from pipeline.geometry.surface import SurfaceMesh


def grid(n: int = 20, size: float = 4.0) -> SurfaceMesh:
    """A flat square in z = 0 centred on the origin, normal +z, ``2 n^2`` triangles."""
    x = np.linspace(-size / 2, size / 2, n + 1)
    xx, yy = np.meshgrid(x, x, indexing="ij")
    vertices = np.column_stack([xx.ravel(), yy.ravel(), np.zeros(xx.size)])
    i, j = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
    v = (i * (n + 1) + j).ravel()
    faces = np.concatenate([np.column_stack([v, v + n + 1, v + n + 2]), np.column_stack([v, v + n + 2, v + 1])])
    return SurfaceMesh(vertices, faces)


def cube() -> SurfaceMesh:
    box = trimesh.creation.box(extents=(2.0, 2.0, 2.0))
    return SurfaceMesh(box.vertices, box.faces)


def sphere(subdivisions: int = 4) -> SurfaceMesh:
    ball = trimesh.creation.icosphere(subdivisions=subdivisions, radius=1.0)
    return SurfaceMesh(ball.vertices, ball.faces)


def torus() -> SurfaceMesh:
    shape = trimesh.creation.torus(major_radius=1.0, minor_radius=0.4, major_sections=48, minor_sections=24)
    return SurfaceMesh(shape.vertices, shape.faces)


def icosphere() -> SurfaceMesh:
    ball = trimesh.creation.icosphere(subdivisions=3)
    return SurfaceMesh(ball.vertices, ball.faces)


def solid_of(vertices: np.ndarray, faces: np.ndarray) -> manifold3d.Manifold:
    return manifold3d.Manifold(manifold3d.Mesh64(np.array(vertices, order="C"), np.array(faces, dtype=np.uint64, order="C")))
