"""The crushed zone at a crack's impact node (issue 36): a small crater and frosted walls.

Where glass or ice is struck, the material under the blow is crushed: a shallow, chipped crater
at the impact point, and fracture surfaces near it so finely broken that they scatter light like
frosted glass. Radial cracks leave that zone with clear walls. Numpy only: this module makes the
crater's closed mesh (carved with the crack) and the per-vertex weight that tells a renderer how
crushed a crack wall is; :mod:`pipeline.render.mitsuba_backend` gives the weight its look.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np
import trimesh

from pipeline.geometry.cutter.solid import CarvingVolume
from pipeline.geometry.shading import ShadedMesh
from pipeline.geometry.surface import SurfaceMesh
from pipeline.geometry.vectors import lengths

#: Deepest crater as a share of its radius: a chip, not a drill hole.
CRATER_DEPTH_SHARE = 0.3
#: Deepest crater as a share of the object's thickness under the impact (a thin pane keeps a
#: floor under its crater; the crack itself may go through).
CRATER_THICKNESS_SHARE = 0.3
#: How much the crater's radius varies around it (chipped, not turned), as a share.
CRATER_JAGGEDNESS = 0.3
#: Icosphere subdivisions of the crater: 80 flat facets, the conchoidal chips of a struck pane
#: (a finer sphere reads as a polished bead).
CRATER_SUBDIVISIONS = 1


@dataclass(frozen=True)
class ImpactZone:
    """The crushed zone around one crack's impact node, full grown, object space.

    Attributes:
        centre: ``(3,)`` the impact point on the surface.
        normal: ``(3,)`` unit outward surface normal there.
        crushed_radius: how far from the centre crack walls are crushed (object units; 0: none).
        crater_radius: the crater's radius on the surface (object units; 0: no crater).
        crater_depth: how deep it goes below the surface (object units).
        seed: the seed of its chipped rim.
    """

    centre: np.ndarray
    normal: np.ndarray
    crushed_radius: float
    crater_radius: float
    crater_depth: float
    seed: int = 0

    def grown(self, opening: float) -> ImpactZone:
        """The zone as far opened as its node: radii and depth times ``opening`` in [0, 1]."""
        share = float(np.clip(opening, 0.0, 1.0))
        return replace(
            self,
            crushed_radius=self.crushed_radius * share,
            crater_radius=self.crater_radius * share,
            crater_depth=self.crater_depth * share,
        )


def impact_zone(
    mesh: SurfaceMesh,
    centre: np.ndarray,
    normal: np.ndarray,
    crushed_radius: float,
    crater_radius: float,
    crack_depth: float,
    seed: int = 0,
) -> ImpactZone:
    """The zone at ``centre`` on ``mesh``, its crater no deeper than the crack, a share of its
    radius and a share of the object's thickness below it.

    Args:
        mesh: the closed, outward object (object space).
        centre: ``(3,)`` the impact point on the surface.
        normal: ``(3,)`` outward normal there.
        crushed_radius, crater_radius: object units (>= 0).
        crack_depth: the crack's deepest section at its root (object units).
        seed: of the crater's chipped rim.
    """
    centre = np.asarray(centre, dtype=np.float64)
    normal = np.asarray(normal, dtype=np.float64)
    normal = normal / np.linalg.norm(normal)
    depth = min(CRATER_DEPTH_SHARE * crater_radius, crack_depth)
    if crater_radius > 0:
        # A ray from just inside, inward: the object's thickness under the impact.
        start = centre - 1e-6 * mesh.scale * normal
        hit = mesh.cast_ray(start, -normal)
        if hit is not None:
            face, weights = hit
            thickness = float(np.linalg.norm(weights @ mesh.corners[face] - centre))
            depth = min(depth, CRATER_THICKNESS_SHARE * thickness)
    return ImpactZone(centre, normal, float(crushed_radius), float(crater_radius), float(max(depth, 0.0)), int(seed))


def crater_volume(zone: ImpactZone) -> CarvingVolume | None:
    """The crater as a carving volume: a squashed, chipped ellipsoid centred on the impact point,
    ``crater_radius`` across the surface and ``crater_depth`` below it (None without a crater).

    A sphere scaled along its own rays stays star-shaped about its centre, so the chipped rim
    never makes the mesh cross itself; it is one closed, outward component.
    """
    if not (zone.crater_radius > 0 and zone.crater_depth > 0):
        return None
    sphere = trimesh.creation.icosphere(subdivisions=CRATER_SUBDIVISIONS, radius=1.0)
    unit = np.array(sphere.vertices, dtype=np.float64)
    faces = np.array(sphere.faces, dtype=np.int64)
    rng = np.random.default_rng(zone.seed)
    # Chips: each vertex of the coarse sphere pulled in or out on its own ray (star-shaped).
    radial = 1.0 + CRATER_JAGGEDNESS * rng.uniform(-1.0, 1.0, len(unit))
    tangent = np.cross(zone.normal, [1.0, 0.0, 0.0])
    if np.linalg.norm(tangent) < 0.5:
        tangent = np.cross(zone.normal, [0.0, 1.0, 0.0])
    tangent /= np.linalg.norm(tangent)
    bitangent = np.cross(zone.normal, tangent)
    frame = np.stack([tangent * zone.crater_radius, bitangent * zone.crater_radius, zone.normal * zone.crater_depth])
    vertices = zone.centre + (unit * radial[:, None]) @ frame
    return CarvingVolume(vertices, faces, np.zeros(len(faces), dtype=np.int64), (), 0)


def crushed_weights(points: np.ndarray, zones: Sequence[ImpactZone]) -> np.ndarray:
    """How crushed each point of a crack wall is, in [0, 1]: 1 at an impact point, falling
    smoothly (smoothstep) to 0 at ``crushed_radius``; the largest over the zones.

    Args:
        points: ``(n, 3)`` positions, in the zones' space.
        zones: the impact zones (as grown).

    Returns:
        ``(n,)`` float64.
    """
    points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    weight = np.zeros(len(points))
    for zone in zones:
        if zone.crushed_radius <= 0:
            continue
        x = np.clip(1.0 - lengths(points - zone.centre) / zone.crushed_radius, 0.0, 1.0)
        weight = np.maximum(weight, x * x * (3.0 - 2.0 * x))
    return weight


def crushed_levels(walls: ShadedMesh, levels: int) -> tuple[ShadedMesh, ...]:
    """Crack walls split by how crushed their faces are, so a renderer can give each part one
    roughness: part 0 the clear faces (every vertex's weight 0), part ``k`` (1..``levels``) the
    faces whose mean weight lies in ``((k - 1) / levels, k / levels]`` (a touched face with a mean
    of 0 goes to part 1). Each part keeps its vertices' weights; without weights all is clear.

    Returns:
        ``levels + 1`` meshes, every face of ``walls`` in exactly one.
    """
    weights = walls.crushed if walls.crushed is not None else np.zeros(len(walls.vertices))
    level = crushed_face_levels(walls, levels)
    return tuple(_subset(walls, level == k, weights) for k in range(levels + 1))


def crushed_face_levels(walls: ShadedMesh, levels: int) -> np.ndarray:
    """``(m,)`` int64 the part of :func:`crushed_levels` each face of ``walls`` goes to (0: clear)."""
    if walls.crushed is None or not len(walls.faces):
        return np.zeros(len(walls.faces), dtype=np.int64)
    corner = walls.crushed[walls.faces]
    level = np.clip(np.ceil(corner.mean(axis=1) * levels), 1, levels).astype(np.int64)
    level[corner.max(axis=1) <= 0] = 0
    return level


def _subset(walls: ShadedMesh, chosen: np.ndarray, weights: np.ndarray) -> ShadedMesh:
    faces = walls.faces[chosen]
    used, inverse = np.unique(faces.ravel(), return_inverse=True)
    return ShadedMesh(
        walls.vertices[used],
        inverse.reshape(-1, 3).astype(np.int64),
        None if walls.normals is None else walls.normals[used],
        None if walls.uvs is None else walls.uvs[used],
        np.asarray(weights, dtype=np.float64)[used],
    )
