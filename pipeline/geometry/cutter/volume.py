"""The carving volume (paper, Section 3.3): the whole crack as one valid closed mesh, subtracted once."""

from __future__ import annotations

import numpy as np

from pipeline.crack.template import CrackTemplate
from pipeline.geometry.cutter.folding import Piece, cached_tube, conflicting_pairs, folding_chains
from pipeline.geometry.cutter.junctions import (
    End,
    Groups,
    assemble,
    cut_index,
    junction_solids,
    trim_distance,
    union_of_whole_tubes,
)
from pipeline.geometry.cutter.solid import GLUE_RETRIES, CarvingVolume
from pipeline.geometry.skeleton import Skeleton
from pipeline.geometry.surface import SurfaceMesh
from pipeline.geometry.sweep.cache import SweepCache
from pipeline.geometry.sweep.chain import Chain
from pipeline.geometry.sweep.sections import SECTION_POINTS
from pipeline.geometry.sweep.swept import swept_chains
from pipeline.geometry.sweep.tubes import TubeMesh, end_kind


def carving_volume(
    skeleton: Skeleton,
    template: CrackTemplate,
    scale: float,
    resample: bool = True,
    count: int = SECTION_POINTS,
    cache: SweepCache | None = None,
    gaps: dict[int, np.ndarray] | None = None,
    beneath: SurfaceMesh | None = None,
) -> CarvingVolume:
    """Sweep the template's profiles along ``skeleton`` and join them into one cutter.

    Args:
        skeleton: the pattern on the surface.
        template: the template that was mapped.
        scale: object units per pattern unit.
        resample: apply the paper's adaptive resampling (Section 3.4) and unfold sharp turns.
        count: points per profile sample.
        cache: kept by the caller across the frames of a sequence: chains and junction solids
            that have stopped changing are built once, not once per frame.
        gaps: per skeleton arc, the depth of the object's surface below each skeleton point (a
            skeleton mapped on a carrier), see :func:`pipeline.geometry.carrier.surface_gaps`.
        beneath: the object: under the carrier (with ``gaps``), or the one mapped on; see
            :func:`swept_chains`.
    """
    chains, raw_folds, folds = swept_chains(skeleton, template, scale, resample, count, gaps, cache, beneath)
    return joined_volume(chains, cache, folds, raw_folds)


def joined_volume(chains: list[Chain], cache: SweepCache | None = None, folds: int = 0, raw_folds: int = 0) -> CarvingVolume:
    """The chains' tubes joined into one cutter: junction solids where chain ends meet (see the
    module docstring).

    Args:
        chains: swept chains (:func:`swept_chains`), or those of a growing crack at one time
            (:func:`pipeline.geometry.propagation.grown_chains`).
        cache: see :func:`carving_volume`.
        folds, raw_folds: recorded in the result.
    """
    if not chains:
        return CarvingVolume.empty()
    # A retry (below) redoes only the unions whose members changed: the rest come from the cache.
    cache = SweepCache() if cache is None else cache
    junction_nodes, cut = junction_cuts(chains)
    folding = folding_chains(chains, cache)
    pieces = chain_pieces(chains, cut, set(junction_nodes), folding)
    groups, conflicts = piece_groups(pieces)
    retries = 0
    for _ in range(GLUE_RETRIES + 1):
        members: dict[object, list[int]] = {}
        for k in range(len(pieces)):
            members.setdefault(groups.find(("piece", k)), []).append(k)
        bodies: list[tuple[TubeMesh, int]] = []
        united: list[list[tuple[TubeMesh, str]]] = []
        united_members: list[list[int]] = []
        for ks in members.values():
            if len(ks) == 1 and pieces[ks[0]].anchor is None and not pieces[ks[0]].hulls:
                piece = pieces[ks[0]]
                bodies.append((cached_tube(cache, piece.chain, piece.start, piece.end), ks[0]))
                continue
            group = []
            for k in ks:
                piece = pieces[k]
                # Inside a union an open end is capped (tagged): the union keeps the ring for gluing.
                start = "cap" if piece.start == "open" else piece.start
                end = "cap" if piece.end == "open" else piece.end
                group.append((cached_tube(cache, piece.chain, start, end, piece.hulls), piece.what))
            united.append(group)
            united_members.append(ks)
        junction_meshes = junction_solids(united, cache)
        vertices, faces, parts, tubes, bad_parts = assemble(bodies, junction_meshes)
        if not bad_parts:
            return CarvingVolume(
                vertices,
                faces,
                parts,
                tuple(chains),
                folds,
                raw_folds,
                len(junction_nodes),
                0,
                tubes,
                len(conflicts),
                retries,
                len(folding),
            )
        # Where a union cut into a ring it should have kept (another piece reached the cap), the
        # bodies glued there join the union instead, and it is done again.
        retries += 1
        rejoin_bad_parts(groups, pieces, bodies, united_members, bad_parts)
    vertices, faces, parts = union_of_whole_tubes(chains, folding)
    return CarvingVolume(
        vertices, faces, parts, tuple(chains), folds, raw_folds, len(junction_nodes), 1, (), len(conflicts), retries, len(folding)
    )


