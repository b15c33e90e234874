"""The carving volume: cross sections swept along the skeleton (paper, Sections 3.2-3.4).

The skeleton's arcs are joined into *chains*: maximal runs of arcs through binary nodes. Each
chain becomes one closed tube (a piecewise generalized cylinder joining consecutive cross
sections) with an end volume at each end, so the Boolean sees a few large solids instead of one
per segment. Tubes of chains that meet at an n-ary node overlap there; the Boolean difference
takes their union.

Cross sections (Section 3.2): along an arc from ``c_i`` to ``c_j`` the section at ``s_k`` is the
profile interpolated by arc length, ``X_k = (1 - λ_k) C_i + λ_k C_j``, placed in the frame
``R_k``: ``u`` along ``t_k``, ``v`` along ``-n_k``. Open profiles are closed with a lid above the
surface (half the section's radius high) so that the tube cuts through the surface cleanly.

End volumes (Fig. 6): the end section swept forward about the end vertex's normal axis, as a
quarter-ellipse dome of a few rings, then closed by a flat triangulated cap. A section that has
shrunk to a point (leaves of animated patterns) ends in an apex instead.

Adaptive resampling (Section 3.4), per chain with its end vertices fixed:

* merge two consecutive vertices when ``δ_ij < r_i + r_j`` into
  ``s_k = (r_i s_i + r_j s_j) / (r_i + r_j)``, ``X_k = (r_i X_i + r_j X_j) / (r_i + r_j)``;
* split a segment that is too long for its sections. The paper prints the split condition as
  ``r_i + r_j < 2 δ_ij``, which with the merge condition leaves no stable length at all; we read
  it as ``2 (r_i + r_j) < δ_ij`` and split into the fewest equal pieces no longer than
  ``2 (r_i + r_j)`` (each then at least ``r_i + r_j``, so merging does not undo it).

A segment *folds* when some point of its start section lies ahead of the matching point of its
end section along the segment: the generalized cylinder then turns inside out and intersects
itself (Fig. 7). Resampled chains have none: after merging every segment is at least
``r_i + r_j`` long while sections stay within their circles.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import manifold3d
import numpy as np

from pipeline.crack.profile import (
    ProfileCurve,
    best_cyclic_shift,
    matched_samples,
    polygon_area,
)
from pipeline.crack.template import CrackTemplate
from pipeline.errors import CrackleError
from pipeline.geometry.skeleton import Skeleton, SkeletonArc
from pipeline.geometry.surface import signed_volume

#: Points sampled along each profile curve (open profiles get two lid points more).
SECTION_POINTS = 16
#: Rings of each end dome.
DOME_RINGS = 2
#: Angle (degrees) the end dome sweeps before its flat cap.
DOME_ANGLE = 75.0


class VolumeError(CrackleError):
    """A carving volume cannot be built (a tube is not a valid solid)."""


@dataclass(frozen=True)
class Chain:
    """A run of skeleton arcs through binary nodes, with a cross section at every vertex.

    Attributes:
        points: ``(k, 3)`` skeleton vertices ``s_k``, object units.
        normals: ``(k, 3)`` unit ``n_k``.
        directions: ``(k, 3)`` unit ``d_k``, orthogonal to ``n_k``.
        sections: ``(k, p, 2)`` cross sections ``(u, v)`` in object units, counter-clockwise.
        loop: the chain closes on itself (a cycle of binary nodes): no end volumes.
    """

    points: np.ndarray
    normals: np.ndarray
    directions: np.ndarray
    sections: np.ndarray
    loop: bool = False

    @property
    def radii(self) -> np.ndarray:
        """``(k,)`` radius ``r_k`` of the circle around ``s_k`` enclosing each section."""
        return np.linalg.norm(self.sections, axis=2).max(axis=1)

    @property
    def binormals(self) -> np.ndarray:
        return np.cross(self.normals, self.directions)

    def rings(self) -> np.ndarray:
        """``(k, p, 3)`` the sections placed in their frames."""
        u, v = self.sections[..., :1], self.sections[..., 1:]
        return self.points[:, None, :] + u * self.binormals[:, None, :] - v * self.normals[:, None, :]


# --- sections ------------------------------------------------------------------------------------


def _closed_samples(start: ProfileCurve, end: ProfileCurve, count: int) -> tuple[np.ndarray, np.ndarray, bool]:
    """Matched samples of two profiles, ``(count, 2)`` each, counter-clockwise for closed ones."""
    a, b = matched_samples(start, end, count)
    closed = start.closed if not start.is_point else end.closed
    if closed:
        area = polygon_area(a)
        if area == 0.0:
            area = polygon_area(b)
        if area < 0:
            a, b = a[::-1], b[::-1]
    return a, b, closed


def _with_lid(sections: np.ndarray) -> np.ndarray:
    """Close the open sections ``(k, p, 2)`` of one arc with two points half a radius above the
    surface, counter-clockwise in ``(u, v)``. The sections of an arc are blends of two matched
    samplings, so they all run the same way round: one orientation test serves them all."""
    k, p = sections.shape[:2]
    ring = np.empty((k, p + 2, 2))
    ring[:, :p] = sections
    height = -0.5 * np.sqrt((sections**2).sum(axis=2).max(axis=1))
    ring[:, p, 0], ring[:, p + 1, 0] = sections[:, -1, 0], sections[:, 0, 0]
    ring[:, p, 1] = ring[:, p + 1, 1] = height
    largest = int(np.argmax(height * -1.0))
    if polygon_area(ring[largest]) < 0:
        ring = ring[:, ::-1]
    return ring


@dataclass(frozen=True)
class _OrientedArc:
    points: np.ndarray
    normals: np.ndarray
    directions: np.ndarray
    start: ProfileCurve
    end: ProfileCurve
    full_length: float  # object units: λ runs 0..1 over the arc's full length


def _orient(arc: SkeletonArc, template: CrackTemplate, scale: float, forward: bool) -> _OrientedArc:
    """The arc as a chain walks it, with the profiles of that traversal (the ways ``C_ijk``)."""
    pattern_arc = template.pattern.arcs[arc.arc]
    tail, head = pattern_arc.tail, pattern_arc.head
    walked = float(arc.arc_lengths[-1])
    at_tail_out, at_head_in = template.profiles[tail].leaving_to(head), template.profiles[head].arriving_from(tail)
    at_head_out, at_tail_in = template.profiles[head].leaving_to(tail), template.profiles[tail].arriving_from(head)
    if forward:
        # A walk cut by a boundary stops short: λ still runs over the arc's full length δ.
        full = pattern_arc.length * scale if arc.truncated else walked
        return _OrientedArc(arc.points, arc.normals, arc.directions, at_tail_out, at_head_in, full)
    start = at_head_out
    if arc.truncated:
        fraction = min(walked / (pattern_arc.length * scale), 1.0)
        start = _blend_profile(at_tail_in, at_head_out, fraction)
    return _OrientedArc(arc.points[::-1], arc.normals[::-1], -arc.directions[::-1], start, at_tail_in, walked)


def _blend_profile(at_zero: ProfileCurve, at_one: ProfileCurve, fraction: float) -> ProfileCurve:
    """A profile a fraction of the way between two (used where an arc was cut by a boundary)."""
    a, b, closed = _closed_samples(at_zero, at_one, SECTION_POINTS)
    points = (1 - fraction) * a + fraction * b
    if np.allclose(points, points[0]):
        return ProfileCurve.point(*points[0])
    return ProfileCurve._trusted(points, closed)


# --- chains --------------------------------------------------------------------------------------


Run = tuple[list[tuple[int, bool]], bool]


def build_chains(skeleton: Skeleton, template: CrackTemplate, scale: float, count: int = SECTION_POINTS) -> list[Chain]:
    """Join the skeleton's arcs into chains through binary nodes and compute their sections.

    Args:
        skeleton: the pattern on the surface.
        template: the template that was mapped (profiles).
        scale: object units per pattern unit.
        count: points per profile sample.
    """
    return [_chain_of(run, skeleton, template, scale, count, loop) for run, loop in chain_runs(skeleton, template)]


def chain_runs(skeleton: Skeleton, template: CrackTemplate) -> list[Run]:
    """The chains as runs of ``(skeleton arc index, walked forward)``, each with its loop flag."""
    pattern = template.pattern
    # Ends of mapped arcs: pattern nodes, or a boundary stop (its own key).
    ends: list[tuple[int, int]] = []
    incident: dict[int, list[tuple[int, bool]]] = {}
    for index, arc in enumerate(skeleton.arcs):
        pattern_arc = pattern.arcs[arc.arc]
        head = pattern_arc.head if not arc.truncated else -(index + 1)
        ends.append((pattern_arc.tail, head))
        incident.setdefault(pattern_arc.tail, []).append((index, True))
        incident.setdefault(head, []).append((index, False))
    used = np.zeros(len(skeleton.arcs), dtype=bool)

    passed: set[int] = set()

    def arriving(step: tuple[int, bool]) -> np.ndarray:
        arc = skeleton.arcs[step[0]]
        return arc.directions[-1] if step[1] else -arc.directions[0]

    def leaving(step: tuple[int, bool]) -> np.ndarray:
        arc = skeleton.arcs[step[0]]
        return arc.directions[0] if step[1] else -arc.directions[-1]

    def straightest(key: int, previous: tuple[int, bool]) -> tuple[int, bool] | None:
        """At an n-ary node, the unused arc that continues ``previous`` most nearly straight
        (within 45 degrees): a crack runs through a junction and the branches leave it."""
        if key in passed or key < 0:
            return None
        candidates = [(i, ends[i][0] == key and forward) for i, forward in incident[key] if not used[i]]
        if not candidates:
            return None
        incoming = arriving(previous)
        best = max(candidates, key=lambda step: float(incoming @ leaving(step)))
        if float(incoming @ leaving(best)) < np.cos(np.radians(45.0)):
            return None
        passed.add(key)
        return best

    def follow(start_key: int, first: tuple[int, bool]) -> tuple[list[tuple[int, bool]], bool]:
        run = [first]
        used[first[0]] = True
        key = ends[first[0]][1] if first[1] else ends[first[0]][0]
        while key != start_key and len(incident.get(key, ())) >= 2:
            if len(incident[key]) == 2:
                following = next(((i, f) for i, f in incident[key] if not used[i]), None)
            else:
                following = straightest(key, run[-1])
            if following is None:
                break
            run.append(following)
            used[following[0]] = True
            key = ends[following[0]][1] if following[1] else ends[following[0]][0]
        return run, key == start_key and len(incident.get(key, ())) == 2

    breaks = [key for key, around in incident.items() if len(around) != 2]
    runs: list[tuple[list[tuple[int, bool]], bool]] = []
    for key in breaks:
        for index, leaves_here in incident[key]:
            if not used[index]:
                # Leave ``key`` along the arc: forward if the arc's tail is here.
                runs.append(follow(key, (index, ends[index][0] == key and leaves_here)))
    for index in range(len(skeleton.arcs)):
        if not used[index]:
            runs.append(follow(ends[index][0], (index, True)))
    return runs


def _chain_of(run: list[tuple[int, bool]], skeleton: Skeleton, template: CrackTemplate, scale: float,
              count: int, loop: bool) -> Chain:
    """Concatenate a run's arcs into a chain and compute every vertex's section at once.

    Each arc gives its end profiles' matched samples (scaled to object units) and the arc-length
    fraction λ of each of its vertices; the node shared by two arcs is one vertex, with the next
    arc's section (the same way through the node) and the bisector of the two arcs' frames.
    """
    oriented = [_orient(skeleton.arcs[index], template, scale, forward) for index, forward in run]
    starts, ends, lams = [], [], []
    closed = False
    for k, arc in enumerate(oriented):
        a, b, closed = _closed_samples(arc.start, arc.end, count)
        a, b = a * scale, b * scale
        if closed and k > 0:
            # Start each arc's rings where the previous arc's end ring starts: no twist at the node.
            shift = best_cyclic_shift(ends[-1], a)
            a, b = np.roll(a, -shift, axis=0), np.roll(b, -shift, axis=0)
        starts.append(a)
        ends.append(b)
        lengths = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(arc.points, axis=0), axis=1))])
        lams.append(np.clip(lengths / arc.full_length, 0.0, 1.0) if arc.full_length > 0 else np.zeros(len(lengths)))
    last = len(oriented) - 1
    # Every arc but the last gives all its vertices except its end node, which the next arc starts at.
    take = [slice(None) if k == last else slice(0, -1) for k in range(len(oriented))]
    points = np.concatenate([arc.points[t] for arc, t in zip(oriented, take)])
    normals = np.concatenate([arc.normals[t] for arc, t in zip(oriented, take)])
    directions = np.concatenate([arc.directions[t] for arc, t in zip(oriented, take)])
    lam = np.concatenate([l[t] for l, t in zip(lams, take)])
    which = np.concatenate([np.full(len(l[t]), k) for k, (l, t) in enumerate(zip(lams, take))])
    offsets = np.concatenate([[0], np.cumsum([len(l[t]) for l, t in zip(lams, take)])[:-1]])
    for k in range(1, len(oriented)):
        normals[offsets[k]], directions[offsets[k]] = _frame_blend(
            oriented[k - 1].normals[-1], oriented[k].normals[0], oriented[k - 1].directions[-1], oriented[k].directions[0], 0.5, 0.5)
    a_all, b_all = np.stack(starts)[which], np.stack(ends)[which]
    sections = (1.0 - lam)[:, None, None] * a_all + lam[:, None, None] * b_all
    if not closed:
        sections = _with_lid(sections)
    if loop and len(points) > 2:
        return Chain(points[:-1], normals[:-1], directions[:-1], sections[:-1], loop=True)
    return Chain(points, normals, directions, sections)


# --- adaptive resampling (Section 3.4) ------------------------------------------------------------


def _frame_blend(normal_a: np.ndarray, normal_b: np.ndarray, direction_a: np.ndarray, direction_b: np.ndarray,
                 weight_a: float, weight_b: float) -> tuple[np.ndarray, np.ndarray]:
    """The weighted mean of two frames, re-orthonormalized (plain floats: called per vertex)."""
    na, nb, da, db = normal_a.tolist(), normal_b.tolist(), direction_a.tolist(), direction_b.tolist()
    n = [weight_a * a + weight_b * b for a, b in zip(na, nb)]
    length = math.sqrt(n[0] * n[0] + n[1] * n[1] + n[2] * n[2])
    n = [x / length for x in n]
    d = [weight_a * a + weight_b * b for a, b in zip(da, db)]
    along = d[0] * n[0] + d[1] * n[1] + d[2] * n[2]
    d = [x - along * y for x, y in zip(d, n)]
    length = math.sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2])
    return np.array(n), (np.array([x / length for x in d]) if length > 1e-12 else direction_a)


def resample_chain(chain: Chain) -> Chain:
    """Merge vertices whose sections may intersect, then split segments too long for their
    sections (see the module docstring). The chain's end vertices stay where they are."""
    points = chain.points.tolist()  # plain floats: the merge loop is sequential
    radii = chain.radii.tolist()
    normals, directions, sections = chain.normals, chain.directions, chain.sections
    last = len(points) - 1
    # Merging, greedily from the start; an end vertex absorbs its neighbour instead of moving.
    # Each kept vertex is an original one (``source``) or a blend of two kept ones (``blends``).
    keep_p, keep_r, fixed = [points[0]], [radii[0]], [True]
    keep_n, keep_d, keep_x = [normals[0]], [directions[0]], [sections[0]]
    for k in range(1, len(points)):
        gap = math.dist(points[k], keep_p[-1])
        if gap < keep_r[-1] + radii[k] and not (fixed[-1] and k == last and len(keep_p) == 1):
            if k == last and not chain.loop:
                # Keep the end vertex; drop the interior one before it (unless that is the start).
                if not fixed[-1]:
                    keep_p.pop(); keep_r.pop(); fixed.pop(); keep_n.pop(); keep_d.pop(); keep_x.pop()  # noqa: E702
                keep_p.append(points[k]); keep_r.append(radii[k]); fixed.append(True)  # noqa: E702
                keep_n.append(normals[k]); keep_d.append(directions[k]); keep_x.append(sections[k])  # noqa: E702
                continue
            if fixed[-1]:
                continue  # the start absorbs it
            total = keep_r[-1] + radii[k]
            wa, wb = (keep_r[-1] / total, radii[k] / total) if total > 0 else (0.5, 0.5)
            keep_p[-1] = [wa * a + wb * b for a, b in zip(keep_p[-1], points[k])]
            keep_n[-1], keep_d[-1] = _frame_blend(keep_n[-1], normals[k], keep_d[-1], directions[k], wa, wb)
            keep_x[-1] = wa * keep_x[-1] + wb * sections[k]
            keep_r[-1] = float(np.sqrt((keep_x[-1] ** 2).sum(axis=1).max()))
        else:
            keep_p.append(points[k]); keep_r.append(radii[k]); fixed.append(k == last)  # noqa: E702
            keep_n.append(normals[k]); keep_d.append(directions[k]); keep_x.append(sections[k])  # noqa: E702
    p, r = np.array(keep_p), np.array(keep_r)
    n, d, x = np.array(keep_n), np.array(keep_d), np.array(keep_x)
    # Splitting, all segments at once: the fewest equal pieces no longer than 2 (r_i + r_j).
    gaps = np.linalg.norm(np.diff(p, axis=0), axis=1)
    reach = r[:-1] + r[1:]
    pieces = np.where((reach > 0) & (gaps > 2 * reach), np.ceil(gaps / np.where(reach > 0, 2 * reach, 1.0)), 1).astype(np.int64)
    if len(pieces) == 0 or pieces.max() == 1:
        return Chain(p, n, d, x, chain.loop)
    segment = np.repeat(np.arange(len(pieces)), pieces)            # the segment each output vertex starts in
    lam = (np.arange(len(segment)) - np.repeat(np.cumsum(pieces) - pieces, pieces)) / pieces[segment]
    a, b = segment, segment + 1
    out_p = (1 - lam)[:, None] * p[a] + lam[:, None] * p[b]
    out_x = (1 - lam)[:, None, None] * x[a] + lam[:, None, None] * x[b]
    out_n = (1 - lam)[:, None] * n[a] + lam[:, None] * n[b]
    out_n /= np.linalg.norm(out_n, axis=1, keepdims=True)
    out_d = (1 - lam)[:, None] * d[a] + lam[:, None] * d[b]
    out_d -= np.einsum("ij,ij->i", out_d, out_n)[:, None] * out_n
    length = np.linalg.norm(out_d, axis=1, keepdims=True)
    out_d = np.where(length > 1e-12, out_d / np.where(length > 1e-12, length, 1.0), d[a])
    # Vertices at λ = 0 are the kept ones themselves: copy them exactly.
    exact = lam == 0
    out_p[exact], out_n[exact], out_d[exact], out_x[exact] = p[a[exact]], n[a[exact]], d[a[exact]], x[a[exact]]
    return Chain(np.vstack([out_p, p[-1:]]), np.vstack([out_n, n[-1:]]), np.vstack([out_d, d[-1:]]),
                 np.concatenate([out_x, x[-1:]]), chain.loop)


