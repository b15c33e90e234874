"""The carving volume: the whole crack as one valid closed mesh, subtracted once (paper, Section 3.3).

Chains (:mod:`pipeline.geometry.volume`) meet at n-ary nodes, where their tubes overlap. A mesh
of overlapping tubes is not a valid solid: a Boolean engine gives silently wrong answers on it
(manifold3d does), or must take the union of every tube first, which costs a Boolean the size of
the whole crack. Instead, at every n-ary node:

* each chain end there is cut where its tube has left the others (the *trim distance*: the
  smallest distance from the node beyond which no two tubes of the node come within their half
  widths of each other, with a margin, measured between spines: top-to-bottom segments of the
  sections, since tubes that lean differ most at depth); the part from the node to the cut is a
  *stub*, closed at the cut by a flat cap, and at the node by its end volume;
* the stubs of the node are united (a small Boolean: a few rings each) into a *junction solid*;
  its caps are removed, leaving open rings that are exactly the cut rings;
* each chain's *body* (between its cuts, with end volumes at leaves) is glued to the junction
  solids at those rings: the same vertices, so the pieces share faces instead of overlapping.

A chain whose tube crosses itself (:func:`folding_chains`: an exact check of the chains whose
rings fall out of order or whose frames turn sharply) is built instead as the union of the convex
hulls of its sweep's steps (:func:`hull_tube`), whole and inside its junctions' union: the set its
section sweeps, and a valid solid however the sweep folds.

A chain too short to leave its junctions becomes part of them whole, merging their unions; a
chain of (almost) no length is dropped and the nodes at its ends become one. The
result is one closed mesh whose parts (bodies and junction solids) meet only at shared rings: it
is checked (every edge shared by two faces, opposite ways) and, where gluing does not close it,
the affected component falls back to the union of whole tubes. :func:`carving_volume` returns it
with per-face part labels, so :mod:`pipeline.geometry.solid_check` can verify independently that
no part crosses itself or another.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field, replace

import manifold3d
import numpy as np
from scipy.spatial import cKDTree

from pipeline.crack.template import CrackTemplate
from pipeline.errors import VolumeError
from pipeline.geometry.carrier import gaps_along_normals
from pipeline.geometry.skeleton import Skeleton
from pipeline.geometry.solid_check import crossing_pairs
from pipeline.geometry.surface import SurfaceMesh, distinct, ray_hits, signed_volume
from pipeline.geometry.volume import (
    SECTION_POINTS,
    VIRTUAL_NODES,
    Chain,
    TubeMesh,
    _chain_of,
    _cut_chain,
    _raised,
    chain_runs,
    end_kind,
    ends_on_own_side,
    folded_segments,
    interpolated,
    releveled,
    resample_chain,
    segment_steps,
    settle_tilts,
    split_at_creases,
    split_at_rolls,
    split_at_sharp_turns,
    steady_frames,
    surface_clearance,
    swept_hulls,
    tube_mesh,
    unfold_chain,
)

#: Under a carrier, how far the object may dip below the straight sweep between two vertices, as
#: a share of the section's depth below the surface there, before a vertex is added; at most
#: DIP_SAMPLES places per segment are probed (one per edge of the object), DIP_PASSES times.
OBJECT_DIP = 0.25
DIP_SAMPLES = 8
DIP_PASSES = 3
#: The gap down a turned normal may be up to this many times the gap as mapped (measured at the
#: tip of the bunny's ear with wood/split: 2.6 times, down a normal turned 70 degrees).
GAP_SLACK = 3.0
#: How far up its normal, in its section's radii, the object's surface is looked for above a
#: vertex of a chain swept on the object itself (see :func:`clear_of_object`).
SINK_REACH = 4.0
#: Tubes of one node count as apart when their centres are this many times their radii apart.
SEPARATION = 1.25
#: Times a junction whose union cut into a ring is done again with the bodies glued there.
GLUE_RETRIES = 3
#: A chain *returns* to itself where two of its spines (see :func:`_spines`) come as close as two
#: tubes' at a conflict but lie more than this many times their reaches apart along the chain.
RETURN_ALONG = 2.0
#: Chains whose frames turn more than this between two vertices (degrees) have their tubes checked
#: for crossing themselves (see :func:`folding_chains`).
TURN_CHECK = 30.0
#: Face id given to the caps of stubs (manifold keeps face ids as 32-bit ints), above every real one.
CAP_ID = 2**31 - 2


@dataclass(frozen=True)
class CarvingVolume:
    """What is subtracted from the object.

    Attributes:
        vertices: ``(n, 3)`` the cutter: one closed, outward mesh (disjoint components allowed).
        faces: ``(m, 3)``.
        parts: ``(m,)`` the part each face belongs to (a body, a junction solid or a fallback union).
        chains: the chains swept (after resampling and unfolding).
        folds: segments still folded after unfolding (0 unless resampling was off).
        raw_folds: folded segments of the skeleton as mapped, before resampling.
        junctions: n-ary nodes whose chains were joined by junction solids.
        fallbacks: components that needed the union of whole tubes instead.
        tubes: the pieces, each a closed mesh (bodies with their cut rings capped, junction
            solids), for inspection and ``--volume-out``.
        conflicts: pairs of pieces that came close without sharing a junction (united instead).
        retries: times unions were done again with the bodies at their rings included.
        hulled: chains whose tubes crossed themselves, swept as hulls instead (:func:`hull_tube`).
    """

    vertices: np.ndarray
    faces: np.ndarray
    parts: np.ndarray
    chains: tuple[Chain, ...]
    folds: int
    raw_folds: int = 0
    junctions: int = 0
    fallbacks: int = 0
    tubes: tuple[tuple[np.ndarray, np.ndarray], ...] = field(default=())
    conflicts: int = 0
    retries: int = 0
    hulled: int = 0

    @classmethod
    def empty(cls) -> CarvingVolume:
        return cls(np.zeros((0, 3)), np.zeros((0, 3), dtype=np.int64), np.zeros(0, dtype=np.int64), (), 0)

    @property
    def triangle_count(self) -> int:
        return len(self.faces)

    def volume(self) -> float:
        """The enclosed volume of the cutter."""
        return signed_volume(self.vertices, self.faces) if len(self.faces) else 0.0


class SweepCache:
    """Pieces of the previous frame of a sequence, reused while they do not change.

    Entries not used during a frame are dropped at :meth:`next_frame`, so memory stays bounded
    by one frame's pieces however long the sequence (a piece that changed never comes back).
    """

    def __init__(self) -> None:
        self._previous: dict = {}
        self._current: dict = {}

    def get(self, key: tuple) -> object | None:
        value = self._current.get(key)
        if value is None:
            value = self._previous.get(key)
            if value is not None:
                self._current[key] = value
        return value

    def put(self, key: tuple, value: object) -> None:
        self._current[key] = value

    def next_frame(self) -> None:
        self._previous, self._current = self._current, {}

    def __len__(self) -> int:
        return len(self._current) + len(self._previous)


# --- chains ----------------------------------------------------------------------------------------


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
        chain = _chain_of(run, skeleton, template, scale, count, gaps)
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
                    # turn: the frames carried over the turn then roll against it (measured on
                    # the eight: 15 degrees in one segment of a 300:1 blade), so each piece's
                    # frames are carried again from its own start.
                    cut = [settle_tilts(steady_frames(piece)) for piece in cut]
                # Last, with the frames final: cut where a frame is set back onto the normal.
                cut, virtual = _cut_each(cut, split_at_rolls, virtual)
                pieces.extend(cut)
            unfolded = [unfold_chain(piece) for piece in pieces]
            pieces = [piece for piece, _ in unfolded]
            chain_folds = sum(left for _, left in unfolded)
        if beneath is not None and gaps is not None:
            pieces = [_on_object(piece, beneath) for piece in pieces]
        # A piece of no length (a walk that arrived where it started) carves nothing.
        pieces = [
            piece
            for piece in pieces
            if piece.loop
            or len(piece.points) > 1
            and float(np.linalg.norm(np.diff(piece.points, axis=0), axis=1).sum()) > 1e-12 * max(1.0, scale)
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
    there (clay/network at the camel's hoof: 122 crossing triangle pairs). Cut, the two passes are
    tubes of different pieces, which :func:`joined_volume` unites like any two tubes that come
    close (see :func:`_conflicts`).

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
            first, second = _cut_chain(piece, [cut], {cut: key})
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
    top, bottom, half, along = _spines(chain, along=True)
    reach = _spine_reach(top, bottom, half)
    steps = np.linalg.norm(np.diff(chain.points, axis=0), axis=1)
    length = float(steps.sum()) + (float(np.linalg.norm(chain.points[0] - chain.points[-1])) if chain.loop else 0.0)
    if length <= RETURN_ALONG * 2.0 * float(reach.min()):
        return None  # too short to come back to itself

    def along_gap(i: np.ndarray, j: np.ndarray) -> np.ndarray:
        gap = along[j] - along[i]
        return np.minimum(gap, length - gap) if chain.loop else gap

    i, j = _close_spine_pairs(top, bottom, half, lambda i, j: along_gap(i, j) > RETURN_ALONG * (reach[i] + reach[j]))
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


def _on_object(chain: Chain, beneath: SurfaceMesh) -> Chain:
    """A carrier chain whose sections hang from the object's surface down each final normal,
    with vertices added where the object dips below the straight sweep between two vertices by
    more than :data:`OBJECT_DIP` of the section's depth there (a shallow tip over a bump of
    the object: metal/fatigue on the bunny, a 3e-4-deep section over a 1e-3 dip)."""
    if len(chain.points) == 0:
        return chain
    chain = releveled(chain, gaps_along_normals(beneath, chain.points, chain.normals, chain.levels, _gap_reach(chain)))
    for _ in range(DIP_PASSES):
        deeper = _with_dips(chain, beneath)
        if deeper is chain:
            break
        chain = deeper
    return chain


def clear_of_object(chains: list[Chain], mesh: SurfaceMesh) -> list[Chain]:
    """Chains swept on ``mesh`` itself, each lid raised by how far the object's surface lies above
    its vertex and above the segments next to it, up their normals (rays that leave the object
    within :data:`SINK_REACH` radii; the segments probed at up to :data:`DIP_SAMPLES` places, one
    per edge of the object).

    The skeleton lies on the surface, but resampling merges vertices into weighted means, which
    lie under a curved surface, and the rings added later lie on their chords: on the camel with
    glass/star, 75 % of the final vertices lay inside the object, the median 3e-4 of its size deep
    and one in ten deeper than 3e-3, below lids sized for the vertex (a glass blade's radius is
    4e-5 to 4e-3 there), so that 7 % of the crack did not open the surface. Between vertices a
    rough surface can rise over the chord with no turn of the normals to tell (wood/split on the
    camel: segments 0.012 long over edges 0.01 long). Each section's part above the vertex is
    stretched up (:func:`pipeline.geometry.volume._raised`) to clear the highest of those by the
    clearance the vertex's own lid had; a chain with nothing under the surface is returned as it is.
    """
    if not chains:
        return chains
    sampled = [_segment_probes(chain, mesh) for chain in chains]
    probes = [probe for *_, probe in sampled]
    points = np.concatenate([chain.points for chain in chains] + [probe.points for probe in probes])
    normals = np.concatenate([chain.normals for chain in chains] + [probe.normals for probe in probes])
    reach = SINK_REACH * np.concatenate([chain.radii for chain in chains] + [probe.radii for probe in probes])
    faces, distances = ray_hits(mesh.corners, points, normals, reach, mesh.face_bounds)
    # Only a ray that leaves the object started inside it; one that enters another part (a leg
    # beside the crack) started outside.
    leaving = (faces >= 0) & (np.einsum("ij,ij->i", mesh.face_normals[np.maximum(faces, 0)], normals) > 0)
    counts = [len(chain.points) for chain in chains] + [len(probe.points) for probe in probes]
    sinks = np.split(np.where(leaving, distances, 0.0), np.cumsum(counts)[:-1])
    lifted = []
    for chain, sink, probe_sink, (a, b, which, _, _) in zip(chains, sinks[: len(chains)], sinks[len(chains) :], sampled):
        if not (sink > 0).any() and not (probe_sink > 0).any():
            lifted.append(chain)
            continue
        # A segment's highest surface is cleared by the lids at both its ends (the lid between
        # two rings is their blend).
        over_segment = np.zeros(len(a))
        np.maximum.at(over_segment, which, probe_sink)
        need = sink.copy()
        np.maximum.at(need, a, over_segment)
        np.maximum.at(need, b, over_segment)
        clearance = np.where(need > 0, surface_clearance(chain.points, chain.normals, chain.sections) + need, 0.0)
        lifted.append(replace(chain, sections=_raised(chain.sections, clearance, chain.levels)))
    return lifted


def _gap_reach(chain: Chain) -> np.ndarray:
    """How far down each vertex's normal the object is looked for: GAP_SLACK times the gap as
    measured, plus the section's depth below it. Further down, the ray has slipped past the
    object's edge where its normal grazes the surface (ice/impact on the bunny: 0.037 of its
    size where the object lay 0.004 away), and the measured gap is kept."""
    return GAP_SLACK * chain.levels + np.maximum(chain.sections[..., 1].max(axis=1) - chain.levels, 0.0)


def _segment_probes(chain: Chain, mesh: SurfaceMesh) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, Chain]:
    """Where the object is probed between a chain's vertices: up to :data:`DIP_SAMPLES` places
    per segment, one per edge of ``mesh``, evenly inside it.

    Returns:
        Each segment's start and end vertex ``(s,)``, the segment of each probe and its ``λ``
        ``(j,)``, and the probes as a chain of interpolated vertices (:func:`interpolated`).
    """
    n = len(chain.points)
    a = np.arange(n if chain.loop and n > 2 else max(n - 1, 0))
    b = (a + 1) % max(n, 1)
    steps = np.linalg.norm(chain.points[b] - chain.points[a], axis=1)
    per = np.clip(np.ceil(steps / mesh.mean_edge), 1, DIP_SAMPLES).astype(np.int64)
    which, rank = segment_steps(per)
    lam = (rank + 1.0) / (per[which] + 1.0)
    return a, b, which, lam, interpolated(chain, a[which], b[which], lam)


def _with_dips(chain: Chain, beneath: SurfaceMesh) -> Chain:
    """One pass of :func:`_on_object`'s added vertices: in each segment, the sample where the
    object lies deepest below the straight sweep, if deeper than allowed; else ``chain`` itself."""
    n = len(chain.points)
    if (n if chain.loop and n > 2 else n - 1) <= 0:
        return chain
    a, b, which, lam, probe = _segment_probes(chain, beneath)
    gaps = gaps_along_normals(beneath, probe.points, probe.normals, probe.levels, _gap_reach(probe))
    depth = probe.sections[..., 1].max(axis=1) - probe.levels
    excess = (gaps - probe.levels) - OBJECT_DIP * np.maximum(depth, 0.0)
    deep = np.flatnonzero(excess > 0)
    if len(deep) == 0:
        return chain
    by_segment = deep[np.lexsort((excess[deep], which[deep]))]
    chosen = by_segment[np.append(which[by_segment][1:] != which[by_segment][:-1], True)]  # each segment's deepest
    # The new vertex order: each vertex, then its segment's added sample (lambda 0 copies a vertex).
    order = np.argsort(np.concatenate([np.arange(n), which[chosen] + 0.5]), kind="stable")
    ends_a = np.concatenate([np.arange(n), a[which[chosen]]])[order]
    ends_b = np.concatenate([np.arange(n), b[which[chosen]]])[order]
    grown = interpolated(chain, ends_a, ends_b, np.concatenate([np.zeros(n), lam[chosen]])[order])
    return releveled(grown, np.concatenate([chain.levels, gaps[chosen]])[order])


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
        and float(np.linalg.norm(np.diff(chain.points, axis=0), axis=1).sum()) < DEGENERATE_SHARE * float(chain.radii.max())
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


# --- junctions -------------------------------------------------------------------------------------


@dataclass(frozen=True)
class _End:
    """A chain end at an n-ary node."""

    chain: int
    at_start: bool


def _end_samples(chain: Chain, at_start: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Points, distance from the node along the chain, and half widths of a chain end, node first.

    Tubes leaving one node part sideways, across the surface: their sections all hang along the
    surface normal, so how wide they are across (``|u|``), not how deep, decides where they part.
    """
    walked = chain if at_start else chain.reversed()
    steps = np.linalg.norm(np.diff(walked.points, axis=0), axis=1)
    distance = np.concatenate([[0.0], np.cumsum(steps)])
    return walked.points, distance, np.abs(walked.sections[..., 0]).max(axis=1)


