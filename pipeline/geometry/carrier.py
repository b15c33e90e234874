"""Carrier surfaces for bumpy meshes (paper, Section 3.5).

On bark or rough stone the skeleton mapped onto the exact surface folds over every bump. The
pattern is mapped instead onto a smooth *carrier* that embeds the object: the mesh smoothed, then
pushed out wherever it fell inside. The carrier keeps the mesh's faces (same connectivity), so a
point maps one to one between the two.

Smoothing is uniform Laplacian smoothing. Embedding is a one-sided offset along the original
vertex normals: each vertex needs at least the depth by which it sank below its original
position, plus a margin; that requirement is dilated to the vertex's neighbours and diffused so
the offset stays smooth. (Every smoother leaves part of the original outside the smoothed mesh;
pushing back along the normals is what makes the carrier embed it.)
"""

from __future__ import annotations

import numpy as np
import scipy.sparse

from pipeline.errors import MeshError
from pipeline.geometry.skeleton import Skeleton
from pipeline.geometry.surface import SurfaceMesh, ray_hits


def _adjacency(mesh: SurfaceMesh) -> scipy.sparse.csr_matrix:
    f = mesh.faces
    rows = np.concatenate([f[:, 0], f[:, 1], f[:, 2], f[:, 1], f[:, 2], f[:, 0]])
    cols = np.concatenate([f[:, 1], f[:, 2], f[:, 0], f[:, 0], f[:, 1], f[:, 2]])
    matrix = scipy.sparse.coo_matrix((np.ones(len(rows)), (rows, cols)), shape=(len(mesh.vertices),) * 2).tocsr()
    matrix.data[:] = 1.0
    return matrix


def carrier_surface(mesh: SurfaceMesh, iterations: int = 20, margin: float = 2e-3, diffusion: int = 3) -> SurfaceMesh:
    """A smooth surface that embeds ``mesh``, with the same faces.

    Args:
        mesh: the bumpy object.
        iterations: Laplacian smoothing passes (each moves a vertex half way to its neighbours' mean).
        margin: extra outward offset, relative to the mesh's bounding-box diagonal.
        diffusion: passes that spread the required offset over neighbours.
    """
    if iterations < 1:
        raise MeshError(f"carrier smoothing needs at least 1 iteration, got {iterations}")
    adjacency = _adjacency(mesh)
    degree = np.asarray(adjacency.sum(axis=1)).ravel()
    mean = scipy.sparse.diags(1.0 / np.maximum(degree, 1)) @ adjacency
    original = mesh.vertices
    smooth = original.copy()
    for _ in range(iterations):
        smooth = 0.5 * smooth + 0.5 * (mean @ smooth)
    normals = mesh.vertex_normals
    sunk = np.einsum("ij,ij->i", original - smooth, normals)  # > 0 where the carrier fell inside
    # Push out so that every vertex ends at least ``margin`` outside its original position.
    need = np.maximum(sunk + margin * mesh.scale, 0.0)
    for _ in range(diffusion):
        # Dilate (a vertex needs at least what its neighbours need), then average to keep it smooth.
        dilated = np.maximum(need, adjacency.multiply(need[None, :]).max(axis=1).toarray().ravel())
        need = np.maximum(need, mean @ dilated)
    return SurfaceMesh(smooth + need[:, None] * normals, mesh.faces)


def surface_gaps(carrier: SurfaceMesh, mesh: SurfaceMesh, skeleton: Skeleton) -> dict[int, np.ndarray]:
    """How far the object's surface lies below each point of a skeleton mapped on its carrier.

    The carrier keeps the object's faces, so a point in carrier face ``f`` with barycentric
    coordinates ``w`` corresponds to ``w`` in the object's face ``f``; the gap is the distance
    between the two along the skeleton's normal there (0 where the carrier touches the object).

    Returns:
        Skeleton arc index -> ``(k,)`` gaps, object units, >= 0.
    """
    gaps: dict[int, np.ndarray] = {}
    for index, arc in enumerate(skeleton.arcs):
        corners = carrier.corners[arc.faces]
        weights = _barycentric_many(corners, arc.points)
        below = np.einsum("ki,kij->kj", weights, mesh.corners[arc.faces])
        gaps[index] = np.maximum(np.einsum("ij,ij->i", arc.points - below, arc.normals), 0.0)
    return gaps


def gaps_along_normals(
    mesh: SurfaceMesh, points: np.ndarray, normals: np.ndarray, guess: np.ndarray, reach: np.ndarray
) -> np.ndarray:
    """How far the object's surface lies below points on its carrier, down the given normals.

    :func:`surface_gaps` measures the gap down the skeleton's normals; resampling, steadying
    and unfolding then turn a sweep's frames (by up to 70 degrees at the tip of a thin part,
    measured on the bunny's ear), and a section hangs down its own normal. Down that normal
    the object can lie much deeper (the bunny's ear with wood/split: 0.0096 of its size where
    the skeleton's normal said 0.0037), and a shallow section there no longer reaches it.

    Args:
        mesh: the object.
        points: ``(k, 3)`` sweep vertices on the carrier.
        normals: ``(k, 3)`` their unit normals.
        guess: ``(k,)`` the gaps as measured before; kept where the ray meets nothing.
        reach: ``(k,)`` how far down to look (object units).

    Returns:
        ``(k,)`` gaps, object units, >= 0.
    """
    faces, distances = ray_hits(mesh.corners, points, -normals, reach, mesh.face_bounds)
    return np.where(faces >= 0, distances, guess)


def _barycentric_many(triangles: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Barycentric coordinates ``(k, 3)`` of points ``(k, 3)`` projected into triangles ``(k, 3, 3)``."""
    a, b, c = triangles[:, 0], triangles[:, 1], triangles[:, 2]
    v0, v1, v2 = b - a, c - a, points - a
    d00, d01, d11 = (np.einsum("ij,ij->i", x, y) for x, y in ((v0, v0), (v0, v1), (v1, v1)))
    d20, d21 = np.einsum("ij,ij->i", v2, v0), np.einsum("ij,ij->i", v2, v1)
    denominator = d00 * d11 - d01 * d01
    v = (d11 * d20 - d01 * d21) / denominator
    w = (d00 * d21 - d01 * d20) / denominator
    return np.column_stack([1.0 - v - w, v, w])
