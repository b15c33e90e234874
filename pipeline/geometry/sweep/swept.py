"""A skeleton's chains swept, every step in order: built, resampled, framed, cut where they turn, roll
or return, unfolded, and kept clear of the object."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace

import numpy as np

from pipeline.crack.template import CrackTemplate
from pipeline.geometry.skeleton import Skeleton
from pipeline.geometry.surface import SurfaceMesh
from pipeline.geometry.sweep.building import chain_of, chain_runs
from pipeline.geometry.sweep.cache import SweepCache
from pipeline.geometry.sweep.chain import VIRTUAL_NODES, Chain
from pipeline.geometry.sweep.clearance import clear_of_object, on_object
from pipeline.geometry.sweep.cuts import cut_chain, ends_on_own_side, split_at_creases, split_at_rolls, split_at_sharp_turns
from pipeline.geometry.sweep.folds import folded_segments, unfold_chain
from pipeline.geometry.sweep.frames import settle_tilts, steady_frames
from pipeline.geometry.sweep.resampling import resample_chain
from pipeline.geometry.sweep.sections import SECTION_POINTS
from pipeline.geometry.sweep.spines import close_spine_pairs, section_spines, spine_reach
from pipeline.geometry.vectors import segment_lengths

#: A chain *returns* to itself where two of its spines (see :func:`section_spines`) come as close as two
#: tubes' at a conflict but lie more than this many times their reaches apart along the chain.
RETURN_ALONG = 2.0


def swept_chains(
    skeleton: Skeleton,
    template: CrackTemplate,
    scale: float,
    resample: bool = True,
    count: int = SECTION_POINTS,
    gaps: dict[int, np.ndarray] | None = None,
    cache: SweepCache | None = None,
    beneath: SurfaceMesh | None = None,
) -> tuple[list[Chain], int, int]:
    """The chains of a skeleton with their sections, resampled and unfolded.

    ``gaps`` and ``beneath`` (the object) are given for a skeleton mapped on a carrier: the gaps
    place the object's surface in each section as mapped, and once the frames are final each
    vertex's gap is measured again down its own normal (:func:`gaps_along_normals`). ``beneath``
    without ``gaps`` is the object the skeleton was mapped on: the lids are raised over vertices
    that resampling left under its surface (:func:`clear_of_object`).

    Returns:
        The chains, the folded segments before resampling, and those left after unfolding.
    """
    chains, raw_folds, folds = [], 0, 0
    virtual = VIRTUAL_NODES + 2**30  # keys of cuts at sharp turns found after resampling
    for run in chain_runs(skeleton, template):
        key = None
        if cache is not None:
            # A chain is the same when its arcs' polylines and end profiles are.
            key = ("chain", resample, count, scale, run.loop, run.start, run.end) + tuple(
                (skeleton.arcs[i].points.tobytes(), forward)
                + template.arc_profiles(skeleton.arcs[i].arc)
                + ((gaps[i].tobytes(),) if gaps is not None else ())
                for i, forward in run.steps
            )
            key = key + (virtual,)
            hit = cache.get(key)
            if hit is not None:
                pieces, chain_raw, chain_folds, used = hit
                chains.extend(pieces)
                virtual += used
                raw_folds, folds = raw_folds + chain_raw, folds + chain_folds
                continue
        chain = chain_of(run, skeleton, template, scale, count, gaps)
        chain_raw = folded_segments(chain)
        chain_folds = chain_raw
        pieces = [chain]
        if resample:
            # Creases first (on the skeleton as mapped, before merging smears them), then each
            # side resampled, its frames steadied and its tilts refined, then cut at sharp turns
            # and where it comes back beside itself.
            sides = split_at_creases(chain, virtual)
            virtual += len(sides)
            pieces = []
            for side in sides:
                smooth = settle_tilts(steady_frames(ends_on_own_side(resample_chain(side))))
                cut = split_at_sharp_turns(smooth, virtual)
                virtual += len(cut)
                cut, virtual = _cut_each(cut, split_where_it_returns, virtual)
                if len(cut) > 1:
                    # A cut piece's end ring faces along its own last segment, not across the
                    # turn: the frames carried over the turn then roll against it, so each piece's
                    # frames are carried again from its own start.
                    cut = [settle_tilts(steady_frames(piece)) for piece in cut]
                # Last, with the frames final: cut where a frame is set back onto the normal.
                cut, virtual = _cut_each(cut, split_at_rolls, virtual)
                pieces.extend(cut)
            unfolded = [unfold_chain(piece) for piece in pieces]
            pieces = [piece for piece, _ in unfolded]
            chain_folds = sum(left for _, left in unfolded)
        if beneath is not None and gaps is not None:
            pieces = [on_object(piece, beneath) for piece in pieces]
        # A piece of no length (a walk that arrived where it started) carves nothing.
        pieces = [
            piece
            for piece in pieces
            if piece.loop or len(piece.points) > 1 and float(segment_lengths(piece.points).sum()) > 1e-12 * max(1.0, scale)
        ]
        chains.extend(pieces)
        raw_folds, folds = raw_folds + chain_raw, folds + chain_folds
        if cache is not None:
            cache.put(key, (pieces, chain_raw, chain_folds, virtual - key[-1]))
    if beneath is not None and gaps is None:
        chains = clear_of_object(chains, beneath)  # all chains' rays in one call: each call looks over the whole crack
    return contracted(chains), raw_folds, folds


def _cut_each(chains: list[Chain], cut: Callable[[Chain, int], list[Chain]], key: int) -> tuple[list[Chain], int]:
    """Every chain cut by ``cut(chain, first_key)``, in order, each taking its node keys from
    ``key`` on; returns the pieces and the next free key (one per piece returned, as many as the
    cuts can use)."""
    pieces: list[Chain] = []
    for chain in chains:
        cut_pieces = cut(chain, key)
        pieces.extend(cut_pieces)
        key += len(cut_pieces)
    return pieces, key


def split_where_it_returns(chain: Chain, first_key: int) -> list[Chain]:
    """The chain cut until no piece returns to itself: where a crack winds round a thin part of
    the object (a leg) and comes back beside its own path, the tube of one chain crosses itself
    there. Cut, the two passes are
    tubes of different pieces, which :func:`joined_volume` unites like any two tubes that come
    close (see :func:`conflicting_pairs`).

    Args:
        chain: a resampled chain.
        first_key: node key for the first cut; the next take the following integers, no more
            of them than pieces are returned.
    """
    pending, pieces, key = [chain], [], first_key
    while pending:
        piece = pending.pop()
        cut = _return_cut(piece)
        if cut is None:
            pieces.append(piece)
        elif piece.loop:
            pending.append(piece.opened_at(cut, key))
            key += 1
        else:
            first, second = cut_chain(piece, [cut], {cut: key})
            key += 1
            pending.extend([second, first])  # the first piece is taken next: pieces stay in order
    return pieces


def _return_cut(chain: Chain) -> int | None:
    """The vertex to cut ``chain`` at where it returns to itself (see
    :func:`split_where_it_returns`): the one halfway along between the closest return's two
    spines (a loop: where the return starts, opening it); None where it does not return."""
    count = len(chain.points)
    if count < 3:
        return None
    top, bottom, half, along = section_spines(chain, along=True)
    reach = spine_reach(top, bottom, half)
    steps = segment_lengths(chain.points)
    length = float(steps.sum()) + (float(np.linalg.norm(chain.points[0] - chain.points[-1])) if chain.loop else 0.0)
    if length <= RETURN_ALONG * 2.0 * float(reach.min()):
        return None  # too short to come back to itself

    def along_gap(i: np.ndarray, j: np.ndarray) -> np.ndarray:
        gap = along[j] - along[i]
        return np.minimum(gap, length - gap) if chain.loop else gap

    i, j = close_spine_pairs(top, bottom, half, lambda i, j: along_gap(i, j) > RETURN_ALONG * (reach[i] + reach[j]))
    if len(i) == 0:
        return None
    closest = int(np.lexsort((j, i, along_gap(i, j)))[0])  # the tightest return (ties: the first along)
    vertex_along = np.concatenate([[0.0], np.cumsum(steps)])
    if chain.loop:
        return int(np.argmin(np.abs(vertex_along - along[i[closest]])))
    inside = np.flatnonzero((vertex_along > along[i[closest]]) & (vertex_along < along[j[closest]]))
    inside = inside[(inside > 0) & (inside < count - 1)]
    if len(inside) == 0:
        return None
    halfway = 0.5 * (along[i[closest]] + along[j[closest]])
    return int(inside[np.argmin(np.abs(vertex_along[inside] - halfway))])


#: A chain shorter than this share of its widest section's radius is a section turning in place
#: (its tube can only cross itself): it is dropped and its two end nodes become one.
DEGENERATE_SHARE = 0.01


def contracted(chains: list[Chain]) -> list[Chain]:
    """``chains`` without those of (almost) no length, the nodes at their two ends identified.

    On the cube's corner the walk steps round the vertex: pieces 3e-8 long between cuts, whose
    sections (1.5e-4 across) turn 25 degrees over them, crossed themselves 72 times each. The
    chains that met them there meet at the node that is left (the smaller key: a pattern node
    before a cut's), so they still join in one junction.
    """
    short = {
        i
        for i, chain in enumerate(chains)
        if not chain.loop
        and len(chain.points) > 0
        and float(segment_lengths(chain.points).sum()) < DEGENERATE_SHARE * float(chain.radii.max())
    }
    if not short:
        return chains
    parent: dict[int, int] = {}

    def find(key: int) -> int:
        while parent.get(key, key) != key:
            key = parent[key]
        return key

    for i in sorted(short):
        a, b = chains[i].start, chains[i].end
        if a >= 0 and b >= 0:  # (a negative key is a stop on an open boundary, shared by many)
            ra, rb = find(a), find(b)
            if ra != rb:
                parent[max(ra, rb)] = min(ra, rb)
    return [
        replace(
            chain,
            start=find(chain.start) if chain.start >= 0 else chain.start,
            end=find(chain.end) if chain.end >= 0 else chain.end,
        )
        for i, chain in enumerate(chains)
        if i not in short
    ]
