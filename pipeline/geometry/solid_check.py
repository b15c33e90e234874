"""An independent validity check for triangle meshes meant as solids (numpy only; no manifold3d).

A closed mesh bounds a valid solid only if no two of its triangles cross. manifold3d does not
check this and gives wrong Booleans silently when it happens, so crackle checks its carving
volumes itself: exact triangle-triangle intersection tests (Möller's interval test, with a
coplanar fallback) on the candidate pairs a uniform grid finds. Triangles that share an edge or a
vertex are tested for crossing away from what they share.

Faces carry a *part* label (one tube, one junction): a crossing inside one part is a
self-intersection (a fold), a crossing between two parts an overlap.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pipeline.geometry.surface import distinct, ray_hits
from pipeline.geometry.vectors import cross, lengths

#: Triangles whose height is below this share of the mesh's size count as slivers (segments).
SLIVER = 1e-6
#: Distances below this share of the mesh's size count as touching (double precision leaves
#: Boolean output vertices about this far off the surfaces they lie on). Measured on the survey of
#: 12 templates on the icosphere and the bunny: 1e-8 turned near-coplanar neighbours into
#: "coplanar overlaps" (5 templates with 1-2 pairs), 1e-9 leaves one 1.5e-8-deep crossing of
#: glass/star's blades, which is real.
TOUCHING = 1e-9
#: Cap on (triangle, grid cell) incidences: the grid coarsens until it fits (bounded memory and time).
MAX_INCIDENCES = 4_000_000
#: Pairs of cell members made at a time by :func:`candidate_pairs` (bounded memory: 16 bytes each).
PAIR_CHUNK = 1 << 23


@dataclass(frozen=True)
class IntersectionReport:
    """Crossing triangle pairs of a mesh.

    Attributes:
        pairs: ``(k, 2)`` int64 face indices of crossing pairs (first < second).
        parts: ``(m,)`` the part label of every face.
    """

    pairs: np.ndarray
    parts: np.ndarray

    @property
    def self_intersections(self) -> np.ndarray:
        """Pairs within one part."""
        return self.pairs[self.parts[self.pairs[:, 0]] == self.parts[self.pairs[:, 1]]]

    @property
    def overlaps(self) -> np.ndarray:
        """Pairs between two parts."""
        return self.pairs[self.parts[self.pairs[:, 0]] != self.parts[self.pairs[:, 1]]]

    def folded_parts(self) -> np.ndarray:
        """Part labels with a self-intersection."""
        return distinct(self.parts[self.self_intersections[:, 0]])

    def overlapping_parts(self) -> np.ndarray:
        """``(j, 2)`` pairs of part labels that overlap."""
        if len(self.overlaps) == 0:
            return np.zeros((0, 2), dtype=np.int64)
        a, b = self.parts[self.overlaps[:, 0]], self.parts[self.overlaps[:, 1]]
        return np.unique(np.column_stack([np.minimum(a, b), np.maximum(a, b)]), axis=0)

    @property
    def valid(self) -> bool:
        return len(self.pairs) == 0

    def summary(self, part_count: int | None = None) -> dict[str, object]:
        """For ``crackle carve --check-volume``."""
        folded = self.folded_parts()
        overlapping = self.overlapping_parts()
        parts = int(part_count if part_count is not None else (self.parts.max() + 1 if len(self.parts) else 0))
        return {
            "valid": self.valid,
            "parts": parts,
            "crossing_triangle_pairs": int(len(self.pairs)),
            "self_intersecting_parts": int(len(folded)),
            "self_intersecting_pairs": int(len(self.self_intersections)),
            "overlapping_part_pairs": int(len(overlapping)),
            "overlapping_pairs": int(len(self.overlaps)),
        }


def candidate_pairs(corners: np.ndarray, cell: float | None = None) -> np.ndarray:
    """Pairs of triangles whose bounding boxes overlap: ``(k, 2)`` int64, first < second.

    Args:
        corners: ``(m, 3, 3)`` triangle corners.
        cell: grid cell size (default: the cheapest of :data:`CELL_TRIALS` times the median
            bounding-box extent; carving volumes' long thin strips make larger cells crowded
            and smaller ones long to fill).
    """
    m = len(corners)
    if m < 2:
        return np.zeros((0, 2), dtype=np.int64)
    low, high = corners.min(axis=1), corners.max(axis=1)
    extent = float(np.max(high.max(axis=0) - low.min(axis=0)))
    tiny = 1e-12 * max(extent, 1e-300)
    low, high = low - tiny, high + tiny
    origin = low.min(axis=0)
    if cell is None:
        # The cheapest of a few cell sizes about the median bounding-box extent, by the pairs its
        # cells hold plus its incidences: which is fastest depends on the mesh (measured: half the
        # median took 5.9 s against 14.6 s on the cube's glass/star cutter, the median 3.9 s
        # against 9.5 s on the bunny's); every size finds the same pairs.
        median = float(np.median((high - low).max(axis=1)))
        trials = [_cell_grid(low, high, origin, max(median * f, extent / 2048.0, 1e-300)) for f in CELL_TRIALS]
        key, triangle = min(trials, key=lambda grid: grid[2])[:2]
    else:
        key, triangle, _ = _cell_grid(low, high, origin, max(cell, extent / 2048.0, 1e-300))
    boundaries = np.flatnonzero(np.concatenate([[True], key[1:] != key[:-1], [True]]))
    group_size = np.diff(boundaries)
    group_start = boundaries[:-1]
    busy = group_size > 1
    group_size, group_start = group_size[busy], group_start[busy]
    # Every pair within every cell: the member at rank r pairs with the members after it.
    member_group = np.repeat(np.arange(len(group_size)), group_size)
    member = _ranges(group_start, group_size)
    rank = member - group_start[member_group]
    after = group_size[member_group] - 1 - rank
    if after.sum() == 0:
        return np.zeros((0, 2), dtype=np.int64)
    # Made and filtered a bounded number of pairs at a time: crowded cells hold far more pairs than
    # overlap (measured: glass/pan's 965k-triangle cutter on the camel, 1.0e9 pairs in its cells,
    # 24 GB at once).
    made = np.cumsum(after)  # pairs made up to and including each member
    cuts = np.searchsorted(made, np.arange(PAIR_CHUNK, int(made[-1]), PAIR_CHUNK), side="left")
    found = []
    for start, stop in zip(np.concatenate([[0], cuts]), np.concatenate([cuts, [len(member)]])):
        steps = after[start:stop]
        if steps.sum() == 0:
            continue
        left = np.repeat(member[start:stop], steps)
        right = left + 1 + (np.arange(len(left)) - np.repeat(np.cumsum(steps) - steps, steps))
        a, b = triangle[left], triangle[right]
        # Boxes that do not overlap go first (most of a crowded cell's pairs), duplicates after.
        keep = a != b
        for axis in range(3):
            keep &= (low[a, axis] <= high[b, axis]) & (low[b, axis] <= high[a, axis])
        a, b = a[keep], b[keep]
        found.append(distinct(np.minimum(a, b) * m + np.maximum(a, b)))
    pairs = distinct(np.concatenate(found)) if found else np.zeros(0, dtype=np.int64)
    return np.column_stack([pairs // m, pairs % m])


#: Cell sizes tried by :func:`candidate_pairs`, as multiples of the median triangle extent.
CELL_TRIALS = (0.5, 1.0, 2.0)


def _cell_grid(low: np.ndarray, high: np.ndarray, origin: np.ndarray, cell: float) -> tuple[np.ndarray, np.ndarray, int]:
    """The (cell key, triangle) incidences of a uniform grid, sorted by key, and the work they
    mean: incidences plus pairs within cells. Cells are coarsened until the incidences fit
    :data:`MAX_INCIDENCES` (huge triangles among tiny ones)."""
    first = np.floor((low - origin) / cell).astype(np.int64)
    last = np.floor((high - origin) / cell).astype(np.int64)
    span = last - first + 1
    count = span.prod(axis=1)
    while int(count.sum()) > MAX_INCIDENCES:
        cell *= 2.0
        first = np.floor((low - origin) / cell).astype(np.int64)
        last = np.floor((high - origin) / cell).astype(np.int64)
        span = last - first + 1
        count = span.prod(axis=1)
    triangle = np.repeat(np.arange(len(low)), count)
    offset = np.arange(len(triangle)) - np.repeat(np.cumsum(count) - count, count)
    sy, sz = span[triangle, 1], span[triangle, 2]
    cx = first[triangle, 0] + offset // (sy * sz)
    cy = first[triangle, 1] + (offset // sz) % sy
    cz = first[triangle, 2] + offset % sz
    size = last.max(axis=0) + 2
    key = (cx * size[1] + cy) * size[2] + cz
    order = np.argsort(key, kind="stable")
    key, triangle = key[order], triangle[order]
    groups = np.diff(np.flatnonzero(np.concatenate([[True], key[1:] != key[:-1], [True]])))
    return key, triangle, int(len(key) + (groups * (groups - 1) // 2).sum())


def _ranges(starts: np.ndarray, sizes: np.ndarray) -> np.ndarray:
    """``concatenate([arange(s, s + n) for s, n in zip(starts, sizes)])``, vectorized."""
    return np.repeat(starts, sizes) + (np.arange(int(sizes.sum())) - np.repeat(np.cumsum(sizes) - sizes, sizes))


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return cross(a, b)


def _dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.einsum("ij,ij->i", a, b)


def triangles_cross(first: np.ndarray, second: np.ndarray, tolerance: float) -> np.ndarray:
    """Whether each pair of triangles crosses: ``(k,)`` bool.

    Args:
        first, second: ``(k, 3, 3)`` triangles.
        tolerance: distances below this count as touching, not crossing (object units).

    Two triangles cross when their intersection has positive length (Möller's interval test on
    the line where their planes meet), or, when they are coplanar and face the same way, when they
    overlap with positive area. Triangles that touch at a point or along a shared edge, or lie on
    each other facing opposite ways (touching sheets), do not cross.
    """
    k = len(first)
    result = np.zeros(k, dtype=bool)
    if k == 0:
        return result
    n1 = _cross(first[:, 1] - first[:, 0], first[:, 2] - first[:, 0])
    n2 = _cross(second[:, 1] - second[:, 0], second[:, 2] - second[:, 0])
    l1 = lengths(n1)
    l2 = lengths(n2)
    good = (l1 > 0) & (l2 > 0)
    n1 = n1 / np.where(l1 > 0, l1, 1.0)[:, None]
    n2 = n2 / np.where(l2 > 0, l2, 1.0)[:, None]
    # Signed distances of each triangle's corners to the other's plane.
    raw1 = np.einsum("kij,kj->ki", first - second[:, :1], n2)  # first's corners vs second's plane
    raw2 = np.einsum("kij,kj->ki", second - first[:, :1], n1)
    d1 = np.where(np.abs(raw1) < tolerance, 0.0, raw1)
    d2 = np.where(np.abs(raw2) < tolerance, 0.0, raw2)
    separated = np.all(d1 > 0, axis=1) | np.all(d1 < 0, axis=1) | np.all(d2 > 0, axis=1) | np.all(d2 < 0, axis=1)
    coplanar = np.all(d1 == 0, axis=1) | np.all(d2 == 0, axis=1)
    # Interiors cross only where each triangle has corners strictly on both sides of the other's
    # plane; otherwise they touch (along an edge, at a corner), as two sheets of one solid may.
    mixed = ((d1 > 0).any(axis=1) & (d1 < 0).any(axis=1)) & ((d2 > 0).any(axis=1) & (d2 < 0).any(axis=1))
    general = good & ~separated & ~coplanar & mixed
    if general.any():
        index = np.flatnonzero(general)
        direction = _cross(n1[index], n2[index])
        length = lengths(direction)
        direction = direction / np.where(length > 0, length, 1.0)[:, None]
        # The intervals from the distances as they are: the snapped ones decide which side a
        # corner is on, but a corner within the tolerance of the other plane may sit at the end of
        # an edge that meets the plane far from it (an edge nearly in that plane), and taken as on
        # the plane it stretched the interval past the other's (fandisk, glass/star: a sliver
        # touching a face it missed by 2.9e-9 in exact arithmetic was found crossing it by 3e-9).
        a0, a1 = _interval(first[index], raw1[index], direction)
        b0, b1 = _interval(second[index], raw2[index], direction)
        overlap = np.minimum(a1, b1) - np.maximum(a0, b0)
        result[index] = overlap > tolerance
    # Coplanar triangles matter only facing the same way (a region covered twice: winding number
    # 2 on one side); facing opposite ways they are touching sheets, which enclose nothing.
    same_way = _dot(n1, n2) > 0
    if (good & coplanar & ~separated & same_way).any():
        index = np.flatnonzero(good & coplanar & ~separated & same_way)
        result[index] = _coplanar_overlap(first[index], second[index], n1[index], tolerance)
    return result


def _interval(triangle: np.ndarray, distance: np.ndarray, direction: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The interval ``[lo, hi]`` along ``direction`` where each triangle meets the other's plane,
    from the corners' signed distances ``(k, 3)`` to that plane."""
    projection = np.einsum("kij,kj->ki", triangle, direction)
    k = len(triangle)
    values = np.full((k, 6), np.nan)
    for slot, (i, j) in enumerate(((0, 1), (1, 2), (2, 0))):
        di, dj = distance[:, i], distance[:, j]
        crossing = di * dj < 0
        t = np.where(crossing, di / np.where(crossing, di - dj, 1.0), 0.0)
        values[:, slot] = np.where(crossing, projection[:, i] + t * (projection[:, j] - projection[:, i]), np.nan)
        values[:, 3 + slot] = np.where(di == 0, projection[:, i], np.nan)  # corners on the plane
    return np.nanmin(values, axis=1), np.nanmax(values, axis=1)