def _trim_distance(ends: list[_End], chains: list[Chain]) -> float:
    """The smallest distance from the node beyond which no two of its tubes come within
    :data:`SEPARATION` times their half widths of each other.

    Tubes are compared as spines (each ring's top to its bottom), not by their skeleton points:
    tubes that leave a node side by side (a hairpin at a crease cut) lean into each other with
    depth (measured on knot1: two glass blades 4 mm deep, 4 degrees apart, overlapped in 118
    triangle pairs past a trim that kept their skeletons apart).
    """
    walked = [chains[end.chain] if end.at_start else chains[end.chain].reversed() for end in ends]
    # Per end, once: its spines, their middles and how far from its middle each may reach.
    spines = [_spines(chain, along=True) for chain in walked]
    middles = [0.5 * (top + bottom) for top, bottom, _, _ in spines]
    reaches = [_spine_reach(top, bottom, half) for top, bottom, half, _ in spines]
    trees = [cKDTree(middle) for middle in middles]
    trim = 0.0
    for a in range(len(walked)):
        for b in range(a + 1, len(walked)):
            (ta, ba, ha, sa), (tb, bb, hb, sb) = spines[a], spines[b]
            # Spines farther apart than their lengths and widths allow are apart: only the rest
            # are measured exactly.
            near = trees[b].query_ball_point(middles[a], reaches[a] + float(reaches[b].max()))
            sizes = np.fromiter((len(n) for n in near), dtype=np.int64, count=len(near))
            if sizes.sum() == 0:
                continue
            ia = np.repeat(np.arange(len(near)), sizes)
            ib = np.fromiter((j for n in near for j in n), dtype=np.int64, count=int(sizes.sum()))
            gap = _segment_distances(ta[ia], ba[ia], tb[ib], bb[ib]) - SEPARATION * (ha[ia] + hb[ib])
            close = gap < 0
            if close.any():
                trim = max(trim, float(np.max(np.maximum(sa[ia[close]], sb[ib[close]]))))
    # The end volume at the node reaches one half width beyond it: keep the bodies clear of it too.
    reach = max(float(np.abs(chain.sections[0, :, 0]).max()) for chain in walked)
    return trim + SEPARATION * reach


