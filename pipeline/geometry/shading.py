"""Shading attributes of a triangle mesh for rendering: smooth normals with a crease angle, and
box-projected texture coordinates (numpy only).

A renderer stores one normal and one texture coordinate per vertex, so a vertex whose corners
need different ones (a hard edge, a seam between projections) is split: :func:`shaded` returns a
new vertex array where each vertex carries exactly one of each, and faces indexing it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pipeline.geometry.vectors import cross, lengths


@dataclass(frozen=True)
class ShadedMesh:
    """A mesh ready for a renderer.

    Attributes:
        vertices: ``(n, 3)`` float64 positions.
        faces: ``(m, 3)`` int64.
        normals: ``(n, 3)`` unit shading normals, or None for flat shading.
        uvs: ``(n, 2)`` texture coordinates, or None.
        crushed: ``(n,)`` how crushed each vertex of a crack wall is, in [0, 1] (the impact's
            frosted zone, :mod:`pipeline.geometry.impact`), or None where nothing is.
    """

    vertices: np.ndarray
    faces: np.ndarray
    normals: np.ndarray | None = None
    uvs: np.ndarray | None = None
    crushed: np.ndarray | None = None


def face_normals(vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unit normals ``(m, 3)`` and areas ``(m,)`` of the faces (zero-area faces get a zero normal)."""
    corners = vertices[faces]
    product = cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0])
    length = lengths(product)
    unit = product / np.where(length > 0, length, 1.0)[:, None]
    return unit, 0.5 * length


def crease_normals(vertices: np.ndarray, faces: np.ndarray, crease_angle: float) -> tuple[np.ndarray, np.ndarray]:
    """Per-corner smooth normals: each corner averages (by area) the normals of the faces around
    its vertex that turn less than ``crease_angle`` degrees from its own face, so edges sharper
    than that stay hard.

    Args:
        vertices: ``(n, 3)``.
        faces: ``(m, 3)``.
        crease_angle: degrees in [0, 180].

    Returns:
        ``normals (m, 3, 3)`` unit, and ``labels (m, 3)`` int64: corners of one vertex with equal
        normals have equal labels.
    """
    normals, areas = face_normals(vertices, faces)
    weighted = normals * areas[:, None]
    corner_vertex = faces.ravel()
    corner_face = np.repeat(np.arange(len(faces)), 3)
    cosine = np.cos(np.radians(crease_angle)) - 1e-9
    # Fast path: where every face normal lies within half the crease angle of the vertex's mean,
    # any two faces there are within the crease angle of each other: one normal for the vertex.
    summed = np.zeros_like(vertices)
    for axis in range(3):
        summed[:, axis] = np.bincount(corner_vertex, weights=weighted[corner_face, axis], minlength=len(vertices))
    mean = summed / np.maximum(lengths(summed, keepdims=True), 1e-300)
    half = np.cos(0.5 * np.radians(crease_angle)) - 1e-9
    spread = np.einsum("ij,ij->i", normals[corner_face], mean[corner_vertex]) < half
    crease_vertex = np.zeros(len(vertices), dtype=bool)
    crease_vertex[corner_vertex[spread]] = True
    result = mean[corner_vertex]
    labels = np.zeros(len(corner_vertex), dtype=np.int64)
    hard = np.flatnonzero(crease_vertex[corner_vertex])  # corners that need the full test
    if len(hard):
        order = np.argsort(corner_vertex, kind="stable")
        counts = np.bincount(corner_vertex, minlength=len(vertices))
        starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
        # Every (hard corner, face around its vertex) pair.
        degree = counts[corner_vertex[hard]]
        pair = np.repeat(np.arange(len(hard)), degree)
        offset = np.arange(len(pair)) - np.repeat(np.cumsum(degree) - degree, degree)
        pair_face = corner_face[order[starts[corner_vertex[hard[pair]]] + offset]]
        keep = np.einsum("ij,ij->i", normals[corner_face[hard[pair]]], normals[pair_face]) >= cosine
        local = np.zeros((len(hard), 3))
        for axis in range(3):
            local[:, axis] = np.bincount(pair[keep], weights=weighted[pair_face[keep], axis], minlength=len(hard))
        length = lengths(local, keepdims=True)
        result[hard] = np.where(length > 0, local / np.where(length > 0, length, 1.0), normals[corner_face[hard]])
        quantized = np.round(result[hard] * 1e9).astype(np.int64)
        _, inverse = np.unique(np.column_stack([corner_vertex[hard], quantized]), axis=0, return_inverse=True)
        labels[hard] = inverse.ravel() + 1
    return result.reshape(-1, 3, 3), labels.reshape(-1, 3)


