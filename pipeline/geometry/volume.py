"""The sweep: cross sections along the skeleton, joined into chains and tubes (paper, Sections 3.2-3.4).

The skeleton's arcs are joined into *chains*: maximal runs of arcs through binary nodes (a chain
ends at every leaf, n-ary node and boundary stop; a cycle of binary nodes is a loop). Each chain
is swept into pieces of tube: rings (the cross sections placed in their frames) joined by strips,
with an end volume at a leaf and an open or capped end where :mod:`pipeline.geometry.carving_volume`
joins the chains meeting at an n-ary node.

Cross sections (Section 3.2): along an arc from ``c_i`` to ``c_j`` the section at ``s_k`` is the
profile interpolated by arc length, ``X_k = (1 - λ_k) C_i + λ_k C_j``, placed in the frame
``R_k``: ``u`` along ``t_k``, ``v`` along ``-n_k``. Open profiles are closed with a lid above the
surface, high enough to clear the surface's deviation from the section's plane (its curvature
across the crack and along the chord between skeleton vertices), and at least half the section's
radius, so that the tube opens the surface all along the crack; closed profiles that reach above
the surface (glass, ice) have that part stretched up to the same clearance. On a carrier surface (Section
3.5) every section is lowered by the gap between the carrier and the object, so that depths are
measured from the object's surface while the lid stays above the carrier.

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

A segment *folds* when some point of its start ring lies ahead of the matching point of its end
ring along the segment: the generalized cylinder then turns inside out and intersects itself
(Fig. 7). Merging leaves folds only where the skeleton turns by more than about 90 degrees within
a section's width; :func:`unfold_chain` shrinks the sections there (about their skeleton vertex)
until no segment folds: the paper's intent, a volume swept along the skeleton, is kept, with a
crack narrower at a hairpin than its profile says.

Frames roll towards the surface normal a little at each vertex (:func:`steady_frames`); where a
thin section's frame is set back onto the normal in one step instead, the strip over that step
would twist the section through itself, so the chain is cut there (:func:`split_at_rolls`) and the
section turns in place, at a junction of the two pieces.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import manifold3d
import numpy as np

from pipeline.crack.profile import ProfileCurve, best_cyclic_shift, matched_samples, polygon_area
from pipeline.crack.template import CrackTemplate
from pipeline.geometry.skeleton import Skeleton, SkeletonArc, cross3, dot3, unit3

#: Points sampled along each profile curve (open profiles get two lid points more).
SECTION_POINTS = 16
#: Rings of each end dome.
DOME_RINGS = 2
#: Angle (degrees) the end dome sweeps before its flat cap.
DOME_ANGLE = 75.0
#: Height of an open profile's lid above the surface, relative to the section's radius (at least).
LID_HEIGHT = 0.5
#: Safety factor on the estimated deviation of the surface from a section's plane.
CLEARANCE_FACTOR = 3.0
#: A chain turning more than this (degrees) at a vertex is split there into two tubes joined like
#: the tubes of an n-ary node: a tube cannot turn that sharply within its width without folding.
SHARP_TURN = 60.0
#: Node keys from here on name the places where chains are cut at sharp turns (pattern nodes are
#: below): the chain ends there are joined like those at an n-ary node.
VIRTUAL_NODES = 2**40
#: Factor sections are shrunk by per round of unfolding, and the most rounds.
UNFOLD_SHRINK = 0.8
UNFOLD_ROUNDS = 20


@dataclass(frozen=True)
class ChainSchedule:
    """Where a chain's vertices lie in the pattern, for growing it (paper, Section 4): per vertex
    of the chain *as mapped* (before resampling), its coordinate along the chain and the pattern arc
    and fraction of it (from the arc's tail) it lies at.

    Attributes:
        along: ``(n,)`` arc length along the chain as mapped, object units, increasing (a loop's
            last entry is its start again, at the loop's full length).
        arcs: ``(n,)`` the pattern arc of each vertex (a vertex at a node: either arc).
        fractions: ``(n,)`` λ from the arc's tail, in ``[0, 1]``.
    """

    along: np.ndarray
    arcs: np.ndarray
    fractions: np.ndarray


@dataclass(frozen=True)
class Chain:
    """A run of skeleton arcs through binary nodes, with a cross section at every vertex.

    Attributes:
        points: ``(k, 3)`` skeleton vertices ``s_k``, object units.
        normals: ``(k, 3)`` unit ``n_k``.
        directions: ``(k, 3)`` unit ``d_k``, orthogonal to ``n_k``.
        sections: ``(k, p, 2)`` cross sections ``(u, v)`` in object units, counter-clockwise.
        loop: the chain closes on itself (a cycle of binary nodes): no end volumes.
        start, end: the pattern nodes the chain starts and ends at (negative for a stop on an open
            boundary; equal for a loop).
        along: ``(k,)`` each vertex's coordinate along the chain as mapped (see
            :class:`ChainSchedule`; resampled vertices carry the blend of those they came from).
            Default: the arc length of ``points``.
        levels: ``(k,)`` where the object's surface lies in each section (``v``; 0, or the gap
            below a carrier). Default: zeros.
        schedule: the chain as mapped, for growing it; None for a chain not swept from a pattern.
    """

    points: np.ndarray
    normals: np.ndarray
    directions: np.ndarray
    sections: np.ndarray
    loop: bool = False
    start: int = -1
    end: int = -1
    along: np.ndarray | None = None
    levels: np.ndarray | None = None
    schedule: ChainSchedule | None = None

    def __post_init__(self) -> None:
        if self.along is None:
            steps = np.linalg.norm(np.diff(self.points, axis=0), axis=1) if len(self.points) else np.zeros(0)
            object.__setattr__(self, "along", np.concatenate([[0.0], np.cumsum(steps)])[: len(self.points)])
        if self.levels is None:
            object.__setattr__(self, "levels", np.zeros(len(self.points)))

    def taken(self, index: np.ndarray | slice) -> Chain:
        """The vertices ``index`` (in that order) as a chain with the same ends and kind."""
        return replace(
            self,
            points=self.points[index],
            normals=self.normals[index],
            directions=self.directions[index],
            sections=self.sections[index],
            along=self.along[index],
            levels=self.levels[index],
        )

    def opened_at(self, index: int, key: int) -> Chain:
        """A loop opened at vertex ``index``: an open chain from it round to it again, both ends
        keyed ``key``; coordinates keep increasing over the loop's closing segment."""
        count = len(self.points)
        order = np.r_[np.arange(index, count), np.arange(0, index + 1)]
        if self.schedule is not None:
            length = float(self.schedule.along[-1])
        else:
            length = float(self.along[-1] + np.linalg.norm(self.points[0] - self.points[-1]))
        along = self.along[order] + np.where(np.arange(len(order)) >= count - index, length, 0.0)
        return replace(self.taken(order), along=along, loop=False, start=key, end=key)

    def piece(self, first: int, last: int) -> Chain:
        """Vertices ``first..last`` (inclusive) as a chain (not a loop)."""
        at_start, at_end = first == 0, last == len(self.points) - 1
        return replace(
            self.taken(slice(first, last + 1)), loop=False, start=self.start if at_start else -1, end=self.end if at_end else -1
        )

    def reversed(self) -> Chain:
        """The chain walked the other way: its sections mirrored so the tube is the same solid."""
        sections = self.sections[::-1] * np.array([-1.0, 1.0])
        flipped = self.taken(slice(None, None, -1))
        return replace(flipped, directions=-flipped.directions, sections=sections[:, ::-1], start=self.end, end=self.start)

    @property
    def radii(self) -> np.ndarray:
        """``(k,)`` radius ``r_k`` of the circle around ``s_k`` enclosing each section."""
        return np.linalg.norm(self.sections, axis=2).max(axis=1)

    @property
    def binormals(self) -> np.ndarray:
        return np.cross(self.normals, self.directions)

    def surface_trace(self, spacing: float) -> tuple[np.ndarray, np.ndarray]:
        """Points where the middle of each section meets the object's surface, at most
        ``spacing`` apart along every segment (midpoints of equal steps, so no point falls on a
        ring), with their normals: ``(j, 3)`` and ``(j, 3)``.

        Between two vertices a tube is the straight blend of their rings, so these points lie
        inside the tube however thin it is (a glass crack is 4e-5 of its scale wide).
        """
        u = self.sections[..., 0]
        middle = 0.5 * (u.min(axis=1) + u.max(axis=1))
        base = self.points + middle[:, None] * self.binormals - self.levels[:, None] * self.normals
        if self.loop and len(base) > 1:
            base, normals = np.concatenate([base, base[:1]]), np.concatenate([self.normals, self.normals[:1]])
        else:
            normals = self.normals
        if len(base) < 2:
            return np.zeros((0, 3)), np.zeros((0, 3))
        steps = np.maximum(np.ceil(np.linalg.norm(np.diff(base, axis=0), axis=1) / spacing).astype(np.int64), 1)
        segment, rank = segment_steps(steps)
        t = ((rank + 0.5) / steps[segment])[:, None]
        points = (1 - t) * base[segment] + t * base[segment + 1]
        blended = (1 - t) * normals[segment] + t * normals[segment + 1]
        length = np.linalg.norm(blended, axis=1, keepdims=True)
        return points, blended / np.where(length > 0, length, 1.0)

    def rings(self) -> np.ndarray:
        """``(k, p, 3)`` the sections placed in their frames."""
        u, v = self.sections[..., :1], self.sections[..., 1:]
        return self.points[:, None, :] + u * self.binormals[:, None, :] - v * self.normals[:, None, :]


