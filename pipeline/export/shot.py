"""What a shot's frames hold, as exchange formats take it (numpy only): each object's mesh per
frame exactly as the renderer received it, the camera and light frames in USD's conventions, and
per-frame mesh files.

Conventions (USD's, which the other formats share):

* Positions are the renderer's: float32, world space (Mitsuba takes float32 positions), world
  units are metres, +z up.
* An object is one mesh: its surface faces, then its crack walls; ``crack_faces`` says which.
* Shading normals are per face corner ("faceVarying"): the surface's smooth normals with hard
  creases where it is smooth, the face's own normal on flat faces and on every crack wall (the
  renderer shades crack walls flat).
* Texture coordinates have ``v`` up (USD, OpenGL): ``1 - v`` of Mitsuba's, whose ``v`` runs down
  an image.
* A transform is a ``(4, 4)`` matrix for column vectors; a camera or light looks down its local
  ``-z`` with ``+y`` up (USD's cameras and lights).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from pipeline.errors import CrackleError
from pipeline.geometry.object_frame import ObjectFrame
from pipeline.geometry.shading import face_normals

#: The film width the camera's focal length is stated for, millimetres (a full-frame sensor, as
#: the scene's ``f_number`` conversion uses).
SENSOR_WIDTH_MM = 36.0
#: Formats ``crackle export --format`` writes as a folder of per-frame meshes.
MESH_FORMATS = ("ply", "obj", "glb")


class ExportError(CrackleError):
    """A shot cannot be exported as asked (an output path or format that cannot be written)."""


@dataclass(frozen=True)
class ExportMesh:
    """One object at one frame as an exchange format holds it.

    Attributes:
        points: ``(n, 3)`` float32 world-space positions, the surface's vertices then the crack
            walls', bit for bit what the renderer received.
        faces: ``(m, 3)`` int32 triangles, the surface's then the crack walls'.
        crack_faces: ``(k,)`` int32 indices into ``faces`` of the crack walls (the last ``k``).
        normals: ``(m * 3, 3)`` float32 unit shading normals, one per face corner.
        uvs: ``(n, 2)`` float32 texture coordinates (``v`` up), or None where nothing is textured.
        crushed: ``(n,)`` float32 how crushed each vertex is (the impact's frosted zone, 0 on the
            surface), or None where nothing is.
    """

    points: np.ndarray
    faces: np.ndarray
    crack_faces: np.ndarray
    normals: np.ndarray
    uvs: np.ndarray | None
    crushed: np.ndarray | None

    @property
    def crack_mask(self) -> np.ndarray:
        """``(m,)`` bool: True on crack-wall faces."""
        mask = np.zeros(len(self.faces), dtype=bool)
        mask[self.crack_faces] = True
        return mask

    def extent(self) -> np.ndarray:
        """``(2, 3)`` float32 bounding box (min, max); zeros for an empty mesh."""
        if not len(self.points):
            return np.zeros((2, 3), dtype=np.float32)
        return np.stack([self.points.min(axis=0), self.points.max(axis=0)]).astype(np.float32)


def _corner_normals(vertices: np.ndarray, faces: np.ndarray, normals: np.ndarray | None) -> np.ndarray:
    """``(m * 3, 3)`` per-corner normals: the vertex normals where given, else each face's own."""
    if normals is not None:
        return np.asarray(normals, dtype=np.float64)[faces].reshape(-1, 3)
    own, _ = face_normals(np.asarray(vertices, dtype=np.float64), faces)
    own[~np.any(own != 0.0, axis=1)] = (0.0, 0.0, 1.0)  # a zero-area face: any unit normal
    return np.repeat(own, 3, axis=0)


