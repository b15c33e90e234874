"""A chain: a maximal run of skeleton arcs through binary nodes, with its cross sections in their
frames (paper, Section 3.2), and the operations that make new chains from old (relevel, interpolate,
join, subdivide)."""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from pipeline.geometry.sweep.sections import axis_leans
from pipeline.geometry.vectors import cross, lengths, segment_lengths

#: Node keys from here on name the places where chains are cut at sharp turns (pattern nodes are
#: below): the chain ends there are joined like those at an n-ary node.
VIRTUAL_NODES = 2**40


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
            steps = segment_lengths(self.points) if len(self.points) else np.zeros(0)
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
        return lengths(self.sections, axis=2).max(axis=1)

    @property
    def binormals(self) -> np.ndarray:
        return cross(self.normals, self.directions)

    def surface_trace(self, spacing: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Points where the middle of each section meets the object's surface, at most
        ``spacing`` apart along every segment (midpoints of equal steps, so no point falls on a
        ring), with the directions up each section's axis there and the section's span across it
        there: ``(j, 3)`` each. The axis is the normal, or a leaned section's mid-line
        (:func:`~pipeline.geometry.sweep.sections.axis_leans`), so that a ray down it from above
        stays inside a leaned blade wherever the surface is; the span is the binormal times the
        section's width where it crosses the surface.

        Between two vertices a tube is the straight blend of their rings, so these points lie
        inside the tube however thin it is (a glass crack is 4e-5 of its scale wide), up to how
        far its walls' triangles bow off that blend (a fraction of its width; see
        :func:`~pipeline.geometry.sweep.frames.steady_frames`).
        """
        low, high, found = surface_crossings(self.sections, self.levels)
        u = self.sections[..., 0]
        low, high = np.where(found, low, u.min(axis=1)), np.where(found, high, u.max(axis=1))  # not reached: its extent
        base = self.points + (0.5 * (low + high))[:, None] * self.binormals - self.levels[:, None] * self.normals
        leans = axis_leans(self.sections)
        axes = self.normals - leans[:, None] * self.binormals if leans.any() else self.normals
        widths, across = (high - low)[:, None], self.binormals
        if self.loop and len(base) > 1:
            base, axes, widths, across = (np.concatenate([a, a[:1]]) for a in (base, axes, widths, across))
        if len(base) < 2:
            return np.zeros((0, 3)), np.zeros((0, 3)), np.zeros((0, 3))
        steps = np.maximum(np.ceil(segment_lengths(base) / spacing).astype(np.int64), 1)
        segment, rank = segment_steps(steps)
        t = ((rank + 0.5) / steps[segment])[:, None]
        points = (1 - t) * base[segment] + t * base[segment + 1]
        return (
            points,
            _unit_blend(axes, segment, t),
            _unit_blend(across, segment, t) * ((1 - t) * widths[segment] + t * widths[segment + 1]),
        )

    def rings(self) -> np.ndarray:
        """``(k, p, 3)`` the sections placed in their frames."""
        u, v = self.sections[..., :1], self.sections[..., 1:]
        return self.points[:, None, :] + u * self.binormals[:, None, :] - v * self.normals[:, None, :]


def _unit_blend(vectors: np.ndarray, segment: np.ndarray, t: np.ndarray) -> np.ndarray:
    """``(j, 3)`` unit blends of ``vectors[segment]`` and ``vectors[segment + 1]`` by ``t`` ``(j, 1)``."""
    blended = (1 - t) * vectors[segment] + t * vectors[segment + 1]
    length = lengths(blended, keepdims=True)
    return blended / np.where(length > 0, length, 1.0)


def surface_crossings(sections: np.ndarray, levels: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Where each closed section ``(k, p, 2)`` crosses its surface line ``v = levels`` ``(k,)``:
    the least and the greatest ``u`` there and whether it crosses at all, ``(k,)`` each (``inf``
    and ``-inf`` where it does not). An edge crosses when one end is at or above the line and the
    other below it, so a vertex that only touches the line is no crossing.

    A leaned blade (``roll``) crosses the surface 40 of its widths from the middle of its extent,
    which lies half its depth down the lean: a ray down from there misses the blade."""
    u, v = sections[..., 0], sections[..., 1] - levels[:, None]
    u_next, v_next = np.roll(u, -1, axis=-1), np.roll(v, -1, axis=-1)
    crosses = (v <= 0) != (v_next <= 0)
    t = np.where(crosses, v / np.where(crosses, v - v_next, 1.0), 0.0)
    at = u + t * (u_next - u)
    low = np.where(crosses, at, np.inf).min(axis=-1)
    high = np.where(crosses, at, -np.inf).max(axis=-1)
    return low, high, crosses.any(axis=-1)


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
    size = lengths(normals, keepdims=True)
    normals = np.where(size > 1e-12, normals / np.where(size > 1e-12, size, 1.0), chain.normals[a])
    directions = w0 * chain.directions[a] + w1 * chain.directions[b]
    directions -= np.einsum("ij,ij->i", directions, normals)[:, None] * normals
    size = lengths(directions, keepdims=True)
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


def subdivided(chain: Chain, pieces: np.ndarray) -> Chain:
    """Each segment ``i`` of an open chain cut into ``pieces[i]`` equal steps (new vertices are
    plain interpolations; the chain's own vertices are kept exactly)."""
    segment, rank = segment_steps(pieces)  # the segment each output vertex starts in
    lam = rank / pieces[segment]
    return joined([interpolated(chain, segment, segment + 1, lam), chain.taken(slice(-1, None))])