def releveled(chain: Chain, levels: np.ndarray) -> Chain:
    """The chain with the object's surface found at ``levels`` ``(k,)`` (``v``) instead of its
    own: the part of each section below the surface moves with it, so that depths stay measured
    from the object's surface (paper, Section 3.5), and the lid's top stays where it was.

    Between the lid's top and the surface ``v`` is stretched linearly, so each section's points
    keep their order in ``v`` (a section stays a simple polygon)."""
    levels = np.asarray(levels, dtype=np.float64)
    old = chain.levels
    top = chain.sections[..., 1].min(axis=1)
    span = old - top
    # The surface cannot rise to the lid's top (that would bury the lid); a carrier's gap is >= 0.
    levels = np.maximum(levels, np.maximum(0.0, top + 0.05 * span))
    shift = np.where(span > 0, levels - old, 0.0)
    v = chain.sections[..., 1]
    weight = np.where(span[:, None] > 0, np.clip((v - top[:, None]) / np.where(span > 0, span, 1.0)[:, None], 0.0, 1.0), 1.0)
    sections = chain.sections.copy()
    sections[..., 1] = v + weight * shift[:, None]
    return replace(chain, sections=sections, levels=np.where(span > 0, levels, old))


def interpolated(chain: Chain, a: np.ndarray, b: np.ndarray, lam: np.ndarray) -> Chain:
    """Vertices ``(1 - λ) V_a + λ V_b`` between vertices ``a`` and ``b`` (``(m,)`` each) of a chain:
    points, sections, coordinates and levels blended, frames blended and re-orthonormalized; where
    ``λ = 0`` the vertex ``a`` itself, exactly. A chain with the same ends and kind."""
    w0, w1 = (1 - lam)[:, None], lam[:, None]
    points = w0 * chain.points[a] + w1 * chain.points[b]
    sections = w0[:, :, None] * chain.sections[a] + w1[:, :, None] * chain.sections[b]
    normals = w0 * chain.normals[a] + w1 * chain.normals[b]
    size = np.linalg.norm(normals, axis=1, keepdims=True)
    normals = np.where(size > 1e-12, normals / np.where(size > 1e-12, size, 1.0), chain.normals[a])
    directions = w0 * chain.directions[a] + w1 * chain.directions[b]
    directions -= np.einsum("ij,ij->i", directions, normals)[:, None] * normals
    size = np.linalg.norm(directions, axis=1, keepdims=True)
    directions = np.where(size > 1e-12, directions / np.where(size > 1e-12, size, 1.0), chain.directions[a])
    along = (1 - lam) * chain.along[a] + lam * chain.along[b]
    levels = (1 - lam) * chain.levels[a] + lam * chain.levels[b]
    exact = lam == 0
    points[exact], normals[exact], directions[exact], sections[exact] = (
        chain.points[a[exact]],
        chain.normals[a[exact]],
        chain.directions[a[exact]],
        chain.sections[a[exact]],
    )
    along[exact], levels[exact] = chain.along[a[exact]], chain.levels[a[exact]]
    return replace(chain, points=points, normals=normals, directions=directions, sections=sections, along=along, levels=levels)


def joined(parts: list[Chain]) -> Chain:
    """Chains concatenated vertex by vertex: a chain with the ends and kind of the first."""
    return replace(
        parts[0],
        points=np.vstack([c.points for c in parts]),
        normals=np.vstack([c.normals for c in parts]),
        directions=np.vstack([c.directions for c in parts]),
        sections=np.concatenate([c.sections for c in parts]),
        along=np.concatenate([c.along for c in parts]),
        levels=np.concatenate([c.levels for c in parts]),
    )


def segment_steps(counts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """For ``counts`` ``(s,)`` steps in each segment: the segment of every step and its rank in
    it (0, 1, ...), ``(sum(counts),)`` int64 each."""
    segment = np.repeat(np.arange(len(counts)), counts)
    return segment, np.arange(len(segment)) - np.repeat(np.cumsum(counts) - counts, counts)


def _subdivided(chain: Chain, pieces: np.ndarray) -> Chain:
    """Each segment ``i`` of an open chain cut into ``pieces[i]`` equal steps (new vertices are
    plain interpolations; the chain's own vertices are kept exactly)."""
    segment, rank = segment_steps(pieces)  # the segment each output vertex starts in
    lam = rank / pieces[segment]
    return joined([interpolated(chain, segment, segment + 1, lam), chain.taken(slice(-1, None))])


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


def _with_lid(sections: np.ndarray, clearance: np.ndarray | None = None) -> np.ndarray:
    """Close the open sections ``(k, p, 2)`` of a chain with two points above the surface,
    counter-clockwise in ``(u, v)``: :data:`LID_HEIGHT` of the radius high, or ``clearance``
    ``(k,)`` where that is more. The sections are blends of matched samplings, so they all run the
    same way round: one orientation test serves them all."""
    k, p = sections.shape[:2]
    ring = np.empty((k, p + 2, 2))
    ring[:, :p] = sections
    height = -LID_HEIGHT * np.sqrt((sections**2).sum(axis=2).max(axis=1))
    if clearance is not None:
        height = np.minimum(height, -clearance)
    ring[:, p, 0], ring[:, p + 1, 0] = sections[:, -1, 0], sections[:, 0, 0]
    ring[:, p, 1] = ring[:, p + 1, 1] = height
    largest = int(np.argmax(height * -1.0))
    if polygon_area(ring[largest]) < 0:
        ring = ring[:, ::-1]
    return ring


def _raised(sections: np.ndarray, clearance: np.ndarray, level: np.ndarray | None = None) -> np.ndarray:
    """Closed sections ``(k, p, 2)`` whose part above the object's surface (``v < level``; the
    surface is at ``v = 0``, or ``level`` ``(k,)`` below a carrier) is stretched up so that their
    top reaches ``clearance`` ``(k,)`` above ``v = 0``; the part below is unchanged. On a carrier
    the object may rise up to the carrier anywhere between skeleton vertices, so the top clears the
    carrier, not only the object's surface at the vertex."""
    level = np.zeros(len(sections)) if level is None else level
    height = level - sections[..., 1].min(axis=1)  # how far above the surface line the top is
    wanted = level + clearance
    need = wanted > height
    if not need.any():
        return sections
    stretch = np.where(need & (height > 0), wanted / np.where(height > 0, height, 1.0), 1.0)
    raised = sections.copy()
    above = raised[..., 1] < level[:, None]
    raised[..., 1] = np.where(above, level[:, None] + (raised[..., 1] - level[:, None]) * stretch[:, None], raised[..., 1])
    return raised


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


@dataclass(frozen=True)
class Run:
    """A chain as a run of skeleton arcs.

    Attributes:
        steps: ``(skeleton arc index, walked forward)`` in order.
        loop: the run closes on itself.
        start, end: the node keys it starts and ends at (pattern nodes; negative for boundary stops).
    """

    steps: tuple[tuple[int, bool], ...]
    loop: bool
    start: int
    end: int


def build_chains(
    skeleton: Skeleton,
    template: CrackTemplate,
    scale: float,
    count: int = SECTION_POINTS,
    gaps: dict[int, np.ndarray] | None = None,
) -> list[Chain]:
    """Join the skeleton's arcs into chains through binary nodes and compute their sections.

    Args:
        skeleton: the pattern on the surface.
        template: the template that was mapped (profiles).
        scale: object units per pattern unit.
        count: points per profile sample.
        gaps: per skeleton arc, ``(k,)`` distance from each point down to the object's surface
            (a skeleton mapped on a carrier); None on the object itself.
    """
    return [_chain_of(run, skeleton, template, scale, count, gaps) for run in chain_runs(skeleton, template)]


def chain_runs(skeleton: Skeleton, template: CrackTemplate) -> list[Run]:
    """The chains as runs of arcs: maximal through binary nodes, broken at every other node, and
    at binary nodes where the crack turns more than :data:`SHARP_TURN` degrees (those ends get keys
    from :data:`VIRTUAL_NODES` on, and are joined like the ends at an n-ary node)."""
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

    def follow(start_key: int, first: tuple[int, bool]) -> Run:
        run = [first]
        used[first[0]] = True
        key = ends[first[0]][1] if first[1] else ends[first[0]][0]
        while key != start_key and len(incident.get(key, ())) == 2:
            following = next(((i, f) for i, f in incident[key] if not used[i]), None)
            if following is None:
                break
            run.append(following)
            used[following[0]] = True
            key = ends[following[0]][1] if following[1] else ends[following[0]][0]
        loop = key == start_key and len(incident.get(key, ())) == 2
        return Run(tuple(run), loop, start_key, key)

    breaks = [key for key, around in incident.items() if len(around) != 2]
    runs: list[Run] = []
    for key in breaks:
        for index, leaves_here in incident[key]:
            if not used[index]:
                # Leave ``key`` along the arc: forward if the arc's tail is here.
                runs.append(follow(key, (index, ends[index][0] == key and leaves_here)))
    for index in range(len(skeleton.arcs)):
        if not used[index]:
            runs.append(follow(ends[index][0], (index, True)))
    return _split_sharp_runs(runs, skeleton)


def _split_sharp_runs(runs: list[Run], skeleton: Skeleton) -> list[Run]:
    """Runs cut at the binary nodes where they turn more than :data:`SHARP_TURN` degrees."""
    limit = math.cos(math.radians(SHARP_TURN))

    def heading(points: np.ndarray) -> np.ndarray:
        """The direction from the first point to the one a quarter of the way along (the walk's
        own directions at a node can be off: a closing arc's last join, a nudge past a vertex)."""
        along = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(points, axis=0), axis=1))])
        k = min(int(np.searchsorted(along, 0.25 * along[-1])), len(points) - 1)
        k = max(k, 1)
        chord = points[k] - points[0]
        size = np.linalg.norm(chord)
        return chord / size if size > 0 else chord

    def arriving(step: tuple[int, bool]) -> np.ndarray:
        points = skeleton.arcs[step[0]].points
        return -heading(points[::-1] if step[1] else points)

    def leaving(step: tuple[int, bool]) -> np.ndarray:
        points = skeleton.arcs[step[0]].points
        return heading(points if step[1] else points[::-1])

    result: list[Run] = []
    key = VIRTUAL_NODES
    for run in runs:
        steps = list(run.steps)
        joints = range(len(steps)) if run.loop else range(1, len(steps))
        sharp = [k for k in joints if float(arriving(steps[k - 1]) @ leaving(steps[k])) < limit]
        if not sharp:
            result.append(run)
            continue
        if run.loop:
            # Open the loop at its first sharp node.
            steps = steps[sharp[0] :] + steps[: sharp[0]]
            sharp = [k - sharp[0] for k in sharp[1:]] + [0]
            start = end = key
            key += 1
        else:
            start, end = run.start, run.end
        cuts = sorted(k for k in sharp if 0 < k < len(steps))
        previous, current = 0, start
        for cut in cuts:
            result.append(Run(tuple(steps[previous:cut]), False, current, key))
            current, previous = key, cut
            key += 1
        result.append(Run(tuple(steps[previous:]), False, current, end))
    return result