def _cut_index(chain: Chain, at_start: bool, distance: float) -> int:
    """The index of the first vertex (from the given end) at least ``distance`` along the chain."""
    _, along, _ = _end_samples(chain, at_start)
    index = int(np.searchsorted(along, distance, side="left"))
    return max(index, 1)


class _Groups:
    """Union-find over hashable keys (junction nodes, pieces)."""

    def __init__(self) -> None:
        self.parent: dict = {}

    def find(self, key: object) -> object:
        self.parent.setdefault(key, key)
        while self.parent[key] != key:
            self.parent[key] = self.parent[self.parent[key]]
            key = self.parent[key]
        return key

    def join(self, a: object, b: object) -> None:
        self.parent[self.find(a)] = self.find(b)


def _solid(tube: TubeMesh, part: int, what: str) -> manifold3d.Manifold:
    ids = np.arange(len(tube.faces), dtype=np.uint64)
    ids[tube.caps] = np.uint64(CAP_ID)
    solid = manifold3d.Manifold(
        manifold3d.Mesh64(
            np.array(tube.vertices, dtype=np.float64, order="C"), np.array(tube.faces, dtype=np.uint64, order="C"), face_id=ids
        )
    )
    if solid.status() != manifold3d.Error.NoError:
        raise VolumeError(f"{what} is not a valid solid ({solid.status().name})")
    return solid