def junction_cuts(chains: list[Chain]) -> tuple[list[int], dict[tuple[int, bool], int]]:
    """The nodes where two or more chain ends meet (they get a junction), and where each of those
    ends is cut: ``(chain, at_start) -> index of the cut vertex``. (A node of the whole pattern
    has one end, or three or more: chains run on through binary nodes. Two ends meet at a node of
    a growing crack whose other chains have not arrived yet, and at cuts.)"""
    ends_at: dict[int, list[End]] = {}
    for index, chain in enumerate(chains):
        if chain.loop:
            continue
        ends_at.setdefault(chain.start, []).append(End(index, True))
        ends_at.setdefault(chain.end, []).append(End(index, False))
    junction_nodes = [node for node, ends in ends_at.items() if node >= 0 and len(ends) >= 2]
    cut: dict[tuple[int, bool], int] = {}
    for node in junction_nodes:
        trim = trim_distance(ends_at[node], chains)
        for end in ends_at[node]:
            cut[(end.chain, end.at_start)] = cut_index(chains[end.chain], end.at_start, trim)
    return junction_nodes, cut


def chain_pieces(chains: list[Chain], cut: dict[tuple[int, bool], int], at_junctions: set[int], folding: set[int]) -> list[Piece]:
    """Each chain as the pieces its tube is built from: whole (no junction, or too short to leave
    its junctions), as hulls (its tube crosses itself), or a body between its cuts and a stub at
    each cut end, anchored to that end's junction.

    Args:
        cut: ``(chain, at_start) -> index of the cut vertex`` at each chain end that meets a junction.
        at_junctions: the nodes that get a junction solid.
        folding: the chains whose tubes cross themselves (:func:`folding_chains`).
    """
    pieces: list[Piece] = []
    for index, chain in enumerate(chains):
        last = len(chain.points) - 1
        if index in folding:
            # Its tube crosses itself: the chain is swept whole as hulls (see hull_tube), united
            # with the junctions at its ends, where it is not cut.
            nodes = frozenset(n for n in (chain.start, chain.end) if n in at_junctions and not chain.loop)
            pieces.append(
                Piece(chain, None, None, nodes, min(nodes) if nodes else None, f"chain {index}'s hulls", index, hulls=True)
            )
            continue
        first_cut, last_cut = cut.get((index, True)), cut.get((index, False))
        start_at = first_cut if first_cut is not None else 0
        end_at = last - last_cut if last_cut is not None else last
        if first_cut is None and last_cut is None:
            pieces.append(Piece(chain, None, None, frozenset(), None, f"chain {index}", index))
            continue
        nodes = frozenset(n for n, c in ((chain.start, first_cut), (chain.end, last_cut)) if c is not None)
        if end_at - start_at < 1:
            # Too short to leave its junctions: part of them whole (and their unions become one).
            pieces.append(Piece(chain, None, None, nodes, min(nodes), f"chain {index}", index))
            continue
        body = chain.piece(start_at, end_at)
        pieces.append(
            Piece(
                body,
                "open" if first_cut is not None else None,
                "open" if last_cut is not None else None,
                nodes,
                None,
                f"chain {index} body",
                index,
            )
        )
        if first_cut is not None:
            stub = chain.piece(0, start_at)
            pieces.append(
                Piece(stub, end_kind(stub, True), "cap", frozenset([chain.start]), chain.start, f"chain {index} start", index)
            )
        if last_cut is not None:
            stub = chain.piece(end_at, last)
            pieces.append(
                Piece(stub, "cap", end_kind(stub, False), frozenset([chain.end]), chain.end, f"chain {index} end", index)
            )
    return pieces


def piece_groups(pieces: list[Piece]) -> tuple[Groups, list[tuple[int, int]]]:
    """The groups of pieces united into one solid, and the pairs of pieces that come close.

    Each junction node with the pieces anchored to it; whole chains join their nodes' groups;
    pieces whose tubes come close to each other (not by design at a shared junction) too.
    """
    groups = Groups()
    for k, piece in enumerate(pieces):
        if piece.anchor is not None:
            for node in piece.nodes:
                groups.join(("node", node), ("node", piece.anchor))
            groups.join(("piece", k), ("node", piece.anchor))
        else:
            groups.find(("piece", k))
    conflicts = conflicting_pairs(pieces)
    for a, b in conflicts:
        groups.join(("piece", a), ("piece", b))
    return groups, conflicts


def rejoin_bad_parts(
    groups: Groups, pieces: list[Piece], bodies: list[tuple[TubeMesh, int]], united_members: list[list[int]], bad_parts: list[int]
) -> None:
    """Join to a union the bodies glued where it cut into a ring it should have kept (``groups``
    is updated in place for the next try)."""
    for part in bad_parts:
        if part < len(bodies):
            touched = pieces[bodies[part][1]].nodes
            keys = [("piece", bodies[part][1])]
        else:
            ks = united_members[part - len(bodies)]
            touched = frozenset().union(*(pieces[k].nodes for k in ks))
            keys = [("piece", ks[0])]
        for k, piece in enumerate(pieces):
            if piece.anchor is None and piece.nodes & touched:
                keys.append(("piece", k))
        for key in keys[1:]:
            groups.join(keys[0], key)