def _chain_of(
    run: Run, skeleton: Skeleton, template: CrackTemplate, scale: float, count: int, gaps: dict[int, np.ndarray] | None = None
) -> Chain:
    """Concatenate a run's arcs into a chain and compute every vertex's section at once.

    Each arc gives its end profiles' matched samples (scaled to object units) and the arc-length
    fraction λ of each of its vertices; the node shared by two arcs is one vertex, with the next
    arc's section (the same way through the node) and the bisector of the two arcs' frames.
    """
    oriented = [_orient(skeleton.arcs[index], template, scale, forward) for index, forward in run.steps]
    # Where each vertex lies in the pattern (for growth): its arc and the fraction from the tail.
    tail_fractions = []
    for index, forward in run.steps:
        arc = skeleton.arcs[index]
        from_tail = arc.arc_lengths if forward else arc.arc_lengths[-1] - arc.arc_lengths[::-1]
        full = template.pattern.arcs[arc.arc].length * scale if arc.truncated else float(arc.arc_lengths[-1])
        tail_fractions.append(np.clip(from_tail / full, 0.0, 1.0) if full > 0 else np.zeros(len(from_tail)))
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
    lam = np.concatenate([fraction[t] for fraction, t in zip(lams, take)])
    fractions = np.concatenate([fraction[t] for fraction, t in zip(tail_fractions, take)])
    pattern_arcs = np.concatenate(
        [np.full(len(f[t]), skeleton.arcs[index].arc) for f, t, (index, _) in zip(tail_fractions, take, run.steps)]
    )
    which = np.concatenate([np.full(len(fraction[t]), k) for k, (fraction, t) in enumerate(zip(lams, take))])
    offsets = np.concatenate([[0], np.cumsum([len(fraction[t]) for fraction, t in zip(lams, take)])[:-1]])
    for k in range(1, len(oriented)):
        normals[offsets[k]], directions[offsets[k]] = _frame_blend(
            oriented[k - 1].normals[-1],
            oriented[k].normals[0],
            oriented[k - 1].directions[-1],
            oriented[k].directions[0],
            0.5,
            0.5,
        )
    a_all, b_all = np.stack(starts)[which], np.stack(ends)[which]
    sections = (1.0 - lam)[:, None, None] * a_all + lam[:, None, None] * b_all
    gap = None
    if gaps is not None:
        per_arc = [gaps[index] if forward else gaps[index][::-1] for index, forward in run.steps]
        gap = np.concatenate([g[t] for g, t in zip(per_arc, take)])
        # Depths are measured from the object's surface, which lies ``gap`` below the carrier.
        sections = sections + np.stack([np.zeros_like(gap), gap], axis=1)[:, None, :]
    # Points repeated by the walk (a node reached exactly, a vertex passed) make zero-length
    # segments: drop the repeats, keeping the chain's ends.
    if len(points) > 2:
        step = np.linalg.norm(np.diff(points, axis=0), axis=1)
        tiny = 1e-12 * max(1.0, float(np.abs(points).max()))
        keep = np.concatenate([[True], step > tiny])
        keep[-1] = True
        if not keep.all():
            if step[-1] <= tiny:
                keep[-2] = False
            points, normals, directions, sections = points[keep], normals[keep], directions[keep], sections[keep]
            fractions, pattern_arcs = fractions[keep], pattern_arcs[keep]
            gap = gap[keep] if gap is not None else None
    clearance = surface_clearance(points, normals, sections)
    sections = _with_lid(sections, clearance) if not closed else _raised(sections, clearance, gap)
    along = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(points, axis=0), axis=1))])
    levels = gap if gap is not None else np.zeros(len(points))
    schedule = ChainSchedule(along, pattern_arcs, fractions)
    if run.loop and len(points) > 2:
        # The loop's last vertex is its first again: the schedule keeps it (at the full length).
        return Chain(
            points[:-1], normals[:-1], directions[:-1], sections[:-1], True, run.start, run.end, along[:-1], levels[:-1], schedule
        )
    return Chain(points, normals, directions, sections, False, run.start, run.end, along, levels, schedule)


