"""Crack propagation: timed patterns and their instances ``F(t0)`` (paper, Section 4).

Timing (4.1). Every node carries ``(t_i, Δt_i)``: when the crack starts growing there and how
long its cross section takes to reach full size. From a propagation speed ``v`` (pattern units
per second) and a growth time ``τ``, starting at the root: ``t_j = t_i + δ_ij / v`` along tree arcs
and ``Δt_j = τ``. Times can be edited per node; a whole subtree can be delayed or advanced, and
its growth sped up or slowed down.

Instancing (4.2). We write ``a_i = t_i`` and ``b_i = t_i + Δt_i``. The printed conditions have
typos (``a_i > t0`` for kept nodes, ``a_i < t0 < b_j`` for cut arcs); we read them as:

* node ``N_i`` is in ``G(t0)`` when ``a_i <= t0``; its profile is ``C_i`` scaled by
  ``(t0 - a_i) / (b_i - a_i)`` while ``t0 < b_i`` and ``C_i`` itself from ``b_i`` on;
* a tree arc ``A_ij`` with ``a_i <= t0`` is kept whole when ``t0 >= a_j``; when ``t0 < a_j`` it is cut
  by a new leaf ``N_k`` with ``δ_ik = (t0 - a_i) / (a_j - a_i) · δ_ij`` and ``α_ik = α_ij``;
* a closing arc ``A_ij`` travels from its tail and arrives at ``a_i + δ_ij / v``: it is whole
  from then on, cut like a tree arc before; it closes its cycle once ``N_j`` is in ``G(t0)``,
  and ends at a new leaf of its own while the tree has not reached ``N_j`` yet;
* the new leaves (the crack tips in flight) carry single-point profiles; the pattern's own
  leaves keep their profiles, so that ``F(t_end) = F``. Arcs cut at zero length are left out.

Mapping once (the skeleton of ``F(t0)`` is a prefix of that of ``F``): :func:`instance_skeleton`
cuts the polylines of the whole mapped pattern at arc length instead of marching again.

Sweeping once (:func:`grown_chains`). A growing crack must never put back material it has carved:
each frame's carving volume must contain the last one's. Sweeping ``F(t0)`` afresh every frame
does not give that, because adaptive resampling (Section 3.4) merges and splits skeleton vertices
by the *current* section sizes, so the tube's vertices and chords move from frame to frame (measured
on the bunny with stone/branching: 2.5e-6 of material put back against 3.2e-5 carved over 24
frames, in 22 of them). Instead ``F`` itself is swept once, with every decision (merges, splits,
cuts at sharp turns and creases, frames, lids) taken on the full-grown sections, and each frame
is that sweep cut where the crack has reached and with its sections scaled:

* a point at fraction ``λ`` (from the tail) of arc ``A_ij`` is reached at
  ``τ = a_i + λ (a_j' - a_i)``, ``a_j'`` the arc's arrival (the head's start, or
  ``a_i + δ_ij / v`` for a closing arc); at ``t0 >= τ`` its section is the full one scaled by
  ``f = (1 - λ) g_i + λ g_j`` on a whole arc and ``f = (1 - λ / s) g_i`` on an arc cut at share
  ``s``, with ``g`` the nodes' growth factors as above: 0 at the tip, 1 from the end of growth on;
* the part of a section below the object's surface is scaled by ``f`` about the skeleton point;
  its lid (the part above the surface, which keeps the tube open between skeleton vertices on a
  curved surface) by ``min(1, f / LID_GROWTH)``, so that a young crack is open too.

``f`` never decreases with ``t0`` and the reached part only grows, so every section contains the
previous frame's where the profile narrows with depth (all atlas profiles do, up to the eggshell's
slight undercut). This differs from interpolating the scaled node profiles along an arc only where
the two ends grow at different rates, by a second-order amount; at the end of growth it is ``F``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace
from functools import cached_property

import numpy as np

from pipeline.crack.pattern import Arc, CrackPattern
from pipeline.crack.profile import ProfileCurve
from pipeline.crack.template import CrackTemplate, NodeProfiles
from pipeline.errors import CrackleError
from pipeline.geometry.skeleton import Skeleton, SkeletonArc
from pipeline.geometry.surface import SurfaceMesh
from pipeline.geometry.sweep.chain import VIRTUAL_NODES, Chain, ChainSchedule, interpolated, joined
from pipeline.geometry.sweep.folds import unfold_chain
from pipeline.geometry.vectors import segment_lengths

#: Smallest growth factor given to a node that is not a leaf of ``G(t0)``: a zero-size cross
#: section in the middle of a crack would pinch its carving volume into a non-manifold point.
MIN_GROWTH = 1e-3
#: Growth factor from which a section's lid (its part above the object's surface) has its full
#: height: below it the lid grows faster than the section, so that a young crack opens the surface.
LID_GROWTH = 0.25
#: Keys given to the ends of loops opened where growth has not closed them yet.
OPENED_LOOPS = VIRTUAL_NODES + 2**36


class TimingError(CrackleError):
    """Propagation parameters or edits that make no sense (negative speed, time running backwards)."""


@dataclass(frozen=True)
class TimedTemplate:
    """A template whose nodes carry start times and growth durations.

    Attributes:
        template: the static template ``F``.
        start: ``(n,)`` ``t_i`` in seconds.
        duration: ``(n,)`` ``Δt_i`` in seconds (> 0).
        speed: the propagation speed ``v`` closing arcs travel at, pattern units per second.
    """

    template: CrackTemplate
    start: np.ndarray
    duration: np.ndarray
    speed: float

    def __post_init__(self) -> None:
        start = np.array(self.start, dtype=np.float64)
        duration = np.array(self.duration, dtype=np.float64)
        n = self.template.pattern.node_count
        if start.shape != (n,) or duration.shape != (n,):
            raise TimingError(f"start and duration need one value per node ({n})")
        if not (np.all(np.isfinite(start)) and np.all(np.isfinite(duration))):
            raise TimingError("start times and durations must be finite")
        if np.any(duration <= 0):
            raise TimingError(f"growth durations must be > 0 (node {int(np.argmin(duration))} has {duration.min()})")
        if not (np.isfinite(self.speed) and self.speed > 0):
            raise TimingError(f"speed must be a number > 0, got {self.speed}")
        for k, arc in enumerate(self.template.pattern.arcs):
            if not arc.closing and start[arc.head] < start[arc.tail]:
                raise TimingError(
                    f"arcs[{k}]: node {arc.head} would start at {start[arc.head]:.4g} s, before its parent node "
                    f"{arc.tail} at {start[arc.tail]:.4g} s; a crack cannot reach a node before the node it comes from"
                )
        start.setflags(write=False)
        duration.setflags(write=False)
        object.__setattr__(self, "start", start)
        object.__setattr__(self, "duration", duration)

    @property
    def end_time(self) -> float:
        """When every node has finished growing and every closing arc has arrived."""
        ends = [float(np.max(self.start + self.duration))]
        ends += [self.arrival(k) for k, a in enumerate(self.template.pattern.arcs) if a.closing]
        return max(ends)

    @cached_property
    def arc_ends(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(m,)`` each arc's tail, head, and arrival time (:meth:`arrival`), as arrays."""
        arcs = self.template.pattern.arcs
        return (
            np.array([a.tail for a in arcs], dtype=np.int64),
            np.array([a.head for a in arcs], dtype=np.int64),
            np.array([self.arrival(k) for k in range(len(arcs))]),
        )

    def arrival(self, arc_index: int) -> float:
        """When the crack reaches the head of arc ``arc_index``."""
        arc = self.template.pattern.arcs[arc_index]
        if arc.closing:
            return float(self.start[arc.tail] + arc.length / self.speed)
        return float(self.start[arc.head])

    def delayed(self, node: int, seconds: float) -> TimedTemplate:
        """The subtree of ``node`` starting ``seconds`` later (earlier when negative)."""
        inside = self.template.pattern.subtree(node)
        start = self.start.copy()
        start[inside] += seconds
        return TimedTemplate(self.template, start, self.duration, self.speed)

    def growth_scaled(self, node: int, factor: float) -> TimedTemplate:
        """The subtree of ``node`` growing ``factor`` times as long (``factor < 1`` is faster)."""
        if not (np.isfinite(factor) and factor > 0):
            raise TimingError(f"growth factor must be a number > 0, got {factor}")
        inside = self.template.pattern.subtree(node)
        duration = self.duration.copy()
        duration[inside] *= factor
        return TimedTemplate(self.template, self.start, duration, self.speed)


