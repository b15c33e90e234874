"""Carved meshes that survive an importer's weld (issue 10, section 5).

DCC tools weld points closer than a small share of the object's size when they import a mesh. Where
a crack's blade is thinner than that distance, or pinches at a junction, the weld makes edges
shared by more than two faces; zero-area slivers left by the Boolean are refused by the next tool
in line (crackle's own loader among them). :func:`weld_safe` makes the carved mesh one a weld
leaves unchanged, with every change about the weld distance or less: it welds the close points
itself where that keeps the mesh manifold, pushes them apart where a weld would pinch it, and
flips or collapses an edge of each zero-area face (or, last, lifts a corner of it). :func:`weld_report` is the
independent count of what a
weld would do, used to check it.

Pure numpy (and scipy's k-d tree); positions in object units.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from pipeline.geometry.vectors import cross, lengths

#: Share of the object's size (bounding-box diagonal) below which an importer may weld points; the
#: area ``(WELD_TOLERANCE * size)**2`` is what :class:`SurfaceMesh` refuses as a degenerate face.
WELD_TOLERANCE = 1e-7

#: Rounds of weld-or-part and cap mending: each round fixes what the last one uncovered (the
#: probed carves settle in two or three, the last finding nothing; the bound keeps the work on any
#: input bounded).
WELD_ROUNDS = 8

#: Points moved apart end this much further than the weld distance, so rounding cannot bring them
#: back inside it.
PART_MARGIN = 1.05

#: How far (in weld distances) past a caller's region :func:`weld_safe` still looks: each round
#: moves a point about a weld distance or less (a part, a collapse's midpoint, a lift of 1.1), so
#: nothing it moves in ``WELD_ROUNDS`` rounds leaves the region widened by this much.
REGION_MARGIN = 4 * WELD_ROUNDS

#: A lifted face ends this many times the zero-area bound (see :func:`_lift`).
LIFT_AREA = 1.5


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
        return {
            "weld_safe": self.safe,
            "close_vertex_groups": self.close_groups,
            "zero_area_faces": self.zero_area_faces,
            "non_manifold_edges_after_weld": self.non_manifold_edges,
        }


@dataclass(frozen=True)
class WeldSafeMesh:
    """A mesh a weld at ``tolerance`` leaves as it is.

    Attributes:
        vertices: ``(n, 3)`` float64.
        faces: ``(m, 3)`` int64, the input's orientation.
        flags: ``(m,)`` bool, carried from the input's faces (a flipped pair takes the flag of the
            face the cap lay against).
        welded: points merged (a group of k points counts k - 1).
        parted: moves of points parted because merging them would have pinched the mesh (a point
            may move in several rounds, once per round it is still too close).
        mended: zero-area faces removed by an edge flip or collapse.
        report: :func:`weld_report` of the result.
    """

    vertices: np.ndarray
    faces: np.ndarray
    flags: np.ndarray
    welded: int
    parted: int
    mended: int
    report: WeldReport


def weld_report(vertices: np.ndarray, faces: np.ndarray, tolerance: float) -> WeldReport:
    """What welding the points of a mesh closer than ``tolerance`` would do (independent of manifold3d).

    Args:
        vertices: ``(n, 3)``.
        faces: ``(m, 3)``.
        tolerance: the weld distance (object units).
    """
    vertices = np.asarray(vertices, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64)
    labels = weld_labels(vertices, tolerance)
    if labels is None:
        labels = np.arange(len(vertices))
    group_sizes = np.bincount(labels)
    welded = labels[faces]
    collapsed = collapsed_faces(welded)
    counts = _edge_counts(welded[~collapsed], len(vertices))
    return WeldReport(
        int(np.sum(group_sizes > 1)),
        int(np.sum(_areas(vertices, faces) <= tolerance**2)),
        int(collapsed.sum()),
        int(np.sum(counts > 2)),
        int(np.sum(counts == 1)),
    )


def weld_safe(
    vertices: np.ndarray,
    faces: np.ndarray,
    flags: np.ndarray,
    tolerance: float,
    region: tuple[np.ndarray, np.ndarray] | None = None,
) -> WeldSafeMesh:
    """The closed manifold mesh made safe for a weld at ``tolerance``: merged points sit at their
    group's mean, parted ones move about half the tolerance, a collapse keeps an edge's midpoint or
    one of its ends (measured: no output point is a tolerance from every input point), a lifted
    corner moves about a tolerance (1.1 on the camel, the one case seen).

    Args:
        vertices: ``(n, 3)`` float64, object units.
        faces: ``(m, 3)`` int64, a closed edge-manifold mesh.
        flags: ``(m,)`` bool per face (the crack's walls), carried to the result.
        tolerance: the weld distance (object units, > 0).
        region: ``(low (3,), high (3,))``, a box holding every point the caller made or moved (a
            carve: its crack's walls). Outside it, widened by :data:`REGION_MARGIN` tolerances, the
            mesh is taken as safe already (faces of area above ``tolerance**2``, which
            :class:`~pipeline.geometry.surface.SurfaceMesh` guarantees of a loaded object) and
            passed through unsearched, and the report covers the points inside it. None: the whole
            mesh.
    """
    vertices = np.array(vertices, dtype=np.float64)
    faces = np.array(faces, dtype=np.int64)
    flags = np.array(flags, dtype=bool)
    welded = parted = fixed = 0
    report = None
    if len(faces) == 0:
        report = WeldReport(0, 0, 0, 0, 0)
    for _ in range(WELD_ROUNDS if len(faces) else 0):
        active = _inside(vertices, region, REGION_MARGIN * tolerance)
        pairs = _close_pairs(vertices, tolerance, active)
        labels = weld_labels(vertices, tolerance, pairs)
        if labels is not None:
            vertices, faces, flags, merged, moved = _weld_or_part(vertices, faces, flags, labels, pairs, tolerance)
            welded, parted = welded + merged, parted + moved
            active = _inside(vertices, region, REGION_MARGIN * tolerance)
        # A face wholly outside the region is the caller's own, above the zero-area bound.
        near = np.arange(len(faces)) if active is None else np.flatnonzero(active[faces].any(axis=1))
        caps = near[_areas(vertices, faces[near]) <= tolerance**2]
        if labels is None and len(caps) == 0:
            # Nothing to weld and no zero-area face: the report needs only the edges.
            counts = _edge_counts(faces, len(vertices), active)
            report = WeldReport(0, 0, 0, int(np.sum(counts > 2)), int(np.sum(counts == 1)))
            break
        vertices, faces, flags, mended = _mend_caps(vertices, faces, flags, caps, tolerance, near)
        vertices, faces = _compact(vertices, faces)
        fixed += mended
    if report is None:
        report = weld_report(vertices, faces, tolerance)
    return WeldSafeMesh(vertices, faces, flags, welded, parted, fixed, report)


def _inside(vertices: np.ndarray, region: tuple[np.ndarray, np.ndarray] | None, margin: float) -> np.ndarray | None:
    """``(n,)`` the points inside the box ``region`` widened by ``margin`` (None: no region, all)."""
    if region is None:
        return None
    low, high = region
    return np.all((vertices >= np.asarray(low) - margin) & (vertices <= np.asarray(high) + margin), axis=1)


def _compact(vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The vertices some face uses, and the faces renumbered to them."""
    # A count, not np.unique: the same sorted indices without sorting the corners.
    used = np.flatnonzero(np.bincount(faces.ravel(), minlength=len(vertices)))
    if len(used) == len(vertices):
        return vertices, faces
    remap = np.full(len(vertices), -1, dtype=np.int64)
    remap[used] = np.arange(len(used))
    return vertices[used], remap[faces]


def _weld_or_part(
    vertices: np.ndarray, faces: np.ndarray, flags: np.ndarray, labels: np.ndarray, pairs: np.ndarray, tolerance: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray, int, int]:
    """One round: merge each group of close points (``labels`` of the close ``pairs``, see
    :func:`weld_labels`) whose
    merge keeps every edge shared by two faces running opposite ways; move the points of the other
    groups apart (``(vertices, faces, flags, merged, moved)``)."""
    sizes = np.bincount(labels)
    groups = labels
    pinching = np.zeros(len(sizes), dtype=bool)
    fresh = len(sizes)
    # Only edges with an end in a group change; every face on such an edge holds that end.
    grouped = faces[(sizes[labels] > 1)[faces].any(axis=1)]
    for _ in range(len(sizes)):
        merged = labels[grouped]
        bad = _bad_edge_ends(merged[~collapsed_faces(merged)], fresh)
        bad = bad[bad < len(sizes)]
        bad = bad[sizes[bad] > 1]
        if len(bad) == 0:
            break
        # Each point of a pinching group keeps a label of its own.
        pinching[bad] = True
        members = np.flatnonzero(np.isin(labels, bad))
        labels = labels.copy()
        labels[members] = fresh + np.arange(len(members))
        fresh += len(members)
    moved = _parted(vertices, faces, pairs, pinching[groups], tolerance)
    merged_count = int(np.sum(sizes[~pinching] - 1))
    parted_count = int(np.sum(sizes[pinching]))
    if merged_count == 0:
        return moved, faces, flags, 0, parted_count
    # Merged points sit at their group's mean: each moves by at most its group's extent (under
    # the weld distance for a pair; a chain of close points can reach further).
    _, compact = np.unique(labels, return_inverse=True)
    counts = np.bincount(compact)
    means = np.stack([np.bincount(compact, weights=moved[:, k]) for k in range(3)], axis=1) / counts[:, None]
    new_faces = compact[faces]
    keep = ~collapsed_faces(new_faces)
    return means, new_faces[keep], flags[keep], merged_count, parted_count


def _parted(vertices: np.ndarray, faces: np.ndarray, pairs: np.ndarray, pinching: np.ndarray, tolerance: float) -> np.ndarray:
    """``vertices`` with each close pair of pinching points (``pinching``: ``(n,)`` bool) pushed
    apart along the line between them to ``PART_MARGIN * tolerance``, each point half the way
    (a point in several pairs takes the sum); points on one spot move into their own faces and
    into the solid (:func:`_into_own_faces`), which parts two blade walls that touch. Pairwise, so a chain of pairs
    parts
    where one push from the chain's centre would leave its links close."""
    pairs = pairs[pinching[pairs[:, 0]] & pinching[pairs[:, 1]]]
    if len(pairs) == 0:
        return vertices
    first, second = vertices[pairs[:, 0]], vertices[pairs[:, 1]]
    apart = first - second
    length = lengths(apart)
    push = 0.5 * np.maximum(PART_MARGIN * tolerance - length, 0.0)
    along = apart / np.maximum(length, 1e-300)[:, None] * push[:, None]
    inward = _into_own_faces(vertices, faces, pairs.ravel()).reshape(len(pairs), 2, 3)
    on_one_spot = (length <= 1e-3 * tolerance)[:, None]
    step = 0.5 * PART_MARGIN * tolerance
    moves = np.zeros_like(vertices)
    np.add.at(moves, pairs[:, 0], np.where(on_one_spot, inward[:, 0] * step, along))
    np.add.at(moves, pairs[:, 1], np.where(on_one_spot, inward[:, 1] * step, -along))
    return vertices + moves


def _mend_caps(
    vertices: np.ndarray, faces: np.ndarray, flags: np.ndarray, caps: np.ndarray, tolerance: float, near: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
    """Remove the faces of area at most ``tolerance**2``: a cap (a corner on the opposite edge) by
    flipping that edge, a small face whose edges are all longer than the weld distance by
    collapsing its shortest edge that can go (then the next); neither where it would fold a face or pinch the mesh.
    Faces and
    points an operation touched wait for the next round (``(vertices, faces, flags, mended)``).
    ``near``: indices of faces holding every face that has a corner of a cap (None: all)."""
    if len(caps) == 0:
        return vertices, faces, flags, 0
    around = _Incidence(faces, np.unique(faces[caps]), near)
    vertices, faces, flags = vertices.copy(), faces.copy(), flags.copy()
    removed = np.zeros(len(faces), dtype=bool)
    touched: set[int] = set()
    mended = 0
    for cap in caps.tolist():
        if touched.intersection(faces[cap].tolist()):
            continue
        corners = vertices[faces[cap]]
        shortest_first = np.argsort(lengths(corners - np.roll(corners, -1, axis=0))).tolist()
        done = (
            _flip(vertices, faces, flags, around, cap, tolerance, touched)
            or any(_collapse(vertices, faces, around, cap, edge, tolerance, touched, removed) for edge in shortest_first)
            or _lift(vertices, faces, around, cap, tolerance, touched)
        )
        mended += done
    return vertices, faces[~removed], flags[~removed], mended


class _Incidence:
    """The faces around the vertices of some faces, and around the vertices those faces share a
    face with, as they were when built (callers skip what they changed): ``faces_of`` is complete
    for the ``centres`` and, for any other vertex, holds its faces that touch a centre."""

    def __init__(self, faces: np.ndarray, centres: np.ndarray, among: np.ndarray | None = None) -> None:
        among = np.arange(len(faces)) if among is None else among
        near = among[np.isin(faces[among], centres).any(axis=1)]
        corners = faces[near].ravel()
        order = np.argsort(corners, kind="stable")
        self.corners = corners[order]
        self.faces = near[order // 3]

    def faces_of(self, vertex: int) -> np.ndarray:
        lo, hi = np.searchsorted(self.corners, (vertex, vertex + 1))
        return self.faces[lo:hi]


def _flip(
    vertices: np.ndarray, faces: np.ndarray, flags: np.ndarray, around: _Incidence, cap: int, tolerance: float, touched: set[int]
) -> bool:
    """Flip the longest edge of ``cap`` (in place); False where the flip is not safe."""
    corners = vertices[faces[cap]]
    k = int(np.argmax(lengths(corners - np.roll(corners, -1, axis=0))))
    a, b, c = (int(faces[cap, (k + i) % 3]) for i in range(3))
    twins = [f for f in np.intersect1d(around.faces_of(a), around.faces_of(b)).tolist() if f != cap]
    if len(twins) != 1:
        return False
    twin = twins[0]
    d = int(faces[twin][~np.isin(faces[twin], (a, b))][0])
    if len(np.intersect1d(around.faces_of(c), around.faces_of(d))):
        return False  # the edge c-d is there already
    first, second = np.array([a, d, c]), np.array([d, b, c])
    # The quad a-d-b-c's normal (the cross product of its diagonals): the twin may be a cap too,
    # whose own normal means nothing.
    quad_normal = cross(vertices[b] - vertices[a], vertices[c] - vertices[d])
    for new in (first, second):
        if _area(vertices[new]) <= tolerance**2 or float(_normal(vertices[new]) @ quad_normal) <= 0:
            return False
    faces[cap], faces[twin] = first, second
    flags[cap] = flags[twin]
    touched.update((a, b, c, d))
    return True


def _collapse(
    vertices: np.ndarray,
    faces: np.ndarray,
    around: _Incidence,
    cap: int,
    edge: int,
    tolerance: float,
    touched: set[int],
    removed: np.ndarray,
) -> bool:
    """Collapse edge ``edge`` (0-2) of ``cap`` to its midpoint or to one of its ends (in place, the
    two faces on it marked ``removed``); False where that would pinch the mesh, fold a face or
    leave a degenerate one."""
    u, v = int(faces[cap, edge]), int(faces[cap, (edge + 1) % 3])
    near = np.union1d(around.faces_of(u), around.faces_of(v))
    if removed[near].any() or touched.intersection(faces[near].ravel().tolist()):
        return False
    on_edge = near[np.isin(faces[near], (u, v)).sum(axis=1) == 2]
    if len(on_edge) != 2:
        return False
    # The link condition: u and v share exactly the two points opposite the edge.
    ring_u = np.setdiff1d(faces[around.faces_of(u)], (u, v))
    ring_v = np.setdiff1d(faces[around.faces_of(v)], (u, v))
    if len(np.intersect1d(ring_u, ring_v)) != 2:
        return False
    kept = np.setdiff1d(near, on_edge)
    new_faces = np.where(faces[kept] == v, u, faces[kept])
    old_normals = [_normal(corners) for corners in vertices[faces[kept]]]
    # A neighbour that is a zero-area face already waits for its own mending: not checked here.
    checked = _areas(vertices, faces[kept]) > tolerance**2
    # The midpoint first; else one end stays where it is (the other, removed, may be a valence-3
    # point whose faces cannot take a moved neighbour).
    for target in (0.5 * (vertices[u] + vertices[v]), vertices[v].copy(), vertices[u].copy()):
        new_corners = vertices[new_faces]
        new_corners[new_faces == u] = target
        if all(
            _area(new) > tolerance**2 and float(_normal(new) @ old) > 0
            for new, old, check in zip(new_corners, old_normals, checked)
            if check
        ):
            break
    else:
        return False
    vertices[u] = target
    faces[kept] = new_faces
    removed[on_edge] = True
    touched.update(faces[near].ravel().tolist())
    touched.update((u, v))
    return True


def _lift(vertices: np.ndarray, faces: np.ndarray, around: _Incidence, cap: int, tolerance: float, touched: set[int]) -> bool:
    """Move the corner of ``cap`` opposite its longest edge away from that edge, across it in the
    surface round it, until the face's area is ``LIFT_AREA`` times ``tolerance**2`` (in place):
    the last resort where neither a flip nor a collapse can go (a crumpled patch a few weld
    distances across, measured on the camel with glass/star: a face 1.1, 1.3 and 2.3 weld distances
    long of area 0.17, whose every collapse failed the link condition or folded a neighbour).
    False where the move would fold a face round the corner or leave one of area
    ``tolerance**2`` or less."""
    corners = vertices[faces[cap]]
    k = int(np.argmax(lengths(corners - np.roll(corners, -1, axis=0))))
    a, b, c = (int(faces[cap, (k + i) % 3]) for i in range(3))
    if touched.intersection((a, b, c)):
        return False
    ring = around.faces_of(c)
    normal = np.zeros(3)
    for face in ring.tolist():
        if face != cap:
            normal += cross(
                vertices[faces[face, 1]] - vertices[faces[face, 0]], vertices[faces[face, 2]] - vertices[faces[face, 0]]
            )
    edge = vertices[b] - vertices[a]
    length = float(np.linalg.norm(edge))
    across = cross(normal, edge)
    size = float(np.linalg.norm(across))
    if size == 0.0 or length == 0.0:
        return False
    across /= size
    # The face a-b-c runs counter-clockwise about the normal: c lies on the side ``normal x edge``.
    height = float((vertices[c] - vertices[a]) @ across)
    wanted = 2.0 * LIFT_AREA * tolerance**2 / length
    if height >= wanted:
        return False
    target = vertices[c] + (wanted - height) * across
    old_normals = [_normal(vertices[faces[face]]) for face in ring.tolist()]
    moved = vertices[faces[ring]]
    moved[faces[ring] == c] = target
    for face, new, old in zip(ring.tolist(), moved, old_normals):
        if _area(new) <= tolerance**2 or (face != cap and float(_normal(new) @ old) <= 0):
            return False
    vertices[c] = target
    touched.update(faces[ring].ravel().tolist())
    return True


def _close_pairs(vertices: np.ndarray, tolerance: float, among: np.ndarray | None = None) -> np.ndarray:
    """``(k, 2)`` the pairs of vertices at most ``tolerance`` apart (both ``among``, ``(n,)`` bool,
    where given)."""
    if among is not None:
        which = np.flatnonzero(among)
        return which[_close_pairs(vertices[which], tolerance)]
    if len(vertices) < 2:
        return np.zeros((0, 2), dtype=np.int64)
    tree = cKDTree(vertices, balanced_tree=False, compact_nodes=False)
    # Only points whose nearest other point is within the tolerance can be in a pair.
    nearest, _ = tree.query(vertices, k=2, distance_upper_bound=tolerance * (1 + 1e-9), workers=-1)
    close = np.flatnonzero(nearest[:, 1] <= tolerance)
    if len(close) == 0:
        return np.zeros((0, 2), dtype=np.int64)
    return close[cKDTree(vertices[close]).query_pairs(tolerance, output_type="ndarray")].astype(np.int64)


def weld_labels(vertices: np.ndarray, tolerance: float, pairs: np.ndarray | None = None) -> np.ndarray | None:
    """``(n,)`` one label per group of vertices chained by distances of at most ``tolerance``
    (``pairs``: :func:`_close_pairs` when the caller has them); None where no two are that close."""
    pairs = _close_pairs(vertices, tolerance) if pairs is None else pairs
    if len(pairs) == 0:
        return None
    graph = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(len(vertices),) * 2)
    # int64: the labels make edge keys (label * count + label), which overflow int32 on big meshes.
    return connected_components(graph, directed=False)[1].astype(np.int64)


def collapsed_faces(faces: np.ndarray) -> np.ndarray:
    """``(m,)`` faces with two equal corners."""
    return (faces[:, 0] == faces[:, 1]) | (faces[:, 1] == faces[:, 2]) | (faces[:, 2] == faces[:, 0])


def _edge_counts(faces: np.ndarray, vertex_count: int, among: np.ndarray | None = None) -> np.ndarray:
    """Faces per undirected edge, one entry per distinct edge (with an end ``among``, ``(n,)``
    bool, where given: every face on such an edge holds that end)."""
    a, b = faces.ravel(), np.roll(faces, -1, axis=1).ravel()
    if among is not None:
        keep = among[a] | among[b]
        a, b = a[keep], b[keep]
    key = np.minimum(a, b) * (vertex_count + 1) + np.maximum(a, b)
    return np.unique(key, return_counts=True)[1]


def _bad_edge_ends(faces: np.ndarray, vertex_count: int) -> np.ndarray:
    """Vertices of the edges not shared by exactly two faces running opposite ways."""
    a, b = faces.ravel(), np.roll(faces, -1, axis=1).ravel()
    n = vertex_count + 1
    key = np.minimum(a, b) * n + np.maximum(a, b)
    forward = (a < b).astype(np.int64)
    unique, inverse, counts = np.unique(key, return_inverse=True, return_counts=True)
    forwards = np.bincount(inverse, weights=forward, minlength=len(unique))
    bad = (counts != 2) | (forwards != 1)
    return np.unique(np.concatenate([unique[bad] // n, unique[bad] % n]))


def _areas(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """``(m,)`` face areas (the cross product written out: numpy's ``cross`` is three times slower)."""
    a, b, c = vertices[faces[:, 0]], vertices[faces[:, 1]], vertices[faces[:, 2]]
    u, v = (b - a).T, (c - a).T
    x = u[1] * v[2] - u[2] * v[1]
    y = u[2] * v[0] - u[0] * v[2]
    z = u[0] * v[1] - u[1] * v[0]
    return 0.5 * np.sqrt(x * x + y * y + z * z)


def _area(triangle: np.ndarray) -> float:
    return 0.5 * float(np.linalg.norm(cross(triangle[1] - triangle[0], triangle[2] - triangle[0])))


def _normal(triangle: np.ndarray) -> np.ndarray:
    normal = cross(triangle[1] - triangle[0], triangle[2] - triangle[0])
    return normal / max(float(np.linalg.norm(normal)), 1e-300)


def _into_own_faces(vertices: np.ndarray, faces: np.ndarray, which: np.ndarray) -> np.ndarray:
    """``(len(which), 3)`` unit directions from each vertex ``which`` into its own faces (towards
    the mean of their centroids) and into the solid (against its normal): two points on one spot
    whose faces lie on different sides part along it, also where their normals agree."""
    near = np.isin(faces, which).any(axis=1)
    centroids = vertices[faces[near]].mean(axis=1)
    sums = np.zeros_like(vertices)
    counts = np.zeros(len(vertices))
    for k in range(3):
        np.add.at(sums, faces[near, k], centroids)
        np.add.at(counts, faces[near, k], 1.0)
    towards = sums[which] / np.maximum(counts[which], 1.0)[:, None] - vertices[which]
    towards /= np.maximum(lengths(towards, keepdims=True), 1e-300)
    direction = towards - _vertex_normals(vertices, faces, which)
    length = lengths(direction, keepdims=True)
    return direction / np.where(length == 0, 1.0, length)


def _vertex_normals(vertices: np.ndarray, faces: np.ndarray, which: np.ndarray) -> np.ndarray:
    """``(len(which), 3)`` area-weighted normals of the vertices ``which`` (unit; zero where their
    faces cancel)."""
    near = np.isin(faces, which).any(axis=1)
    corners = vertices[faces[near]]
    weighted = cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0])
    sums = np.zeros_like(vertices)
    for k in range(3):
        np.add.at(sums, faces[near, k], weighted)
    picked = sums[which]
    length = lengths(picked, keepdims=True)
    return picked / np.where(length == 0, 1.0, length)
