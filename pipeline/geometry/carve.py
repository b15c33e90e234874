"""Carving: the cracked object ``O - V`` by a Boolean difference with manifold3d (paper, Section 1.2).

Double precision throughout (``Mesh64``): the glass templates' cracks are thinner than 1e-4 of
the object. Face provenance survives the Boolean through manifold's original ids, so the result
knows which faces are the original surface and which are the crack's inner walls.
"""

from __future__ import annotations

from dataclasses import dataclass

import manifold3d
import numpy as np

from pipeline.errors import CrackleError
from pipeline.geometry.surface import SurfaceMesh, signed_volume
from pipeline.geometry.volume import CarvingVolume


class CarveError(CrackleError):
    """The Boolean difference failed (invalid input solid or result)."""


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

    def is_watertight(self) -> bool:
        """Every edge is shared by exactly two faces, running opposite ways."""
        a = self.faces.ravel()
        b = np.roll(self.faces, -1, axis=1).ravel()
        key = a * (len(self.vertices) + 1) + b
        twin = b * (len(self.vertices) + 1) + a
        return len(np.unique(key)) == len(key) and bool(np.isin(key, twin).all())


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


def carve(mesh: SurfaceMesh, volume: CarvingVolume, solid: manifold3d.Manifold | None = None,
          tube_solids: dict[int, manifold3d.Manifold] | None = None) -> CrackedMesh:
    """``mesh`` minus every tube of ``volume``.

    Args:
        mesh: the closed, outward object.
        volume: the carving volume (tubes in the object's units).
        solid: ``object_solid(mesh)`` when the caller already has it (animation reuses it).
        tube_solids: solids of tubes already converted, by ``id`` of the tube's vertex array; a
            caller that reuses tube arrays across frames (see SweepCache) keeps it, and new
            solids are added.
    """
    base = object_solid(mesh) if solid is None else solid
    base_id = base.original_id()
    # One batch: manifold unions the cutters pairwise, then subtracts once. (Composing tubes that
    # cannot touch into fewer operands was measured slower: a union's cost follows operand size.)
    cutters = []
    for k, (vertices, faces) in enumerate(volume.tubes):
        cutter = tube_solids.get(id(vertices)) if tube_solids is not None else None
        if cutter is None:
            cutter = _manifold(vertices, faces, f"carving tube {k}")
            if tube_solids is not None:
                tube_solids[id(vertices)] = cutter
        cutters.append(cutter)
    result = manifold3d.Manifold.batch_boolean([base] + cutters, manifold3d.OpType.Subtract) if cutters else base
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