def timed(template: CrackTemplate, speed: float, growth_time: float, start_time: float = 0.0) -> TimedTemplate:
    """Times from a constant speed (pattern units per second) and growth time (seconds):
    ``t_j = t_i + δ_ij / v``, ``Δt_j = τ``, the root starting at ``start_time``."""
    if not (np.isfinite(speed) and speed > 0):
        raise TimingError(f"speed must be a number > 0, got {speed}")
    if not (np.isfinite(growth_time) and growth_time > 0):
        raise TimingError(f"growth time must be a number > 0, got {growth_time}")
    pattern = template.pattern
    start = np.zeros(pattern.node_count)
    start[0] = start_time
    for arc in pattern.arcs:
        if not arc.closing:
            start[arc.head] = start[arc.tail] + arc.length / speed
    return TimedTemplate(template, start, np.full(pattern.node_count, float(growth_time)), float(speed))


@dataclass(frozen=True)
class Instance:
    """``F(t0)`` and how it relates to ``F``.

    Attributes:
        template: the instance ``F(t0)`` (None before the root starts: nothing to carve).
        time: ``t0``.
        node_of: ``(n',)`` the node of ``F`` behind each node of ``F(t0)`` (for a cut leaf: the
            head of the arc it cuts).
        arc_of: ``(m',)`` the arc of ``F`` behind each arc of ``F(t0)``.
        fraction: ``(m',)`` share of that arc's length present (1 for whole arcs).
    """

    template: CrackTemplate | None
    time: float
    node_of: np.ndarray
    arc_of: np.ndarray
    fraction: np.ndarray