def _coplanar_overlap(first: np.ndarray, second: np.ndarray, normal: np.ndarray, tolerance: float) -> np.ndarray:
    """Whether coplanar triangles overlap with positive area (edges crossing properly, or one's
    interior point inside the other)."""
    axis = np.argmax(np.abs(normal), axis=1)
    keep = np.array([[1, 2], [2, 0], [0, 1]])[axis]
    a = np.take_along_axis(first, keep[:, None, :].repeat(3, 1), axis=2)
    b = np.take_along_axis(second, keep[:, None, :].repeat(3, 1), axis=2)
    result = np.zeros(len(first), dtype=bool)

    def orient(p: np.ndarray, q: np.ndarray, r: np.ndarray) -> np.ndarray:
        return (q[:, 0] - p[:, 0]) * (r[:, 1] - p[:, 1]) - (q[:, 1] - p[:, 1]) * (r[:, 0] - p[:, 0])

    scale = tolerance * np.maximum(np.abs(a).max(axis=(1, 2)), 1.0)
    for i in range(3):
        p, q = a[:, i], a[:, (i + 1) % 3]
        for j in range(3):
            r, s = b[:, j], b[:, (j + 1) % 3]
            o1, o2, o3, o4 = orient(p, q, r), orient(p, q, s), orient(r, s, p), orient(r, s, q)
            result |= (o1 * o2 < -(scale**2)) & (o3 * o4 < -(scale**2))

    def inside(point: np.ndarray, triangle: np.ndarray) -> np.ndarray:
        w = [orient(triangle[:, i], triangle[:, (i + 1) % 3], point) for i in range(3)]
        return np.all(np.stack(w) > scale**2, axis=0) | np.all(np.stack(w) < -(scale**2), axis=0)

    result |= inside(a.mean(axis=1), b) | inside(b.mean(axis=1), a)
    return result