def folded_segments(chain: Chain) -> int:
    """Number of segments whose generalized cylinder turns inside out (see the module docstring)."""
    if len(chain.points) < 2:
        return 0
    rings = chain.rings()
    chords = np.diff(chain.points, axis=0)
    moves = np.einsum("kpi,ki->kp", rings[1:] - rings[:-1], chords)
    folded = np.any(moves <= 0.0, axis=1)
    if chain.loop:
        closing = np.einsum("pi,i->p", rings[0] - rings[-1], chain.points[0] - chain.points[-1])
        folded = np.append(folded, np.any(closing <= 0.0))
    return int(np.sum(folded))


# --- tubes ----------------------------------------------------------------------------------------


def _dome(point: np.ndarray, normal: np.ndarray, direction: np.ndarray, section: np.ndarray, forward: float) -> list[np.ndarray]:
    """Rings of the end volume beyond a chain end, ordered away from the chain: ``(p, 3)`` each."""
    across = np.cross(normal, direction)
    u, v = section[:, 0], section[:, 1]
    reach = np.abs(u)
    rings = []
    for j in range(1, DOME_RINGS + 1):
        phi = np.radians(DOME_ANGLE) * j / DOME_RINGS
        rings.append(point + np.outer(u * np.cos(phi), across) - np.outer(v, normal)
                     + forward * np.outer(reach * np.sin(phi), direction))
    return rings