def surface_clearance(points: np.ndarray, normals: np.ndarray, sections: np.ndarray) -> np.ndarray:
    """How far ``(k,)`` the surface may rise above each vertex's tangent plane within its section
    and the segments next to it: the curvature seen along the skeleton (the turn of the normal per
    unit length, ``κ``, measured over at least the section's width so that a nudge past a mesh
    vertex does not look like a crease), applied across the section's half width ``w`` and along
    half the segment ``δ``: ``κ (w² / 2 + δ² / 8)``, times :data:`CLEARANCE_FACTOR` (the curvature
    across the crack is not measured, so it is taken to be as large), and at most that factor
    times ``w`` plus half the segment (no surface rises faster than it runs), and at most the
    section's radius."""
    k = len(points)
    if k < 2:
        return np.zeros(k)
    step = np.linalg.norm(np.diff(points, axis=0), axis=1)
    along = np.concatenate([[0.0], np.cumsum(step)])
    half_width = 0.5 * np.ptp(sections[..., 0], axis=1)
    window = np.maximum(half_width, 1e-300)
    lo = np.searchsorted(along, along - window, side="right") - 1
    hi = np.searchsorted(along, along + window, side="left")
    lo, hi = np.clip(lo, 0, k - 1), np.clip(hi, 0, k - 1)
    span = along[hi] - along[lo]
    turn = np.arccos(np.clip(np.einsum("ij,ij->i", normals[lo], normals[hi]), -1.0, 1.0))
    kappa = np.where(span > 0, turn / np.where(span > 0, span, 1.0), 0.0)
    length = np.maximum(np.concatenate([step[:1], step]), np.concatenate([step, step[-1:]]))
    rise = kappa * (0.5 * half_width**2 + 0.125 * length**2)
    # Never more than the section's own size: a surface that strays further within one section
    # is not resolved by the skeleton, and a taller lid would reach other parts of the object.
    radius = np.sqrt((sections**2).sum(axis=2).max(axis=1))
    return np.minimum(CLEARANCE_FACTOR * np.minimum(rise, half_width + 0.5 * length), radius)


# --- adaptive resampling (Section 3.4) ------------------------------------------------------------


def _frame_blend(
    normal_a: np.ndarray, normal_b: np.ndarray, direction_a: np.ndarray, direction_b: np.ndarray, weight_a: float, weight_b: float
) -> tuple[np.ndarray, np.ndarray]:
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


def _merge_pass(
    p: np.ndarray, n: np.ndarray, d: np.ndarray, x: np.ndarray, r: np.ndarray, c: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, bool]:
    """One pass of pairwise merging: every pair of neighbours closer than ``r_i + r_j`` that
    shares no vertex with a pair merged before it (from the start) becomes one vertex. The end
    vertices stay where they are: an end absorbs its neighbour. ``c`` ``(k, m)`` are values carried
    along (coordinates, levels), blended with the same weights."""
    count = len(p)
    gaps = np.linalg.norm(np.diff(p, axis=0), axis=1)
    close = gaps < r[:-1] + r[1:]
    if not close.any():
        return p, n, d, x, r, c, False
    # Within each run of close pairs take every other one, so that no vertex is merged twice.
    run_start = np.flatnonzero(close & ~np.concatenate([[False], close[:-1]]))
    run_id = np.cumsum(close & ~np.concatenate([[False], close[:-1]])) - 1
    position = np.arange(len(close)) - run_start[np.maximum(run_id, 0)]
    pair = np.flatnonzero(close & (position % 2 == 0))
    if count == 2:
        return p, n, d, x, r, c, False
    keep = np.ones(count, dtype=bool)
    i, j = pair, pair + 1
    at_start = i == 0
    at_end = j == count - 1
    keep[j[at_start]] = False  # the start absorbs its neighbour
    keep[i[at_end & ~at_start]] = False  # so does the end
    middle = ~at_start & ~at_end
    a, b = i[middle], j[middle]
    total = r[a] + r[b]
    wa = np.where(total > 0, r[a] / np.where(total > 0, total, 1.0), 0.5)
    wb = 1.0 - wa
    p, n, d, x, c = p.copy(), n.copy(), d.copy(), x.copy(), c.copy()
    p[a] = wa[:, None] * p[a] + wb[:, None] * p[b]
    c[a] = wa[:, None] * c[a] + wb[:, None] * c[b]
    x[a] = wa[:, None, None] * x[a] + wb[:, None, None] * x[b]
    blend_n = wa[:, None] * n[a] + wb[:, None] * n[b]
    blend_n /= np.linalg.norm(blend_n, axis=1, keepdims=True)
    blend_d = wa[:, None] * d[a] + wb[:, None] * d[b]
    blend_d -= np.einsum("ij,ij->i", blend_d, blend_n)[:, None] * blend_n
    length = np.linalg.norm(blend_d, axis=1, keepdims=True)
    d[a] = np.where(length > 1e-12, blend_d / np.where(length > 1e-12, length, 1.0), d[a])
    n[a] = blend_n
    keep[b] = False
    r = r.copy()
    r[a] = np.sqrt((x[a] ** 2).sum(axis=2).max(axis=1))
    return p[keep], n[keep], d[keep], x[keep], r[keep], c[keep], True


def resample_chain(chain: Chain) -> Chain:
    """Merge vertices whose sections may intersect, then split segments too long for their
    sections (see the module docstring). The chain's end vertices stay where they are.

    Merging is pairwise, in passes: each pass merges disjoint pairs of close neighbours into their
    weighted mean, until no neighbours are closer than ``r_i + r_j``. (Merging greedily into one
    running vertex lets it crawl along a densely sampled chain and swallow it: its mean then lies
    on a long chord, buried under a curved surface.)
    """
    p, n, d, x, r = chain.points, chain.normals, chain.directions, chain.sections, chain.radii
    c = np.column_stack([chain.along, chain.levels])
    for _ in range(64):  # each pass halves the runs of close pairs: a handful of passes suffice
        p, n, d, x, r, c, merged = _merge_pass(p, n, d, x, r, c)
        if not merged:
            break
    # The lids were raised for the segments as mapped: merged vertices are farther apart, and a
    # longer chord lies deeper under a curved surface, so they are raised again for these (never
    # lowered). Measured on the bunny: ice/shatter's merged segments, 0.039 long, left most of
    # their chains unopened under lids sized for 0.005.
    x = _raised(x, surface_clearance(p, n, x), c[:, 1])
    merged_chain = replace(chain, points=p, normals=n, directions=d, sections=x, along=c[:, 0], levels=c[:, 1])
    # Splitting, all segments at once: the fewest equal pieces no longer than 2 (r_i + r_j).
    gaps = np.linalg.norm(np.diff(p, axis=0), axis=1)
    reach = r[:-1] + r[1:]
    pieces = np.where((reach > 0) & (gaps > 2 * reach), np.ceil(gaps / np.where(reach > 0, 2 * reach, 1.0)), 1).astype(np.int64)
    if len(pieces) == 0 or pieces.max() == 1:
        return merged_chain
    return _subdivided(merged_chain, pieces)


