"""The carving volume as a mesh with per-face part labels, and the mesh-level steps that make it one
closed solid (unions, closed-edge checks, boundary welds)."""

from __future__ import annotations

from dataclasses import dataclass, field

import manifold3d
import numpy as np

from pipeline.errors import VolumeError
from pipeline.geometry.surface import distinct, signed_volume
from pipeline.geometry.sweep.chain import Chain
from pipeline.geometry.sweep.tubes import TubeMesh

#: Times a junction whose union cut into a ring is done again with the bodies glued there.
GLUE_RETRIES = 3


#: Face id given to the caps of stubs (manifold keeps face ids as 32-bit ints), above every real one.
CAP_ID = 2**31 - 2


@dataclass(frozen=True)
class CarvingVolume:
    """What is subtracted from the object.

    Attributes:
        vertices: ``(n, 3)`` the cutter: one closed, outward mesh (disjoint components allowed).
        faces: ``(m, 3)``.
        parts: ``(m,)`` the part each face belongs to (a body, a junction solid or a fallback union).
        chains: the chains swept (after resampling and unfolding).
        folds: segments still folded after unfolding (0 unless resampling was off).
        raw_folds: folded segments of the skeleton as mapped, before resampling.
        junctions: n-ary nodes whose chains were joined by junction solids.
        fallbacks: components that needed the union of whole tubes instead.
        tubes: the pieces, each a closed mesh (bodies with their cut rings capped, junction
            solids), for inspection and ``--volume-out``.
        conflicts: pairs of pieces that came close without sharing a junction (united instead).
        retries: times unions were done again with the bodies at their rings included.
        hulled: chains whose tubes crossed themselves, swept as hulls instead (:func:`hull_tube`).
    """

    vertices: np.ndarray
    faces: np.ndarray
    parts: np.ndarray
    chains: tuple[Chain, ...]
    folds: int
    raw_folds: int = 0
    junctions: int = 0
    fallbacks: int = 0
    tubes: tuple[tuple[np.ndarray, np.ndarray], ...] = field(default=())
    conflicts: int = 0
    retries: int = 0
    hulled: int = 0

    @classmethod
    def empty(cls) -> CarvingVolume:
        return cls(np.zeros((0, 3)), np.zeros((0, 3), dtype=np.int64), np.zeros(0, dtype=np.int64), (), 0)

    @property
    def triangle_count(self) -> int:
        return len(self.faces)

    def volume(self) -> float:
        """The enclosed volume of the cutter."""
        return signed_volume(self.vertices, self.faces) if len(self.faces) else 0.0


def tube_solid(tube: TubeMesh, part: int, what: str) -> manifold3d.Manifold:
    ids = np.arange(len(tube.faces), dtype=np.uint64)
    ids[tube.caps] = np.uint64(CAP_ID)
    solid = manifold3d.Manifold(
        manifold3d.Mesh64(
            np.array(tube.vertices, dtype=np.float64, order="C"), np.array(tube.faces, dtype=np.uint64, order="C"), face_id=ids
        )
    )
    if solid.status() != manifold3d.Error.NoError:
        raise VolumeError(f"{what} is not a valid solid ({solid.status().name})")
    return solid


def unclosed_parts(faces: np.ndarray, vertex_count: int, parts: np.ndarray) -> list[int]:
    """The parts with an edge that is not shared by exactly two faces running opposite ways."""
    if len(faces) == 0:
        return []
    a = faces.ravel()
    b = np.roll(faces, -1, axis=1).ravel()
    n = vertex_count + 1
    key = a * n + b
    order = np.argsort(key, kind="stable")
    ordered = key[order]
    repeated = np.zeros(len(key), dtype=bool)
    same = ordered[1:] == ordered[:-1]
    repeated[order[1:][same]] = True
    repeated[order[:-1][same]] = True
    twinless = ~_contains(ordered, b * n + a)
    bad = repeated | twinless
    return sorted(set(np.repeat(parts, 3)[bad].tolist()))


def _contains(ordered: np.ndarray, values: np.ndarray) -> np.ndarray:
    """``(k,)`` whether each of ``values`` is in the sorted array ``ordered`` (``np.isin`` hashes,
    several times slower on the few hundred thousand edge keys of a glass crack)."""
    if len(ordered) == 0:
        return np.zeros(len(values), dtype=bool)
    position = np.minimum(np.searchsorted(ordered, values), len(ordered) - 1)
    return ordered[position] == values


def weld_boundaries(vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Merge the vertices of open boundaries that lie at exactly the same place (the rings where
    a body meets a junction solid). Only boundary vertices are merged: elsewhere coincident
    vertices of one piece (thin blades meeting in a junction) must stay apart."""
    if len(faces) == 0:
        return vertices, faces
    a = faces.ravel()
    b = np.roll(faces, -1, axis=1).ravel()
    n = len(vertices) + 1
    key = a * n + b
    open_edge = ~_contains(np.sort(key), b * n + a)
    boundary = distinct(np.concatenate([a[open_edge], b[open_edge]]))
    if len(boundary) == 0:
        return vertices, faces
    _, first, inverse = np.unique(vertices[boundary], axis=0, return_index=True, return_inverse=True)
    target = np.arange(len(vertices))
    target[boundary] = boundary[first[inverse.ravel()]]
    used, compact = np.unique(target[faces].ravel(), return_inverse=True)
    return vertices[used], compact.reshape(-1, 3)


def union_mesh(solids: list[manifold3d.Manifold], what: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The union of ``solids`` as ``(vertices (v, 3), faces (f, 3), face ids (f,) uint64)``.

    Raises:
        VolumeError: the union is not a valid solid (``what`` names it).
    """
    union = manifold3d.Manifold.batch_boolean(solids, manifold3d.OpType.Add) if len(solids) > 1 else solids[0]
    if union.status() != manifold3d.Error.NoError:
        raise VolumeError(f"{what} is not a valid solid ({union.status().name})")
    out = union.to_mesh64()
    return (
        np.asarray(out.vert_properties, dtype=np.float64)[:, :3],
        np.asarray(out.tri_verts, dtype=np.int64),
        np.asarray(out.face_id, dtype=np.uint64),
    )