def _growth(timing: TimedTemplate, node: int, t0: float) -> float:
    a, b = timing.start[node], timing.start[node] + timing.duration[node]
    return 1.0 if t0 >= b else max(0.0, (t0 - a) / (b - a))


def instance(timing: TimedTemplate, t0: float) -> Instance:
    """The crack model at time ``t0`` (see the module docstring for the rules)."""
    template = timing.template
    pattern = template.pattern
    empty = Instance(None, float(t0), np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64), np.zeros(0))
    if t0 < timing.start[0]:
        return empty
    reached = timing.start <= t0
    new_id = np.full(pattern.node_count, -1, dtype=np.int64)
    node_of: list[int] = []
    arcs: list[Arc] = []
    arc_of: list[int] = []
    fraction: list[float] = []
    tips: list[int] = []

    def add_node(original: int) -> int:
        node_of.append(original)
        return len(node_of) - 1

    new_id[0] = add_node(0)
    arrived: list[int] = []  # closing arcs that have arrived: placed once every node has its id
    for k, arc in enumerate(pattern.arcs):
        if not reached[arc.tail] or new_id[arc.tail] < 0:
            continue
        a_tail, a_head = float(timing.start[arc.tail]), timing.arrival(k)
        if t0 >= a_head and (arc.closing or reached[arc.head]):
            if arc.closing:
                arrived.append(k)
                continue
            new_id[arc.head] = add_node(arc.head)
            arcs.append(Arc(int(new_id[arc.tail]), int(new_id[arc.head]), arc.length, arc.angle))
            arc_of.append(k)
            fraction.append(1.0)
            continue
        share = (t0 - a_tail) / (a_head - a_tail) if a_head > a_tail else 1.0
        if share <= 0.0:
            continue  # cut at zero length: nothing of it exists yet
        tip = add_node(arc.head)
        tips.append(tip)
        arcs.append(Arc(int(new_id[arc.tail]), tip, arc.length * share, arc.angle))
        arc_of.append(k)
        fraction.append(share)
    for k in arrived:
        arc = pattern.arcs[k]
        if new_id[arc.head] >= 0:
            arcs.append(Arc(int(new_id[arc.tail]), int(new_id[arc.head]), arc.length, arc.angle, closing=True))
        else:
            # Arrived before the tree reaches its head node: whole, ending at a leaf of its own
            # until that node starts (dropping it there would shrink the crack from one frame to
            # the next).
            tip = add_node(arc.head)
            tips.append(tip)
            arcs.append(Arc(int(new_id[arc.tail]), tip, arc.length, arc.angle))
        arc_of.append(k)
        fraction.append(1.0)
    # The arcs in F's order (the arrived closing arcs were placed last).
    in_order = np.argsort(np.array(arc_of, dtype=np.int64), kind="stable")
    arcs, arc_of, fraction = [arcs[i] for i in in_order], [arc_of[i] for i in in_order], [fraction[i] for i in in_order]
    # Number the nodes as in F (kept nodes in their original order, the root first), then the
    # tips: F(t_end) is then F itself, node for node.
    tip_set = set(tips)
    kept = sorted((i for i in range(len(node_of)) if i not in tip_set), key=lambda i: node_of[i])
    order = kept + [i for i in range(len(node_of)) if i in tip_set]
    renumber = np.empty(len(order), dtype=np.int64)
    renumber[order] = np.arange(len(order))
    arcs = [Arc(int(renumber[a.tail]), int(renumber[a.head]), a.length, a.angle, a.closing) for a in arcs]
    node_of = [node_of[i] for i in order]
    tip_set = {int(renumber[i]) for i in tips}
    cut = CrackPattern.measured(len(node_of), tuple(arcs))
    point = ProfileCurve.point()
    profiles = []
    for node, original in enumerate(node_of):
        ways = cut.ways(node)
        if node in tip_set:
            profiles.append(NodeProfiles.uniform(ways, point))
            continue
        source = template.profiles[original]
        growth = _growth(timing, original, t0)
        if cut.degrees[node] >= 2 or template.pattern.degrees[original] >= 2:
            growth = max(growth, MIN_GROWTH)
        curves = []
        for arrive, leave in ways:
            if arrive >= 0:
                curve = (
                    source.arriving_from(node_of[arrive]) if node_of[arrive] in pattern.neighbours[original] else source.curves[0]
                )
            elif leave >= 0:
                curve = source.leaving_to(node_of[leave]) if node_of[leave] in pattern.neighbours[original] else source.curves[0]
            else:
                curve = source.curves[0]
            curves.append(curve if growth >= 1.0 else curve.scaled(growth))
        profiles.append(NodeProfiles(ways, tuple(curves)))
    # Consistent by construction (ways from the cut pattern, profiles from F): no re-validation.
    frame = CrackTemplate._trusted(
        template.name, template.material, cut, tuple(profiles), template.description, template.synthesis
    )
    return Instance(frame, float(t0), np.array(node_of, dtype=np.int64), np.array(arc_of, dtype=np.int64), np.array(fraction))


