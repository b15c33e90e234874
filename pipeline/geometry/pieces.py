"""The pieces of a carved object: its connected components (numpy only).

A crack that goes through an object splits it; each closed component of the carved mesh is a
piece. Pieces are named by ids that do not depend on the order the Boolean emits faces in, nor
on the frame: a crack only grows (its carving volume at a later time holds the earlier one), so
the object's pieces at any time are unions of its pieces once every crack has fully grown (its
*final* pieces). The final pieces are numbered by volume, largest first (id 0); a piece at any
time takes the id of the largest final piece it holds. So a piece keeps its id while the crack
grows until it splits, and then the part that holds its largest final piece keeps it.

Pieces smaller than a share of the object's volume (:data:`MIN_SHARE`) are no pieces of their
own: by default they are merged into the piece nearest them (they keep their geometry and move
with it), or dropped (their faces removed).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pipeline.geometry.solid_check import winding_numbers
from pipeline.geometry.surface import closed_and_oriented, face_components

#: Below this share of the object's volume a component is dust, not a piece (see module doc).
MIN_SHARE = 1e-3
#: What becomes of dust: merged into the nearest piece, or dropped.
SMALL_POLICIES = ("merge", "drop")


@dataclass(frozen=True)
class Piece:
    """One piece of a carved object (object space).

    Attributes:
        id: stable id (see the module doc).
        faces: ``(k,)`` int64 indices of the carved mesh's faces that make it.
        volume: enclosed volume (object units cubed).
        centroid: ``(3,)`` centre of mass of the solid (uniform density).
        bounds: ``(2, 3)`` min and max corner.
        interior_faces: how many of its faces are crack walls (interior faces).
        closed: every edge is shared by exactly two of its faces, in opposite directions.
    """

    id: int
    faces: np.ndarray
    volume: float
    centroid: np.ndarray
    bounds: np.ndarray
    interior_faces: int
    closed: bool

    def summary(self) -> dict:
        return {
            "id": self.id,
            "volume": self.volume,
            "centroid": [float(v) for v in self.centroid],
            "bounds": [[float(v) for v in corner] for corner in self.bounds],
            "faces": int(len(self.faces)),
            "interior_faces": self.interior_faces,
            "closed": self.closed,
        }


def _moments(vertices: np.ndarray, faces: np.ndarray) -> tuple[float, np.ndarray]:
    """Volume and centroid of a closed mesh (signed tetrahedra from the origin)."""
    a, b, c = vertices[faces[:, 0]], vertices[faces[:, 1]], vertices[faces[:, 2]]
    signed = np.einsum("ij,ij->i", a, np.cross(b, c)) / 6.0
    volume = float(signed.sum())
    if volume == 0.0:
        return 0.0, vertices[np.unique(faces)].mean(axis=0)
    centroid = (signed[:, None] * (a + b + c)).sum(axis=0) / (4.0 * volume)
    return volume, centroid


def _inside_point(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """A point strictly inside a closed piece: just below the centre of its largest face."""
    corners = vertices[faces]
    normals = np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0])
    areas = np.linalg.norm(normals, axis=1)
    k = int(np.argmax(areas))
    unit = normals[k] / max(areas[k], 1e-300)
    size = float(np.ptp(vertices[np.unique(faces)], axis=0).min())
    return corners[k].mean(axis=0) - unit * max(1e-4 * size, 1e-12)


def pieces_of(
    vertices: np.ndarray, faces: np.ndarray, crack: np.ndarray, final: tuple[tuple[np.ndarray, float], ...] | None = None
) -> tuple[Piece, ...]:
    """The pieces of a carved mesh, each with its id.

    Args:
        vertices: ``(n, 3)`` the carved mesh (object space).
        faces: ``(m, 3)`` outward.
        crack: ``(m,)`` bool, True on crack walls.
        final: the object's final pieces as ``(inside point (3,), volume)`` in id order (see
            :func:`final_markers`); None when these are the final pieces (ids by volume).

    Returns:
        The pieces by id.
    """
    labels = face_components(faces, len(vertices))
    count = int(labels.max()) + 1 if len(labels) else 0
    groups = [np.flatnonzero(labels == k) for k in range(count)]
    measured = [_moments(vertices, faces[group]) for group in groups]
    if final is None:
        # By volume, largest first; ties by centroid, so the order never depends on face order.
        order = sorted(range(count), key=lambda k: (-round(measured[k][0], 15), *np.round(measured[k][1], 12)))
        ids = {k: rank for rank, k in enumerate(order)}
    else:
        ids = {}
        for k, group in enumerate(groups):
            inside = winding_numbers(vertices, faces[group], np.array([point for point, _ in final])) > 0.5
            held = np.flatnonzero(inside)
            # The largest final piece it holds names it (final ids are by volume, so the smallest id).
            ids[k] = int(held.min()) if len(held) else len(final) + k
    pieces = [
        Piece(
            ids[k],
            group,
            measured[k][0],
            measured[k][1],
            np.stack([vertices[faces[group]].reshape(-1, 3).min(axis=0), vertices[faces[group]].reshape(-1, 3).max(axis=0)]),
            int(crack[group].sum()),
            closed_and_oriented(faces[group], len(vertices)),
        )
        for k, group in enumerate(groups)
    ]
    return tuple(sorted(pieces, key=lambda piece: piece.id))


def final_markers(vertices: np.ndarray, faces: np.ndarray, pieces: tuple[Piece, ...]) -> tuple[tuple[np.ndarray, float], ...]:
    """Each final piece's inside point and volume, in id order: what names the pieces of the
    same object at earlier times (:func:`pieces_of`)."""
    return tuple((_inside_point(vertices, faces[piece.faces]), piece.volume) for piece in pieces)


def settle_dust(
    pieces: tuple[Piece, ...], total_volume: float, min_share: float, policy: str
) -> tuple[tuple[Piece, ...], np.ndarray]:
    """Pieces smaller than ``min_share`` of ``total_volume`` merged into the nearest larger piece
    (``merge``: their faces join it) or dropped (``drop``).

    Returns:
        ``(pieces, dropped)``: the pieces that remain (merged ones grown), and ``(d,)`` int64
        indices of dropped faces.
    """
    if policy not in SMALL_POLICIES:
        raise ValueError(f"small-piece policy {policy!r}: use one of {SMALL_POLICIES}")
    limit = min_share * abs(total_volume)
    big = [piece for piece in pieces if abs(piece.volume) >= limit]
    dust = [piece for piece in pieces if abs(piece.volume) < limit]
    if not big:  # all dust: the largest stays a piece
        big, dust = (
            [max(pieces, key=lambda piece: piece.volume)],
            [p for p in pieces if p is not max(pieces, key=lambda q: q.volume)],
        )
    if policy == "drop":
        dropped = np.concatenate([piece.faces for piece in dust]) if dust else np.zeros(0, dtype=np.int64)
        return tuple(big), dropped
    grown = {piece.id: [piece] for piece in big}
    for speck in dust:
        host = min(big, key=lambda piece: (float(np.linalg.norm(piece.centroid - speck.centroid)), piece.id))
        grown[host.id].append(speck)
    merged = []
    for piece in big:
        parts = grown[piece.id]
        if len(parts) == 1:
            merged.append(piece)
            continue
        volume = sum(part.volume for part in parts)
        centroid = sum(part.volume * part.centroid for part in parts) / volume
        merged.append(
            Piece(
                piece.id,
                np.sort(np.concatenate([part.faces for part in parts])),
                volume,
                centroid,
                np.stack([np.min([p.bounds[0] for p in parts], axis=0), np.max([p.bounds[1] for p in parts], axis=0)]),
                sum(part.interior_faces for part in parts),
                all(part.closed for part in parts),
            )
        )
    return tuple(merged), np.zeros(0, dtype=np.int64)


def face_pieces(pieces: tuple[Piece, ...], face_count: int) -> np.ndarray:
    """``(m,)`` int64 the id of each face's piece (-1: in none, dropped)."""
    labels = np.full(face_count, -1, dtype=np.int64)
    for piece in pieces:
        labels[piece.faces] = piece.id
    return labels
