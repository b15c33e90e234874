"""Texture space for crack maps: a UV atlas of a surface and the surface point of every texel
(numpy; the atlas by xatlas).

A crack drawn as maps (issue 39, the paper's closing suggestion) needs texture coordinates in
which no two parts of the surface share a texel. A mesh's own UVs are used when they are that;
otherwise :func:`uv_atlas` cuts the surface into charts and packs them (xatlas, the unwrapper
game engines use). :func:`texel_points` then finds, for every texel a chart covers, the surface
point at its centre: what a bake evaluates the crack at.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import xatlas
from scipy.spatial import cKDTree

#: Texels of empty gutter xatlas leaves around each chart at :data:`PACK_RESOLUTION`, so a
#: bilinear lookup near a chart's edge never reads a neighbour's texels (at lower bake resolutions
#: the gutter shrinks in proportion: half a texel at a quarter of it).
PACK_PADDING = 4
#: The texture width the atlas is packed for (a bake may use another power of two).
PACK_RESOLUTION = 1024


@dataclass(frozen=True)
class UVAtlas:
    """A surface re-indexed onto a UV atlas.

    Attributes:
        source: ``(n,)`` int64 the vertex of the input mesh each atlas vertex copies (a vertex on
            a chart seam is copied once per chart).
        faces: ``(m, 3)`` int64 the input's faces, in the same order, over the atlas vertices.
        uvs: ``(n, 2)`` float64 in [0, 1].
    """

    source: np.ndarray
    faces: np.ndarray
    uvs: np.ndarray


def uv_atlas(vertices: np.ndarray, faces: np.ndarray) -> UVAtlas:
    """A UV atlas of a triangle mesh, charts packed without overlap (xatlas, deterministic).

    Args:
        vertices: ``(n, 3)``.
        faces: ``(m, 3)`` int64.
    """
    atlas = xatlas.Atlas()
    atlas.add_mesh(np.ascontiguousarray(vertices, dtype=np.float32), np.ascontiguousarray(faces, dtype=np.uint32))
    pack = xatlas.PackOptions()
    pack.resolution = PACK_RESOLUTION
    pack.padding = PACK_PADDING
    pack.bilinear = True
    atlas.generate(xatlas.ChartOptions(), pack)
    source, indices, uvs = atlas[0]
    return UVAtlas(np.asarray(source, dtype=np.int64), np.asarray(indices, dtype=np.int64), np.asarray(uvs, dtype=np.float64))


@dataclass(frozen=True)
class Texels:
    """The texels a surface's atlas covers, at one resolution.

    Attributes:
        resolution: the texture's width and height in texels.
        rows, columns: ``(t,)`` int64 each covered texel: row ``floor(v r)``, column ``floor(u r)``
            (Mitsuba's bitmap texture reads row 0 at ``v`` = 0).
        faces: ``(t,)`` int64 the face under the texel's centre.
        barycentric: ``(t, 3)`` the centre's weights on that face's corners.
    """

    resolution: int
    rows: np.ndarray
    columns: np.ndarray
    faces: np.ndarray
    barycentric: np.ndarray

    def points(self, vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
        """``(t, 3)`` the texels' centres on the mesh ``vertices (n, 3)``, ``faces (m, 3)``
        (the atlas's, or any mesh with the same faces)."""
        return np.einsum("tk,tkd->td", self.barycentric, vertices[faces[self.faces]])


def _centre_hits(uvs: np.ndarray, faces: np.ndarray, resolution: int, chunk: int = 1 << 21, limits=None):
    """Every (face, texel centre inside it) pair: faces, x, y (y up) and barycentric weights;
    ``limits``: ``(m, 2, 2)`` a texel-space box per face to look in (None: the face's own)."""
    corners = uvs[faces] * resolution  # (m, 3, 2) in texel units
    low = np.floor(corners.min(axis=1) - 0.5).astype(np.int64).clip(0, resolution - 1)
    high = np.ceil(corners.max(axis=1) - 0.5).astype(np.int64).clip(0, resolution - 1)
    if limits is not None:
        low = np.maximum(low, np.floor(limits[:, 0] - 0.5).astype(np.int64))
        high = np.minimum(high, np.ceil(limits[:, 1] - 0.5).astype(np.int64))
    counts = np.where(np.all(high >= low, axis=1), (high[:, 0] - low[:, 0] + 1) * (high[:, 1] - low[:, 1] + 1), 0)
    bounds = np.concatenate([[0], np.cumsum(counts)])
    hits: list[tuple[np.ndarray, ...]] = []
    start = 0
    while start < len(faces):
        stop = max(int(np.searchsorted(bounds, bounds[start] + chunk, side="right")) - 1, start + 1)
        repeat = counts[start:stop]
        face = np.repeat(np.arange(start, stop), repeat)
        rank = np.arange(int(repeat.sum())) - np.repeat(np.cumsum(repeat) - repeat, repeat)
        width = high[face, 0] - low[face, 0] + 1
        x = low[face, 0] + rank % width
        y = low[face, 1] + rank // width
        px, py = x + 0.5, y + 0.5
        a, b, c = corners[face, 0], corners[face, 1], corners[face, 2]
        area = (b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0])
        safe = np.where(np.abs(area) > 1e-18, area, 1.0)
        w1 = ((px - a[:, 0]) * (c[:, 1] - a[:, 1]) - (py - a[:, 1]) * (c[:, 0] - a[:, 0])) / safe
        w2 = ((b[:, 0] - a[:, 0]) * (py - a[:, 1]) - (b[:, 1] - a[:, 1]) * (px - a[:, 0])) / safe
        w0 = 1.0 - w1 - w2
        inside = (np.abs(area) > 1e-18) & (w0 >= -1e-9) & (w1 >= -1e-9) & (w2 >= -1e-9)
        hits.append((face[inside], x[inside], y[inside], np.stack([w0, w1, w2], axis=1)[inside]))
        start = stop
    if not hits:
        return np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros((0, 3))
    return tuple(np.concatenate(part) for part in zip(*hits))


def texel_points(
    uvs: np.ndarray,
    faces: np.ndarray,
    resolution: int,
    region: tuple[np.ndarray, np.ndarray] | None = None,
    vertices: np.ndarray | None = None,
) -> Texels:
    """The texels whose centres lie in a face of the atlas (a centre on a shared edge: the
    first face's).

    Args:
        uvs: ``(n, 2)`` atlas coordinates in [0, 1].
        faces: ``(m, 3)`` int64 over them.
        resolution: texels per side.
        region: ``(low (3,), high (3,))`` a box in space: only texels whose surface points may
            lie in it (those of faces that reach it, within the box's image in each face's
            texture space), for a bake that needs no texel far from a crack; with ``vertices``
            ``(n, 3)`` the atlas's positions.
    """
    limits = None
    if region is not None:
        corners = vertices[faces]
        low, high = (np.asarray(bound, dtype=np.float64) for bound in region)
        reaches = np.all(corners.max(axis=1) >= low, axis=1) & np.all(corners.min(axis=1) <= high, axis=1)
        limits = np.zeros((len(faces), 2, 2))
        limits[:, 0], limits[:, 1] = 1.0, 0.0  # empty where the face does not reach the box
        chosen = np.flatnonzero(reaches)
        if len(chosen):
            # The box's part of a face's plane lies in the hull of the box's corners projected on it,
            # whose image in texture space the face's own (affine) map gives.
            box = np.array(
                [[low[0] if i & 1 else high[0], low[1] if i & 2 else high[1], low[2] if i & 4 else high[2]] for i in range(8)]
            )
            a, b, c = (corners[chosen][:, k] for k in range(3))
            weights = _barycentric(box[None, :, :], a[:, None], b[:, None], c[:, None])  # (k, 8, 3)
            texture = np.einsum("kbc,kcd->kbd", weights, uvs[faces[chosen]]) * resolution
            limits[chosen, 0], limits[chosen, 1] = texture.min(axis=1), texture.max(axis=1)
    face, x, y, weights = _centre_hits(uvs, faces, resolution, limits=limits)
    _, first = np.unique(y * resolution + x, return_index=True)
    return Texels(resolution, y[first], x[first], face[first], weights[first])


def overlapping_texels(uvs: np.ndarray, faces: np.ndarray, resolution: int) -> int:
    """How many texel centres lie strictly inside two or more faces of the atlas (0 for a valid
    atlas; a centre on an edge two neighbouring faces share does not count)."""
    face, x, y, weights = _centre_hits(uvs, faces, resolution)
    strict = np.all(weights > 1e-6, axis=1)
    keys = y[strict] * resolution + x[strict]
    return int(len(keys) - len(np.unique(keys)))


def transferred_uvs(
    vertices: np.ndarray, faces: np.ndarray, atlas: UVAtlas, surface: np.ndarray, surface_faces: np.ndarray
) -> np.ndarray:
    """Atlas coordinates of the corners of a surface that lies on the atlas's mesh (carved from
    it: each of its faces part of one of the mesh's, or of coplanar neighbours).

    Each face takes the mesh face its centroid lies in (of the 16 with the nearest centroids,
    the one nearest its plane that holds it), and its corners that face's linear map.

    Args:
        vertices, faces: the mesh the atlas was made for, ``(n, 3)`` and ``(m, 3)``.
        surface: ``(k, 3)`` the surface's vertices, in the mesh's space.
        surface_faces: ``(j, 3)``.

    Returns:
        ``(j, 3, 2)``.
    """
    if not len(surface_faces):
        return np.zeros((0, 3, 2))
    result = np.zeros((len(surface_faces), 3, 2))
    # Faces the carve left as they were (every face, for an uncarved object) are found by their
    # corners' positions: exact, and the bulk of a large mesh.
    _, ids = np.unique(np.concatenate([vertices, surface]), axis=0, return_inverse=True)
    ids = ids.ravel()
    count = int(ids.max()) + 1
    own, theirs = ids[: len(vertices)][faces], ids[len(vertices) :][surface_faces]

    def code(triples: np.ndarray) -> np.ndarray:
        ordered = np.sort(triples, axis=1).astype(np.int64)
        return (ordered[:, 0] * count + ordered[:, 1]) * count + ordered[:, 2]

    own_codes = code(own)
    order = np.argsort(own_codes, kind="stable")
    codes = code(theirs)
    at = np.clip(np.searchsorted(own_codes[order], codes), 0, len(order) - 1)
    same = own_codes[order][at] == codes
    source = order[at[same]]
    corner = (own[source][:, None, :] == theirs[same][:, :, None]).argmax(axis=2)
    result[same] = atlas.uvs[atlas.faces[source][np.arange(len(source))[:, None], corner]]
    if same.all():
        return result
    rest = np.flatnonzero(~same)
    result[rest] = _projected_uvs(vertices, faces, atlas, surface, surface_faces[rest])
    return result


def _projected_uvs(
    vertices: np.ndarray, faces: np.ndarray, atlas: UVAtlas, surface: np.ndarray, surface_faces: np.ndarray
) -> np.ndarray:
    """:func:`transferred_uvs` for faces the carve made: by the mesh face under each centroid."""
    corners = vertices[faces]
    tree = cKDTree(corners.mean(axis=1))
    centre = surface[surface_faces].mean(axis=1)
    count = min(16, len(faces))
    _, candidates = tree.query(centre, count)
    candidates = np.asarray(candidates).reshape(len(centre), count)
    a, b, c = (corners[candidates][:, :, k] for k in range(3))  # (j, count, 3)
    weights = _barycentric(centre[:, None, :], a, b, c)
    normal = np.cross(b - a, c - a)
    normal /= np.maximum(np.linalg.norm(normal, axis=-1, keepdims=True), 1e-30)
    height = np.abs(np.einsum("jkd,jkd->jk", centre[:, None, :] - a, normal))
    outside = np.clip(-weights, 0.0, None).sum(axis=-1)
    score = height + 1e3 * outside * np.sqrt(np.linalg.norm(np.cross(b - a, c - a), axis=-1))
    chosen = candidates[np.arange(len(centre)), np.argmin(score, axis=1)]
    corner_weights = _barycentric(surface[surface_faces], *(corners[chosen][:, None, k] for k in range(3)))
    return np.einsum("jck,jkd->jcd", corner_weights, atlas.uvs[atlas.faces[chosen]])


def _barycentric(point: np.ndarray, a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    """Weights ``(..., 3)`` of ``point`` projected on the plane of triangles ``a b c`` (broadcast)."""
    e1, e2, d = b - a, c - a, point - a
    d11, d12, d22 = (e1 * e1).sum(-1), (e1 * e2).sum(-1), (e2 * e2).sum(-1)
    p1, p2 = (d * e1).sum(-1), (d * e2).sum(-1)
    det = d11 * d22 - d12 * d12
    det = np.where(np.abs(det) > 1e-300, det, 1.0)
    w1 = (d22 * p1 - d12 * p2) / det
    w2 = (d11 * p2 - d12 * p1) / det
    return np.stack([1.0 - w1 - w2, w1, w2], axis=-1)


def gutter_texels(resolution: int) -> float:
    """Texels of the gutter round each chart at ``resolution`` (:data:`PACK_PADDING` at
    :data:`PACK_RESOLUTION`, in proportion elsewhere)."""
    return PACK_PADDING * resolution / PACK_RESOLUTION


def spread_into_gutters(images: list[np.ndarray], covered: np.ndarray) -> list[np.ndarray]:
    """``images`` (each ``(h, w, ...)``) with every texel ``covered (h, w)`` does not mark given
    its nearest covered texel's value, so a bilinear lookup at a chart's edge reads the chart's own."""
    if not covered.any() or covered.all():
        return images
    from scipy import ndimage

    _, (rows, columns) = ndimage.distance_transform_edt(~covered, return_indices=True)
    return [image[rows, columns] for image in images]


def box_texture_on_atlas(surface, to_object: np.ndarray, uv_scale: float, resolution: int, tile: np.ndarray) -> np.ndarray:
    """A repeating texture as box projection lays it on a surface, moved into the surface's atlas:
    what a material's texture becomes on an object whose texture coordinates are its atlas's.

    Args:
        surface: the surface (:class:`pipeline.geometry.shading.ShadedMesh`, world space, its
            ``uvs`` the atlas's).
        to_object: ``(4, 4)`` world to object space, where the box projection is made
            (:func:`pipeline.geometry.shading.box_uvs`).
        uv_scale: object units per repeat of ``tile``.
        resolution: texels per side of the result.
        tile: ``(h, w, c)`` the texture (row 0 at ``v`` = 0, as Mitsuba reads a bitmap).

    Returns:
        ``(resolution, resolution, c)`` float32 (texels no chart covers: their nearest's value).
    """
    from pipeline.geometry.shading import box_uvs

    vertices = surface.vertices @ to_object[:3, :3].T + to_object[:3, 3]
    texels = texel_points(surface.uvs, surface.faces, resolution)
    corner_uvs, _ = box_uvs(vertices, surface.faces, uv_scale)
    uv = np.einsum("tk,tkd->td", texels.barycentric, corner_uvs[texels.faces])
    height, width = tile.shape[:2]
    # Bilinear, repeating: texel centres at (i + 0.5) / size.
    x = uv[:, 0] * width - 0.5
    y = uv[:, 1] * height - 0.5
    x0, y0 = np.floor(x).astype(np.int64), np.floor(y).astype(np.int64)
    fx, fy = (x - x0)[:, None], (y - y0)[:, None]

    def at(row: np.ndarray, column: np.ndarray) -> np.ndarray:
        return tile[row % height, column % width].astype(np.float64)

    values = (1 - fy) * ((1 - fx) * at(y0, x0) + fx * at(y0, x0 + 1)) + fy * ((1 - fx) * at(y0 + 1, x0) + fx * at(y0 + 1, x0 + 1))
    image = np.zeros((resolution, resolution, tile.shape[2]), dtype=np.float32)
    covered = np.zeros((resolution, resolution), dtype=bool)
    image[texels.rows, texels.columns] = values
    covered[texels.rows, texels.columns] = True
    return spread_into_gutters([image], covered)[0]


def uv_coverage(atlas: UVAtlas) -> float:
    """The share of the unit square the atlas's charts cover."""
    uv = atlas.uvs[atlas.faces]
    doubled = (uv[:, 1, 0] - uv[:, 0, 0]) * (uv[:, 2, 1] - uv[:, 0, 1]) - (uv[:, 1, 1] - uv[:, 0, 1]) * (
        uv[:, 2, 0] - uv[:, 0, 0]
    )
    return float(0.5 * np.abs(doubled).sum())