def cut_arc(mesh: SurfaceMesh, arc: SkeletonArc, length: float, index: int) -> SkeletonArc:
    """The first ``length`` (object units) of a skeleton arc, renumbered as arc ``index``: what
    walking only that far would have given (the walk is the same up to the cut)."""
    lengths = arc.arc_lengths
    if length >= lengths[-1]:
        return replace(arc, arc=index)
    k = max(int(np.searchsorted(lengths, length, side="right")), 1)  # points[:k] come before the cut
    span = lengths[k] - lengths[k - 1]
    s = (length - lengths[k - 1]) / span if span > 0 else 0.0
    end = arc.points[k - 1] + s * (arc.points[k] - arc.points[k - 1])
    face = int(arc.faces[k - 1])  # the face the segment k-1 .. k crosses
    direction = arc.points[k] - arc.points[k - 1]
    direction = direction / np.linalg.norm(direction) if span > 0 else arc.directions[k - 1]
    return SkeletonArc(
        index,
        np.vstack([arc.points[:k], end[None]]),
        np.vstack([arc.normals[:k], mesh.face_normals[face][None]]),
        np.vstack([arc.directions[:k], direction[None]]),
        np.append(arc.faces[:k], face),
        False,
    )


def instance_skeleton(mesh: SurfaceMesh, skeleton: Skeleton, frame: Instance, scale: float) -> Skeleton:
    """The skeleton of ``F(t0)`` from the skeleton of ``F`` mapped once: whole arcs are copied,
    cut arcs are their prefix of length ``δ_ik · scale``.

    Args:
        mesh: the surface ``skeleton`` was mapped on.
        skeleton: ``F`` mapped onto it.
        frame: ``instance(timing, t0)`` of the same template.
        scale: object units per pattern unit (as mapped).
    """
    if frame.template is None:
        return Skeleton(np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0, dtype=bool), ())
    mapped = {arc.arc: arc for arc in skeleton.arcs}
    pattern = frame.template.pattern
    nodes = np.full((pattern.node_count, 3), np.nan)
    normals = np.full((pattern.node_count, 3), np.nan)
    reached = np.zeros(pattern.node_count, dtype=bool)
    nodes[0], normals[0], reached[0] = skeleton.nodes[0], skeleton.node_normals[0], True
    arcs = []
    for index, (original, share) in enumerate(zip(frame.arc_of.tolist(), frame.fraction.tolist())):
        source = mapped.get(original)
        if source is None or not reached[pattern.arcs[index].tail]:
            continue  # beyond an open boundary
        # A closing arc steers to its head, so its polyline is not δ long: cut it by its share.
        wanted = share * source.length if source.closing else pattern.arcs[index].length * scale
        piece = cut_arc(mesh, source, wanted, index) if share < 1.0 else replace(source, arc=index)
        arcs.append(piece)
        head = pattern.arcs[index].head
        if not pattern.arcs[index].closing and not piece.truncated:
            nodes[head] = piece.points[-1]
            normals[head] = mesh.face_normals[int(piece.faces[-1])]
            reached[head] = True
    return Skeleton(nodes, normals, reached, tuple(arcs))


