"""One object at one frame, in world space: the renderer's input (numpy only)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pipeline.geometry.carve import CrackedMesh


@dataclass(frozen=True)
class ObjectFrame:
    """One object at one frame, world space: its surface faces and its crack walls."""

    name: str
    surface_vertices: np.ndarray
    surface_faces: np.ndarray
    crack_vertices: np.ndarray
    crack_faces: np.ndarray


def apply_transform(matrix: np.ndarray, points: np.ndarray) -> np.ndarray:
    """``points (n, 3)`` through the affine ``matrix (4, 4)``."""
    return points @ matrix[:3, :3].T + matrix[:3, 3]


def posed(name: str, cracked: CrackedMesh, to_world: np.ndarray) -> ObjectFrame:
    """The cracked mesh as two vertex-compact meshes in world space: surface and crack walls."""
    vertices = apply_transform(to_world, cracked.vertices)
    if np.linalg.det(to_world[:3, :3]) < 0:
        faces = cracked.faces[:, ::-1]
    else:
        faces = cracked.faces

    def compact(mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        chosen = faces[mask]
        used, inverse = np.unique(chosen.ravel(), return_inverse=True)
        return vertices[used], inverse.reshape(-1, 3)

    surface_vertices, surface_faces = compact(~cracked.crack)
    crack_vertices, crack_faces = compact(cracked.crack)
    return ObjectFrame(name, surface_vertices, surface_faces, crack_vertices, crack_faces)