def crossing_pairs(
    vertices: np.ndarray, faces: np.ndarray, parts: np.ndarray | None = None, tolerance: float | None = None
) -> IntersectionReport:
    """Every pair of faces of a mesh that cross each other.

    Args:
        vertices: ``(n, 3)``.
        faces: ``(m, 3)``.
        parts: ``(m,)`` part label of every face (default: all one part).
        tolerance: touching closer than this is not crossing (default :data:`TOUCHING` of the
            mesh size).

    Faces that share vertices are tested only for crossing away from what they share: two faces
    sharing an edge never cross (folded flat they are touching sheets); faces sharing one vertex
    cross if the edge opposite that vertex in one passes through the other. Faces thinner
    than the tolerance (slivers) are left out.
    """
    vertices = np.asarray(vertices, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64)
    parts = np.zeros(len(faces), dtype=np.int64) if parts is None else np.asarray(parts, dtype=np.int64)
    if len(faces) < 2:
        return IntersectionReport(np.zeros((0, 2), dtype=np.int64), parts)
    size = float(np.linalg.norm(np.ptp(vertices, axis=0))) or 1.0
    tolerance = TOUCHING * size if tolerance is None else tolerance
    corners = vertices[faces]
    # A triangle thinner than the tolerance is a segment (Boolean engines leave such slivers):
    # it encloses nothing and cannot cross anything in a way that matters.
    edges = lengths(corners - np.roll(corners, -1, axis=1), axis=2).max(axis=1)
    area2 = lengths(cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0]))
    solid_faces = area2 > SLIVER * size * np.maximum(edges, 1e-300)
    pairs = candidate_pairs(corners)
    pairs = pairs[solid_faces[pairs[:, 0]] & solid_faces[pairs[:, 1]]]
    # Tested a bounded number at a time (glass/pan's cutter on the camel: 47 million pairs, 17 GB
    # at once).
    found = [pairs[:0]] + [
        _crossing_among(corners, faces, pairs[start : start + PAIR_CHUNK], tolerance)
        for start in range(0, len(pairs), PAIR_CHUNK)
    ]
    return IntersectionReport(np.concatenate(found), parts)


