"""Carving: the cracked object ``O - V`` by a Boolean difference with manifold3d (paper, Section 1.2).

Double precision throughout (``Mesh64``): the glass templates' cracks are thinner than 1e-4 of
the object. Face provenance survives the Boolean through manifold's original ids, so the result
knows which faces are the original surface and which are the crack's inner walls.

:func:`weld_report` says what a DCC tool's weld on import (points closer than a small share of
the object's size) would do to a carved mesh: where the crack's blades are thinner than the weld
distance or pinch at a junction, welding makes edges shared by more than two faces (issue 10,
section 5: measured, not yet prevented; ``crackle carve --check-volume`` reports it).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import manifold3d
import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from pipeline.errors import CrackleError
from pipeline.geometry.surface import SurfaceMesh, distinct, signed_volume
from pipeline.geometry.carving_volume import CarvingVolume


class CarveError(CrackleError):
    """The Boolean difference failed (invalid input solid or result)."""


#: Share of the object's size (bounding-box diagonal) below which an importer may weld points; the
#: area ``(WELD_TOLERANCE * size)**2`` is what :class:`SurfaceMesh` refuses as a degenerate face.
WELD_TOLERANCE = 1e-7


@dataclass(frozen=True)
class WeldReport:
    """What welding a mesh's points closer than a tolerance would do to it.

    Attributes:
        close_groups: groups of distinct vertices closer than the tolerance (a weld merges each).
        zero_area_faces: faces of area at most ``tolerance**2`` (what :class:`SurfaceMesh` refuses
            as degenerate: crackle's output must be crackle's valid input).
        collapsed_faces: faces the weld would collapse (two corners merged).
        non_manifold_edges: edges of the welded mesh shared by more than two faces.
        open_edges: edges of the welded mesh with one face.
    """

    close_groups: int
    zero_area_faces: int
    collapsed_faces: int
    non_manifold_edges: int
    open_edges: int

    @property
    def safe(self) -> bool:
        """Welding changes nothing and there are no zero-area faces."""
        return self.close_groups == 0 and self.zero_area_faces == 0

    def summary(self) -> dict[str, int | bool]:
        return {"weld_safe": self.safe, "close_vertex_groups": self.close_groups,
                "zero_area_faces": self.zero_area_faces, "non_manifold_edges_after_weld": self.non_manifold_edges}


@dataclass(frozen=True)
class CrackedMesh:
    """The carved object.

    Attributes:
        vertices: ``(n, 3)`` float64.
        faces: ``(m, 3)`` int64, outward.
        crack: ``(m,)`` bool, True on the crack's inner walls.
        volume: enclosed volume.
    """

    vertices: np.ndarray
    faces: np.ndarray
    crack: np.ndarray
    volume: float

    @classmethod
    def untouched(cls, mesh: SurfaceMesh) -> CrackedMesh:
        """The object as it is: no crack (yet), every face original surface."""
        return cls(mesh.vertices, mesh.faces, np.zeros(len(mesh.faces), dtype=bool), signed_volume(mesh.vertices, mesh.faces))

    @property
    def triangle_count(self) -> int:
        return len(self.faces)

    def rim_length(self) -> float:
        """Total length of the crack's rim: edges between an original surface face and a crack
        wall, where the crack opens the surface (object units)."""
        if not self.crack.any():
            return 0.0
        a = self.faces.ravel()
        b = np.roll(self.faces, -1, axis=1).ravel()
        wall = np.repeat(self.crack, 3)
        n = len(self.vertices) + 1
        # Each rim edge appears once from its wall face and once (reversed) from its surface face.
        wall_edges = a[wall] * n + b[wall]
        surface_reversed = b[~wall] * n + a[~wall]
        rim = np.isin(wall_edges, surface_reversed)
        edges = np.flatnonzero(wall)[rim]
        return float(np.linalg.norm(self.vertices[a[edges]] - self.vertices[b[edges]], axis=1).sum())

    def is_watertight(self) -> bool:
        """Every edge is shared by exactly two faces, running opposite ways."""
        a = self.faces.ravel()
        b = np.roll(self.faces, -1, axis=1).ravel()
        key = a * (len(self.vertices) + 1) + b
        twin = b * (len(self.vertices) + 1) + a
        return len(distinct(key)) == len(key) and bool(np.isin(key, twin).all())


def weld_report(vertices: np.ndarray, faces: np.ndarray, tolerance: float) -> WeldReport:
    """What welding the points of a mesh closer than ``tolerance`` would do (independent of manifold3d).

    Args:
        vertices: ``(n, 3)``.
        faces: ``(m, 3)``.
        tolerance: the weld distance (object units).
    """
    vertices = np.asarray(vertices, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64)
    labels = _weld_labels(vertices, tolerance)
    group_sizes = np.bincount(labels)
    corners = vertices[faces]
    areas = 0.5 * np.linalg.norm(np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0]), axis=1)
    welded = labels[faces]
    collapsed = (welded[:, 0] == welded[:, 1]) | (welded[:, 1] == welded[:, 2]) | (welded[:, 2] == welded[:, 0])
    kept = welded[~collapsed]
    a = np.concatenate([kept[:, 0], kept[:, 1], kept[:, 2]])
    b = np.concatenate([kept[:, 1], kept[:, 2], kept[:, 0]])
    key = np.minimum(a, b) * (len(vertices) + 1) + np.maximum(a, b)
    _, counts = np.unique(key, return_counts=True)
    return WeldReport(int(np.sum(group_sizes > 1)), int(np.sum(areas <= tolerance**2)), int(collapsed.sum()),
                      int(np.sum(counts > 2)), int(np.sum(counts == 1)))


def _weld_labels(vertices: np.ndarray, tolerance: float) -> np.ndarray:
    """``(n,)`` one label per group of vertices chained by distances below ``tolerance``."""
    pairs = cKDTree(vertices).query_pairs(tolerance, output_type="ndarray")
    if len(pairs) == 0:
        return np.arange(len(vertices))
    graph = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(len(vertices),) * 2)
    return connected_components(graph, directed=False)[1]


def _manifold(vertices: np.ndarray, faces: np.ndarray, what: str) -> manifold3d.Manifold:
    # Copies: manifold's bindings refuse read-only arrays.
    solid = manifold3d.Manifold(manifold3d.Mesh64(np.array(vertices, dtype=np.float64, order="C"),
                                                  np.array(faces, dtype=np.uint64, order="C")))
    status = solid.status()
    if status != manifold3d.Error.NoError:
        raise CarveError(f"{what} is not a valid solid for the Boolean ({status.name})")
    return solid.as_original()


def object_solid(mesh: SurfaceMesh) -> manifold3d.Manifold:
    """The object as a manifold solid (checked)."""
    return _manifold(mesh.vertices, mesh.faces, "the object mesh")


def cutter_solid(volume: CarvingVolume) -> manifold3d.Manifold:
    """The carving volume as a manifold solid (checked)."""
    return _manifold(volume.vertices, volume.faces, "the carving volume")


def carve(mesh: SurfaceMesh, volumes: CarvingVolume | Sequence[CarvingVolume], solid: manifold3d.Manifold | None = None,
          cutters: Sequence[manifold3d.Manifold] | None = None) -> CrackedMesh:
    """``mesh`` minus the carving volumes: one Boolean difference.

    Args:
        mesh: the closed, outward object.
        volumes: one carving volume per crack (each one valid closed mesh, in the object's units).
        solid: ``object_solid(mesh)`` when the caller already has it (animation reuses it).
        cutters: the volumes' solids when the caller already has them (``cutter_solid``).
    """
    volumes = [volumes] if isinstance(volumes, CarvingVolume) else list(volumes)
    volumes_with_faces = [v for v in volumes if len(v.faces)]
    base = object_solid(mesh) if solid is None else solid
    base_id = base.original_id()
    if not volumes_with_faces:
        return CrackedMesh.untouched(mesh)
    if cutters is None:
        cutters = [cutter_solid(v) for v in volumes_with_faces]
    # Several cracks on one object may cross: the batch unites their cutters, then subtracts once.
    result = base - cutters[0] if len(cutters) == 1 else manifold3d.Manifold.batch_boolean(
        [base, *cutters], manifold3d.OpType.Subtract)
    status = result.status()
    if status != manifold3d.Error.NoError:
        raise CarveError(f"the Boolean difference failed ({status.name})")
    out = result.to_mesh64()
    vertices = np.asarray(out.vert_properties, dtype=np.float64)[:, :3]
    faces = np.asarray(out.tri_verts, dtype=np.int64)
    run_index = np.asarray(out.run_index, dtype=np.int64)
    run_original = np.asarray(out.run_original_id, dtype=np.int64)
    per_run = np.diff(run_index) // 3
    original = np.repeat(run_original, per_run) if len(per_run) else np.full(len(faces), base_id)
    return CrackedMesh(vertices, faces, original != base_id, float(result.volume()))