def box_uvs(vertices: np.ndarray, faces: np.ndarray, scale: float) -> tuple[np.ndarray, np.ndarray]:
    """Per-corner box-projected texture coordinates: each face is projected along the axis its
    normal is closest to (onto the other two axes, in a right-handed order), divided by ``scale``
    (units per texture repeat).

    Returns:
        ``uvs (m, 3, 2)`` and ``labels (m, 3)`` int64 (the projection, 0..5: corners of one vertex
        with equal labels have equal coordinates).
    """
    normals, _ = face_normals(vertices, faces)
    axis = np.argmax(np.abs(normals), axis=1)
    first = np.array([1, 2, 0])[axis]
    second = np.array([2, 0, 1])[axis]
    corners = vertices[faces]
    # The sign flips u on faces looking down an axis, so the texture is not mirrored there.
    back = normals[np.arange(len(faces)), axis] < 0
    sign = np.where(back, -1.0, 1.0)
    u = np.take_along_axis(corners, first[:, None, None].repeat(3, 1), axis=2)[..., 0] * sign[:, None]
    v = np.take_along_axis(corners, second[:, None, None].repeat(3, 1), axis=2)[..., 0]
    labels = np.repeat((2 * axis + back)[:, None], 3, axis=1).astype(np.int64)
    return np.stack([u, v], axis=-1) / scale, labels


def split_corners(
    vertices: np.ndarray, faces: np.ndarray, labels: np.ndarray, *corner_attributes: np.ndarray
) -> tuple[np.ndarray, np.ndarray, list[np.ndarray]]:
    """Vertices split so that each carries one value of every per-corner attribute.

    Args:
        vertices: ``(n, 3)``.
        faces: ``(m, 3)``.
        labels: ``(m, 3)`` int64 >= 0: corners of one vertex whose attributes agree share a label.
        corner_attributes: arrays ``(m, 3, k)``, one value per face corner.

    Returns:
        ``vertices (n', 3)``, ``faces (m, 3)``, and each attribute as ``(n', k)``.
    """
    corner_vertex = faces.ravel()
    width = int(labels.max()) + 1 if labels.size else 1
    key = corner_vertex * width + labels.ravel()
    _, first, inverse = np.unique(key, return_index=True, return_inverse=True)
    flat = [a.reshape(len(faces) * 3, -1)[first] for a in corner_attributes]
    return vertices[corner_vertex[first]], inverse.reshape(-1, 3), flat


def shaded(
    vertices: np.ndarray,
    faces: np.ndarray,
    smooth: bool,
    crease_angle: float = 40.0,
    uv_scale: float | None = None,
    uv_vertices: np.ndarray | None = None,
    corner_uvs: np.ndarray | None = None,
) -> ShadedMesh:
    """A mesh with the shading attributes asked for.

    Args:
        vertices: ``(n, 3)`` positions (world space).
        faces: ``(m, 3)``.
        smooth: compute crease-angle normals (else flat shading: no normals).
        crease_angle: degrees.
        uv_scale: box-project texture coordinates with this many units per repeat (None: no UVs).
        uv_vertices: ``(n, 3)`` positions to project UVs from (object space, so a texture moves
            with its object); default ``vertices``.
        corner_uvs: ``(m, 3, 2)`` texture coordinates per face corner (a UV atlas's), instead of
            box-projected ones (``uv_scale`` is then ignored).
    """
    textured = uv_scale is not None or corner_uvs is not None
    if len(faces) == 0 or (not smooth and not textured):
        return ShadedMesh(vertices, faces)
    attributes = []
    labels = np.zeros(faces.shape, dtype=np.int64)
    sides = 6  # box projections: labels 0..5
    if corner_uvs is not None:
        uvs = np.asarray(corner_uvs, dtype=np.float64)
        # Corners of one vertex share a label where their coordinates agree (a chart seam splits).
        key = np.concatenate([faces.reshape(-1, 1).astype(np.float64), np.round(uvs.reshape(-1, 2), 9)], axis=1)
        _, first, inverse = np.unique(key, axis=0, return_index=True, return_inverse=True)
        rank = inverse.ravel() - np.searchsorted(key[first][:, 0], key[first][inverse.ravel(), 0])
        labels = rank.reshape(faces.shape).astype(np.int64)
        sides = int(labels.max()) + 1
    elif uv_scale is not None:
        uvs, labels = box_uvs(vertices if uv_vertices is None else uv_vertices, faces, uv_scale)
    if smooth:
        normals, normal_labels = crease_normals(vertices, faces, crease_angle)
        attributes.append(normals)
        labels = labels + sides * normal_labels  # the two labels combine uniquely
    if textured:
        attributes.append(uvs)
    new_vertices, new_faces, values = split_corners(vertices, faces, labels, *attributes)
    normals = values.pop(0) if smooth else None
    if normals is not None:
        normals = normals / lengths(normals, keepdims=True)
    uvs = values.pop(0) if textured else None
    return ShadedMesh(new_vertices, new_faces, normals, uvs)
