"""One object at one frame, in world space: what a renderer receives (numpy only)."""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from pipeline.geometry.carve import CrackedMesh
from pipeline.geometry.crack_maps import CrackMaps
from pipeline.geometry.impact import ImpactZone, crushed_weights
from pipeline.geometry.shading import ShadedMesh, shaded
from pipeline.geometry.uv_atlas import UVAtlas, transferred_uvs


@dataclass(frozen=True)
class ObjectFrame:
    """One object at one frame, world space.

    Attributes:
        name: the scene object's name.
        surface: its outer surface, with smooth normals where the object is smooth.
        crack: its crack walls (flat shaded), with ``crushed`` weights near an impact; may
            have no faces.
        surface_pieces, crack_pieces: ``(m,)`` int64 the piece id of each face of ``surface`` and
            ``crack`` (:mod:`pipeline.geometry.pieces`), where the object's pieces are known.
        pieces: those pieces (object space, as carved).
        named_pieces: the ids of the pieces the object has over its whole sequence, the same
            at every frame (its pieces at its break, or with every crack grown): what ID mattes
            name (a renderer's parts stay fixed while a crack splits the object).
        maps: the cracks drawn as maps on ``surface`` (issue 39; its ``uvs`` are then the atlas's
            the maps lie on), or None for an object whose cracks are all carved.
        drawn: how each of its cracks is drawn at this frame (``geometry`` or ``maps``), for an
            object with maps.
    """

    name: str
    surface: ShadedMesh
    crack: ShadedMesh
    surface_pieces: np.ndarray | None = None
    crack_pieces: np.ndarray | None = None
    pieces: tuple = ()
    named_pieces: tuple[int, ...] = ()
    maps: CrackMaps | None = None
    drawn: tuple[str, ...] = ()


def apply_transform(matrix: np.ndarray, points: np.ndarray) -> np.ndarray:
    """``points (n, 3)`` through the affine ``matrix (4, 4)``."""
    return points @ matrix[:3, :3].T + matrix[:3, 3]


def world_scale(to_world: np.ndarray) -> float:
    """World units per object unit of ``to_world (4, 4)``: the cube root of its linear part's
    determinant (its uniform scale)."""
    return float(abs(np.linalg.det(to_world[:3, :3]))) ** (1.0 / 3.0)


def posed(
    name: str,
    cracked: CrackedMesh,
    to_world: np.ndarray,
    smooth: bool = False,
    crease_angle: float = 40.0,
    surface_uv_scale: float | None = None,
    crack_uv_scale: float | None = None,
    impacts: tuple[ImpactZone, ...] = (),
    face_pieces: np.ndarray | None = None,
    pieces: tuple = (),
    named_pieces: tuple[int, ...] = (),
    atlas: tuple[np.ndarray, np.ndarray, UVAtlas] | None = None,
) -> ObjectFrame:
    """The cracked mesh in world space, split into surface and crack walls, with shading attributes.

    Args:
        name: the object's name.
        cracked: the carved object, object space.
        to_world: ``(4, 4)`` object-to-world matrix.
        smooth: smooth normals (crease angle) on the surface; crack walls always stay flat.
        crease_angle: degrees.
        surface_uv_scale, crack_uv_scale: object units per texture repeat of box-projected texture
            coordinates (from object space, so a texture moves with its object); None for none.
        impacts: the cracks' crushed zones (object space): the crack walls get
            :attr:`ShadedMesh.crushed` weights where any has a crushed radius.
        face_pieces: ``(m,)`` the piece id of each face of ``cracked``, or None.
        pieces: the pieces those ids name.
        named_pieces: see :attr:`ObjectFrame.named_pieces`.
        atlas: ``(vertices, faces, atlas)`` of the object's mesh (object space): the surface's
            texture coordinates are then the atlas's (crack maps), not box-projected.
    """
    vertices = apply_transform(to_world, cracked.vertices)
    faces = cracked.faces[:, ::-1] if np.linalg.det(to_world[:3, :3]) < 0 else cracked.faces

    def part(mask: np.ndarray, part_smooth: bool, uv_scale: float | None, mapped: bool = False) -> ShadedMesh:
        chosen = faces[mask]
        used, inverse = np.unique(chosen.ravel(), return_inverse=True)
        compact = inverse.reshape(-1, 3)
        corners = None
        if mapped:
            corners = transferred_uvs(atlas[0], atlas[1], atlas[2], cracked.vertices[used], compact)
        return shaded(vertices[used], compact, part_smooth, crease_angle, uv_scale, cracked.vertices[used], corners)

    walls = part(cracked.crack, False, crack_uv_scale)
    if any(zone.crushed_radius > 0 for zone in impacts) and len(walls.faces):
        # World-space zones: the walls' vertices are world space (and split per projection).
        stretch = world_scale(to_world)
        world = tuple(
            replace(zone, centre=apply_transform(to_world, zone.centre[None])[0], crushed_radius=zone.crushed_radius * stretch)
            for zone in impacts
        )
        walls = replace(walls, crushed=crushed_weights(walls.vertices, world))
    surface = part(~cracked.crack, smooth, surface_uv_scale, atlas is not None)
    if face_pieces is None:
        return ObjectFrame(name, surface, walls)
    return ObjectFrame(
        name, surface, walls, face_pieces[~cracked.crack], face_pieces[cracked.crack], tuple(pieces), tuple(named_pieces)
    )


def moved(frame: ObjectFrame, transforms: dict[int, np.ndarray]) -> ObjectFrame:
    """``frame`` with each piece ``transforms`` names moved by its ``(4, 4)`` world transform
    (positions and normals; texture coordinates and crushed weights stay on the piece)."""

    def move(mesh: ShadedMesh, labels: np.ndarray | None) -> ShadedMesh:
        if labels is None or not len(mesh.faces):
            return mesh
        vertex_piece = np.full(len(mesh.vertices), -1, dtype=np.int64)
        vertex_piece[mesh.faces.ravel()] = np.repeat(labels, 3)
        vertices = mesh.vertices.copy()
        normals = None if mesh.normals is None else mesh.normals.copy()
        for piece, transform in transforms.items():
            chosen = vertex_piece == piece
            vertices[chosen] = vertices[chosen] @ transform[:3, :3].T + transform[:3, 3]
            if normals is not None:
                normals[chosen] = normals[chosen] @ transform[:3, :3].T
        return replace(mesh, vertices=vertices, normals=normals)

    return replace(frame, surface=move(frame.surface, frame.surface_pieces), crack=move(frame.crack, frame.crack_pieces))
