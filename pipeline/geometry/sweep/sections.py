"""Cross sections (paper, Section 3.2): profiles sampled into closed polygons, lids above the surface
for open profiles, the part above the surface raised to clear it, and arcs oriented along a chain."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pipeline.crack.profile import ProfileCurve, matched_samples, polygon_area
from pipeline.crack.template import CrackTemplate
from pipeline.geometry.skeleton import SkeletonArc
from pipeline.geometry.vectors import segment_lengths

#: Points sampled along each profile curve (open profiles get two lid points more).
SECTION_POINTS = 16


#: Height of an open profile's lid above the surface, relative to the section's radius (at least).
LID_HEIGHT = 0.5


#: Safety factor on the estimated deviation of the surface from a section's plane.
CLEARANCE_FACTOR = 3.0


def closed_samples(start: ProfileCurve, end: ProfileCurve, count: int) -> tuple[np.ndarray, np.ndarray, bool]:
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


def axis_leans(sections: np.ndarray) -> np.ndarray:
    """``(k,)`` the slope ``du/dv`` of each closed section's axis ``(k, p, 2)``: the line an end
    volume folds it about (:func:`fold_lean`), along which its part
    above the surface is raised (:func:`raised`), and down which
    :meth:`~pipeline.geometry.sweep.chain.Chain.surface_trace` looks for its opening.

    0 (the vertex's normal axis, paper Fig. 6) unless the section leans off that axis by more than
    its own mean width, as a leaned glass or ice blade does (``roll``,
    :meth:`~pipeline.crack.profile.ProfileCurve.leaned`); then its mid-line, the least-squares fit
    of ``u`` against ``v``. A section that keeps the axis inside it keeps the paper's end volume
    and lid, bit for bit."""
    u, v = sections[..., 0], sections[..., 1]
    height = v.max(axis=-1) - v.min(axis=-1)
    dv = v - v.mean(axis=-1, keepdims=True)
    spread = np.einsum("...p,...p->...", dv, dv)
    lean = np.einsum("...p,...p->...", u - u.mean(axis=-1, keepdims=True), dv) / np.where(spread > 0, spread, 1.0)
    mean_width = np.abs(polygon_area(sections)) / np.where(height > 0, height, 1.0)
    leaned = (height > 0) & (np.abs(lean) * height > np.maximum(mean_width, 1e-9 * height))
    return np.where(leaned, lean, 0.0)


def fold_lean(section: np.ndarray) -> float:
    """:func:`axis_leans` of one section ``(p, 2)``.

    Folded about the normal axis, a blade 400 times deeper than wide leaned by 6 degrees is cut
    obliquely by the fold (its deep part lies 40 widths to one side), and the end volume's strips
    cross each other: 58 crossing pairs at the tips of glass/star on issue 9's sphere."""
    return float(axis_leans(section[None])[0])


def with_lid(sections: np.ndarray, clearance: np.ndarray | None = None) -> np.ndarray:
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


def raised(sections: np.ndarray, clearance: np.ndarray, level: np.ndarray | None = None) -> np.ndarray:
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
    leans = axis_leans(sections)
    if leans.any():
        # A leaned blade is raised along its own axis: stretched straight up, its part above the
        # surface would lean less than the rest, and no one line would run inside it.
        rows = leans != 0
        moved = raised[rows, :, 1] - sections[rows, :, 1]
        raised[rows, :, 0] = sections[rows, :, 0] + moved * leans[rows, None]
    return raised


@dataclass(frozen=True)
class _OrientedArc:
    points: np.ndarray
    normals: np.ndarray
    directions: np.ndarray
    start: ProfileCurve
    end: ProfileCurve
    full_length: float  # object units: λ runs 0..1 over the arc's full length


def orient(arc: SkeletonArc, template: CrackTemplate, scale: float, forward: bool) -> _OrientedArc:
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
    a, b, closed = closed_samples(at_zero, at_one, SECTION_POINTS)
    points = (1 - fraction) * a + fraction * b
    if np.allclose(points, points[0]):
        return ProfileCurve.point(*points[0])
    return ProfileCurve._trusted(points, closed)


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
    step = segment_lengths(points)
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