def _cap(section: np.ndarray, phi: float) -> np.ndarray:
    """Triangles ``(t, 3)`` over a ring's points, counter-clockwise in its (u, v) plane."""
    flat = np.column_stack([section[:, 0] * np.cos(phi), section[:, 1]])
    return np.asarray(manifold3d.triangulate([flat]), dtype=np.int64).reshape(-1, 3)


def chain_tube(chain: Chain) -> tuple[np.ndarray, np.ndarray]:
    """The closed tube of a chain: ``vertices (v, 3)`` and outward ``faces (f, 3)``."""
    rings = list(chain.rings())
    p = chain.sections.shape[1]
    tiny = 1e-9 * max(1.0, float(np.abs(chain.points).max()))
    radii = chain.radii
    apex_start = not chain.loop and radii[0] <= tiny
    apex_end = not chain.loop and radii[-1] <= tiny
    start_rings: list[np.ndarray] = []
    end_rings: list[np.ndarray] = []
    if not chain.loop:
        if not apex_start:
            start_rings = _dome(chain.points[0], chain.normals[0], chain.directions[0], chain.sections[0], -1.0)[::-1]
        if not apex_end:
            end_rings = _dome(chain.points[-1], chain.normals[-1], chain.directions[-1], chain.sections[-1], 1.0)
    body = rings[1 if apex_start else 0: len(rings) - (1 if apex_end else 0)]
    all_rings = start_rings + body + end_rings
    vertices = [np.concatenate(all_rings)]
    faces = []
    count = len(all_rings)
    i = np.arange(p)
    j = (i + 1) % p
    strips = np.arange(count - 1 + (1 if chain.loop else 0))
    a = (strips * p)[:, None]
    b = (((strips + 1) % count) * p)[:, None]
    faces.append(np.stack([a + i, b + i, b + j], axis=-1).reshape(-1, 3))
    faces.append(np.stack([a + i, b + j, a + j], axis=-1).reshape(-1, 3))
    last = (count - 1) * p
    if not chain.loop:
        phi = np.radians(DOME_ANGLE)
        if apex_start:
            apex = count * p
            vertices.append(chain.points[:1] - chain.sections[0, :1, 1:] * chain.normals[:1])
            faces.append(np.column_stack([np.full(p, apex), i, j]))
        else:
            faces.append(_cap(chain.sections[0], phi))
        if apex_end:
            apex = count * p + (1 if apex_start else 0)
            vertices.append(chain.points[-1:] - chain.sections[-1, :1, 1:] * chain.normals[-1:])
            faces.append(np.column_stack([np.full(p, apex), last + j, last + i]))
        else:
            faces.append(_cap(chain.sections[-1], phi)[:, ::-1] + last)
    return np.concatenate(vertices), np.concatenate(faces)