def _crossing_among(corners: np.ndarray, faces: np.ndarray, pairs: np.ndarray, tolerance: float) -> np.ndarray:
    """The pairs ``(k, 2)`` of faces that cross, of those given (see :func:`crossing_pairs`)."""
    fa, fb = faces[pairs[:, 0]], faces[pairs[:, 1]]
    shared = fa[:, :, None] == fb[:, None, :]
    shared_count = shared.any(axis=2).sum(axis=1)
    crossing = np.zeros(len(pairs), dtype=bool)
    disjoint = shared_count == 0
    crossing[disjoint] = triangles_cross(corners[pairs[disjoint, 0]], corners[pairs[disjoint, 1]], tolerance)
    one = np.flatnonzero(shared_count == 1)
    if len(one):
        crossing[one] = _cross_beyond_shared_vertex(corners, pairs[one], shared[one], tolerance)
    # Neighbours across an edge never cross: folded flat onto each other they are two sheets of
    # opposite orientation, which leave the winding number 0 or 1 everywhere (a zero-volume fin,
    # as Boolean engines leave where two solids touch).
    return pairs[crossing]


def _cross_beyond_shared_vertex(corners: np.ndarray, pairs: np.ndarray, shared: np.ndarray, tolerance: float) -> np.ndarray:
    """Faces sharing exactly one vertex cross when the edge of one opposite the shared vertex
    passes through the other triangle (or the other way round)."""
    a, b = corners[pairs[:, 0]], corners[pairs[:, 1]]
    ia = np.argmax(shared.any(axis=2), axis=1)  # the shared corner's index in a
    ib = np.argmax(shared.any(axis=1), axis=1)  # ... in b
    rows = np.arange(len(pairs))

    def opposite_edge(triangle: np.ndarray, corner: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return triangle[rows, (corner + 1) % 3], triangle[rows, (corner + 2) % 3]

    result = np.zeros(len(pairs), dtype=bool)
    for edge_of, other in ((opposite_edge(a, ia), b), (opposite_edge(b, ib), a)):
        p, q = edge_of
        result |= _segment_through_triangle(p, q, other, tolerance)
    return result


def _segment_through_triangle(p: np.ndarray, q: np.ndarray, triangle: np.ndarray, tolerance: float) -> np.ndarray:
    """Whether segments ``p q`` (``(k, 3)`` each) pass through the interiors of the triangles."""
    e1 = triangle[:, 1] - triangle[:, 0]
    e2 = triangle[:, 2] - triangle[:, 0]
    normal = _cross(e1, e2)
    length = lengths(normal)
    normal = normal / np.where(length > 0, length, 1.0)[:, None]
    dp = _dot(p - triangle[:, 0], normal)
    dq = _dot(q - triangle[:, 0], normal)
    proper = (dp > tolerance) & (dq < -tolerance) | (dp < -tolerance) & (dq > tolerance)
    t = np.where(proper, dp / np.where(proper, dp - dq, 1.0), 0.0)
    point = p + t[:, None] * (q - p)
    # Barycentric inside test with a margin, so touching an edge does not count.
    v0, v1, v2 = e1, e2, point - triangle[:, 0]
    d00, d01, d11 = _dot(v0, v0), _dot(v0, v1), _dot(v1, v1)
    d20, d21 = _dot(v2, v0), _dot(v2, v1)
    denominator = np.where(np.abs(d00 * d11 - d01 * d01) > 0, d00 * d11 - d01 * d01, 1.0)
    v = (d11 * d20 - d01 * d21) / denominator
    w = (d00 * d21 - d01 * d20) / denominator
    u = 1.0 - v - w
    margin = 1e-9
    return proper & (u > margin) & (v > margin) & (w > margin)


def winding_numbers(vertices: np.ndarray, faces: np.ndarray, points: np.ndarray, chunk: int = 2_000_000) -> np.ndarray:
    """The generalized winding number of a triangle mesh at each point: ``(k,)`` float64.

    About 1 inside a closed outward mesh, 0 outside, above 1 where parts overlap or fold; it needs
    no Boolean engine, so tests use it as an independent truth (Jacobson et al. 2013: the sum of
    the signed solid angles of the faces over 4 pi, by Van Oosterom and Strackee's formula).

    Args:
        vertices: ``(n, 3)``.
        faces: ``(m, 3)``.
        points: ``(k, 3)`` query points.
        chunk: point-face pairs evaluated at once (bounds the memory: about 200 bytes each).
    """
    corners = np.asarray(vertices, dtype=np.float64)[np.asarray(faces, dtype=np.int64)]
    points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    result = np.zeros(len(points))
    step = max(1, chunk // max(len(corners), 1))
    for start in range(0, len(points), step):
        p = points[start : start + step]
        a = corners[None, :, 0] - p[:, None]
        b = corners[None, :, 1] - p[:, None]
        c = corners[None, :, 2] - p[:, None]
        la, lb, lc = lengths(a, axis=2), lengths(b, axis=2), lengths(c, axis=2)
        numerator = np.einsum("pfi,pfi->pf", a, cross(b, c))
        denominator = (
            la * lb * lc
            + np.einsum("pfi,pfi->pf", a, b) * lc
            + np.einsum("pfi,pfi->pf", b, c) * la
            + np.einsum("pfi,pfi->pf", c, a) * lb
        )
        result[start : start + step] = 2.0 * np.arctan2(numerator, denominator).sum(axis=1) / (4.0 * np.pi)
    return result


def free_heights(
    corners: np.ndarray, points: np.ndarray, normals: np.ndarray, most: float, bounds: tuple[np.ndarray, np.ndarray] | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """How high above each point a ray for :func:`opened_fraction` may start, and how deep under
    the object's surface the point lies (0 where it is not inside): ``(k,)`` each, object units.

    ``most`` where the object leaves that much free space above the point; where another part of
    the object hangs lower over it (an ear over the head, a leg beside the body), halfway between
    the surface and that part, so that the ray starts in the air above this surface, not inside
    the other part (measured on the camel: from 5e-3 of its size above, every point of
    metal/fatigue's crack that seemed buried lay under such a part, the gap 2e-3 at the median).
    A point under the surface (a chord between two vertices of a curved crack) counts from where
    the ray up leaves the object.

    Args:
        corners: ``(m, 3, 3)`` the object's triangles, before it was carved.
        points: ``(k, 3)`` points of the crack's path.
        normals: ``(k, 3)`` unit outward normals there.
        most: the highest start (object units).
        bounds: the triangles' boxes, ``(m, 3)`` low and high, if known.
    """
    points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    normals = np.asarray(normals, dtype=np.float64).reshape(-1, 3)
    corners = np.asarray(corners, dtype=np.float64)
    face_normals = cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0])
    reach = np.full(len(points), most)
    faces, distances = ray_hits(corners, points, normals, reach, bounds)
    facing = np.einsum("ij,ij->i", face_normals[np.maximum(faces, 0)], normals)
    leaving = (faces >= 0) & (facing > 0)
    exits = np.where(leaving, distances, 0.0)
    # Above the exit, the next face met is the underside of another part (the first face met
    # where the point was not inside at all).
    gaps = np.where((faces >= 0) & (facing < 0), distances, np.inf)
    if leaving.any():
        rows = np.flatnonzero(leaving)
        # From just past the exit, so that the face left is not met again.
        past = exits[rows] + 1e-6 * most
        again, beyond = ray_hits(corners, points[rows] + past[:, None] * normals[rows], normals[rows], reach[rows], bounds)
        entering = again >= 0
        gaps[rows[entering]] = past[entering] - exits[rows[entering]] + beyond[entering]
    heights = np.where(exits < most, np.minimum(most, exits + 0.5 * gaps), exits + np.minimum(0.5 * gaps, most))
    return heights, exits


def opened_fraction(
    vertices: np.ndarray,
    faces: np.ndarray,
    crack: np.ndarray,
    points: np.ndarray,
    normals: np.ndarray,
    above: float | np.ndarray,
    reach: float,
    depths: np.ndarray | None = None,
) -> np.ndarray:
    """Whether a carved mesh is open at each point of a crack's path: ``(k,)`` bool.

    A ray from ``above`` over each point (:func:`free_heights` tells how high it may start), down
    its normal, meets a crack wall first where the crack breaks the surface there, and the object's
    own surface first where the crack is buried under it (or never cut it). A ray that meets
    nothing within ``reach`` went into a cut through the object: open.

    Args:
        vertices, faces: the carved mesh, ``(n, 3)`` and ``(m, 3)``.
        crack: ``(m,)`` bool, True for crack-wall faces.
        points: ``(k, 3)`` points of the crack's path on the object's surface (object units).
        normals: ``(k, 3)`` unit outward normals there.
        above: how far above each point the ray starts (object units): one for all, or ``(k,)``.
        reach: how far the ray goes.
        depths: ``(k,)`` how far under the object's surface each point lies, before it was carved
            (:func:`free_heights`). A ray from outside that reaches such a point before it meets
            any face has crossed the surface through an opening: open, whatever it meets below
            (the far side of a thin part cut through, measured on the camel with wood/split).
    """
    points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    normals = np.asarray(normals, dtype=np.float64).reshape(-1, 3)
    corners = np.asarray(vertices, dtype=np.float64)[np.asarray(faces, dtype=np.int64)]
    above = np.broadcast_to(np.asarray(above, dtype=np.float64), (len(points),))
    hits, distances = ray_hits(corners, points + above[:, None] * normals, -normals, reach)
    opened = (hits < 0) | np.asarray(crack, dtype=bool)[np.maximum(hits, 0)]
    if depths is not None:
        opened |= (np.asarray(depths) > 0) & (distances > above)
    return opened
