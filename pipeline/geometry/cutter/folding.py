"""Tubes that cross themselves: the exact check of the suspect chains (rings out of order, sharp
turns), and the union of convex hulls built instead."""

from __future__ import annotations

from dataclasses import dataclass

import manifold3d
import numpy as np
from scipy.spatial import cKDTree

from pipeline.geometry.cutter.solid import union_mesh
from pipeline.geometry.solid_check import crossing_pairs
from pipeline.geometry.sweep.cache import SweepCache
from pipeline.geometry.sweep.chain import Chain
from pipeline.geometry.sweep.spines import close_spine_pairs, section_spines
from pipeline.geometry.sweep.tubes import TubeMesh, swept_hulls, tube_mesh
from pipeline.geometry.vectors import lengths

#: Chains whose frames turn more than this between two vertices (degrees) have their tubes checked
#: for crossing themselves (see :func:`folding_chains`).
TURN_CHECK = 30.0


@dataclass(frozen=True)
class Piece:
    """A piece of a chain: a body between cuts, a stub at a junction, or a whole chain.

    Attributes:
        start, end: end kinds when built alone (``open`` at a cut, None for the default).
        nodes: the junction nodes it touches.
        anchor: the junction node whose union it belongs to by design (None for a body).
    """

    chain: Chain
    start: str | None
    end: str | None
    nodes: frozenset
    anchor: int | None
    what: str
    source: int = -1  # the chain it is a piece of
    hulls: bool = False  # built as hull_tube, not tube_mesh


def conflicting_pairs(pieces: list[Piece]) -> list[tuple[int, int]]:
    """Pairs of pieces whose tubes may touch without sharing a junction: two pieces conflict
    where spines of theirs (see :func:`section_spines`) come within :data:`SEPARATION` times the sum of
    their half widths of each other."""
    tops, bottoms, halves, owners = [], [], [], []
    for k, piece in enumerate(pieces):
        top, bottom, half = section_spines(piece.chain)
        tops.append(top)
        bottoms.append(bottom)
        halves.append(half)
        owners.append(np.full(len(top), k))
    top, bottom, half, owner = (np.concatenate(tops), np.concatenate(bottoms), np.concatenate(halves), np.concatenate(owners))
    i, j = close_spine_pairs(top, bottom, half, lambda i, j: owner[i] != owner[j])
    found = set()
    for a, b in zip(owner[i].tolist(), owner[j].tolist()):
        if pieces[a].source == pieces[b].source:
            continue  # pieces of one chain meet at their shared rings only
        if pieces[a].nodes & pieces[b].nodes:
            continue  # designed neighbours at a shared junction: the trim keeps them apart
        if pieces[a].anchor is not None and pieces[a].anchor == pieces[b].anchor:
            continue
        found.add((min(a, b), max(a, b)))
    return sorted(found)


def cached_tube(cache: SweepCache | None, chain: Chain, start: str | None, end: str | None, hulls: bool = False) -> TubeMesh:
    """:func:`tube_mesh` (or :func:`hull_tube` with ``hulls``) of a chain, from ``cache`` when it was built before."""
    build = hull_tube if hulls else tube_mesh
    if cache is None:
        return build(chain, start, end)
    key = (
        "hulls" if hulls else "tube",
        chain.points.tobytes(),
        chain.sections.tobytes(),
        chain.normals.tobytes(),
        chain.loop,
        start,
        end,
    )
    hit = cache.get(key)
    if hit is None:
        hit = build(chain, start, end)
        cache.put(key, hit)
    return hit


