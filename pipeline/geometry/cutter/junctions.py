"""Junction solids at n-ary nodes: chain ends cut where their tubes have left the others, the stubs
united, and the bodies glued to them at shared rings."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from pipeline.geometry.cutter.folding import hull_tube
from pipeline.geometry.cutter.solid import CAP_ID, tube_solid, unclosed_parts, union_mesh, weld_boundaries
from pipeline.geometry.sweep.cache import SweepCache
from pipeline.geometry.sweep.chain import Chain
from pipeline.geometry.sweep.spines import SEPARATION, section_spines, segment_distances, spine_reach
from pipeline.geometry.sweep.tubes import TubeMesh, tube_mesh
from pipeline.geometry.vectors import segment_lengths


@dataclass(frozen=True)
class End:
    """A chain end at an n-ary node."""

    chain: int
    at_start: bool


def _end_samples(chain: Chain, at_start: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Points, distance from the node along the chain, and half widths of a chain end, node first.

    Tubes leaving one node part sideways, across the surface: their sections all hang along the
    surface normal, so how wide they are across (``|u|``), not how deep, decides where they part.
    """
    walked = chain if at_start else chain.reversed()
    steps = segment_lengths(walked.points)
    distance = np.concatenate([[0.0], np.cumsum(steps)])
    return walked.points, distance, np.abs(walked.sections[..., 0]).max(axis=1)


def trim_distance(ends: list[End], chains: list[Chain]) -> float:
    """The smallest distance from the node beyond which no two of its tubes come within
    :data:`SEPARATION` times their half widths of each other.

    Tubes are compared as spines (each ring's top to its bottom), not by their skeleton points:
    tubes that leave a node side by side (a hairpin at a crease cut) lean into each other with
    depth, and overlap past a trim that keeps their skeletons apart.
    """
    walked = [chains[end.chain] if end.at_start else chains[end.chain].reversed() for end in ends]
    # Per end, once: its spines, their middles and how far from its middle each may reach.
    spines = [section_spines(chain, along=True) for chain in walked]
    middles = [0.5 * (top + bottom) for top, bottom, _, _ in spines]
    reaches = [spine_reach(top, bottom, half) for top, bottom, half, _ in spines]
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
            gap = segment_distances(ta[ia], ba[ia], tb[ib], bb[ib]) - SEPARATION * (ha[ia] + hb[ib])
            close = gap < 0
            if close.any():
                trim = max(trim, float(np.max(np.maximum(sa[ia[close]], sb[ib[close]]))))
    # The end volume at the node reaches one half width beyond it: keep the bodies clear of it too.
    reach = max(float(np.abs(chain.sections[0, :, 0]).max()) for chain in walked)
    return trim + SEPARATION * reach


def cut_index(chain: Chain, at_start: bool, distance: float) -> int:
    """The index of the first vertex (from the given end) at least ``distance`` along the chain."""
    _, along, _ = _end_samples(chain, at_start)
    index = int(np.searchsorted(along, distance, side="left"))
    return max(index, 1)


class Groups:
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


def junction_solids(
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
        solids = [tube_solid(tube, k, f"the {what}") for k, (tube, what) in enumerate(members)]
        vertices, faces, face_ids = union_mesh(solids, f"the junction of {len(members)} tube pieces")
        result = (vertices, faces, face_ids == np.uint64(CAP_ID))
        if cache is not None:
            cache.put(key, result)
        results.append(result)
    return results


def assemble(
    bodies: list[tuple[TubeMesh, int]], junctions: list[tuple[np.ndarray, np.ndarray, np.ndarray]]
) -> tuple[np.ndarray, np.ndarray, np.ndarray, tuple[tuple[np.ndarray, np.ndarray], ...], list[int]]:
    """Glue bodies and junction solids at their shared rings into one mesh (exact vertex match).

    Returns:
        ``(vertices, faces, parts, tubes, bad)``: the welded mesh, each face's part (bodies first,
        then unions), each piece as a closed mesh, and the parts with edges that did not close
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
    welded_vertices, welded_faces = weld_boundaries(all_vertices, all_faces)
    bad = unclosed_parts(welded_faces, len(welded_vertices), all_parts)
    return welded_vertices, welded_faces, all_parts, tuple(tubes), bad


def union_of_whole_tubes(chains: list[Chain], folding: set[int]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The fallback: every chain as a whole closed tube (hulls where it folds), united by manifold3d."""
    solids = [
        tube_solid(hull_tube(chain) if k in folding else tube_mesh(chain), k, f"chain {k}'s tube")
        for k, chain in enumerate(chains)
    ]
    vertices, faces, _ = union_mesh(solids, "the union of the crack's tubes")
    return vertices, faces, np.zeros(len(faces), dtype=np.int64)
