"""Where a chain is cut into pieces: at creases, sharp turns and rolls (a thin section set back onto
the normal in one step), and its ends turned to face their own side."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from pipeline.geometry.sweep.building import SHARP_TURN
from pipeline.geometry.sweep.chain import Chain
from pipeline.geometry.vectors import cross, lengths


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
        pieces = cut_chain(opened, sorted(rest), {position: first_key + 1 + k for k, position in enumerate(sorted(rest))})
        keys = {first_key} | {first_key + 1 + k for k in range(len(rest))}
    else:
        pieces = cut_chain(chain, cuts, {c: first_key + k for k, c in enumerate(cuts)})
        keys = {first_key + k for k in range(len(cuts))}
    return [_facing_own_side(piece, piece.start in keys, piece.end in keys) for piece in pieces]


def ends_on_own_side(chain: Chain) -> Chain:
    """The chain with an end's normal taken from its neighbour where the two are more than
    :data:`SHARP_TURN` degrees apart: a node on a tip or a crease (all its chains share one vertex
    normal), or merged vertices whose mean normal has turned away from the end's (a blade rolled
    that far over one segment twists into itself)."""
    if chain.loop or len(chain.points) < 2:
        return chain
    cosines = np.einsum("ij,ij->i", chain.normals[[0, -1]], chain.normals[[1, -2]])
    at_start, at_end = (cosines < math.cos(math.radians(SHARP_TURN))).tolist()
    return _facing_own_side(chain, at_start, at_end)


def _facing_own_side(chain: Chain, at_start: bool, at_end: bool) -> Chain:
    """The chain with the normal at a crease end taken from its neighbour on its own side: the
    vertex normal on the crease is an average of both sides' (45 degrees off each on a cube), and a
    deep thin section rolled from it to its side's normal over one short segment twists into
    itself."""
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
    product = lengths(before) * lengths(after)
    cosine = np.einsum("ij,ij->i", before, after) / np.where(product > 0, product, 1.0)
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
        return cut_chain(opened, sorted(cuts), keys)
    return cut_chain(chain, sorted(int(v) for v in sharp), keys)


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
    return turned / np.maximum(lengths(turned, keepdims=True), 1e-300)


def segment_rolls(chain: Chain) -> np.ndarray:
    """``(k - 1,)`` degrees each segment's end frame is rolled, about its direction of travel,
    against the start frame carried over the segment (a loop's closing segment is not included)."""
    if len(chain.points) < 2:
        return np.zeros(0)
    carried = _carried(chain.normals[:-1], chain.directions[:-1], chain.directions[1:])
    side = cross(chain.directions[1:], chain.normals[1:])
    return np.degrees(np.arctan2(np.einsum("ij,ij->i", carried, side), np.einsum("ij,ij->i", carried, chain.normals[1:])))


def split_at_rolls(chain: Chain, first_key: int) -> list[Chain]:
    """The chain cut where its frame rolls more than :data:`ROLL_CUT` degrees over one segment.

    :func:`steady_frames` lets a thin section's frame drift off the surface normal, and once it is
    more than a right angle off sets it back in one step. The strip over that step joins two rings
    rolled about 90 degrees against each other: on a blade far deeper than wide its two walls
    cross. Cut there, the piece before ends in the frame it arrived with, the piece after starts
    in the frame set back, and the two meet at the cut vertex like the tubes of an n-ary node
    (:func:`pipeline.geometry.cutter.joined_volume` unites them): the section turns in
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


def cut_chain(chain: Chain, cuts: list[int], keys: dict[int, int]) -> list[Chain]:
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