def _closed_edges(faces: np.ndarray, vertex_count: int) -> bool:
    """Every edge shared by exactly two faces, running opposite ways."""
    a = faces.ravel()
    b = np.roll(faces, -1, axis=1).ravel()
    key = a * (vertex_count + 1) + b
    twin = b * (vertex_count + 1) + a
    return len(distinct(key)) == len(key) and bool(np.isin(key, twin).all())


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
    # Chain ends at each node: where two or more meet they get a junction. (A pattern node of the
    # whole pattern has one end, or three or more: chains run on through binary nodes. Two ends
    # meet at a node of a growing crack whose other chains have not arrived yet, and at cuts.)
    ends_at: dict[int, list[_End]] = {}
    for index, chain in enumerate(chains):
        if chain.loop:
            continue
        ends_at.setdefault(chain.start, []).append(_End(index, True))
        ends_at.setdefault(chain.end, []).append(_End(index, False))
    junction_nodes = [node for node, ends in ends_at.items() if node >= 0 and len(ends) >= 2]
    cut: dict[tuple[int, bool], int] = {}  # (chain, at_start) -> index of the cut vertex
    for node in junction_nodes:
        trim = _trim_distance(ends_at[node], chains)
        for end in ends_at[node]:
            cut[(end.chain, end.at_start)] = _cut_index(chains[end.chain], end.at_start, trim)
    pieces: list[_Piece] = []
    at_junctions = set(junction_nodes)
    folding = folding_chains(chains, cache)
    for index, chain in enumerate(chains):
        last = len(chain.points) - 1
        if index in folding:
            # Its tube crosses itself: the chain is swept whole as hulls (see hull_tube), united
            # with the junctions at its ends, where it is not cut.
            nodes = frozenset(n for n in (chain.start, chain.end) if n in at_junctions and not chain.loop)
            pieces.append(
                _Piece(chain, None, None, nodes, min(nodes) if nodes else None, f"chain {index}'s hulls", index, hulls=True)
            )
            continue
        first_cut, last_cut = cut.get((index, True)), cut.get((index, False))
        start_at = first_cut if first_cut is not None else 0
        end_at = last - last_cut if last_cut is not None else last
        if first_cut is None and last_cut is None:
            pieces.append(_Piece(chain, None, None, frozenset(), None, f"chain {index}", index))
            continue
        nodes = frozenset(n for n, c in ((chain.start, first_cut), (chain.end, last_cut)) if c is not None)
        if end_at - start_at < 1:
            # Too short to leave its junctions: part of them whole (and their unions become one).
            pieces.append(_Piece(chain, None, None, nodes, min(nodes), f"chain {index}", index))
            continue
        body = chain.piece(start_at, end_at)
        pieces.append(
            _Piece(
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
                _Piece(stub, end_kind(stub, True), "cap", frozenset([chain.start]), chain.start, f"chain {index} start", index)
            )
        if last_cut is not None:
            stub = chain.piece(end_at, last)
            pieces.append(
                _Piece(stub, "cap", end_kind(stub, False), frozenset([chain.end]), chain.end, f"chain {index} end", index)
            )

    # Groups: each junction node with the pieces anchored to it; whole chains join their nodes'
    # groups; pieces whose tubes come close to each other (not by design at a shared junction) too.
    groups = _Groups()
    for k, piece in enumerate(pieces):
        if piece.anchor is not None:
            for node in piece.nodes:
                groups.join(("node", node), ("node", piece.anchor))
            groups.join(("piece", k), ("node", piece.anchor))
        else:
            groups.find(("piece", k))
    conflicts = _conflicts(pieces)
    for a, b in conflicts:
        groups.join(("piece", a), ("piece", b))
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
                bodies.append((_cached_tube(cache, piece.chain, piece.start, piece.end), ks[0]))
                continue
            group = []
            for k in ks:
                piece = pieces[k]
                # Inside a union an open end is capped (tagged): the union keeps the ring for gluing.
                start = "cap" if piece.start == "open" else piece.start
                end = "cap" if piece.end == "open" else piece.end
                group.append((_cached_tube(cache, piece.chain, start, end, piece.hulls), piece.what))
            united.append(group)
            united_members.append(ks)
        junction_meshes = _junction_solids(united, cache)
        volume, bad_parts = _assemble(
            chains, bodies, junction_meshes, folds, raw_folds, len(junction_nodes), len(conflicts), retries, len(folding)
        )
        if not bad_parts:
            return volume
        # Where a union cut into a ring it should have kept (another piece reached the cap), the
        # bodies glued there join the union instead, and it is done again.
        retries += 1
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
    vertices, faces, parts = _union_of_whole_tubes(chains, folding)
    return CarvingVolume(
        vertices, faces, parts, tuple(chains), folds, raw_folds, len(junction_nodes), 1, (), len(conflicts), retries, len(folding)
    )


@dataclass(frozen=True)
class _Piece:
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


#: Spines sampled per segment at most (see :func:`_spines`).
SPINES_PER_SEGMENT = 8


def _spines(chain: Chain, along: bool = False) -> tuple[np.ndarray, ...]:
    """The tube as *spines*: segments from a ring's highest point to its deepest along the normal,
    at every ring and between rings (as many as make them no farther apart than the ring's width,
    up to :data:`SPINES_PER_SEGMENT`), each with the half width across plus half the spacing, so
    that the tube lies within them: tops ``(s, 3)``, bottoms ``(s, 3)``, half widths ``(s,)``;
    with ``along``, each spine's distance from the chain's start along it ``(s,)`` too."""
    sections = chain.sections
    top = chain.points - (sections[..., 1].min(axis=1))[:, None] * chain.normals
    bottom = chain.points - (sections[..., 1].max(axis=1))[:, None] * chain.normals
    half = np.abs(sections[..., 0]).max(axis=1)
    # An end volume reaches one half width beyond the end.
    ends = half.copy()
    ends[1:-1] = 0.0
    if len(top) < 2:
        return (top, bottom, half + ends) + ((np.zeros(len(top)),) if along else ())
    steps = np.linalg.norm(np.diff(chain.points, axis=0), axis=1)
    width = np.minimum(half[:-1], half[1:]) * 2.0
    count = np.clip(np.ceil(steps / np.maximum(width, 1e-300)), 1, SPINES_PER_SEGMENT).astype(np.int64)
    segment = np.repeat(np.arange(len(steps)), count)
    s = ((np.arange(len(segment)) - np.repeat(np.cumsum(count) - count, count)) / count[segment])[:, None]
    tops = np.vstack([(1 - s) * top[segment] + s * top[segment + 1], top[-1:]])
    bottoms = np.vstack([(1 - s) * bottom[segment] + s * bottom[segment + 1], bottom[-1:]])
    spacing = np.append(steps[segment] / count[segment], 0.0)
    halves = np.append((1 - s[:, 0]) * half[segment] + s[:, 0] * half[segment + 1], half[-1])
    reach = np.append((1 - s[:, 0]) * ends[segment] + s[:, 0] * ends[segment + 1], ends[-1])
    widths = halves + 0.5 * np.maximum(spacing, np.roll(spacing, 1)) + reach
    if along:
        return tops, bottoms, widths, np.concatenate([[0.0], np.cumsum(spacing[:-1])])
    return tops, bottoms, widths


def _segment_distances(p0: np.ndarray, p1: np.ndarray, q0: np.ndarray, q1: np.ndarray) -> np.ndarray:
    """Distances ``(k,)`` between segments ``p0 p1`` and ``q0 q1`` (``(k, 3)`` each)."""
    u, v, w = p1 - p0, q1 - q0, p0 - q0
    a, b, c = np.einsum("ij,ij->i", u, u), np.einsum("ij,ij->i", u, v), np.einsum("ij,ij->i", v, v)
    d, e = np.einsum("ij,ij->i", u, w), np.einsum("ij,ij->i", v, w)
    denominator = a * c - b * b
    s = np.where(denominator > 1e-300, (b * e - c * d) / np.where(denominator > 1e-300, denominator, 1.0), 0.0)
    s = np.clip(s, 0.0, 1.0)
    t_ = np.where(c > 1e-300, (b * s + e) / np.where(c > 1e-300, c, 1.0), 0.0)
    t_ = np.clip(t_, 0.0, 1.0)
    s = np.where(a > 1e-300, np.clip((b * t_ - d) / np.where(a > 1e-300, a, 1.0), 0.0, 1.0), 0.0)
    return np.linalg.norm(p0 + s[:, None] * u - q0 - t_[:, None] * v, axis=1)


def _spine_reach(top: np.ndarray, bottom: np.ndarray, half: np.ndarray) -> np.ndarray:
    """``(s,)`` how far from its middle each spine's tube may reach: half its length plus
    :data:`SEPARATION` times its half width."""
    return 0.5 * np.linalg.norm(top - bottom, axis=1) + SEPARATION * half


def _close_spine_pairs(
    top: np.ndarray, bottom: np.ndarray, half: np.ndarray, wanted: Callable[[np.ndarray, np.ndarray], np.ndarray]
) -> tuple[np.ndarray, np.ndarray]:
    """The pairs ``i < j`` of spines (:func:`_spines`: tops, bottoms, half widths ``(s, ...)``)
    whose tubes come within :data:`SEPARATION` times the sum of their half widths of each other,
    among those ``wanted(i, j)`` (a ``(k,)`` mask) keeps; the mask is applied before the exact
    segment distances, which cost the most."""
    empty = np.zeros(0, dtype=np.int64)
    if len(top) < 2:
        return empty, empty
    middle = 0.5 * (top + bottom)
    reach = _spine_reach(top, bottom, half)
    pairs = cKDTree(middle).query_pairs(r=2.0 * float(reach.max()), output_type="ndarray")
    if len(pairs) == 0:
        return empty, empty
    i, j = pairs[:, 0], pairs[:, 1]
    keep = wanted(i, j) & (np.linalg.norm(middle[i] - middle[j], axis=1) < reach[i] + reach[j])
    i, j = i[keep], j[keep]
    close = _segment_distances(top[i], bottom[i], top[j], bottom[j]) < SEPARATION * (half[i] + half[j])
    return i[close], j[close]


def _conflicts(pieces: list[_Piece]) -> list[tuple[int, int]]:
    """Pairs of pieces whose tubes may touch without sharing a junction: two pieces conflict
    where spines of theirs (see :func:`_spines`) come within :data:`SEPARATION` times the sum of
    their half widths of each other."""
    tops, bottoms, halves, owners = [], [], [], []
    for k, piece in enumerate(pieces):
        top, bottom, half = _spines(piece.chain)
        tops.append(top)
        bottoms.append(bottom)
        halves.append(half)
        owners.append(np.full(len(top), k))
    top, bottom, half, owner = (np.concatenate(tops), np.concatenate(bottoms), np.concatenate(halves), np.concatenate(owners))
    i, j = _close_spine_pairs(top, bottom, half, lambda i, j: owner[i] != owner[j])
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


def _cached_tube(cache: SweepCache | None, chain: Chain, start: str | None, end: str | None, hulls: bool = False) -> TubeMesh:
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
    consecutive frames turned more than :data:`TURN_CHECK`. On the 24 carves of the camel and the
    bunny measured, every tube that crossed itself was a suspect.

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
    near = (owner[a] == owner[b]) & (np.linalg.norm(points[a] - points[b], axis=1) < radii[a] + radii[b])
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
    (a 3-vertex clay/mud chain on the camel turning 48 degrees crossed itself with every pair of
    rings in order)."""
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
    vertices, faces, _ = _united(hulls, "the union of a tube's hulls")
    none = np.zeros(0, dtype=np.int64)
    return TubeMesh(vertices, faces, np.zeros(len(faces), dtype=bool), (none, none))


def _junction_solids(
    groups: list[list[tuple[TubeMesh, str]]], cache: SweepCache | None
) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """The union of each group's pieces: ``(vertices, faces, is_cap)`` each."""
    results = []
    for members in groups:
        key = None
        if cache is not None:
            key = ("junction",) + tuple((m.vertices.tobytes(), m.faces.tobytes()) for m, _ in members)
            hit = cache.get(key)
            if hit is not None:
                results.append(hit)
                continue
        solids = [_solid(tube, k, f"the {what}") for k, (tube, what) in enumerate(members)]
        vertices, faces, face_ids = _united(solids, f"the junction of {len(members)} tube pieces")
        result = (vertices, faces, face_ids == np.uint64(CAP_ID))
        if cache is not None:
            cache.put(key, result)
        results.append(result)
    return results


def _assemble(
    chains: list[Chain],
    bodies: list[tuple[TubeMesh, int]],
    junctions: list[tuple[np.ndarray, np.ndarray, np.ndarray]],
    folds: int,
    raw_folds: int,
    junction_count: int,
    conflicts: int = 0,
    retries: int = 0,
    hulled: int = 0,
) -> tuple[CarvingVolume, list[int]]:
    """Glue bodies and junction solids at their shared rings into one mesh (exact vertex match).

    Returns:
        The volume, and the parts (bodies first, then unions) with edges that did not close
        (empty when the mesh is closed).
    """
    vertices: list[np.ndarray] = []
    faces: list[np.ndarray] = []
    parts: list[np.ndarray] = []
    tubes: list[tuple[np.ndarray, np.ndarray]] = []
    offset = 0
    for part, (tube, _) in enumerate(bodies):
        vertices.append(tube.vertices)
        faces.append(tube.faces + offset)
        parts.append(np.full(len(tube.faces), part))
        offset += len(tube.vertices)
        tubes.append((tube.vertices, tube.faces))
    for k, (v, f, is_cap) in enumerate(junctions):
        vertices.append(v)
        faces.append(f[~is_cap] + offset)
        parts.append(np.full(int((~is_cap).sum()), len(bodies) + k))
        offset += len(v)
        tubes.append((v, f))
    all_vertices = np.concatenate(vertices) if vertices else np.zeros((0, 3))
    all_faces = np.concatenate(faces) if faces else np.zeros((0, 3), dtype=np.int64)
    all_parts = np.concatenate(parts) if parts else np.zeros(0, dtype=np.int64)
    welded_vertices, welded_faces = _weld_boundaries(all_vertices, all_faces)
    bad = _unclosed_parts(welded_faces, len(welded_vertices), all_parts)
    volume = CarvingVolume(
        welded_vertices,
        welded_faces,
        all_parts,
        tuple(chains),
        folds,
        raw_folds,
        junction_count,
        0,
        tuple(tubes),
        conflicts,
        retries,
        hulled,
    )
    return volume, bad


def _unclosed_parts(faces: np.ndarray, vertex_count: int, parts: np.ndarray) -> list[int]:
    """The parts with an edge that is not shared by exactly two faces running opposite ways."""
    if len(faces) == 0:
        return []
    a = faces.ravel()
    b = np.roll(faces, -1, axis=1).ravel()
    n = vertex_count + 1
    key = a * n + b
    order = np.argsort(key, kind="stable")
    ordered = key[order]
    repeated = np.zeros(len(key), dtype=bool)
    same = ordered[1:] == ordered[:-1]
    repeated[order[1:][same]] = True
    repeated[order[:-1][same]] = True
    twinless = ~_contains(ordered, b * n + a)
    bad = repeated | twinless
    return sorted(set(np.repeat(parts, 3)[bad].tolist()))


def _contains(ordered: np.ndarray, values: np.ndarray) -> np.ndarray:
    """``(k,)`` whether each of ``values`` is in the sorted array ``ordered`` (``np.isin`` hashes,
    several times slower on the few hundred thousand edge keys of a glass crack)."""
    if len(ordered) == 0:
        return np.zeros(len(values), dtype=bool)
    position = np.minimum(np.searchsorted(ordered, values), len(ordered) - 1)
    return ordered[position] == values


def _weld_boundaries(vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Merge the vertices of open boundaries that lie at exactly the same place (the rings where
    a body meets a junction solid). Only boundary vertices are merged: elsewhere coincident
    vertices of one piece (thin blades meeting in a junction) must stay apart."""
    if len(faces) == 0:
        return vertices, faces
    a = faces.ravel()
    b = np.roll(faces, -1, axis=1).ravel()
    n = len(vertices) + 1
    key = a * n + b
    open_edge = ~_contains(np.sort(key), b * n + a)
    boundary = distinct(np.concatenate([a[open_edge], b[open_edge]]))
    if len(boundary) == 0:
        return vertices, faces
    _, first, inverse = np.unique(vertices[boundary], axis=0, return_index=True, return_inverse=True)
    target = np.arange(len(vertices))
    target[boundary] = boundary[first[inverse.ravel()]]
    used, compact = np.unique(target[faces].ravel(), return_inverse=True)
    return vertices[used], compact.reshape(-1, 3)


def _union_of_whole_tubes(chains: list[Chain], folding: set[int]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The fallback: every chain as a whole closed tube (hulls where it folds), united by manifold3d."""
    solids = [
        _solid(hull_tube(chain) if k in folding else tube_mesh(chain), k, f"chain {k}'s tube") for k, chain in enumerate(chains)
    ]
    vertices, faces, _ = _united(solids, "the union of the crack's tubes")
    return vertices, faces, np.zeros(len(faces), dtype=np.int64)


def _united(solids: list[manifold3d.Manifold], what: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The union of ``solids`` as ``(vertices (v, 3), faces (f, 3), face ids (f,) uint64)``.

    Raises:
        VolumeError: the union is not a valid solid (``what`` names it).
    """
    union = manifold3d.Manifold.batch_boolean(solids, manifold3d.OpType.Add) if len(solids) > 1 else solids[0]
    if union.status() != manifold3d.Error.NoError:
        raise VolumeError(f"{what} is not a valid solid ({union.status().name})")
    out = union.to_mesh64()
    return (
        np.asarray(out.vert_properties, dtype=np.float64)[:, :3],
        np.asarray(out.tri_verts, dtype=np.int64),
        np.asarray(out.face_id, dtype=np.uint64),
    )