def export_mesh(item: ObjectFrame) -> ExportMesh:
    """The mesh of one object at one frame (:class:`ExportMesh`) from what the renderer receives."""
    surface, walls = item.surface, item.crack
    points = np.concatenate([surface.vertices, walls.vertices]).astype(np.float32)
    faces = np.concatenate([surface.faces, walls.faces + len(surface.vertices)]).astype(np.int32)
    crack_faces = np.arange(len(surface.faces), len(faces), dtype=np.int32)
    normals = np.concatenate(
        [_corner_normals(surface.vertices, surface.faces, surface.normals), _corner_normals(walls.vertices, walls.faces, None)]
    ).astype(np.float32)
    uvs = None
    if surface.uvs is not None or walls.uvs is not None:
        parts = [part.uvs if part.uvs is not None else np.zeros((len(part.vertices), 2)) for part in (surface, walls)]
        uvs = np.concatenate(parts).astype(np.float32)
        uvs[:, 1] = 1.0 - uvs[:, 1]
    crushed = None
    if walls.crushed is not None:
        crushed = np.concatenate([np.zeros(len(surface.vertices)), walls.crushed]).astype(np.float32)
    return ExportMesh(points, faces, crack_faces, normals, uvs, crushed)


def split_pieces(item: ObjectFrame) -> dict[int, ObjectFrame]:
    """An object's frame as one frame per piece (by id), for an object whose frame knows them."""
    if item.surface_pieces is None:
        return {0: item}

    def part(mesh, labels: np.ndarray, piece: int):
        chosen = labels == piece
        faces = mesh.faces[chosen]
        used, inverse = np.unique(faces.ravel(), return_inverse=True)
        return replace(
            mesh,
            vertices=mesh.vertices[used],
            faces=inverse.reshape(-1, 3),
            normals=None if mesh.normals is None else mesh.normals[used],
            uvs=None if mesh.uvs is None else mesh.uvs[used],
            crushed=None if mesh.crushed is None else mesh.crushed[used],
        )

    ids = sorted(set(item.surface_pieces.tolist()) | set(item.crack_pieces.tolist()))
    return {
        piece: ObjectFrame(item.name, part(item.surface, item.surface_pieces, piece), part(item.crack, item.crack_pieces, piece))
        for piece in ids
    }


def look_frame(origin, target, up) -> np.ndarray:
    """``(4, 4)`` transform of a camera or light at ``origin`` looking at ``target`` with ``up``
    roughly up: local ``-z`` toward the target, ``+y`` up, ``+x`` right (Mitsuba's ``look_at``
    turned to USD's axes: the same picture)."""
    origin = np.asarray(origin, dtype=np.float64)
    forward = np.asarray(target, dtype=np.float64) - origin
    forward /= np.linalg.norm(forward)
    right = np.cross(forward, np.asarray(up, dtype=np.float64))
    right /= np.linalg.norm(right)
    true_up = np.cross(right, forward)
    matrix = np.eye(4)
    matrix[:3, 0], matrix[:3, 1], matrix[:3, 2], matrix[:3, 3] = right, true_up, -forward, origin
    return matrix


def light_up(origin, target) -> tuple[float, float, float]:
    """The ``up`` the renderer aims a light with (+z, or +y when it points straight up or down)."""
    direction = np.subtract(target, origin)
    return (0.0, 0.0, 1.0) if abs(direction[2]) < 0.999 * np.linalg.norm(direction) else (0.0, 1.0, 0.0)


def direction_frame(direction) -> np.ndarray:
    """``(4, 4)`` rotation whose local ``-z`` is ``direction`` (a distant light's)."""
    direction = np.asarray(direction, dtype=np.float64)
    return look_frame((0.0, 0.0, 0.0), direction, light_up((0.0, 0.0, 0.0), direction))


def focal_length_mm(fov_degrees: float) -> float:
    """Focal length (mm) that gives a :data:`SENSOR_WIDTH_MM` film the horizontal ``fov``."""
    return 0.5 * SENSOR_WIDTH_MM / math.tan(math.radians(0.5 * fov_degrees))


def f_stop(fov_degrees: float, aperture_radius: float) -> float:
    """The f-number of a lens of ``aperture_radius`` (world units, metres) at the focal length
    of :func:`focal_length_mm`; 0 for a pinhole (USD: no depth of field)."""
    if aperture_radius <= 0.0:
        return 0.0
    return focal_length_mm(fov_degrees) / 1000.0 / (2.0 * aperture_radius)