def steady_frames(chain: Chain) -> Chain:
    """The chain's frames with their roll (rotation about the direction of travel) limited.

    Frames are carried from vertex to vertex by the smallest rotation that turns one direction of
    travel into the next (they do not twist on their own), then rolled towards the surface normal
    there, by at most a quarter of the section's width over its depth (the glass templates' blades
    are a thousand times deeper than wide). The limit was set when :func:`tube_mesh` split the
    walls by outline order and a roll bent them into each other; split by depth they bow together,
    but off the blend of the two rings by about the roll times the depth between outline points,
    so a frame free to roll needs rings no more than about ``2 w / dv`` apart in roll to keep its
    slot where its rings put it (1.6 degrees for the 1:500 blades). On a thin blade the limit lets
    the frame drift off the surface normal where the surface banks under the chain (measured on the
    bunny's tail, glass/star: up to 104 degrees); past a right angle it is set back in one step
    (below). A surface normal that jitters from face to face is thereby smoothed; a surface that
    really twists the crack is followed a little later.
    The directions of travel are taken from the polyline (central differences), so that the
    frames, the end volumes and the rings agree with where the chain really goes.
    """
    count = len(chain.points)
    if count < 2:
        return chain
    # Directions of travel from the polyline itself (central differences), in each tangent plane.
    points = chain.points
    if chain.loop:
        tangent = np.roll(points, -1, axis=0) - np.roll(points, 1, axis=0)
    else:
        tangent = (
            np.vstack([points[1] - points[0], points[2:] - points[:-2], points[-1] - points[-2]])
            if count > 2
            else np.vstack([points[1] - points[0]] * 2)
        )
    normals = chain.normals.copy()
    tangent = tangent - np.einsum("ij,ij->i", tangent, normals)[:, None] * normals
    size = np.linalg.norm(tangent, axis=1, keepdims=True)
    directions = np.where(size > 1e-300, tangent / np.where(size > 1e-300, size, 1.0), chain.directions)
    width = np.ptp(chain.sections[..., 0], axis=1)
    reach = np.maximum(np.abs(chain.sections[..., 1]).max(axis=1), 1e-300)
    limit = 0.25 * width / reach
    frame_n = normals[0] - (normals[0] @ directions[0]) * directions[0]
    frame_n /= np.linalg.norm(frame_n)
    # Plain floats in the loop: it runs once per vertex, and numpy's per-call cost on 3-vectors
    # was a quarter of the whole sweep.
    dirs, norms, limits = directions.tolist(), normals.tolist(), limit.tolist()
    n = frame_n.tolist()
    out = [n]
    for k in range(1, count):
        a, b = dirs[k - 1], dirs[k]
        cosine = dot3(a, b)
        if cosine > -0.999999:
            s = [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
            f, g = dot3(s, n) / (1.0 + cosine), 2.0 * dot3(a, n)
            n = [n[i] - f * s[i] + g * b[i] for i in range(3)]  # rotation taking a to b
        along = dot3(n, b)
        n = unit3([n[i] - along * b[i] for i in range(3)])
        target_along = dot3(norms[k], b)
        target = [norms[k][i] - target_along * b[i] for i in range(3)]
        size = math.sqrt(dot3(target, target))
        if size > 0:
            target = [x / size for x in target]
            angle = math.atan2(dot3(b, cross3(n, target)), dot3(n, target))
            # A frame carried more than a right angle off the surface normal has been turned over
            # by the transport (a sharp turn that also pitches): it is set back onto the normal,
            # since a section upside down folds whatever the roll limit (seen on the bunny).
            if abs(angle) <= math.pi / 2:
                angle = max(-limits[k], min(limits[k], angle))
            side = cross3(b, n)
            c, si = math.cos(angle), math.sin(angle)
            n = [c * n[i] + si * side[i] for i in range(3)]
        out.append(n)
    new_normals = np.array(out)
    new_directions = directions - np.einsum("ij,ij->i", directions, new_normals)[:, None] * new_normals
    new_directions /= np.linalg.norm(new_directions, axis=1, keepdims=True)
    return replace(chain, normals=new_normals, directions=new_directions)


#: Most rings inserted into one segment by :func:`refine_tilts`.
MAX_TILT_STEPS = 32


def _tilt_excess(chain: Chain) -> np.ndarray:
    """``(k - 1,)`` per segment, how far its rings lean against each other across the section
    (see :func:`refine_tilts`) as a multiple of half the section's width: above 1 the walls of a
    thin section may cross between the rings."""
    across = np.cross(chain.normals, chain.directions)
    width = np.ptp(chain.sections[..., 0], axis=1)
    reach = np.abs(chain.sections[..., 1]).max(axis=1)
    lean = np.maximum(
        np.abs(np.einsum("ij,ij->i", chain.normals[1:], across[:-1])),
        np.abs(np.einsum("ij,ij->i", chain.normals[:-1], across[1:])),
    )
    return lean * np.maximum(reach[:-1], reach[1:]) / np.maximum(0.5 * np.minimum(width[:-1], width[1:]), 1e-300)


def refine_tilts(chain: Chain) -> Chain:
    """Insert rings into segments where consecutive rings tilt against each other by more than
    half the section's width at its depth.

    Where a chain turns across the surface and over it at once, the depth direction of one ring
    leans towards the across direction of the next (by about the product of the two turns): a
    section a thousand times deeper than wide then crosses itself between the rings. The lean
    falls with the square of the turn, so ``m`` rings per segment cut it by ``m²`` once the frames
    are carried over the shorter steps again (:func:`steady_frames`); the new rings here are plain
    interpolations, for that.

    Since :func:`tube_mesh` splits both walls' quads the same way in depth, a lean no longer bends
    the two walls into each other between rings; the rings added here still keep thin blades open
    and whole on curved meshes (measured without them, bunny, glass/star at three anchors: opened
    0.987, 0.908, 0.984 of the length instead of 0.999, 0.978, 1.000).
    """
    count = len(chain.points)
    if count < 2:
        return chain
    excess = _tilt_excess(chain)
    pieces = np.clip(np.ceil(np.sqrt(np.maximum(excess, 1.0))), 1, MAX_TILT_STEPS).astype(np.int64)
    if pieces.max() == 1:
        return chain
    return _subdivided(chain, pieces)


#: Most rounds of :func:`settle_tilts`.
TILT_ROUNDS = 2


def settle_tilts(chain: Chain) -> Chain:
    """:func:`refine_tilts` and :func:`steady_frames` in turn until no segment needs more rings
    (or :data:`TILT_ROUNDS` rounds): carrying the frames again over the shorter steps changes
    their roll, which can leave a segment that tilts too much once more."""
    for _ in range(TILT_ROUNDS):
        refined = refine_tilts(chain)
        if len(refined.points) == len(chain.points):
            break
        chain = steady_frames(refined)  # frames carried again over the new, shorter steps
    return chain


def split_at_creases(chain: Chain, first_key: int) -> list[Chain]:
    """The chain cut where the surface folds under it by more than :data:`SHARP_TURN` degrees
    between a vertex's two neighbours (a crease of a CAD part): each side is swept on its own and
    the two are joined like the tubes of an n-ary node, instead of one tube bent over the edge."""
    count = len(chain.points)
    if count < 3:
        return [chain]
    normals = chain.normals
    if chain.loop:
        cosine = np.einsum("ij,ij->i", np.roll(normals, 1, axis=0), np.roll(normals, -1, axis=0))
        creases = np.flatnonzero(cosine < math.cos(math.radians(SHARP_TURN)))
    else:
        cosine = np.einsum("ij,ij->i", normals[:-2], normals[2:])
        creases = np.flatnonzero(cosine < math.cos(math.radians(SHARP_TURN))) + 1
    # Of a run of neighbouring vertices over one crease, cut at the middle one.
    if len(creases) == 0:
        return [chain]
    runs = np.split(creases, np.flatnonzero(np.diff(creases) > 1) + 1)
    cuts = [int(run[len(run) // 2]) for run in runs]
    if chain.loop:
        start = cuts[0]
        opened = chain.opened_at(start, first_key)
        rest = _opened_positions(cuts[1:], start, count)
        pieces = _cut_chain(opened, sorted(rest), {position: first_key + 1 + k for k, position in enumerate(sorted(rest))})
        keys = {first_key} | {first_key + 1 + k for k in range(len(rest))}
    else:
        pieces = _cut_chain(chain, cuts, {c: first_key + k for k, c in enumerate(cuts)})
        keys = {first_key + k for k in range(len(cuts))}
    return [_facing_own_side(piece, piece.start in keys, piece.end in keys) for piece in pieces]


def ends_on_own_side(chain: Chain) -> Chain:
    """The chain with an end's normal taken from its neighbour where the two are more than
    :data:`SHARP_TURN` degrees apart: a node on a tip or a crease (all its chains share one vertex
    normal), or merged vertices whose mean normal has turned away from the end's (measured on the
    bunny's lowest vertex with wood/cap: 111 degrees over a chain's first segment after resampling,
    a 5:1 blade twisted into itself, 177 crossing triangle pairs)."""
    if chain.loop or len(chain.points) < 2:
        return chain
    cosines = np.einsum("ij,ij->i", chain.normals[[0, -1]], chain.normals[[1, -2]])
    at_start, at_end = (cosines < math.cos(math.radians(SHARP_TURN))).tolist()
    return _facing_own_side(chain, at_start, at_end)


def _facing_own_side(chain: Chain, at_start: bool, at_end: bool) -> Chain:
    """The chain with the normal at a crease end taken from its neighbour on its own side: the
    vertex normal on the crease is an average of both sides' (45 degrees off each on a cube), and a
    deep thin section rolled from it to its side's normal over one short segment twists into
    itself (seen on the cube: a 9:1 blade rolled 44 degrees over 0.7 of its depth)."""
    if len(chain.points) < 2 or not (at_start or at_end):
        return chain
    normals, directions = chain.normals.copy(), chain.directions.copy()
    for end, neighbour, flag in ((0, 1, at_start), (-1, -2, at_end)):
        if flag:
            normals[end] = normals[neighbour]
            d = directions[end] - (directions[end] @ normals[end]) * normals[end]
            size = np.linalg.norm(d)
            # A direction pitched past the new normal projects backwards: that would mirror the ring.
            directions[end] = d / size if size > 0 and d @ directions[neighbour] > 0 else directions[neighbour]
    return replace(chain, normals=normals, directions=directions)


def split_at_sharp_turns(chain: Chain, first_key: int) -> list[Chain]:
    """The chain cut at every vertex where it turns more than :data:`SHARP_TURN` degrees.

    Args:
        chain: a chain.
        first_key: node key for the first cut (the next cuts take the following integers); the
            pieces meet at these keys like chains at an n-ary node.
    """
    count = len(chain.points)
    if count < 3:
        return [chain]
    points = chain.points
    if chain.loop:
        before, after = points - np.roll(points, 1, axis=0), np.roll(points, -1, axis=0) - points
    else:
        before, after = points[1:-1] - points[:-2], points[2:] - points[1:-1]
    lengths = np.linalg.norm(before, axis=1) * np.linalg.norm(after, axis=1)
    cosine = np.einsum("ij,ij->i", before, after) / np.where(lengths > 0, lengths, 1.0)
    sharp = np.flatnonzero(cosine < np.cos(np.radians(SHARP_TURN)))
    if not chain.loop:
        sharp = sharp + 1  # interior vertices only
    if len(sharp) == 0:
        return [chain]
    keys = {int(v): first_key + k for k, v in enumerate(sharp)}
    if chain.loop:
        # Open the loop at its first sharp vertex, then cut at the others.
        start = int(sharp[0])
        opened = chain.opened_at(start, keys[start])
        cuts = _opened_positions(sharp[1:], start, count)
        keys = {position: keys[int(v)] for position, v in zip(cuts, sharp[1:])}
        return _cut_chain(opened, sorted(cuts), keys)
    return _cut_chain(chain, sorted(int(v) for v in sharp), keys)


#: Degrees a frame may roll about the direction of travel over one segment before the chain is
#: cut there (:func:`split_at_rolls`). :func:`steady_frames` rolls a frame by at most a quarter of
#: its section's width over its depth a vertex (14 degrees for a square section, hundredths of a
#: degree for a glass blade) except where it sets it back onto the normal (90 degrees and more).
ROLL_CUT = 60.0


def _carried(normals: np.ndarray, before: np.ndarray, after: np.ndarray) -> np.ndarray:
    """``(k, 3)`` unit normals turned by the smallest rotation taking each direction of travel
    ``before`` to ``after`` (unit, ``(k, 3)`` each), then made orthogonal to ``after``: the frame
    carried over a segment without rolling, as :func:`steady_frames` carries it."""
    cosine = np.einsum("ij,ij->i", before, after)
    both = before + after
    turned = (
        normals
        - (np.einsum("ij,ij->i", both, normals) / np.maximum(1.0 + cosine, 1e-12))[:, None] * both
        + 2.0 * np.einsum("ij,ij->i", before, normals)[:, None] * after
    )
    turned = np.where((cosine > -0.999999)[:, None], turned, normals)
    turned -= np.einsum("ij,ij->i", turned, after)[:, None] * after
    return turned / np.maximum(np.linalg.norm(turned, axis=1, keepdims=True), 1e-300)


def segment_rolls(chain: Chain) -> np.ndarray:
    """``(k - 1,)`` degrees each segment's end frame is rolled, about its direction of travel,
    against the start frame carried over the segment (a loop's closing segment is not included)."""
    if len(chain.points) < 2:
        return np.zeros(0)
    carried = _carried(chain.normals[:-1], chain.directions[:-1], chain.directions[1:])
    side = np.cross(chain.directions[1:], chain.normals[1:])
    return np.degrees(np.arctan2(np.einsum("ij,ij->i", carried, side), np.einsum("ij,ij->i", carried, chain.normals[1:])))


def split_at_rolls(chain: Chain, first_key: int) -> list[Chain]:
    """The chain cut where its frame rolls more than :data:`ROLL_CUT` degrees over one segment.

    :func:`steady_frames` lets a thin section's frame drift off the surface normal, and once it is
    more than a right angle off sets it back in one step. The strip over that step joins two rings
    rolled about 90 degrees against each other: on a blade 370 times deeper than wide its two
    walls cross (camel, glass/star at the hoof: 177 of its 178 crossing triangle pairs lay in 8
    such strips). Cut there, the piece before ends in the frame it arrived with, the piece after starts
    in the frame set back, and the two meet at the cut vertex like the tubes of an n-ary node
    (:func:`pipeline.geometry.carving_volume.joined_volume` unites them): the section turns in
    place instead of through a twisted strip.

    Args:
        chain: a chain with its frames final.
        first_key: node key for the first cut (the next cuts take the following integers).
    """
    count = len(chain.points)
    if count < 2:
        return [chain]
    if chain.loop:
        closing = replace(chain.taken(np.array([count - 1, 0])), loop=False)
        rolls = np.concatenate([segment_rolls(chain), segment_rolls(closing)])
    else:
        rolls = segment_rolls(chain)
    rolled = np.flatnonzero(np.abs(rolls) > ROLL_CUT)
    if len(rolled) == 0:
        return [chain]
    if chain.loop:
        # Opened at the end of its first rolled segment: that segment becomes the last one.
        start = int((rolled[0] + 1) % count)
        opened = chain.opened_at(start, first_key)
        ends = _opened_positions((rolled[1:] + 1) % count, start, count)
        return _cut_at_rolls(opened, [len(opened.points) - 1] + ends, first_key + 1)
    return _cut_at_rolls(chain, [int(v) + 1 for v in rolled], first_key)


def _cut_at_rolls(chain: Chain, ends: list[int], first_key: int) -> list[Chain]:
    """``chain`` cut at vertices ``ends`` (each the far vertex of a rolled segment): the piece
    before a cut takes, at the cut, its previous vertex's frame carried over the segment; the piece
    after keeps the cut vertex's own frame."""
    normals = chain.normals.copy()
    directions = chain.directions
    last = len(chain.points) - 1
    ends_at = np.array(ends)
    normals[ends_at] = _carried(normals[ends_at - 1], directions[ends_at - 1], directions[ends_at])
    cuts = sorted(v for v in set(ends) if 0 < v < last)
    keys = {v: first_key + k for k, v in enumerate(cuts)}
    pieces = []
    for piece, first, _ in _pieces_between(replace(chain, normals=normals), cuts, keys):
        if first in keys:  # from a cut on, the chain's own frame
            piece = replace(piece, normals=np.vstack([chain.normals[first : first + 1], piece.normals[1:]]))
        pieces.append(piece)
    return pieces


def _opened_positions(vertices: np.ndarray | list[int], start: int, count: int) -> list[int]:
    """Where vertices of a loop of ``count`` vertices lie in it opened at vertex ``start``
    (:meth:`Chain.opened_at`), for vertices other than ``start``."""
    return [int((v - start) % count) for v in vertices]


def _pieces_between(chain: Chain, cuts: list[int], keys: dict[int, int]) -> list[tuple[Chain, int, int]]:
    """``chain`` cut at vertex indices ``cuts`` (sorted; each cut vertex ends one piece and starts
    the next), each piece with its first and last vertex index in ``chain``. A piece starts at the
    key of the cut before it (the chain's start for the first) and ends at ``keys[cut]`` (the
    chain's end for the last)."""
    pieces, previous, start_key = [], 0, chain.start
    last = len(chain.points) - 1
    for cut in cuts + [last]:
        if cut <= previous:
            continue
        end_key = keys.get(cut, chain.end) if cut != last else chain.end
        pieces.append((replace(chain.piece(previous, cut), loop=False, start=start_key, end=end_key), previous, cut))
        start_key, previous = end_key, cut
    return pieces


def _cut_chain(chain: Chain, cuts: list[int], keys: dict[int, int]) -> list[Chain]:
    """``chain`` cut at vertex indices ``cuts`` (each cut vertex ends one piece and starts the next)."""
    pieces = []
    for piece, first, last in _pieces_between(chain, cuts, keys):
        # At a cut the chain's direction is a central difference across the sharp turn: sideways,
        # or backwards at a hairpin, which mirrors the ring there and twists the last strip. Each
        # piece's end frame follows its own last segment instead.
        directions = piece.directions.copy()
        for end, chord, is_cut in (
            (0, piece.points[1] - piece.points[0], first in keys),
            (-1, piece.points[-1] - piece.points[-2], last in keys),
        ):
            if not is_cut:
                continue
            chord = chord - (chord @ piece.normals[end]) * piece.normals[end]
            size = np.linalg.norm(chord)
            if size > 0:
                directions[end] = chord / size
        pieces.append(replace(piece, directions=directions))
    return pieces


def _segment_moves(chain: Chain) -> np.ndarray:
    """``(segments, p)`` how far each ring point moves along its segment's chord (a loop's closing
    segment last): a point that does not move forward folds the tube there."""
    rings = chain.rings()
    chords = np.diff(chain.points, axis=0)
    moves = np.einsum("kpi,ki->kp", rings[1:] - rings[:-1], chords)
    if chain.loop:
        closing = np.einsum("pi,i->p", rings[0] - rings[-1], chain.points[0] - chain.points[-1])
        moves = np.vstack([moves, closing[None]])
    return moves


def folded_segments(chain: Chain) -> int:
    """Number of segments whose generalized cylinder turns inside out (see the module docstring)."""
    if len(chain.points) < 2:
        return 0
    return int(np.sum(np.any(_segment_moves(chain) <= 0.0, axis=1)))


def unfold_chain(chain: Chain) -> tuple[Chain, int]:
    """Shrink the sections at both ends of every folded segment (about their skeleton vertices)
    until no segment folds, or :data:`UNFOLD_ROUNDS` rounds have passed.

    Returns:
        The chain, and the number of segments still folded (0 unless the skeleton itself doubles
        back onto a point).
    """
    if len(chain.points) < 2:
        return chain, 0
    sections = chain.sections.copy()
    count = len(chain.points)
    segments = count if chain.loop else count - 1
    for _ in range(UNFOLD_ROUNDS):
        trial = replace(chain, sections=sections)
        folded = np.flatnonzero(np.any(_segment_moves(trial) <= 0.0, axis=1))
        if len(folded) == 0:
            return trial, 0
        shrink = np.zeros(count, dtype=bool)
        shrink[folded] = True
        shrink[(folded + 1) % count if chain.loop else np.minimum(folded + 1, segments)] = True
        sections[shrink] *= UNFOLD_SHRINK
    final = replace(chain, sections=sections)
    return final, folded_segments(final)


# --- tubes ----------------------------------------------------------------------------------------

#: How a piece of tube ends: an end volume (``dome``, or ``apex`` for a point section), a
#: ``flat`` end, a flat ``cap`` over its last ring (tagged, so that it can be removed where pieces
#: are joined), or ``open`` (the ring is a boundary, to be joined to another piece's).
END_KINDS = ("dome", "apex", "flat", "cap", "open")


@dataclass(frozen=True)
class TubeMesh:
    """A piece of tube.

    Attributes:
        vertices: ``(v, 3)``.
        faces: ``(f, 3)`` outward.
        caps: ``(f,)`` bool, the flat caps of ``cap`` ends.
        rings: vertex indices ``(p,)`` of the first and last ring.
    """

    vertices: np.ndarray
    faces: np.ndarray
    caps: np.ndarray
    rings: tuple[np.ndarray, np.ndarray]


def _dome(point: np.ndarray, normal: np.ndarray, direction: np.ndarray, section: np.ndarray, forward: float) -> list[np.ndarray]:
    """Rings of the end volume beyond a chain end, ordered away from the chain: ``(p, 3)`` each.

    The section keeps the end ring's frame (``normal``, ``direction``) and is swept ``forward``
    (+1 beyond the end, -1 before the start) along ``direction``."""
    across = np.cross(normal, direction)
    u, v = section[:, 0], section[:, 1]
    reach = np.abs(u)
    sweep = forward * direction
    rings = []
    for j in range(1, DOME_RINGS + 1):
        phi = np.radians(DOME_ANGLE) * j / DOME_RINGS
        rings.append(point + np.outer(u * np.cos(phi), across) - np.outer(v, normal) + np.outer(reach * np.sin(phi), sweep))
    return rings


def _cap(section: np.ndarray, phi: float) -> np.ndarray:
    """Triangles ``(t, 3)`` over a ring's points, counter-clockwise in its (u, v) plane."""
    flat = np.column_stack([section[:, 0] * np.cos(phi), section[:, 1]])
    return np.asarray(manifold3d.triangulate([flat]), dtype=np.int64).reshape(-1, 3)


def end_kind(chain: Chain, at_start: bool) -> str:
    """``apex`` where the section there is a point, else ``dome``."""
    radius = chain.radii[0 if at_start else -1]
    tiny = 1e-9 * max(1.0, float(np.abs(chain.points).max()))
    return "apex" if radius <= tiny else "dome"


def _strip_faces(depths: np.ndarray, loop: bool) -> np.ndarray:
    """Two triangles per quad between consecutive rings, each quad split along the diagonal from
    its shallower point on the first ring to its deeper point on the next.

    A section's outline runs down one wall and up the other: split by outline order, the two walls
    of a thin deep blade took diagonals slanting opposite ways in depth, and where consecutive
    rings roll against each other by ``phi`` each wall's triangles bow off the blend of the rings
    by about ``phi * dv / 4`` (``dv`` the depth between outline points), one wall towards the other
    for one sense of roll: they meet at ``phi`` about ``2 w / dv``, and a 1:500 blade of 16
    points (7 down each wall) crossed itself at 2 degrees. Split by depth, the two walls'
    triangles are near translates of each other, a blade's width apart, and bow the same way.

    Args:
        depths: ``(c, p)`` each ring's ``v`` per outline point, the rings' vertices numbered ring
            by ring (``c`` rings of ``p`` points).
        loop: a last strip joins the last ring to the first.

    Returns:
        ``(2 s p, 3)`` the ``s`` strips' triangles (all first triangles of the quads, then the second).
    """
    count, p = depths.shape
    i = np.arange(p)
    j = (i + 1) % p
    strips = np.arange(count - 1 + (1 if loop else 0))
    a = (strips * p)[:, None]
    b = (((strips + 1) % count) * p)[:, None]
    here = depths[strips]
    there = depths[(strips + 1) % count]
    deeper = (here[:, j] + there[:, j]) >= (here[:, i] + there[:, i])  # the outline runs down here
    down = np.stack([a + i, b + i, b + j], axis=-1), np.stack([a + i, b + j, a + j], axis=-1)
    up = np.stack([a + i, b + i, a + j], axis=-1), np.stack([b + i, b + j, a + j], axis=-1)
    first = np.where(deeper[..., None], down[0], up[0])
    second = np.where(deeper[..., None], down[1], up[1])
    return np.concatenate([first.reshape(-1, 3), second.reshape(-1, 3)])


@dataclass(frozen=True)
class _TubeLayout:
    """The rings of a tube as :func:`tube_mesh` builds it.

    Attributes:
        start, end: the end kinds built (``open`` built as ``cap``).
        dropped: whether each end's cap is dropped afterwards (an ``open`` end).
        rings: ``(c, p, 3)`` every ring, end volumes' included, in order along the tube.
        start_rings, end_rings: how many of them belong to the end volumes.
        body_span: the chain's rings among them.
        apexes: ``(3,)`` the point each end closes on where it is an ``apex`` (its section has no
            width), else None.
    """

    start: str
    end: str
    dropped: tuple[bool, bool]
    rings: np.ndarray
    start_rings: int
    end_rings: int
    body_span: slice
    apexes: tuple[np.ndarray | None, np.ndarray | None]

    def sections(self, chain: Chain) -> np.ndarray:
        """``(c, p, 2)`` the section each ring was placed from (an end volume's: its end's)."""
        return np.concatenate(
            [
                np.repeat(chain.sections[:1], self.start_rings, axis=0),
                chain.sections[self.body_span],
                np.repeat(chain.sections[-1:], self.end_rings, axis=0),
            ]
        )


def _tube_layout(chain: Chain, start: str | None, end: str | None) -> _TubeLayout:
    """The rings and ends of ``chain``'s tube with the ends asked for (see :func:`tube_mesh`)."""
    start = start or end_kind(chain, True)
    end = end or end_kind(chain, False)
    if not chain.loop and (start == "dome" or end == "dome"):
        # A piece shorter than its end volumes reach would fold them into each other: flat ends.
        length = float(np.linalg.norm(np.diff(chain.points, axis=0), axis=1).sum())
        reach = math.sin(math.radians(DOME_ANGLE)) * (
            np.abs(chain.sections[0, :, 0]).max() + np.abs(chain.sections[-1, :, 0]).max()
        )
        if length < 1.5 * reach:
            start, end = ("flat" if start == "dome" else start), ("flat" if end == "dome" else end)
    # An open end is built as a cap (so the piece is closed and its orientation can be decided by
    # its volume), then the cap is dropped.
    dropped = (start == "open", end == "open")
    start, end = ("cap" if dropped[0] else start), ("cap" if dropped[1] else end)
    rings = list(chain.rings())
    start_rings: list[np.ndarray] = []
    end_rings: list[np.ndarray] = []
    if not chain.loop:
        if start == "dome":
            start_rings = _dome(chain.points[0], chain.normals[0], chain.directions[0], chain.sections[0], -1.0)[::-1]
        if end == "dome":
            end_rings = _dome(chain.points[-1], chain.normals[-1], chain.directions[-1], chain.sections[-1], 1.0)
    apex_start = not chain.loop and start == "apex"
    apex_end = not chain.loop and end == "apex"
    body_span = slice(1 if apex_start else 0, len(rings) - (1 if apex_end else 0))
    all_rings = start_rings + rings[body_span] + end_rings
    apexes = (
        chain.points[0] - chain.sections[0, 0, 1] * chain.normals[0] if apex_start else None,
        chain.points[-1] - chain.sections[-1, 0, 1] * chain.normals[-1] if apex_end else None,
    )
    return _TubeLayout(start, end, dropped, np.stack(all_rings), len(start_rings), len(end_rings), body_span, apexes)


def tube_mesh(chain: Chain, start: str | None = None, end: str | None = None) -> TubeMesh:
    """The tube of a chain with the ends asked for (default: an end volume at each end).

    Args:
        chain: the chain (a loop has no ends).
        start, end: one of :data:`END_KINDS` each.
    """
    layout = _tube_layout(chain, start, end)
    start, end, dropped, body_span = layout.start, layout.end, layout.dropped, layout.body_span
    apex_start, apex_end = (apex is not None for apex in layout.apexes)
    all_rings = list(layout.rings)
    start_rings, end_rings = all_rings[: layout.start_rings], all_rings[len(all_rings) - layout.end_rings :]
    p = chain.sections.shape[1]
    vertices = [np.concatenate(all_rings)]
    faces = []
    count = len(all_rings)
    i = np.arange(p)
    j = (i + 1) % p
    # Each ring's depths: an end volume's rings keep the end section's (see _dome).
    v = chain.sections[..., 1]
    depths = np.concatenate([np.repeat(v[:1], len(start_rings), axis=0), v[body_span], np.repeat(v[-1:], len(end_rings), axis=0)])
    faces.append(_strip_faces(depths, chain.loop))
    caps = [np.zeros(sum(len(f) for f in faces), dtype=np.int8)]  # 0 wall, 1 cap, 2 cap to drop
    last = (count - 1) * p
    phi = np.radians(DOME_ANGLE)
    first_ring = np.arange(p) + len(start_rings) * p
    last_ring = np.arange(p) + (count - 1 - len(end_rings)) * p
    if not chain.loop:
        extra = count * p
        if apex_start:
            vertices.append(layout.apexes[0][None])
            faces.append(np.column_stack([np.full(p, extra), i, j]))
            caps.append(np.zeros(p, dtype=np.int8))
            extra += 1
        elif start in ("dome", "cap", "flat"):
            cap = _cap(chain.sections[0], phi if start == "dome" else 0.0)
            faces.append(cap)
            caps.append(np.full(len(cap), 2 if dropped[0] else (1 if start == "cap" else 0)))
        if apex_end:
            vertices.append(layout.apexes[1][None])
            faces.append(np.column_stack([np.full(p, extra), last + j, last + i]))
            caps.append(np.zeros(p, dtype=np.int8))
        elif end in ("dome", "cap", "flat"):
            cap = _cap(chain.sections[-1], phi if end == "dome" else 0.0)[:, ::-1] + last
            faces.append(cap)
            caps.append(np.full(len(cap), 2 if dropped[1] else (1 if end == "cap" else 0)))
    vertices_all, faces_all, tags = np.concatenate(vertices), np.concatenate(faces), np.concatenate(caps)
    # Outward by construction: rings run counter-clockwise in (u, v), frames are right-handed
    # (t = n x d) and strips run along d, so every face's normal points out of the tube. (Deciding
    # by each piece's volume instead flips a thin piece whose end volume outweighs its body, and
    # then pieces of one chain disagree where they are joined.)
    keep = tags != 2
    return TubeMesh(vertices_all, faces_all[keep], tags[keep] == 1, (first_ring, last_ring))


def swept_hulls(chain: Chain, start: str | None = None, end: str | None = None) -> list[np.ndarray]:
    """The points of each step of a chain's sweep, for convex hulls whose union is the tube.

    Step ``i`` joins ring ``i`` to ring ``i + 1`` of :func:`tube_mesh`'s tube (end volumes'
    included; a loop's last step joins its last ring to its first; an apex end adds a step of the
    point and the ring next to it). A section that is not convex is split into convex pieces
    (:func:`convex_pieces`, of ring ``i``'s section) and each piece is a step of its own, so the
    hulls do not fill the section's hollows. Each hull is then the sweep of a convex piece between
    two rings: the union of the hulls is the tube where the tube does not fold, and a valid solid
    where it does (the set the section sweeps, which a folded tube's faces do not bound).

    Args:
        chain: the chain.
        start, end: as for :func:`tube_mesh` (an ``open`` end is closed like a ``cap``).

    Returns:
        Point sets ``(k, 3)``, one per step and piece.
    """
    layout = _tube_layout(chain, start, end)
    rings = layout.rings
    sections = layout.sections(chain)
    count = len(rings)
    pairs = [(i, i + 1) for i in range(count - 1)] + ([(count - 1, 0)] if chain.loop else [])
    steps = [np.concatenate([rings[i][piece], rings[j][piece]]) for i, j in pairs for piece in convex_pieces(sections[i])]
    for apex, ring, section in ((layout.apexes[0], rings[0], sections[0]), (layout.apexes[1], rings[-1], sections[-1])):
        if apex is not None:
            steps.extend(np.concatenate([apex[None], ring[piece]]) for piece in convex_pieces(section))
    return steps


def convex_pieces(section: np.ndarray) -> list[np.ndarray]:
    """A counter-clockwise section ``(p, 2)`` as convex polygons: index arrays into it.

    One piece (every index) when the section is convex (the glass profiles, most of the ice ones;
    clay's come in 2, metal's in 3, stone's in 4-6, wood's in 5); else its triangulation with
    every diagonal dropped whose two sides make a convex polygon (Hertel and Mehlhorn: at most
    four times the fewest pieces). Turns smaller than ``1e-9`` of the section's size squared count
    as straight.
    """
    section = np.asarray(section, dtype=np.float64)
    p = len(section)
    tolerance = 1e-9 * float(np.ptp(section, axis=0).max()) ** 2
    if _is_convex(section, tolerance):
        return [np.arange(p)]
    pieces = [list(t) for t in np.asarray(manifold3d.triangulate([section]), dtype=np.int64).reshape(-1, 3)]
    merged = True
    while merged:
        merged = False
        for a in range(len(pieces)):
            for b in range(a + 1, len(pieces)):
                joined_piece = _merged_polygon(pieces[a], pieces[b])
                if joined_piece is not None and _is_convex(section[joined_piece], tolerance):
                    pieces[a] = joined_piece
                    del pieces[b]
                    merged = True
                    break
            if merged:
                break
    return [np.asarray(piece, dtype=np.int64) for piece in pieces]


def _is_convex(polygon: np.ndarray, tolerance: float) -> bool:
    """Every turn of the counter-clockwise ``polygon`` ``(k, 2)`` is to the left (or straight)."""
    edges = np.roll(polygon, -1, axis=0) - polygon
    following = np.roll(edges, -1, axis=0)
    turns = edges[:, 0] * following[:, 1] - edges[:, 1] * following[:, 0]
    return bool(np.all(turns >= -tolerance))


def _merged_polygon(first: list[int], second: list[int]) -> list[int] | None:
    """Two counter-clockwise polygons (index lists) sharing exactly one edge, as one; else None."""
    for k in range(len(first)):
        a, b = first[k], first[(k + 1) % len(first)]
        if a in second and b in second:
            j = second.index(b)
            if second[(j + 1) % len(second)] != a:
                continue
            # first runs a -> b; second runs b -> a: splice second's other vertices in between.
            rest = [second[(j + 1 + m) % len(second)] for m in range(1, len(second) - 1)]
            merged = first[: k + 1] + rest + first[k + 1 :]
            return merged if len(set(merged)) == len(merged) else None
    return None


def chain_tube(chain: Chain) -> tuple[np.ndarray, np.ndarray]:
    """The closed tube of a chain with an end volume at each end: ``vertices (v, 3)``, outward
    ``faces (f, 3)``."""
    tube = tube_mesh(chain)
    return tube.vertices, tube.faces
