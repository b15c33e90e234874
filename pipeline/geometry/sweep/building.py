"""Chains from a mapped skeleton: the runs of arcs through binary nodes, split at sharp turns, each
swept into its sections in their frames, and the surface's clearance above them."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from pipeline.crack.profile import best_cyclic_shift, rolled
from pipeline.crack.template import CrackTemplate
from pipeline.geometry.skeleton import Skeleton
from pipeline.geometry.sweep.chain import VIRTUAL_NODES, Chain, ChainSchedule
from pipeline.geometry.sweep.frames import frame_blend
from pipeline.geometry.sweep.sections import SECTION_POINTS, closed_samples, orient, raised, surface_clearance, with_lid
from pipeline.geometry.vectors import segment_lengths

#: A chain turning more than this (degrees) at a vertex is split there into two tubes joined like
#: the tubes of an n-ary node: a tube cannot turn that sharply within its width without folding.
SHARP_TURN = 60.0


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
    return [chain_of(run, skeleton, template, scale, count, gaps) for run in chain_runs(skeleton, template)]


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

    def heading(index: int, from_tail: bool) -> np.ndarray:
        """The direction from the arc's first point (its tail's, or its head's) to the one a
        quarter of the way along (the walk's own directions at a node can be off: a closing arc's
        last join, a nudge past a vertex). The arc's cached lengths serve both ways (issue 34:
        12,420 calls on a 6,845-node pattern each summed their arc again)."""
        arc = skeleton.arcs[index]
        points = arc.points if from_tail else arc.points[::-1]
        lengths = arc.arc_lengths
        along = lengths if from_tail else lengths[-1] - lengths[::-1]
        k = min(int(np.searchsorted(along, 0.25 * along[-1])), len(points) - 1)
        k = max(k, 1)
        chord = points[k] - points[0]
        size = math.sqrt(float(chord @ chord))
        return chord / size if size > 0 else chord

    def arriving(step: tuple[int, bool]) -> np.ndarray:
        return -heading(step[0], not step[1])

    def leaving(step: tuple[int, bool]) -> np.ndarray:
        return heading(step[0], step[1])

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


def chain_of(
    run: Run, skeleton: Skeleton, template: CrackTemplate, scale: float, count: int, gaps: dict[int, np.ndarray] | None = None
) -> Chain:
    """Concatenate a run's arcs into a chain and compute every vertex's section at once.

    Each arc gives its end profiles' matched samples (scaled to object units) and the arc-length
    fraction λ of each of its vertices; the node shared by two arcs is one vertex, with the next
    arc's section (the same way through the node) and the bisector of the two arcs' frames.
    """
    oriented = [orient(skeleton.arcs[index], template, scale, forward) for index, forward in run.steps]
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
        a, b, closed = closed_samples(arc.start, arc.end, count)
        a, b = a * scale, b * scale
        if closed and k > 0:
            # Start each arc's rings where the previous arc's end ring starts: no twist at the node.
            shift = best_cyclic_shift(ends[-1], a)
            a, b = rolled(a, shift), rolled(b, shift)
        starts.append(a)
        ends.append(b)
        lengths = np.concatenate([[0.0], np.cumsum(segment_lengths(arc.points))])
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
        normals[offsets[k]], directions[offsets[k]] = frame_blend(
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
        step = segment_lengths(points)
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
    sections = with_lid(sections, clearance) if not closed else raised(sections, clearance, gap)
    along = np.concatenate([[0.0], np.cumsum(segment_lengths(points))])
    levels = gap if gap is not None else np.zeros(len(points))
    schedule = ChainSchedule(along, pattern_arcs, fractions)
    if run.loop and len(points) > 2:
        # The loop's last vertex is its first again: the schedule keeps it (at the full length).
        return Chain(
            points[:-1], normals[:-1], directions[:-1], sections[:-1], True, run.start, run.end, along[:-1], levels[:-1], schedule
        )
    return Chain(points, normals, directions, sections, False, run.start, run.end, along, levels, schedule)
