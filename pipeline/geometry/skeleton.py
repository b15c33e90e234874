"""The skeleton on the surface: a pattern marched over a triangle mesh (paper, Section 3.1).

From an anchor point ``c0`` and a direction ``u0`` (projected onto the tangent plane), every tree
arc of the pattern is walked as a *straightest geodesic* of length ``δ · scale``: inside a face
the walk is a straight line; crossing an edge, the direction is unfolded into the next face
about the shared edge, which keeps the angle to the edge (Polthier and Schmies). A walk that
reaches a vertex passes it on the side it leaned to. Each arc turns from the direction in which
the tree arc into its tail arrived, by α about the surface normal (counter-clockwise seen from
outside).

Each arc becomes a polyline whose inner vertices ``s_k`` are its crossings with mesh edges, with
a local frame ``R_k = (s_k, d_k, t_k, n_k)``: ``n_k`` is the face normal inside a face and the
average of the two faces' normals on an edge, ``d_k`` the direction of travel made orthogonal to
``n_k``, ``t_k = n_k × d_k``.

* A closing arc leaves its tail by δ and α like any arc, then steers towards its head node: in
  small steps, each a straightest walk whose direction blends the walk's own with the direction
  of the head (the blend moving from the first to the second over the arc's length δ), until it
  arrives. On a curved surface the pattern's δ and α no longer close the cycle exactly; steering
  closes it without the backward spike a last straight join would make where the walk overshot.
  A growing crack (Section 4) cuts this polyline like any other arc.
* On an open mesh a walk that reaches a boundary stops there: the arc ends on the boundary
  (``SkeletonArc.truncated``) and its head's subtree is not mapped (``Skeleton.reached``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from pipeline.crack.pattern import CrackPattern
from pipeline.errors import MeshError
from pipeline.geometry.surface import SurfaceMesh
from pipeline.geometry.vectors import cross, segment_lengths

#: A crossing closer than this (relative to the edge length) to a vertex is moved off it.
VERTEX_NUDGE = 1e-7


@dataclass(frozen=True)
class SurfacePoint:
    """A point on the mesh: face index and barycentric coordinates ``(3,)``."""

    face: int
    barycentric: np.ndarray

    def position(self, mesh: SurfaceMesh) -> np.ndarray:
        return self.barycentric @ mesh.corners[self.face]


@dataclass(frozen=True)
class SkeletonArc:
    """One pattern arc on the surface.

    Attributes:
        arc: index of the pattern arc.
        points: ``(k, 3)`` polyline: tail node, edge crossings, head node (object units).
        normals: ``(k, 3)`` frame normals ``n_k``.
        directions: ``(k, 3)`` frame directions ``d_k`` (unit, orthogonal to ``n_k``).
        faces: ``(k,)`` face each point lies in (for a crossing: the face entered).
        truncated: the walk stopped on an open boundary before its length.
        closing: the arc closes a cycle (it steered to its head, so it is not δ long).
    """

    arc: int
    points: np.ndarray
    normals: np.ndarray
    directions: np.ndarray
    faces: np.ndarray
    truncated: bool = False
    closing: bool = False

    @property
    def binormals(self) -> np.ndarray:
        """``(k, 3)`` ``t_k = n_k × d_k``: across the crack, to the left of travel."""
        return cross(self.normals, self.directions)

    @cached_property
    def length(self) -> float:
        return float(np.sum(segment_lengths(self.points)))

    @cached_property
    def arc_lengths(self) -> np.ndarray:
        """``(k,)`` distance along the polyline from its first point (computed once: the sweep
        asks for it some 20,000 times on a 6,845-node pattern). Read-only."""
        lengths = np.concatenate([[0.0], np.cumsum(segment_lengths(self.points))])
        lengths.flags.writeable = False
        return lengths


@dataclass(frozen=True)
class Skeleton:
    """A pattern mapped onto a mesh.

    Attributes:
        nodes: ``(n, 3)`` node positions ``c_i`` (NaN where not reached).
        node_normals: ``(n, 3)`` surface normal at each node.
        reached: ``(n,)`` whether the node was mapped (False beyond an open boundary).
        arcs: one :class:`SkeletonArc` per mapped pattern arc, in pattern order.
    """

    nodes: np.ndarray
    node_normals: np.ndarray
    reached: np.ndarray
    arcs: tuple[SkeletonArc, ...]

    @property
    def vertex_count(self) -> int:
        """Skeleton vertices: nodes plus inner crossings of every arc."""
        return int(self.reached.sum()) + sum(max(len(a.points) - 2, 0) for a in self.arcs)


def _rotate(direction: np.ndarray, normal: np.ndarray, angle: float) -> np.ndarray:
    """``direction`` turned by ``angle`` about ``normal`` (counter-clockwise seen from the normal's tip)."""
    d, n = direction.tolist(), normal.tolist()
    c, s = math.cos(angle), math.sin(angle)
    side = cross3(n, d)
    return np.array([c * d[0] + s * side[0], c * d[1] + s * side[1], c * d[2] + s * side[2]])


def _tangent(direction: np.ndarray, normal: np.ndarray) -> np.ndarray:
    projected = direction - (direction @ normal) * normal
    length = np.linalg.norm(projected)
    if length < 1e-12:
        raise MeshError("the direction is along the surface normal at the anchor; give a direction along the surface")
    return projected / length


@dataclass(frozen=True)
class _Walk:
    points: list[np.ndarray]
    normals: list[np.ndarray]
    directions: list[np.ndarray]
    faces: list[int]
    end: SurfacePoint
    end_direction: np.ndarray
    truncated: bool


def _sub(a: list[float], b: list[float]) -> list[float]:
    return [a[0] - b[0], a[1] - b[1], a[2] - b[2]]


def dot3(a: list[float], b: list[float]) -> float:
    """Dot product of two 3-vectors in plain floats (loops that run per vertex: numpy's per-call cost
    on 3-vectors dominates them)."""
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def cross3(a: list[float], b: list[float]) -> list[float]:
    return [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]


def unit3(a: list[float]) -> list[float]:
    length = math.sqrt(dot3(a, a))
    return [a[0] / length, a[1] / length, a[2] / length]


def _flat(a: list[float], normal: list[float]) -> list[float]:
    """``a`` projected onto the plane orthogonal to ``normal``, normalized."""
    k = dot3(a, normal)
    return unit3([a[0] - k * normal[0], a[1] - k * normal[1], a[2] - k * normal[2]])


def walk(mesh: SurfaceMesh, start: SurfacePoint, direction: np.ndarray, length: float) -> _Walk:
    """Walk a straightest geodesic of ``length`` from ``start`` along ``direction``.

    Args:
        mesh: the surface.
        start: where to start.
        direction: ``(3,)`` any vector; its projection onto the start face's plane is used.
        length: distance to walk, object units (>= 0).
    """
    # Plain floats: a walk takes a handful of steps, where numpy's per-call cost would dominate.
    corners_all, normals_all, neighbours, entry_all = mesh.corners, mesh.face_normals, mesh.neighbours, mesh.entry_edges
    face = int(start.face)
    n = normals_all[face].tolist()
    d = _tangent(np.asarray(direction, dtype=np.float64), normals_all[face]).tolist()
    corners = corners_all[face].tolist()
    w = start.barycentric.tolist()
    p = [w[0] * corners[0][i] + w[1] * corners[1][i] + w[2] * corners[2][i] for i in range(3)]
    points, normals, directions, faces = [p], [n], [d], [face]
    remaining = float(length)
    entry_edge = -1
    truncated = False
    tiny = 1e-12 * mesh.scale
    # A straightest geodesic crosses each face a bounded number of times per object size walked:
    # more steps than this means the walk is stuck (round-off at a vertex) and it stops.
    budget = (len(mesh.faces) + 16) * (4 + int(8 * remaining / mesh.scale))
    while budget > 0:
        budget -= 1
        best_t, best_edge, best_s = math.inf, -1, 0.0
        for k in range(3):
            if k == entry_edge:
                continue
            p0, p1 = corners[k], corners[(k + 1) % 3]
            edge = _sub(p1, p0)
            outward = cross3(edge, n)  # in the face plane, pointing out across edge k
            leaving = dot3(d, outward)
            if leaving <= 0.0:  # only edges the walk leaves through
                continue
            offset = _sub(p0, p)
            t = dot3(offset, outward) / leaving
            s = -dot3(offset, edge) / dot3(edge, edge) + t * dot3(d, edge) / dot3(edge, edge)
            if t > -tiny and -1e-9 <= s <= 1 + 1e-9 and t < best_t:
                best_t, best_edge, best_s = t, k, s
        if best_edge < 0 or best_t >= remaining:
            # No exit found happens only by round-off at a corner: stop rather than leave the face.
            end = [p[i] + remaining * d[i] for i in range(3)] if best_edge >= 0 else p
            points.append(end)
            normals.append(n)
            directions.append(d)
            faces.append(face)
            break
        s = min(max(best_s, VERTEX_NUDGE), 1.0 - VERTEX_NUDGE)
        p0, p1 = corners[best_edge], corners[(best_edge + 1) % 3]
        crossing = [p0[i] + s * (p1[i] - p0[i]) for i in range(3)]
        step = _sub(crossing, p)
        remaining -= math.sqrt(dot3(step, step))
        following = int(neighbours[face, best_edge])
        if following < 0:
            points.append(crossing)
            normals.append(n)
            directions.append(d)
            faces.append(face)
            truncated = True
            break
        n_next = normals_all[following].tolist()
        axis = unit3(_sub(p1, p0))
        # Unfold: keep the component along the edge, swing the rest into the next face.
        along, across = dot3(d, axis), dot3(d, cross3(n, axis))
        swing = cross3(n_next, axis)
        d_next = _flat([along * axis[i] + across * swing[i] for i in range(3)], n_next)
        edge_normal = unit3([n[i] + n_next[i] for i in range(3)])
        points.append(crossing)
        normals.append(edge_normal)
        directions.append(_flat([d[i] + d_next[i] for i in range(3)], edge_normal))
        faces.append(following)
        entry_edge = int(entry_all[face, best_edge])
        face, n, d, p = following, n_next, d_next, crossing
        corners = corners_all[face].tolist()
    end_point = np.array(points[-1])
    end_surface = SurfacePoint(face, _clamped_barycentric(corners_all[face], end_point))
    return _Walk(points, normals, directions, faces, end_surface, np.array(d), truncated)


def _clamped_barycentric(triangle: np.ndarray, point: np.ndarray) -> np.ndarray:
    """Barycentric coordinates ``(3,)`` of ``point`` in ``triangle``, clamped into it."""
    (a, b, c), p = triangle.tolist(), point.tolist()
    v0, v1, v2 = _sub(b, a), _sub(c, a), _sub(p, a)
    d00, d01, d11, d20, d21 = dot3(v0, v0), dot3(v0, v1), dot3(v1, v1), dot3(v2, v0), dot3(v2, v1)
    denominator = d00 * d11 - d01 * d01
    v = (d11 * d20 - d01 * d21) / denominator
    w = (d00 * d21 - d01 * d20) / denominator
    weights = [max(1.0 - v - w, 0.0), max(v, 0.0), max(w, 0.0)]
    total = weights[0] + weights[1] + weights[2]
    return np.array([weights[0] / total, weights[1] / total, weights[2] / total])


#: Steps a closing arc takes per its length δ while steering towards its head, and the most steps.
STEER_STEPS = 16
STEER_MAX_STEPS = 256


def steer(mesh: SurfaceMesh, start: SurfacePoint, direction: np.ndarray, target: np.ndarray, length: float) -> _Walk:
    """Walk from ``start`` along ``direction`` while turning towards ``target``, and stop there.

    Each step is a straightest walk of ``length / STEER_STEPS`` whose direction is
    ``(1 - w) d + w h``: ``d`` the walk's current direction, ``h`` the direction of the target in
    the tangent plane, ``w`` the share of ``length`` walked so far (1 beyond it). The walk ends
    within a step of the target (its last point is then the target itself), at a boundary, or
    after :data:`STEER_MAX_STEPS` steps.
    """
    step = max(length / STEER_STEPS, 1e-12 * mesh.scale)
    points, normals, directions, faces = [], [], [], []
    here = start
    heading = np.asarray(direction, dtype=np.float64)
    walked = 0.0
    truncated = False
    last = None
    for _ in range(STEER_MAX_STEPS):
        position = here.position(mesh)
        distance = float(np.linalg.norm(target - position))
        if distance <= 1.5 * step:
            break
        normal = mesh.face_normals[here.face]
        toward = target - position
        toward = toward - (toward @ normal) * normal
        size = np.linalg.norm(toward)
        current = _tangent(heading, normal)
        weight = min(walked / length, 1.0) if length > 0 else 1.0
        if size > 0:
            blend = (1.0 - weight) * current + weight * toward / size
            heading = blend if np.linalg.norm(blend) > 1e-9 else toward / size
        last = walk(mesh, here, heading, min(step, distance))
        if not points:
            points, normals, directions, faces = (list(last.points), list(last.normals), list(last.directions), list(last.faces))
        else:
            points += last.points[1:]
            normals += last.normals[1:]
            directions += last.directions[1:]
            faces += last.faces[1:]
        walked += min(step, distance)
        here, heading = last.end, last.end_direction
        if last.truncated:
            truncated = True
            break
    if last is None:  # already within a step of the target
        last = walk(mesh, start, direction, 0.0)
        points, normals, directions, faces = (list(last.points), list(last.normals), list(last.directions), list(last.faces))
    return _Walk(points, normals, directions, faces, here, np.asarray(heading), truncated)


#: How far a crack may reach along its arcs from its root, in sizes (bounding-box diagonals) of the
#: object: beyond that it wraps the object again and again (and the walk's work grows with it).
MAX_CRACK_SPAN = 8.0
#: How little a crack may reach, in sizes of its object: below that its cross sections are
#: smaller than the Boolean's tolerance (about 1e-12 of the size in double precision, after the
#: section's own 1e-3 of the arc) and the carve comes out empty or unchanged.
MIN_CRACK_SPAN = 1e-5


def crack_span_problem(pattern: CrackPattern, scale: float, mesh: SurfaceMesh) -> str | None:
    """Why ``pattern`` at ``scale`` is too large for ``mesh`` to map (None when it is not).

    The reach is the largest graph distance from the root (pattern units) times ``scale``; a
    crack reaching more than :data:`MAX_CRACK_SPAN` object sizes would wrap the object many times
    over, and mapping it costs in proportion (``scale = 1e9`` on a unit box never ended).
    """
    if not pattern.arcs:
        return None
    distances = pattern.distances_from(0)
    reach = float(np.max(distances[np.isfinite(distances)])) * scale
    longest = max(arc.length for arc in pattern.arcs) * scale
    limit = MAX_CRACK_SPAN * mesh.scale
    if not reach >= MIN_CRACK_SPAN * mesh.scale:
        smallest = MIN_CRACK_SPAN * mesh.scale / max(reach / scale, 1e-300)
        return (
            f"the crack is too small to carve: at scale {scale:g} it reaches {reach:.3g} object units, less than "
            f"{MIN_CRACK_SPAN:g} of the object's size ({mesh.scale:.3g}); use a scale of at least {smallest:.3g}"
        )
    if max(reach, longest) > limit:
        largest = limit / max(reach / scale, longest / scale)
        return (
            f"the crack is far larger than its object: at scale {scale:g} it reaches {max(reach, longest):.3g} "
            f"object units along its arcs, more than {MAX_CRACK_SPAN:g} times the object's size ({mesh.scale:.3g}); "
            f"use a scale of at most {largest:.3g}"
        )
    return None


def map_pattern(mesh: SurfaceMesh, pattern: CrackPattern, anchor: SurfacePoint, direction: np.ndarray, scale: float) -> Skeleton:
    """March ``pattern`` over ``mesh`` from ``anchor`` with reference direction ``direction``.

    Args:
        mesh: the surface.
        pattern: the crack pattern (lengths in pattern units).
        anchor: where the root goes.
        direction: ``(3,)`` the reference direction ``u0`` (projected onto the tangent plane).
        scale: object units per pattern unit.

    Returns:
        The skeleton; arcs beyond an open boundary are absent.
    """
    if not (np.isfinite(scale) and scale > 0):
        raise MeshError(f"scale must be a number > 0, got {scale}")
    problem = crack_span_problem(pattern, scale, mesh)
    if problem:
        raise MeshError(problem)
    n_nodes = pattern.node_count
    nodes = np.full((n_nodes, 3), np.nan)
    node_normals = np.full((n_nodes, 3), np.nan)
    reached = np.zeros(n_nodes, dtype=bool)
    surface_points: list[SurfacePoint | None] = [None] * n_nodes
    arrival: list[np.ndarray | None] = [None] * n_nodes
    root_normal = mesh.face_normals[anchor.face]
    arrival[0] = _tangent(np.asarray(direction, dtype=np.float64), root_normal)
    surface_points[0] = anchor
    nodes[0] = anchor.position(mesh)
    node_normals[0] = root_normal
    reached[0] = True
    arcs: list[SkeletonArc] = []
    for index, arc in enumerate(pattern.arcs):
        if not reached[arc.tail] or (arc.closing and not reached[arc.head]):
            continue
        start = surface_points[arc.tail]
        normal = mesh.face_normals[start.face]
        heading = _rotate(_tangent(arrival[arc.tail], normal), normal, arc.angle)
        if arc.closing:
            result = steer(mesh, start, heading, nodes[arc.head], arc.length * scale)
        else:
            result = walk(mesh, start, heading, arc.length * scale)
        if arc.closing and not result.truncated:
            # Join the head node: a last segment from where the walk ended (the walk itself stays
            # intact, so that a growing crack can cut it anywhere), or a replaced end when it is there.
            gap = float(np.linalg.norm(np.asarray(result.points[-1]) - nodes[arc.head]))
            if gap <= 1e-9 * mesh.scale:
                result.points[-1] = nodes[arc.head]
            else:
                result.points.append(nodes[arc.head])
                result.directions.append(result.directions[-1])
                result.faces.append(surface_points[arc.head].face)
                result.normals.append(node_normals[arc.head])
            result.normals[-1] = node_normals[arc.head]
        else:
            if not result.truncated:
                reached[arc.head] = True
                surface_points[arc.head] = result.end
                arrival[arc.head] = result.end_direction
                nodes[arc.head] = result.points[-1]
                node_normals[arc.head] = mesh.face_normals[result.end.face]
        arcs.append(
            SkeletonArc(
                index,
                np.array(result.points),
                np.array(result.normals),
                np.array(result.directions),
                np.array(result.faces),
                result.truncated,
                arc.closing,
            )
        )
    return Skeleton(nodes, node_normals, reached, tuple(arcs))


#: How far from the surface an anchor point may lie, in sizes (bounding-box diagonals) of the mesh.
ANCHOR_TOLERANCE = 1e-3


def anchor_at(mesh: SurfaceMesh, point: np.ndarray, tolerance: float | None = None) -> SurfacePoint:
    """The surface point at ``point``; an error if it is farther than ``tolerance`` from the surface
    (default: 1e-3 of the mesh's bounding-box diagonal), never a silent snap."""
    face, weights, distance = mesh.closest_point(np.asarray(point, dtype=np.float64))
    limit = ANCHOR_TOLERANCE * mesh.scale if tolerance is None else tolerance
    if distance > limit:
        raise MeshError(
            f"anchor {np.asarray(point).tolist()} is {distance:.4g} from the surface (tolerance {limit:.4g}); "
            "give a point on the surface, or a ray to cast onto it"
        )
    return SurfacePoint(face, weights)


def anchor_by_ray(mesh: SurfaceMesh, origin: np.ndarray, direction: np.ndarray) -> SurfacePoint:
    """Where the ray from ``origin`` along ``direction`` first hits the surface (a staff striking ice)."""
    hit = mesh.cast_ray(origin, direction)
    if hit is None:
        raise MeshError(f"the ray from {np.asarray(origin).tolist()} along {np.asarray(direction).tolist()} misses the mesh")
    return SurfacePoint(*hit)