@dataclass(frozen=True)
class CarvingVolume:
    """The solids to subtract from the object.

    Attributes:
        tubes: ``(vertices (v, 3), faces (f, 3))`` of each closed, outward-oriented tube.
        chains: the chains they were swept from.
        folds: folded segments left after resampling (0 unless resampling was off).
        raw_folds: folded segments of the skeleton as mapped, before resampling.
    """

    tubes: tuple[tuple[np.ndarray, np.ndarray], ...]
    chains: tuple[Chain, ...]
    folds: int
    raw_folds: int = 0

    @property
    def triangle_count(self) -> int:
        return sum(len(f) for _, f in self.tubes)

    def volume(self) -> float:
        """Sum of the tubes' volumes (overlaps at junctions counted twice)."""
        return float(sum(signed_volume(v, f) for v, f in self.tubes))


class SweepCache:
    """Swept chains of the previous frame of a sequence, reused while they do not change.

    Entries not used during a frame are dropped at :meth:`next_frame`, so memory stays bounded
    by one frame's chains however long the sequence (a chain that changed never comes back).
    """

    def __init__(self) -> None:
        self._previous: dict = {}
        self._current: dict = {}

    def get(self, key: tuple) -> tuple | None:
        value = self._current.get(key)
        if value is None:
            value = self._previous.get(key)
            if value is not None:
                self._current[key] = value
        return value

    def put(self, key: tuple, value: tuple) -> None:
        self._current[key] = value

    def next_frame(self) -> None:
        self._previous, self._current = self._current, {}

    def __len__(self) -> int:
        return len(self._current) + len(self._previous)


