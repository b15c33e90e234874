"""Crack patterns: the oriented graph of a template crack model (paper, Section 2.1).

A pattern is abstract: lengths are in units relative to the template's scale, and nothing in
it refers to a mesh. Node 0 is the root, where the crack starts (the impact point, the
anchor). Every other node is reached by exactly one *tree arc*; arcs come in an order in which
a tree arc's tail is already reached and its head is not, so the pattern can be laid out (or
marched over a surface) by one pass over its arcs.

* An arc ``A_ij`` carries its length ``δ_ij`` (``Arc.length``) and the relative angle ``α``
  (``Arc.angle``, radians, counter-clockwise seen from outside the surface) between the
  direction of the tree arc that reached ``N_i`` and its own direction: ``α_hij`` for the
  consecutive arcs ``A_hi`` and ``A_ij``. Arcs that leave the root turn from the pattern's
  reference direction (``+x`` in the plane, ``u0`` on a surface).

* Cycles (dried clay networks, concentric rings in glass) are *closing arcs*: an arc with
  ``closing=True`` joins two nodes that are both reached already. Its length and angle are not
  free: they are those of the straight segment between its end nodes in the plane layout, and
  the constructor checks that they agree (:meth:`CrackPattern.from_layout` and the atlas loader
  compute them). When a pattern is mapped onto a surface, a closing arc joins its two mapped
  end nodes instead of being marched.

Leaf nodes have one incident arc, binary nodes two, n-ary nodes more.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from functools import cached_property

import numpy as np
import scipy.sparse
import scipy.sparse.csgraph

from pipeline.errors import PatternError

#: Relative tolerance when checking a closing arc's length and angle against the layout.
CLOSING_TOLERANCE = 1e-6


@dataclass(frozen=True)
class Arc:
    """An arc ``A_ij`` of the pattern graph, oriented from ``tail`` (i) to ``head`` (j).

    Attributes:
        tail, head: node indices.
        length: ``δ_ij`` in pattern units, > 0.
        angle: ``α`` in radians: turn from the direction of the tree arc into ``tail``.
        closing: a closing arc (both ends already reached; makes a cycle).
    """

    tail: int
    head: int
    length: float
    angle: float
    closing: bool = False


@dataclass(frozen=True)
class LayoutGraph:
    """A pattern laid out in the plane: what designers draw and generators produce.

    Attributes:
        positions: ``(n, 2)`` float64 node positions in pattern units; node 0 is the root.
        edges: ``(m, 2)`` int64 undirected node pairs.
    """

    positions: np.ndarray
    edges: np.ndarray

    def __post_init__(self) -> None:
        positions = np.array(self.positions, dtype=np.float64).reshape(-1, 2)
        edges = np.array(self.edges, dtype=np.int64).reshape(-1, 2)
        positions.setflags(write=False)
        edges.setflags(write=False)
        object.__setattr__(self, "positions", positions)
        object.__setattr__(self, "edges", edges)


def wrap_angle(angle: np.ndarray | float) -> np.ndarray | float:
    """Angles wrapped to ``(-π, π]``."""
    wrapped = np.pi - np.mod(np.pi - np.asarray(angle, dtype=np.float64), 2 * np.pi)
    return float(wrapped) if np.ndim(wrapped) == 0 else wrapped


@dataclass(frozen=True)
class CrackPattern:
    """The oriented pattern graph ``G`` (see the module docstring for its rules).

    Attributes:
        node_count: number of nodes; node 0 is the root.
        arcs: tree arcs and closing arcs in traversal order.
    """

    node_count: int
    arcs: tuple[Arc, ...]

    def __post_init__(self) -> None:
        object.__setattr__(self, "arcs", tuple(self.arcs))
        problems = self._problems()
        if problems:
            raise PatternError(problems)

    def _problems(self) -> list[str]:
        problems: list[str] = []
        if self.node_count < 1:
            return ["nodes: a pattern needs at least one node (the root)"]
        reached = np.zeros(self.node_count, dtype=bool)
        reached[0] = True
        seen_pairs: set[tuple[int, int]] = set()
        for k, arc in enumerate(self.arcs):
            where = f"arcs[{k}]"
            bad = False
            for field in ("tail", "head"):
                node = getattr(arc, field)
                if not 0 <= node < self.node_count:
                    problems.append(f"{where}.{field}: node {node} does not exist (nodes are 0..{self.node_count - 1})")
                    bad = True
            if not (np.isfinite(arc.length) and arc.length > 0):
                problems.append(f"{where}.length: must be a finite number > 0, got {arc.length}")
            if not np.isfinite(arc.angle):
                problems.append(f"{where}.angle: must be a finite number of radians, got {arc.angle}")
            if bad:
                continue
            if arc.tail == arc.head:
                problems.append(f"{where}: an arc cannot join node {arc.tail} to itself")
                continue
            pair = (min(arc.tail, arc.head), max(arc.tail, arc.head))
            if pair in seen_pairs:
                problems.append(f"{where}: nodes {arc.tail} and {arc.head} are already joined by an earlier arc")
            seen_pairs.add(pair)
            if not reached[arc.tail]:
                problems.append(
                    f"{where}.tail: node {arc.tail} is not reached by an earlier arc; list arcs so that each "
                    "starts at the root or at the head of an earlier arc"
                )
            if arc.closing:
                if not reached[arc.head]:
                    problems.append(f"{where}.head: a closing arc must end on a node reached earlier, node {arc.head} is not")
            elif reached[arc.head]:
                problems.append(
                    f"{where}.head: node {arc.head} is already reached; mark this arc `closes = true` to make a cycle"
                )
            reached[arc.head] = True
        unreached = np.flatnonzero(~reached)
        if len(unreached):
            listed = ", ".join(str(i) for i in unreached[:5]) + (" ..." if len(unreached) > 5 else "")
            problems.append(f"nodes: {len(unreached)} node(s) are not reached from the root: {listed}")
        if problems:
            return problems
        positions, headings = self._layout()
        for k, arc in enumerate(self.arcs):
            if not arc.closing:
                continue
            chord = positions[arc.head] - positions[arc.tail]
            length = float(np.hypot(*chord))
            parent = self.parent_arc[arc.tail]
            base = 0.0 if parent < 0 else headings[parent]
            angle = wrap_angle(np.arctan2(chord[1], chord[0]) - base)
            scale = max(length, 1e-12)
            if abs(length - arc.length) > CLOSING_TOLERANCE * scale or abs(wrap_angle(angle - arc.angle)) > 1e-6:
                problems.append(
                    f"arcs[{k}]: closing arc length/angle ({arc.length:.6g}, {arc.angle:.6g}) disagree with the layout "
                    f"({length:.6g}, {angle:.6g}); leave them out of the file and they are computed"
                )
        return problems

    @classmethod
    def measured(cls, node_count: int, arcs: tuple[Arc, ...]) -> CrackPattern:
        """The pattern with the length and angle of every closing arc measured from the layout of
        its tree arcs (whatever the closing arcs carried). Malformed arcs are left for the
        constructor to report."""
        positions = np.zeros((max(node_count, 0), 2))
        heading_in = np.zeros(max(node_count, 0))
        valid = lambda node: isinstance(node, int) and 0 <= node < node_count  # noqa: E731
        for arc in arcs:
            if arc.closing or not (valid(arc.tail) and valid(arc.head)) or not np.isfinite(arc.length * arc.angle):
                continue
            heading = arc.angle + (heading_in[arc.tail] if arc.tail != 0 else 0.0)
            heading_in[arc.head] = heading
            positions[arc.head] = positions[arc.tail] + arc.length * np.array([np.cos(heading), np.sin(heading)])
        filled = []
        for arc in arcs:
            if arc.closing and valid(arc.tail) and valid(arc.head):
                chord = positions[arc.head] - positions[arc.tail]
                base = heading_in[arc.tail] if arc.tail != 0 else 0.0
                angle = float(wrap_angle(np.arctan2(chord[1], chord[0]) - base))
                arc = Arc(arc.tail, arc.head, float(np.hypot(*chord)), angle, closing=True)
            filled.append(arc)
        return cls(node_count, tuple(filled))

    # --- structure -------------------------------------------------------------------------

    @property
    def arc_count(self) -> int:
        return len(self.arcs)

    @cached_property
    def parent_arc(self) -> np.ndarray:
        """``(n,)`` index of the tree arc that reaches each node; -1 for the root."""
        parent = np.full(self.node_count, -1, dtype=np.int64)
        for k, arc in enumerate(self.arcs):
            if not arc.closing and 0 <= arc.head < self.node_count:
                parent[arc.head] = k
        return parent

    @cached_property
    def neighbours(self) -> tuple[tuple[int, ...], ...]:
        """For each node, the nodes joined to it by any arc, in arc order."""
        adjacent: list[list[int]] = [[] for _ in range(self.node_count)]
        for arc in self.arcs:
            adjacent[arc.tail].append(arc.head)
            adjacent[arc.head].append(arc.tail)
        return tuple(tuple(a) for a in adjacent)

    @cached_property
    def degrees(self) -> np.ndarray:
        """``(n,)`` number of arcs at each node (1: leaf, 2: binary, more: n-ary)."""
        return np.array([len(a) for a in self.neighbours], dtype=np.int64)

    def node_kind(self, node: int) -> str:
        """``"isolated"``, ``"leaf"``, ``"binary"`` or ``"n-ary"``."""
        degree = int(self.degrees[node])
        return {0: "isolated", 1: "leaf", 2: "binary"}.get(degree, "n-ary")

    @property
    def has_cycles(self) -> bool:
        return any(arc.closing for arc in self.arcs)

    # --- the plane layout ------------------------------------------------------------------

    def _layout(self) -> tuple[np.ndarray, np.ndarray]:
        positions = np.zeros((self.node_count, 2))
        headings = np.zeros(len(self.arcs))
        parent = self.parent_arc
        for k, arc in enumerate(self.arcs):
            if arc.closing:
                continue
            incoming = parent[arc.tail]
            heading = arc.angle + (0.0 if incoming < 0 else headings[incoming])
            headings[k] = heading
            positions[arc.head] = positions[arc.tail] + arc.length * np.array([np.cos(heading), np.sin(heading)])
        for k, arc in enumerate(self.arcs):
            if arc.closing:
                chord = positions[arc.head] - positions[arc.tail]
                headings[k] = np.arctan2(chord[1], chord[0])
        return positions, headings

    @cached_property
    def positions(self) -> np.ndarray:
        """``(n, 2)`` node positions in the plane: the root at the origin, reference direction ``+x``."""
        positions = self._layout()[0]
        positions.setflags(write=False)
        return positions

    @cached_property
    def headings(self) -> np.ndarray:
        """``(arcs,)`` absolute direction of each arc in the plane, radians from ``+x``."""
        headings = self._layout()[1]
        headings.setflags(write=False)
        return headings

    @cached_property
    def _position_list(self) -> list[list[float]]:
        return self.positions.tolist()

    def layout_graph(self) -> LayoutGraph:
        """The pattern as plane positions and undirected edges."""
        edges = np.array([(a.tail, a.head) for a in self.arcs], dtype=np.int64).reshape(-1, 2)
        return LayoutGraph(self.positions, edges)

    @classmethod
    def from_layout(cls, layout: LayoutGraph) -> CrackPattern:
        """The pattern whose plane layout is ``layout`` (node 0 the root).

        Arcs are oriented away from the root in breadth-first order; every edge that closes a
        cycle becomes a closing arc. δ and α are measured from the positions.

        Raises:
            PatternError: a node is not connected to the root, an edge is a loop or a duplicate,
                or two joined nodes share a position.
        """
        positions = layout.positions
        n = len(positions)
        if n == 0:
            raise PatternError("nodes: a pattern needs at least one node (the root)")
        edges = layout.edges
        if len(edges) and (edges.min() < 0 or edges.max() >= n):
            raise PatternError(f"edges: node indices must lie in 0..{n - 1}")
        adjacency: list[list[int]] = [[] for _ in range(n)]
        for e, (a, b) in enumerate(edges.tolist()):
            adjacency[a].append(e)
            adjacency[b].append(e)
        reached = np.zeros(n, dtype=bool)
        used = np.zeros(len(edges), dtype=bool)
        heading_in = np.zeros(n)  # direction of the tree arc into each node
        arcs: list[Arc] = []
        queue = deque([0])
        reached[0] = True
        while queue:
            node = queue.popleft()
            for e in adjacency[node]:
                if used[e]:
                    continue
                used[e] = True
                a, b = edges[e]
                other = int(b if a == node else a)
                chord = positions[other] - positions[node]
                length = float(np.hypot(*chord))
                if length == 0.0:
                    raise PatternError(f"edges[{e}]: nodes {node} and {other} are at the same position")
                heading = float(np.arctan2(chord[1], chord[0]))
                angle = float(wrap_angle(heading - (heading_in[node] if node != 0 else 0.0)))
                if reached[other]:
                    arcs.append(Arc(node, other, length, angle, closing=True))
                    continue
                reached[other] = True
                heading_in[other] = heading
                arcs.append(Arc(node, other, length, angle))
                queue.append(other)
        if not reached.all():
            missing = np.flatnonzero(~reached)
            raise PatternError(f"edges: {len(missing)} node(s) are not connected to the root, e.g. node {missing[0]}")
        # Closing arcs measured from the δ/α layout (not the input positions) so that a pattern
        # written to a file and read back is bit-identical.
        return cls.measured(n, tuple(arcs))

    # --- distances --------------------------------------------------------------------------

    def distances_from(self, source: int = 0) -> np.ndarray:
        """``(n,)`` graph distance from ``source`` to every node: the minimum over paths of the
        summed arc lengths δ (paper, Section 2.1); arcs count in both directions."""
        if not 0 <= source < self.node_count:
            raise PatternError(f"node {source} does not exist (nodes are 0..{self.node_count - 1})")
        return self.distances_from_nearest(np.array([source]))

    def distances_from_nearest(self, sources: np.ndarray) -> np.ndarray:
        """``(n,)`` graph distance from every node to the nearest of ``sources`` ``(k,)`` (node
        indices; see :meth:`distances_from`)."""
        sources = np.asarray(sources, dtype=np.int64)
        if not self.arcs:
            distances = np.full(self.node_count, np.inf)
            distances[sources] = 0.0
            return distances
        tails = np.array([a.tail for a in self.arcs])
        heads = np.array([a.head for a in self.arcs])
        lengths = np.array([a.length for a in self.arcs])
        graph = scipy.sparse.coo_matrix((lengths, (tails, heads)), shape=(self.node_count,) * 2).tocsr()
        return scipy.sparse.csgraph.dijkstra(graph, directed=False, indices=sources, min_only=True)

    def distance(self, i: int, j: int) -> float:
        """Graph distance between nodes ``i`` and ``j``."""
        if not 0 <= j < self.node_count:
            raise PatternError(f"node {j} does not exist (nodes are 0..{self.node_count - 1})")
        return float(self.distances_from(i)[j])

    def subtree(self, node: int) -> np.ndarray:
        """Indices of ``node`` and every node reached through it by tree arcs, in arc order."""
        if not 0 <= node < self.node_count:
            raise PatternError(f"node {node} does not exist (nodes are 0..{self.node_count - 1})")
        inside = np.zeros(self.node_count, dtype=bool)
        inside[node] = True
        for arc in self.arcs:
            if not arc.closing and inside[arc.tail]:
                inside[arc.head] = True
        return np.flatnonzero(inside)

    # --- the ways through a node ------------------------------------------------------------

    def ways(self, node: int) -> tuple[tuple[int, int], ...]:
        """The ways through ``node``, one profile curve each (paper, Section 2.1).

        A way ``(i, k)`` is the traversal that arrives from neighbour ``i`` and leaves to
        neighbour ``k`` (``C_ijk``); -1 stands for "starts here" or "ends here". A leaf with
        neighbour ``i`` has the two ways ``(i, -1)`` (``C_ij``) and ``(-1, i)`` (``C_ji``); a node
        of degree d >= 2 has d ways, the corners between its neighbours taken counter-clockwise
        in the plane layout, so every neighbour appears once as arrival and once as departure.
        An isolated root has the single way ``(-1, -1)``.
        """
        around = self.neighbours[node]
        if len(around) == 0:
            return ((-1, -1),)
        if len(around) == 1:
            return ((around[0], -1), (-1, around[0]))
        if len(around) == 2:  # the general rule below, without numpy: it runs once per node per frame
            points = self._position_list
            x, y = points[node]
            angles = [math.atan2(points[k][1] - y, points[k][0] - x) for k in around]
            first, second = (around[0], around[1]) if angles[0] <= angles[1] else (around[1], around[0])
            return ((first, second), (second, first))
        offsets = self.positions[list(around)] - self.positions[node]
        order = np.argsort(np.arctan2(offsets[:, 1], offsets[:, 0]), kind="stable")
        ring = [around[i] for i in order]
        return tuple((ring[m], ring[(m + 1) % len(ring)]) for m in range(len(ring)))
