"""Tubes: a chain's rings joined by strips, with end volumes (paper, Fig. 6: domes, apexes, flat caps),
or the convex hulls of its sweep's steps where the tube would cross itself."""

from __future__ import annotations

import math
from dataclasses import dataclass

import manifold3d
import numpy as np

from pipeline.geometry.sweep.chain import Chain
from pipeline.geometry.sweep.sections import fold_lean
from pipeline.geometry.vectors import cross, segment_lengths

#: Rings of each end dome.
DOME_RINGS = 2


#: Angle (degrees) the end dome sweeps before its flat cap.
DOME_ANGLE = 75.0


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


def _dome(
    point: np.ndarray, normal: np.ndarray, direction: np.ndarray, section: np.ndarray, forward: float, lean: float
) -> list[np.ndarray]:
    """Rings of the end volume beyond a chain end, ordered away from the chain: ``(p, 3)`` each.

    The section keeps the end ring's frame (``normal``, ``direction``) and is swept ``forward``
    (+1 beyond the end, -1 before the start) along ``direction``, folded about the line
    ``u = lean v`` (the section's :func:`fold_lean`)."""
    across = cross(normal, direction)
    u, v = section[:, 0], section[:, 1]
    base = u - lean * v if lean else u
    reach = np.abs(base)
    sweep = forward * direction
    rings = []
    for j in range(1, DOME_RINGS + 1):
        phi = np.radians(DOME_ANGLE) * j / DOME_RINGS
        folded = base * np.cos(phi) + lean * v if lean else u * np.cos(phi)
        rings.append(point + np.outer(folded, across) - np.outer(v, normal) + np.outer(reach * np.sin(phi), sweep))
    return rings


def _cap(section: np.ndarray, phi: float, lean: float) -> np.ndarray:
    """Triangles ``(t, 3)`` over a ring's points, counter-clockwise in its (u, v) plane (as
    :func:`_dome` folded it by ``phi`` about ``u = lean v``; unfolded when ``phi`` is 0)."""
    lean = lean if phi else 0.0
    u, v = section[:, 0], section[:, 1]
    folded = (u - lean * v) * np.cos(phi) + lean * v if lean else u * np.cos(phi)
    flat = np.column_stack([folded, v])
    return np.asarray(manifold3d.triangulate([flat]), dtype=np.int64).reshape(-1, 3)


def _fold_reach(section: np.ndarray, lean: float) -> float:
    """How far an end volume reaches beyond its ring: the section's largest distance from its fold
    line ``u = lean v``."""
    return float(np.abs(section[:, 0] - lean * section[:, 1] if lean else section[:, 0]).max())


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
        leans: the :func:`fold_lean` of the first and the last section (0 for a loop).
    """

    start: str
    end: str
    dropped: tuple[bool, bool]
    rings: np.ndarray
    start_rings: int
    end_rings: int
    body_span: slice
    apexes: tuple[np.ndarray | None, np.ndarray | None]
    leans: tuple[float, float]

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
    leans = (0.0, 0.0) if chain.loop else (fold_lean(chain.sections[0]), fold_lean(chain.sections[-1]))
    if not chain.loop and (start == "dome" or end == "dome"):
        # A piece shorter than its end volumes reach would fold them into each other: flat ends.
        length = float(segment_lengths(chain.points).sum())
        reach = math.sin(math.radians(DOME_ANGLE)) * (
            _fold_reach(chain.sections[0], leans[0]) + _fold_reach(chain.sections[-1], leans[1])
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
            start_rings = _dome(chain.points[0], chain.normals[0], chain.directions[0], chain.sections[0], -1.0, leans[0])[::-1]
        if end == "dome":
            end_rings = _dome(chain.points[-1], chain.normals[-1], chain.directions[-1], chain.sections[-1], 1.0, leans[1])
    apex_start = not chain.loop and start == "apex"
    apex_end = not chain.loop and end == "apex"
    body_span = slice(1 if apex_start else 0, len(rings) - (1 if apex_end else 0))
    all_rings = start_rings + rings[body_span] + end_rings
    apexes = (
        chain.points[0] - chain.sections[0, 0, 1] * chain.normals[0] if apex_start else None,
        chain.points[-1] - chain.sections[-1, 0, 1] * chain.normals[-1] if apex_end else None,
    )
    return _TubeLayout(start, end, dropped, np.stack(all_rings), len(start_rings), len(end_rings), body_span, apexes, leans)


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
            cap = _cap(chain.sections[0], phi if start == "dome" else 0.0, layout.leans[0])
            faces.append(cap)
            caps.append(np.full(len(cap), 2 if dropped[0] else (1 if start == "cap" else 0)))
        if apex_end:
            vertices.append(layout.apexes[1][None])
            faces.append(np.column_stack([np.full(p, extra), last + j, last + i]))
            caps.append(np.zeros(p, dtype=np.int8))
        elif end in ("dome", "cap", "flat"):
            cap = _cap(chain.sections[-1], phi if end == "dome" else 0.0, layout.leans[1])[:, ::-1] + last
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
