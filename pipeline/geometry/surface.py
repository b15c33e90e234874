"""Triangle meshes as surfaces to march on: adjacency, normals, anchors (paper, Section 3.1).

Pure numpy; arrays are float64 positions in object units and int64 indices.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from pipeline.errors import MeshError
from pipeline.geometry.vectors import cross, lengths


@dataclass(frozen=True)
class SurfaceMesh:
    """A triangle mesh with the adjacency a surface walker needs.

    Attributes:
        vertices: ``(n, 3)`` float64 positions.
        faces: ``(m, 3)`` int64 vertex indices, counter-clockwise seen from outside.
    """

    vertices: np.ndarray
    faces: np.ndarray

    def __post_init__(self) -> None:
        vertices = np.array(self.vertices, dtype=np.float64).reshape(-1, 3)
        faces = np.array(self.faces, dtype=np.int64).reshape(-1, 3)
        if len(faces) == 0:
            raise MeshError("the mesh has no faces")
        if not np.all(np.isfinite(vertices)):
            bad = int(np.flatnonzero(~np.all(np.isfinite(vertices), axis=1))[0])
            raise MeshError(f"vertex {bad} is not finite (NaN or infinity); fix or remove it")
        if faces.min() < 0 or faces.max() >= len(vertices):
            raise MeshError(f"faces refer to vertices outside 0..{len(vertices) - 1}")
        vertices.setflags(write=False)
        faces.setflags(write=False)
        object.__setattr__(self, "vertices", vertices)
        object.__setattr__(self, "faces", faces)
        degenerate = np.flatnonzero(self.face_areas <= 1e-14 * self.scale**2)
        if len(degenerate):
            raise MeshError(f"{len(degenerate)} degenerate face(s) (zero area), e.g. face {degenerate[0]}; remove them")

    @cached_property
    def scale(self) -> float:
        """Length of the bounding box diagonal: the mesh's own unit of size."""
        return float(np.linalg.norm(np.ptp(self.vertices, axis=0)))

    @cached_property
    def face_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """``(m, 3)`` lows and highs of each face's box (for :func:`ray_hits` and :meth:`closest_point`)."""
        return self.corners.min(axis=1), self.corners.max(axis=1)

    @cached_property
    def mean_edge(self) -> float:
        """Mean edge length (object units)."""
        return float(lengths(self.corners - np.roll(self.corners, 1, axis=1), axis=2).mean())

    @cached_property
    def corners(self) -> np.ndarray:
        """``(m, 3, 3)`` positions of each face's three vertices."""
        return self.vertices[self.faces]

    @cached_property
    def face_areas(self) -> np.ndarray:
        c = self.vertices[self.faces]
        return 0.5 * lengths(cross(c[:, 1] - c[:, 0], c[:, 2] - c[:, 0]))

    @cached_property
    def face_normals(self) -> np.ndarray:
        """``(m, 3)`` unit normals (right-hand rule on the face's vertex order)."""
        c = self.corners
        n = cross(c[:, 1] - c[:, 0], c[:, 2] - c[:, 0])
        return n / lengths(n, keepdims=True)

    @cached_property
    def vertex_normals(self) -> np.ndarray:
        """``(n, 3)`` unit averages of the normals of the faces around each vertex."""
        sums = np.zeros_like(self.vertices)
        for k in range(3):
            np.add.at(sums, self.faces[:, k], self.face_normals)
        length = lengths(sums, keepdims=True)
        return sums / np.where(length == 0, 1.0, length)

    @cached_property
    def _twin_edges(self) -> np.ndarray:
        """``(3 m,)`` for each face's edge k (at ``3 face + k``, from corner k to corner k+1), the
        same edge of the face across it, likewise numbered; -1 on a boundary. Edges shared by
        more than two faces raise :class:`MeshError`."""
        m = len(self.faces)
        a = self.faces
        b = np.roll(self.faces, -1, axis=1)
        lo, hi = np.minimum(a, b).ravel(), np.maximum(a, b).ravel()
        key = lo * (len(self.vertices) + 1) + hi
        # Any sort: an edge has at most two faces, and a pair's two faces get each other either way.
        order = np.argsort(key)
        sorted_key = key[order]
        counts = np.diff(np.flatnonzero(np.concatenate([[True], sorted_key[1:] != sorted_key[:-1], [True]])))
        if np.any(counts > 2):
            raise MeshError(f"{int(np.sum(counts > 2))} edge(s) are shared by more than two faces (non-manifold)")
        twins = np.full(3 * m, -1, dtype=np.int64)
        same = np.flatnonzero(sorted_key[1:] == sorted_key[:-1])
        first, second = order[same], order[same + 1]
        twins[first] = second
        twins[second] = first
        return twins

    @cached_property
    def neighbours(self) -> np.ndarray:
        """``(m, 3)`` the face across edge k of each face (edge k runs from corner k to corner
        k+1); -1 on a boundary. Edges shared by more than two faces raise :class:`MeshError`."""
        twins = self._twin_edges
        neighbours = np.where(twins >= 0, twins // 3, -1).reshape(-1, 3)
        neighbours.setflags(write=False)
        return neighbours

    @cached_property
    def entry_edges(self) -> np.ndarray:
        """``(m, 3)`` for edge k of each face, the index of the same edge in the face across it
        (-1 on a boundary): where a walk that crosses edge k enters the next face."""
        # The twin half-edge's corner: known from the pairing itself (searching the neighbour's
        # three edges for the shared one took 40 ms of the bunny's 75k faces).
        twins = self._twin_edges
        entry = np.where(twins >= 0, twins % 3, -1).reshape(-1, 3)
        entry.setflags(write=False)
        return entry

    @property
    def boundary_edge_count(self) -> int:
        return int(np.sum(self.neighbours < 0))

    def closest_point(self, point: np.ndarray) -> tuple[int, np.ndarray, float]:
        """The surface point nearest ``point``: ``(face, barycentric (3,), distance)``."""
        point = np.asarray(point, dtype=np.float64)
        # Only faces whose boxes are no farther than the nearest vertex can hold the nearest point
        # (the exact test on all 75k faces of the bunny took 35 ms; on these, well under 1).
        low, high = self.face_bounds
        offsets = self.vertices - point
        reach = float(np.sqrt(np.min(np.einsum("ij,ij->i", offsets, offsets))))
        gap = np.maximum(np.maximum(low - point, point - high), 0.0)
        candidates = np.flatnonzero(np.einsum("ij,ij->i", gap, gap) <= reach * reach * (1 + 1e-9))
        if len(candidates) == 0:  # a point of nan or inf: the exact test decides (and fails) as before
            candidates = np.arange(len(self.faces))
        closest = closest_points_on_triangles(point, self.corners[candidates])
        distance = lengths(closest - point)
        nearest = int(np.argmin(distance))
        face = int(candidates[nearest])
        return face, barycentric(self.corners[face], closest[nearest]), float(distance[nearest])

    def cast_ray(self, origin: np.ndarray, direction: np.ndarray) -> tuple[int, np.ndarray] | None:
        """First hit of the ray ``origin + t direction`` (t > 0): ``(face, barycentric)`` or None."""
        # Rays from beyond the float range (a fuzzed scene) overflow to inf/nan: no hit, no warning.
        with np.errstate(all="ignore"):
            origin = np.asarray(origin, dtype=np.float64)
            direction = np.asarray(direction, dtype=np.float64)
            direction = direction / np.linalg.norm(direction)
            c = self.corners
            u, v, t, ok = _ray_triangle(origin, direction[None], c[:, 0], c[:, 1] - c[:, 0], c[:, 2] - c[:, 0])
            hit = ok & (u >= 0) & (v >= 0) & (u + v <= 1) & (t > 1e-12 * self.scale)
        if not hit.any():
            return None
        face = int(np.flatnonzero(hit)[np.argmin(t[hit])])
        return face, np.array([1.0 - u[face] - v[face], u[face], v[face]])


def signed_volume(vertices: np.ndarray, faces: np.ndarray) -> float:
    """Volume enclosed by a closed mesh, positive when its faces point outward."""
    a, b, c = vertices[faces[:, 0]], vertices[faces[:, 1]], vertices[faces[:, 2]]
    return float(np.einsum("ij,ij->i", a, cross(b, c)).sum() / 6.0)


def barycentric(triangle: np.ndarray, point: np.ndarray) -> np.ndarray:
    """Barycentric coordinates ``(3,)`` of ``point`` projected into ``triangle`` ``(3, 3)``."""
    a, b, c = triangle
    v0, v1, v2 = b - a, c - a, point - a
    d00, d01, d11 = v0 @ v0, v0 @ v1, v1 @ v1
    d20, d21 = v2 @ v0, v2 @ v1
    denominator = d00 * d11 - d01 * d01
    v = (d11 * d20 - d01 * d21) / denominator
    w = (d00 * d21 - d01 * d20) / denominator
    return np.array([1.0 - v - w, v, w])


def closest_points_on_triangles(point: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    """Closest point to ``point`` ``(3,)`` on each triangle ``(m, 3, 3)``: ``(m, 3)``.

    Ericson, Real-Time Collision Detection, 5.1.5, vectorized over triangles.
    """
    a, b, c = triangles[:, 0], triangles[:, 1], triangles[:, 2]
    ab, ac, ap = b - a, c - a, point - a
    d1, d2 = np.einsum("ij,ij->i", ab, ap), np.einsum("ij,ij->i", ac, ap)
    bp = point - b
    d3, d4 = np.einsum("ij,ij->i", ab, bp), np.einsum("ij,ij->i", ac, bp)
    cp = point - c
    d5, d6 = np.einsum("ij,ij->i", ab, cp), np.einsum("ij,ij->i", ac, cp)
    va = d3 * d6 - d5 * d4
    vb = d5 * d2 - d1 * d6
    vc = d1 * d4 - d3 * d2
    with np.errstate(divide="ignore", invalid="ignore"):
        denominator = 1.0 / (va + vb + vc)
        v = vb * denominator
        w = vc * denominator
        result = a + ab * v[:, None] + ac * w[:, None]
        # Edge regions.
        t_ab = d1 / (d1 - d3)
        on_ab = (vc <= 0) & (d1 >= 0) & (d3 <= 0)
        result = np.where(on_ab[:, None], a + t_ab[:, None] * ab, result)
        t_ac = d2 / (d2 - d6)
        on_ac = (vb <= 0) & (d2 >= 0) & (d6 <= 0)
        result = np.where(on_ac[:, None], a + t_ac[:, None] * ac, result)
        t_bc = (d4 - d3) / ((d4 - d3) + (d5 - d6))
        on_bc = (va <= 0) & ((d4 - d3) >= 0) & ((d5 - d6) >= 0)
        result = np.where(on_bc[:, None], b + t_bc[:, None] * (c - b), result)
    # Vertex regions last: they win.
    result = np.where(((d1 <= 0) & (d2 <= 0))[:, None], a, result)
    result = np.where(((d3 >= 0) & (d4 <= d3))[:, None], b, result)
    result = np.where(((d6 >= 0) & (d5 <= d6))[:, None], c, result)
    return result


def _ray_triangle(
    origin: np.ndarray, direction: np.ndarray, a: np.ndarray, e1: np.ndarray, e2: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Möller and Trumbore's ray-triangle test, broadcast over rays and faces.

    Args:
        origin: ``(..., 3)`` ray origins.
        direction: ``(..., 1, 3)`` unit ray directions (one row per ray, against every face).
        a, e1, e2: ``(m, 3)`` each face's first corner and its two edges from it.

    Returns:
        ``u``, ``v`` (barycentric coordinates of the second and third corner), ``t`` (distance
        along the ray) and whether the ray is not parallel to the face, each ``(...)``.
    """
    p = cross(direction, e2)
    det = np.einsum("...i,...i->...", e1, p)
    ok = np.abs(det) > 1e-300
    inv = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)
    s = origin - a
    u = np.einsum("...i,...i->...", s, p) * inv
    q = cross(s, e1)
    v = np.matmul(q, np.swapaxes(direction, -1, -2))[..., 0] * inv  # a matrix product, as cast_ray always had
    t = np.einsum("...i,...i->...", e2, q) * inv
    return u, v, t, ok


#: :func:`ray_hits` looks down every ray this share of the longest reach first, then down the
#: rays that met nothing the next share, and so on, the whole reach last: most rays stop near
#: where they start (the opened share's, at a surface or a crack's wall: 0.04-0.07 of their reach
#: at the median, measured on the bunny, camel and fandisk), and a short reach meets few faces.
REACH_SHARES = (1 / 16, 1 / 4)

#: Rays a group of :func:`ray_hits`'s grid holds on average, at least (cells are coarsened to it).
GROUP_RAYS = 16

#: Rays and faces :func:`ray_hits` tests at once, at most (memory: a few arrays of this many doubles).
RAY_FACE_BATCH = 2_000_000


def ray_hits(
    corners: np.ndarray,
    origins: np.ndarray,
    directions: np.ndarray,
    reach: float | np.ndarray,
    bounds: tuple[np.ndarray, np.ndarray] | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """The first face each ray meets within ``reach``, and how far along the ray.

    Args:
        corners: ``(m, 3, 3)`` the faces' corners (``vertices[faces]``).
        origins: ``(k, 3)`` ray origins.
        directions: ``(k, 3)`` unit ray directions.
        reach: how far each ray goes (object units; a scalar or ``(k,)``).
        bounds: the faces' boxes, ``(m, 3)`` lows and highs, when the caller keeps them for
            many calls (else computed here).

    Returns:
        ``(k,)`` int64 face indices, -1 where a ray meets none, and ``(k,)`` float64 distances
        (inf where none).

    Möller and Trumbore's test against the faces whose boxes meet the box of all the rays'
    segments. Where that is more than :data:`RAY_FACE_BATCH` ray-face pairs, rays are grouped by
    the cell of a grid their origins fall in, and each group is tested against the faces whose
    boxes meet the box of its segments: first over the shares :data:`REACH_SHARES` of the longest
    reach (cells that long), the rays that met nothing that near going on to the next, then over
    their whole reach. Among equally near faces the lowest index wins, as when every ray is tested
    against every face.
    """
    corners = np.asarray(corners, dtype=np.float64).reshape(-1, 3, 3)
    origins = np.asarray(origins, dtype=np.float64).reshape(-1, 3)
    directions = np.asarray(directions, dtype=np.float64).reshape(-1, 3)
    reach = np.broadcast_to(np.asarray(reach, dtype=np.float64), (len(origins),))
    faces_hit = np.full(len(origins), -1, dtype=np.int64)
    distances = np.full(len(origins), np.inf)
    if len(origins) == 0 or len(corners) == 0:
        return faces_hit, distances
    face_low, face_high = (corners.min(axis=1), corners.max(axis=1)) if bounds is None else bounds
    everything = np.arange(len(origins))
    pool, pad = _faces_near(face_low, face_high, origins, directions, reach)
    longest = float(reach.max())
    if len(pool) * len(origins) <= RAY_FACE_BATCH or not np.isfinite(longest) or longest <= 0:
        # Few pairs: the plain test, no grouping to pay for (the carrier's gaps, a few rays a call).
        _test(corners, pool, origins, directions, reach, everything, faces_hit, distances)
        return faces_hit, distances
    pool = pool[np.argsort(face_low[pool, 0], kind="stable")]
    rays = everything
    for span in [*(np.minimum(reach, share * longest) for share in REACH_SHARES), reach]:
        # A ray whose first hit lies within the shorter span has it in the longer too: it is done.
        _grouped_hits(corners, face_low, face_high, pool, pad, origins, directions, span, rays, faces_hit, distances)
        rays = rays[(faces_hit[rays] < 0) & (span[rays] < reach[rays])]
        if len(rays) == 0:
            break
    return faces_hit, distances


def _faces_near(
    face_low: np.ndarray, face_high: np.ndarray, origins: np.ndarray, directions: np.ndarray, reach: np.ndarray
) -> tuple[np.ndarray, float]:
    """The faces (ascending) whose boxes meet the box of all the rays' segments, a hair wider so
    that a hit on its edge survives rounding; and that pad (object units)."""
    ends = origins + reach[:, None] * directions
    low, high = np.minimum(origins, ends).min(axis=0), np.maximum(origins, ends).max(axis=0)
    pad = 1e-9 * max(float(np.max(high - low)), float(np.max(np.abs(high))), 1e-300)
    return np.flatnonzero(((face_high >= low - pad) & (face_low <= high + pad)).all(axis=1)), pad


def _grouped_hits(
    corners: np.ndarray,
    face_low: np.ndarray,
    face_high: np.ndarray,
    pool: np.ndarray,
    pad: float,
    origins: np.ndarray,
    directions: np.ndarray,
    reach: np.ndarray,
    rays: np.ndarray,
    faces_hit: np.ndarray,
    distances: np.ndarray,
) -> None:
    """:func:`ray_hits` for the rays ``rays`` over ``reach`` ``(k,)``, grouped by grid cells as
    long as the longest of their reaches, each against the faces of ``pool`` (sorted by their
    boxes' lowest x) its segments' box meets; writes ``faces_hit`` and ``distances`` in place."""
    ends = origins[rays] + reach[rays, None] * directions[rays]
    low, high = np.minimum(origins[rays], ends), np.maximum(origins[rays], ends)
    cell, corner = float(reach[rays].max()), origins[rays].min(axis=0)
    while True:
        keys = np.floor((origins[rays] - corner) / cell).astype(np.int64)
        group = np.unique(keys, axis=0, return_inverse=True)[1].ravel()
        # Cells coarsened until they hold GROUP_RAYS rays on average: each group's test costs
        # about 0.25 ms however few its rays (the lids' probes, 900 rays of stone/branching
        # spread along the bunny's crack, made 430 groups and took 0.1 s).
        if int(group.max()) + 1 <= max(1, len(rays) // GROUP_RAYS):
            break
        cell *= 2.0
    order = np.argsort(group, kind="stable")
    starts = np.flatnonzero(np.concatenate([[True], group[order][1:] != group[order][:-1]]))
    pool_low, pool_high = face_low[pool], face_high[pool]
    # A group's candidates are one slice of the pool: faces starting before its box ends and no
    # more than the widest face before it starts.
    widest = float(np.max(pool_high[:, 0] - pool_low[:, 0]))
    for members in np.split(order, starts[1:]):
        lo, hi = low[members].min(axis=0) - pad, high[members].max(axis=0) + pad
        first, last = np.searchsorted(pool_low[:, 0], (lo[0] - widest, hi[0]), side="right")
        inside = ((pool_high[first:last] >= lo) & (pool_low[first:last] <= hi)).all(axis=1)
        # Ascending face indices: among equally near faces the lowest wins.
        _test(corners, np.sort(pool[first:last][inside]), origins, directions, reach, rays[members], faces_hit, distances)


def _test(
    corners: np.ndarray,
    near: np.ndarray,
    origins: np.ndarray,
    directions: np.ndarray,
    reach: np.ndarray,
    rays: np.ndarray,
    faces_hit: np.ndarray,
    distances: np.ndarray,
) -> None:
    """Each ray of ``rays`` against each face of ``near`` (ascending indices): its nearest hit
    within ``reach``, written into ``faces_hit`` and ``distances`` (-1 and inf where none)."""
    if len(near) == 0:
        faces_hit[rays], distances[rays] = -1, np.inf
        return
    a = corners[near, 0]
    e1, e2 = corners[near, 1] - a, corners[near, 2] - a
    step = max(1, RAY_FACE_BATCH // len(near))
    for begin in range(0, len(rays), step):
        batch = rays[begin : begin + step]
        u, v, t, usable = _ray_triangle(origins[batch, None], directions[batch, None], a, e1, e2)
        hit = usable & (u >= 0) & (v >= 0) & (u + v <= 1) & (t >= 0) & (t <= reach[batch, None])
        t = np.where(hit, t, np.inf)
        nearest = np.argmin(t, axis=1)
        best = t[np.arange(len(t)), nearest]
        found = np.isfinite(best)
        faces_hit[batch] = np.where(found, near[nearest], -1)
        distances[batch] = best


def face_components(faces: np.ndarray, vertex_count: int) -> np.ndarray:
    """``(m,)`` int64 the connected component (faces sharing a vertex) of each face, numbered
    0, 1, ... in the order of each component's lowest vertex."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    if not len(faces):
        return np.zeros(0, dtype=np.int64)
    edges = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]]])
    graph = coo_matrix((np.ones(len(edges)), (edges[:, 0], edges[:, 1])), shape=(vertex_count, vertex_count))
    vertex_component = connected_components(graph, directed=False)[1]
    _, labels = np.unique(vertex_component[faces[:, 0]], return_inverse=True)
    return labels.astype(np.int64)


def closed_and_oriented(faces: np.ndarray, vertex_count: int) -> bool:
    """Every edge shared by exactly two faces, running opposite ways."""
    a = faces.ravel()
    b = np.roll(faces, -1, axis=1).ravel()
    key = a * (vertex_count + 1) + b
    twin = b * (vertex_count + 1) + a
    return len(distinct(key)) == len(key) and bool(np.isin(key, twin).all())


def distinct(values: np.ndarray) -> np.ndarray:
    """The sorted distinct values of a 1-D array.

    ``np.unique(values)`` without ``return_*`` takes a hashing path in numpy 2.4 that is about 50
    times slower than sorting on large integer arrays with repeats (measured: 6 s against 0.12 s
    for 7 million int64), and mesh edges are exactly that.
    """
    ordered = np.sort(np.asarray(values).ravel())
    if len(ordered) == 0:
        return ordered
    return ordered[np.concatenate([[True], ordered[1:] != ordered[:-1]])]