# --- growing one sweep of F (see the module docstring) --------------------------------------------


def node_growth(timing: TimedTemplate, t0: float) -> np.ndarray:
    """``(n,)`` every node's growth factor ``g_i`` at ``t0`` (0 before it starts; nodes of degree
    two or more at least :data:`MIN_GROWTH` once started, as in :func:`instance`)."""
    a, b = timing.start, timing.start + timing.duration
    growth = np.clip((t0 - a) / (b - a), 0.0, 1.0)
    inner = (timing.template.pattern.degrees >= 2) & (a <= t0)
    return np.where(inner, np.maximum(growth, MIN_GROWTH), growth)


def schedule_at(schedule: ChainSchedule, timing: TimedTemplate, t0: float) -> tuple[np.ndarray, np.ndarray]:
    """When each vertex of a chain as mapped is reached, and its growth factor at ``t0``.

    Returns:
        ``τ`` ``(n,)`` seconds, and ``f`` ``(n,)`` in ``[0, 1]`` (meaningful where ``τ <= t0``).
    """
    arc_tails, arc_heads, arc_arrivals = timing.arc_ends
    tails, heads, arrivals = arc_tails[schedule.arcs], arc_heads[schedule.arcs], arc_arrivals[schedule.arcs]
    lam = schedule.fractions
    a_tail = timing.start[tails]
    tau = a_tail + lam * (arrivals - a_tail)
    g = node_growth(timing, t0)
    whole = t0 >= arrivals
    share = np.where(arrivals > a_tail, (t0 - a_tail) / np.where(arrivals > a_tail, arrivals - a_tail, 1.0), 1.0)
    # An arc in flight for a moment (share about 0) has reached nothing beyond its tail.
    reach = np.divide(lam, share, out=np.full_like(lam, np.inf), where=share > 1e-12)
    cut = np.clip(1.0 - reach, 0.0, 1.0) * g[tails]
    cut = np.where(lam <= 0.0, g[tails], cut)
    f = np.where(whole, (1.0 - lam) * g[tails] + lam * g[heads], cut)
    # A vertex at a head node is reached when the node is, whichever arc it was recorded on (a
    # closing arc arrives at a node the tree reached before it).
    at_head = (lam >= 1.0) & (timing.start[heads] <= t0)
    tau = np.where(lam >= 1.0, np.minimum(tau, timing.start[heads]), tau)
    f = np.where(at_head, g[heads], f)
    return tau, f