def environment_frame(rotation_degrees: float) -> np.ndarray:
    """``(4, 4)`` transform of a latitude-longitude environment: its map's pole (+y, the OpenEXR
    and USD ``DomeLight`` convention, Mitsuba's too) to world +z, then ``rotation`` degrees
    counter-clockwise about z (what the renderer applies)."""
    tilt = np.array([[1.0, 0, 0, 0], [0, 0, -1, 0], [0, 1, 0, 0], [0, 0, 0, 1]])  # +90 degrees about x
    angle = math.radians(rotation_degrees)
    turn = np.eye(4)
    turn[:2, :2] = [[math.cos(angle), -math.sin(angle)], [math.sin(angle), math.cos(angle)]]
    return turn @ tilt


def mesh_sequence_path(folder: Path, object_name: str, frame: int, mesh_format: str) -> Path:
    """Where ``--format`` writes one object's mesh of one frame: ``<folder>/<object>.<frame>.<format>``."""
    return Path(folder) / f"{object_name}.{frame:04d}.{mesh_format}"


def write_mesh_frame(folder: Path, object_name: str, frame: int, mesh_format: str, mesh: ExportMesh) -> Path:
    """Write one object's mesh of one frame (surface then crack walls, flagged) atomically."""
    from pipeline.geometry.mesh_files import write_mesh

    if mesh_format not in MESH_FORMATS:
        raise ExportError(f"--format {mesh_format!r}: use usd (the default) or one of {', '.join(MESH_FORMATS)}")
    path = mesh_sequence_path(folder, object_name, frame, mesh_format)
    # Doubles from the float32 positions: the file holds what the renderer received, exactly.
    write_mesh(path, mesh.points.astype(np.float64), mesh.faces.astype(np.int64), mesh.crack_mask)
    return path


def material_tile(material) -> np.ndarray | None:
    """``(h, w, 3)`` linear reflectance of one repeat of a material's texture (its file read and
    decoded from sRGB where it is 8-bit, or the procedural texture baked); None without one."""
    texture = material.texture
    if texture is None:
        return None
    if texture.kind != "file":
        from pipeline.scene.procedural import baked_texture

        return baked_texture(texture.kind, texture.resolution, texture.seed, material.color)
    import imageio.v3 as iio

    pixels = np.asarray(iio.imread(texture.file))
    if pixels.ndim == 2:
        pixels = np.repeat(pixels[..., None], 3, axis=2)
    values = pixels[..., :3].astype(np.float64)
    if np.issubdtype(pixels.dtype, np.integer):
        values /= float(np.iinfo(pixels.dtype).max)
        values = np.where(values <= 0.04045, values / 12.92, ((values + 0.055) / 1.055) ** 2.4)
    return values


def mapped_colour(item: ObjectFrame, spec, base: np.ndarray | None = None) -> np.ndarray:
    """``(r, r, 3)`` linear colour of an object whose cracks are drawn as maps, over its atlas: its
    surface's (``base``, its texture moved into the atlas, or its flat colour) where the mask is 0,
    its crack material's where it is 1 (row 0 at ``v`` = 0, as the maps). What an exchange format
    without a blend of two materials can carry of them (the relief is not)."""
    maps = item.maps
    size = maps.resolution
    surface = np.broadcast_to(np.asarray(spec.material.color, dtype=np.float64), (size, size, 3)) if base is None else base
    crack = np.asarray(spec.crack_material.color, dtype=np.float64)
    mask = maps.mask[..., None].astype(np.float64)
    return surface * (1.0 - mask) + crack * mask


def mapped_base(item: ObjectFrame, spec) -> np.ndarray | None:
    """The object's surface texture moved into its atlas at its maps' resolution (None: untextured)."""
    from pipeline.geometry.uv_atlas import box_texture_on_atlas

    tile = material_tile(spec.material)
    if tile is None or item.maps is None:
        return None
    repeat = spec.material.texture_repeat() / spec.scale
    return box_texture_on_atlas(item.surface, np.linalg.inv(spec.to_world()), repeat, item.maps.resolution, tile).astype(
        np.float64
    )