def carving_volume(skeleton: Skeleton, template: CrackTemplate, scale: float, resample: bool = True,
                   count: int = SECTION_POINTS, cache: SweepCache | None = None) -> CarvingVolume:
    """Sweep the template's profiles along ``skeleton`` into closed tubes.

    Args:
        skeleton: the pattern on the surface.
        template: the template that was mapped.
        scale: object units per pattern unit.
        resample: apply the paper's adaptive resampling (Section 3.4).
        count: points per profile sample.
        cache: kept by the caller across the frames of a sequence: chains that have stopped
            changing (arcs whole, sections full grown) are swept once, not once per frame.
    """
    chains, tubes = [], []
    raw_folds = folds = 0
    for run, loop in chain_runs(skeleton, template):
        key = None
        if cache is not None:
            # A chain is the same solid when its arcs' polylines, directions and end profiles are.
            key = (resample, count, scale, loop) + tuple(
                (skeleton.arcs[i].points.tobytes(), forward) + template.arc_profiles(skeleton.arcs[i].arc)
                for i, forward in run)
            hit = cache.get(key)
            if hit is not None:
                chain, tube, chain_raw_folds, chain_folds = hit
                chains.append(chain)
                tubes.append(tube)
                raw_folds, folds = raw_folds + chain_raw_folds, folds + chain_folds
                continue
        chain = _chain_of(run, skeleton, template, scale, count, loop)
        chain_raw_folds = folded_segments(chain)
        if resample:
            chain = resample_chain(chain)
        chain_folds = folded_segments(chain) if resample else chain_raw_folds
        vertices, faces = chain_tube(chain)
        if signed_volume(vertices, faces) < 0:
            faces = faces[:, ::-1]
        chains.append(chain)
        tubes.append((vertices, faces))
        raw_folds, folds = raw_folds + chain_raw_folds, folds + chain_folds
        if cache is not None:
            cache.put(key, (chain, (vertices, faces), chain_raw_folds, chain_folds))
    return CarvingVolume(tuple(tubes), tuple(chains), folds, raw_folds)