#: Depths tried (as shares of a section's depth below the surface) for the centre it grows about.
CENTRE_CANDIDATES = 16


def growth_centres(sections: np.ndarray, levels: np.ndarray) -> np.ndarray:
    """``(k,)`` the depth ``v`` each section ``(k, p, 2)`` grows about: the object's surface
    (``levels``) where the section is star-shaped about the skeleton point there, else the
    shallowest point on its centre line about which it is (an undercut profile, the eggshell's,
    is not star-shaped about its mouth), else the one that sees most of its edges.

    Scaling a star-shaped polygon about its centre gives polygons that contain each other, so a
    section grown this way never shrinks back anywhere."""
    k = len(sections)
    depth = np.maximum(sections[..., 1].max(axis=1) - levels, 0.0)
    edges = np.roll(sections, -1, axis=1) - sections
    area = 0.5 * np.sum(
        sections[..., 0] * np.roll(sections[..., 1], -1, axis=1) - np.roll(sections[..., 0], -1, axis=1) * sections[..., 1],
        axis=1,
    )
    orientation = np.where(area < 0, -1.0, 1.0)[:, None]
    tolerance = 1e-12 * np.maximum(np.abs(sections).max(axis=(1, 2)), 1e-300)[:, None] ** 2
    best = levels.copy()
    best_hidden = np.full(k, np.iinfo(np.int64).max)
    for j in range(CENTRE_CANDIDATES):
        centre = levels + depth * (j / CENTRE_CANDIDATES)
        to_centre = np.stack([np.zeros(k), centre], axis=1)[:, None, :] - sections
        seen = orientation * (edges[..., 0] * to_centre[..., 1] - edges[..., 1] * to_centre[..., 0])
        hidden = np.sum(seen < -tolerance, axis=1)
        better = hidden < best_hidden
        best[better], best_hidden[better] = centre[better], hidden[better]
    return best


def _scaled_sections(sections: np.ndarray, levels: np.ndarray, f: np.ndarray, centres: np.ndarray) -> np.ndarray:
    """Sections ``(k, p, 2)`` grown by ``f`` ``(k,)``: below the object's surface (``v >= level``)
    scaled about ``(0, centre)`` (see :func:`growth_centres`), above it (the lid) by the lid
    factor, joined where the two meet (see the module docstring)."""
    lid = np.minimum(1.0, f / LID_GROWTH)
    level, centre = levels[:, None], centres[:, None]
    u, v = sections[..., 0], sections[..., 1]
    mouth = centre + (level - centre) * f[:, None]  # where the surface line of the section is taken to
    scaled = np.empty_like(sections)
    scaled[..., 0] = u * f[:, None]
    scaled[..., 1] = np.where(v >= level, centre + (v - centre) * f[:, None], mouth + (v - level) * lid[:, None])
    return scaled


