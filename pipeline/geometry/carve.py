"""Carving: the cracked object ``O - V`` by a Boolean difference with manifold3d (paper, Section 1.2).

Double precision throughout (``Mesh64``): the glass templates' cracks are thinner than 1e-4 of
the object. Face provenance survives the Boolean through manifold's original ids, so the result
knows which faces are the original surface and which are the crack's inner walls.

The result is made safe for an importer's weld (issue 10, section 5): manifold's ``simplify`` at
the weld distance collapses the Boolean's slivers, then :func:`pipeline.geometry.weld.weld_safe`
welds, parts, flips or collapses what is left, each point moving about the weld distance or less.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import manifold3d
import numpy as np

from pipeline.errors import CrackleError
from pipeline.geometry.cutter.solid import CarvingVolume
from pipeline.geometry.surface import SurfaceMesh, distinct, signed_volume
from pipeline.geometry.vectors import lengths
from pipeline.geometry.weld import WELD_TOLERANCE, weld_safe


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
        return float(lengths(self.vertices[a[edges]] - self.vertices[b[edges]]).sum())

    def is_watertight(self) -> bool:
        """Every edge is shared by exactly two faces, running opposite ways."""
        a = self.faces.ravel()
        b = np.roll(self.faces, -1, axis=1).ravel()
        key = a * (len(self.vertices) + 1) + b
        twin = b * (len(self.vertices) + 1) + a
        return len(distinct(key)) == len(key) and bool(np.isin(key, twin).all())


def _manifold(vertices: np.ndarray, faces: np.ndarray, what: str) -> manifold3d.Manifold:
    # Copies: manifold's bindings refuse read-only arrays.
    solid = manifold3d.Manifold(
        manifold3d.Mesh64(np.array(vertices, dtype=np.float64, order="C"), np.array(faces, dtype=np.uint64, order="C"))
    )
    status = solid.status()
    if status != manifold3d.Error.NoError:
        raise CarveError(f"{what} is not a valid solid for the Boolean ({status.name})")
    # A solid built from a mesh already has its own run id, which the Boolean's result keeps on
    # its faces (see :func:`_run_id`); ``as_original`` would give the same provenance for 17 ms of
    # the bunny's 75k triangles.
    return solid


def _run_id(solid: manifold3d.Manifold) -> int:
    """The run id the faces of a solid built by :func:`_manifold` carry through a Boolean."""
    ids = np.asarray(solid.to_mesh64().run_original_id, dtype=np.int64)
    if len(ids) != 1:
        raise CarveError(
            f"the object's solid has {len(ids)} runs of faces, so its surface can not be told from the "
            "crack's walls; build it from the object's mesh alone with object_solid(mesh)"
        )
    return int(ids[0])


def object_solid(mesh: SurfaceMesh) -> manifold3d.Manifold:
    """The object as a manifold solid (checked)."""
    return _manifold(mesh.vertices, mesh.faces, "the object mesh")


def cutter_solid(volume: CarvingVolume) -> manifold3d.Manifold:
    """The carving volume as a manifold solid (checked)."""
    return _manifold(volume.vertices, volume.faces, "the carving volume")


def carve(
    mesh: SurfaceMesh,
    volumes: CarvingVolume | Sequence[CarvingVolume],
    solid: manifold3d.Manifold | None = None,
    cutters: Sequence[manifold3d.Manifold] | None = None,
) -> CrackedMesh:
    """``mesh`` minus the carving volumes: one Boolean difference, made weld-safe.

    Args:
        mesh: the closed, outward object.
        volumes: one carving volume per crack (each one valid closed mesh, in the object's units).
        solid: ``object_solid(mesh)`` when the caller already has it (animation reuses it).
        cutters: the volumes' solids when the caller already has them (``cutter_solid``).
    """
    base = object_solid(mesh) if solid is None else solid
    return weld_safe_result(subtract(base, volumes, cutters), base, mesh)


def subtract(
    solid: manifold3d.Manifold,
    volumes: CarvingVolume | Sequence[CarvingVolume],
    cutters: Sequence[manifold3d.Manifold] | None = None,
) -> manifold3d.Manifold | None:
    """The object's solid minus the carving volumes (None where no volume has a face).

    Args:
        solid: ``object_solid(mesh)``.
        volumes: one carving volume per crack.
        cutters: the volumes' solids when the caller already has them (``cutter_solid``).

    Raises:
        CarveError: the Boolean failed.
    """
    volumes = [volumes] if isinstance(volumes, CarvingVolume) else list(volumes)
    volumes_with_faces = [v for v in volumes if len(v.faces)]
    if not volumes_with_faces:
        return None
    if cutters is None:
        cutters = [cutter_solid(v) for v in volumes_with_faces]
    # Several cracks on one object may cross: the batch unites their cutters, then subtracts once.
    result = (
        solid - cutters[0]
        if len(cutters) == 1
        else manifold3d.Manifold.batch_boolean([solid, *cutters], manifold3d.OpType.Subtract)
    )
    status = result.status()
    if status != manifold3d.Error.NoError:
        raise CarveError(f"the Boolean difference failed ({status.name})")
    return result


def weld_safe_result(result: manifold3d.Manifold | None, solid: manifold3d.Manifold, mesh: SurfaceMesh) -> CrackedMesh:
    """The Boolean's result as a cracked mesh an importer's weld leaves as it is.

    Args:
        result: :func:`subtract`'s solid; None (nothing subtracted) gives ``mesh`` untouched.
        solid: the object's solid it was carved from (its original id marks the surface faces).
        mesh: the object; the weld distance is ``WELD_TOLERANCE * mesh.scale``.
    """
    if result is None:
        return CrackedMesh.untouched(mesh)
    # The Boolean leaves slivers and points closer than an importer's weld; manifold collapses
    # most of them keeping the solid manifold and the faces' provenance, weld_safe the rest.
    tolerance = WELD_TOLERANCE * mesh.scale
    out = result.simplify(tolerance).to_mesh64()
    vertices = np.asarray(out.vert_properties, dtype=np.float64)[:, :3]
    faces = np.asarray(out.tri_verts, dtype=np.int64)
    run_index = np.asarray(out.run_index, dtype=np.int64)
    run_original = np.asarray(out.run_original_id, dtype=np.int64)
    per_run = np.diff(run_index) // 3
    base_id = _run_id(solid)
    original = np.repeat(run_original, per_run) if len(per_run) else np.full(len(faces), base_id)
    crack = original != base_id
    # Every point the Boolean made lies on a crack wall (its rim included), so the weld need only
    # look round them: away from the crack the surface is the object's own, as loaded.
    walls = vertices[faces[crack]].reshape(-1, 3)
    region = (walls.min(axis=0), walls.max(axis=0)) if len(walls) else None
    safe = weld_safe(vertices, faces, crack, tolerance, region)
    return CrackedMesh(safe.vertices, safe.faces, safe.flags, signed_volume(safe.vertices, safe.faces))