def folding_chains(chains: list[Chain], cache: SweepCache | None = None) -> set[int]:
    """The chains whose tubes (:func:`tube_mesh`, end volumes included) cross themselves.

    Exact (:func:`pipeline.geometry.solid_check.crossing_pairs`) on the suspects only: chains
    with two rings within reach of each other out of order (:func:`_rings_out_of_order`) or with
    consecutive frames turned more than :data:`TURN_CHECK` (on the carves measured, every tube
    that crossed itself was a suspect: docs/explanation/carving-volumes.md).

    Args:
        chains: swept chains.
        cache: verdicts of chains checked before (a growing crack's frames).
    """
    suspects = sorted(_rings_out_of_order(chains) | _sharp_turns(chains))
    verdicts: dict[int, bool] = {}
    unchecked = []
    for index in suspects:
        chain = chains[index]
        key = ("folds", chain.points.tobytes(), chain.sections.tobytes(), chain.normals.tobytes(), chain.loop)
        hit = cache.get(key) if cache is not None else None
        if hit is None:
            unchecked.append((index, key))
        else:
            verdicts[index] = hit
    if unchecked:
        # One check for all of them: each tube is a part, and only crossings within a part count.
        tubes = [tube_mesh(chains[index]) for index, _ in unchecked]
        offsets = np.cumsum([0] + [len(tube.vertices) for tube in tubes])
        vertices = np.concatenate([tube.vertices for tube in tubes])
        faces = np.concatenate([tube.faces + offset for tube, offset in zip(tubes, offsets)])
        parts = np.concatenate([np.full(len(tube.faces), k) for k, tube in enumerate(tubes)])
        folded = set(crossing_pairs(vertices, faces, parts).folded_parts().tolist())
        for k, (index, key) in enumerate(unchecked):
            verdicts[index] = k in folded
            if cache is not None:
                cache.put(key, k in folded)
    return {index for index, folds in verdicts.items() if folds}


def _rings_out_of_order(chains: list[Chain]) -> set[int]:
    """Chains with two rings ``i`` before ``j`` closer than their radii together where ring ``j``
    is not wholly ahead of ring ``i``'s plane, or ring ``i`` not wholly behind ``j``'s (planes
    through the skeleton points, across the directions). A tube that folds back between rings
    (deeper than it bends, neighbours or not) has such a pair; one twisted inside a strip or at
    an end volume may not (see :func:`_sharp_turns`)."""
    if not chains:
        return set()
    rings = np.concatenate([chain.rings() for chain in chains])
    points = np.concatenate([chain.points for chain in chains])
    directions = np.concatenate([chain.directions for chain in chains])
    radii = np.concatenate([chain.radii for chain in chains])
    owner = np.concatenate([np.full(len(chain.points), c) for c, chain in enumerate(chains)])
    index = np.concatenate([np.arange(len(chain.points)) for chain in chains])
    size = np.concatenate([np.full(len(chain.points), len(chain.points)) for chain in chains])
    loop = np.concatenate([np.full(len(chain.points), chain.loop) for chain in chains])
    pairs = cKDTree(points).query_pairs(2.0 * float(radii.max()), output_type="ndarray")
    if len(pairs) == 0:
        return set()
    a, b = pairs[:, 0], pairs[:, 1]
    near = (owner[a] == owner[b]) & (lengths(points[a] - points[b]) < radii[a] + radii[b])
    a, b = a[near], b[near]
    # a before b along the chain (round a loop, the shorter way).
    offset = index[b] - index[a]
    swap = (offset < 0) ^ (loop[a] & (np.abs(offset) > size[a] / 2))
    a, b = np.where(swap, b, a), np.where(swap, a, b)
    ahead = np.einsum("jpk,jk->jp", rings[b] - points[a][:, None], directions[a]).min(axis=1)
    behind = np.einsum("jpk,jk->jp", rings[a] - points[b][:, None], directions[b]).max(axis=1)
    return set(np.unique(owner[a[(ahead <= 0) | (behind >= 0)]]).tolist())


def _sharp_turns(chains: list[Chain]) -> set[int]:
    """Chains whose direction or normal turns more than :data:`TURN_CHECK` between two vertices
    (a short chain turning sharply can cross itself with every pair of rings in order)."""
    limit = np.cos(np.radians(TURN_CHECK))
    turned = set()
    for c, chain in enumerate(chains):
        if len(chain.points) < 2:
            continue
        d, n = chain.directions, chain.normals
        if min(float(np.einsum("ij,ij->i", d[1:], d[:-1]).min()), float(np.einsum("ij,ij->i", n[1:], n[:-1]).min())) < limit:
            turned.add(c)
    return turned


def hull_tube(chain: Chain, start: str | None = None, end: str | None = None) -> TubeMesh:
    """A chain's tube as the union of the convex hulls of its sweep's steps (:func:`swept_hulls`):
    a valid solid however the sweep folds."""
    hulls = [
        manifold3d.Manifold.hull_points(np.ascontiguousarray(points, dtype=np.float64))
        for points in swept_hulls(chain, start, end)
    ]
    vertices, faces, _ = union_mesh(hulls, "the union of a tube's hulls")
    none = np.zeros(0, dtype=np.int64)
    return TubeMesh(vertices, faces, np.zeros(len(faces), dtype=bool), (none, none))