def grown_chain(chain: Chain, timing: TimedTemplate, t0: float, loop_key: int) -> list[Chain]:
    """The parts of a swept chain of ``F`` present at ``t0``, their sections grown as then (see the
    module docstring): none before the crack reaches the chain, the chain itself once it has grown.

    Args:
        chain: a chain swept from the whole pattern (with its :class:`ChainSchedule`).
        timing: the timed template that was swept.
        t0: seconds.
        loop_key: the node key joining the two ends of a loop opened because growth has not closed it.
    """
    if chain.schedule is None:
        return [chain]
    tau_raw, f_raw = schedule_at(chain.schedule, timing, t0)
    raw = chain.schedule.along
    reached_raw = tau_raw <= t0
    if reached_raw.all():
        f = np.interp(chain.along, raw, f_raw)
        return [_grown(chain, f)] if f.max() > 0 else []
    if not reached_raw.any():
        return []
    if chain.loop:
        chain = chain.opened_at(0, loop_key)
    # Knots of the growth factor: the reached vertices as mapped and the tips between them.
    crossing = np.flatnonzero(reached_raw[:-1] != reached_raw[1:])
    share = (t0 - tau_raw[crossing]) / (tau_raw[crossing + 1] - tau_raw[crossing])
    tips = raw[crossing] + share * (raw[crossing + 1] - raw[crossing])
    knots = np.concatenate([raw[reached_raw], tips])
    values = np.concatenate([f_raw[reached_raw], np.zeros(len(tips))])
    order = np.argsort(knots, kind="stable")
    knots, values = knots[order], values[order]
    tau = np.interp(chain.along, raw, tau_raw)
    reached = tau <= t0
    # Each reached run of vertices, with a tip where it ends inside the chain: a point section on
    # the segment that crosses it (or its last vertex, when the tip is there).
    count = len(chain.points)
    flags = np.concatenate([[False], reached, [False]]).astype(np.int8)
    starts, stops = np.flatnonzero(np.diff(flags) == 1), np.flatnonzero(np.diff(flags) == -1) - 1
    pieces: list[Chain] = []
    for first, last in zip(starts.tolist(), stops.tolist()):
        parts = [chain.taken(slice(first, last + 1))]
        if first > 0:
            parts = _tip(chain, tau, t0, first, first - 1) + parts
        if last < count - 1:
            parts.extend(_tip(chain, tau, t0, last, last + 1))
        run = joined(parts)
        f = np.interp(run.along, knots, values)
        if first > 0:
            f[0] = 0.0
        if last < count - 1:
            f[-1] = 0.0
        grown = replace(
            _grown(run, f), start=chain.start if first == 0 else -1, end=chain.end if last == count - 1 else -1, loop=False
        )
        length = float(segment_lengths(grown.points).sum()) if len(grown.points) > 1 else 0.0
        if length > 0 and f.max() > 0:
            pieces.append(grown)
    return pieces


def _tip(chain: Chain, tau: np.ndarray, t0: float, inside: int, outside: int) -> list[Chain]:
    """The vertex where the crack's tip lies at ``t0`` between a reached vertex and the next one
    out (one vertex, as a chain), or none when the tip is (almost) on the reached vertex itself."""
    lam = float((t0 - tau[inside]) / (tau[outside] - tau[inside]))
    return [interpolated(chain, np.array([inside]), np.array([outside]), np.array([lam]))] if lam > 1e-9 else []


def _grown(chain: Chain, f: np.ndarray) -> Chain:
    """The chain with its sections scaled by growth factors ``f`` ``(k,)``, unfolded again where
    unevenly scaled neighbours would fold."""
    grown = replace(
        chain, sections=_scaled_sections(chain.sections, chain.levels, f, growth_centres(chain.sections, chain.levels))
    )
    if (f < 1.0).any():
        grown, _ = unfold_chain(grown)
    return grown


def grown_chains(chains: Sequence[Chain], timing: TimedTemplate, t0: float) -> list[Chain]:
    """Every chain of one sweep of ``F`` as grown at ``t0``: the chains of the crack at that time."""
    grown: list[Chain] = []
    for index, chain in enumerate(chains):
        grown.extend(grown_chain(chain, timing, t0, OPENED_LOOPS + index))
    return grown
