"""Pattern synthesis: from a designer's coarse pattern, or a procedural generator, to the final
template (paper, Sections 1.2 and 5).

Everything here works on :class:`~pipeline.crack.pattern.LayoutGraph` (plane positions and edges,
node 0 the root) and is pure: every random choice comes from a generator seeded explicitly, so
the same parameters and seed give the same pattern bit for bit.

* :func:`perturb` inserts nodes on arcs and displaces them at random (stone, the eggshell).
* :func:`smooth` rounds chains of binary nodes by corner cutting while it keeps nodes whose turn
  is sharper than a threshold (the wine glass: "progressively smoothing some of its parts while
  preserving some obtuse sharp angles").
* Generators: :func:`radial_star` (glass, ice: spokes from an impact point and concentric
  rings), :func:`fibre_cracks` (wood), :func:`branching` (stone, metal), :func:`network` (clay),
  and :func:`coarse` (points and edges given by hand). Parameter names follow Houdini's RBD
  Material Fracture where one matches (radial count, ring count, ring spacing, jaggedness, seed).
* :func:`synthesize` runs a *recipe* (generator, parameters, seed, then perturb/smooth steps)
  and assigns per-material profile curves, tapering them away from the root.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import scipy.spatial

from pipeline.crack.pattern import CrackPattern, LayoutGraph
from pipeline.crack.profile import ProfileCurve
from pipeline.crack.template import MATERIALS, CrackTemplate, NodeProfiles
from pipeline.errors import CrackleError, ProfileError, SynthesisError
from pipeline.validation import is_int, is_number

# --- per-material defaults --------------------------------------------------------------------


@dataclass(frozen=True)
class MaterialStyle:
    """Per-material defaults for synthesis.

    Attributes:
        profile: cross section at the root (pattern units: a pattern spans about 1).
        taper: width factor at the node farthest from the root (1: no taper).
        jaggedness: default random displacement of :func:`perturb`, relative to segment length.
        smooth_iterations: default corner-cutting passes of :func:`smooth`.
        sharp_angle: default turn (degrees) above which :func:`smooth` keeps a corner.
        variation: default amplitude of a recipe's ``variation`` of the sections' size along the
            pattern (glass small, stone and clay large; see :class:`SectionShape`).
        roll: default amplitude (degrees) of a recipe's ``roll``: how far the sections' planes
            lean from the surface normal, varying smoothly along the pattern (fracture planes of
            glass and ice tilt and twist; the open gaps of stone, wood and clay hardly).
    """

    profile: ProfileCurve
    taper: float
    jaggedness: float
    smooth_iterations: int
    sharp_angle: float
    variation: float = 0.2
    roll: float = 5.0


def _glass_profile() -> ProfileCurve:
    # A very thin rectangle (paper: "width less than 10 microns"): 4e-5 of the pattern size,
    # reaching a little above the surface so that the Boolean cuts through it cleanly.
    half_width, above, depth = 2e-5, 2e-3, 1.5e-2
    return ProfileCurve(
        np.array([[-half_width, -above], [half_width, -above], [half_width, depth], [-half_width, depth]]),
        closed=True,
        corners=(0, 1, 2, 3),
    )


MATERIAL_STYLES: dict[str, MaterialStyle] = {
    "glass": MaterialStyle(
        _glass_profile(), taper=0.6, jaggedness=0.05, smooth_iterations=2, sharp_angle=35.0, variation=0.08, roll=14.0
    ),
    "ice": MaterialStyle(
        ProfileCurve(np.array([[-2e-3, -4e-3], [2e-3, -4e-3], [6e-4, 4e-2], [-6e-4, 4e-2]]), closed=True, corners=(0, 1)),
        taper=0.35,
        jaggedness=0.12,
        smooth_iterations=1,
        sharp_angle=30.0,
        variation=0.12,
        roll=18.0,
    ),
    "stone": MaterialStyle(
        ProfileCurve(np.array([[-1.2e-2, 0.0], [-4e-3, 1.2e-2], [2e-3, 2.5e-2], [6e-3, 1e-2], [1.1e-2, 0.0]])),
        taper=0.25,
        jaggedness=0.35,
        smooth_iterations=1,
        sharp_angle=25.0,
        variation=0.35,
    ),
    "wood": MaterialStyle(
        ProfileCurve(np.array([[-8e-3, 0.0], [-3e-3, 2e-2], [0.0, 4.5e-2], [3e-3, 2e-2], [8e-3, 0.0]])),
        taper=0.15,
        jaggedness=0.08,
        smooth_iterations=2,
        sharp_angle=40.0,
        variation=0.25,
    ),
    "clay": MaterialStyle(
        ProfileCurve(np.array([[-6e-3, 0.0], [-5e-3, 8e-3], [0.0, 1.2e-2], [5e-3, 8e-3], [6e-3, 0.0]])),
        taper=0.7,
        jaggedness=0.2,
        smooth_iterations=1,
        sharp_angle=30.0,
        variation=0.4,
    ),
    "metal": MaterialStyle(
        ProfileCurve(np.array([[-1.5e-3, 0.0], [0.0, 4e-3], [1.5e-3, 0.0]])),
        taper=0.2,
        jaggedness=0.1,
        smooth_iterations=1,
        sharp_angle=30.0,
        variation=0.1,
    ),
}

#: A non-convex cross section (the paper's Fig. 3): the crack widens below the surface.
UNDERCUT_PROFILE = ProfileCurve(
    np.array([[-8e-3, 0.0], [-5e-3, 9e-3], [-1e-2, 2e-2], [0.0, 3e-2], [9e-3, 1.9e-2], [4e-3, 8e-3], [7e-3, 0.0]])
)

NAMED_PROFILES: dict[str, ProfileCurve] = {
    **{f"{name}": style.profile for name, style in MATERIAL_STYLES.items()},
    "undercut": UNDERCUT_PROFILE,
}


# --- parameter checks -------------------------------------------------------------------------


def _check(condition: bool, parameter: str, message: str) -> None:
    if not condition:
        raise SynthesisError(f"{parameter}: {message}")


def _positive(value: float, parameter: str) -> float:
    _check(is_number(value) and value > 0, parameter, f"must be a number > 0, got {value!r}")
    return float(value)


def _fraction(value: float, parameter: str) -> float:
    _check(is_number(value) and 0.0 <= value <= 1.0, parameter, f"must lie in [0, 1], got {value!r}")
    return float(value)


def _count(value: int, parameter: str, minimum: int = 1, maximum: int = 100_000) -> int:
    _check(
        is_int(value) and minimum <= value <= maximum,
        parameter,
        f"must be a whole number in [{minimum}, {maximum}], got {value!r}",
    )
    return int(value)


# --- building layouts -------------------------------------------------------------------------


class _LayoutBuilder:
    """Accumulates nodes and edges; node 0 is the root at ``root``."""

    def __init__(self, root: Sequence[float] = (0.0, 0.0)) -> None:
        self.points: list[np.ndarray] = [np.asarray(root, dtype=np.float64).reshape(1, 2)]
        self.count = 1
        self.edges: list[np.ndarray] = []

    def chain(self, start: int, points: np.ndarray, end: int | None = None) -> np.ndarray:
        """Append ``points`` as new nodes chained from node ``start`` (and on to ``end``).

        Returns the indices of the new nodes.
        """
        points = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        index = np.arange(self.count, self.count + len(points))
        self.points.append(points)
        self.count += len(points)
        path = np.concatenate([[start], index] + ([[end]] if end is not None else []))
        self.edges.append(np.column_stack([path[:-1], path[1:]]))
        return index

    def layout(self) -> LayoutGraph:
        edges = np.concatenate(self.edges) if self.edges else np.zeros((0, 2), dtype=np.int64)
        return LayoutGraph(np.concatenate(self.points), edges)


def _jitter_perpendicular(points: np.ndarray, amount: np.ndarray | float, rng: np.random.Generator) -> np.ndarray:
    """Displace polyline vertices (all but the first) across the line by ``N(0, amount)``."""
    if len(points) < 2:
        return points
    tangent = np.gradient(points, axis=0)
    tangent /= np.maximum(np.linalg.norm(tangent, axis=1, keepdims=True), 1e-300)
    normal = np.column_stack([-tangent[:, 1], tangent[:, 0]])
    offsets = rng.normal(0.0, 1.0, len(points))[:, None] * np.asarray(amount).reshape(-1, 1) * normal
    offsets[0] = 0.0
    return points + offsets


def coarse(points: Sequence[Sequence[float]], edges: Sequence[Sequence[int]], seed: int = 0) -> LayoutGraph:
    """A designer's coarse pattern: control points (node 0 the root) and the edges between them.

    Args:
        points: ``(n, 2)`` positions in pattern units.
        edges: ``(m, 2)`` node index pairs.
        seed: unused (a coarse pattern has no random choice); accepted so that every generator
            takes one.
    """
    positions = np.asarray(points, dtype=np.float64)
    _check(positions.ndim == 2 and positions.shape[1] == 2 and len(positions) >= 2, "points", "needs at least 2 [x, y] pairs")
    _check(bool(np.all(np.isfinite(positions))), "points", "must be finite numbers")
    edge_array = np.asarray(edges, dtype=np.int64).reshape(-1, 2)
    _check(len(edge_array) >= 1, "edges", "needs at least one [i, j] pair")
    _check(
        bool(edge_array.min() >= 0 and edge_array.max() < len(positions)),
        "edges",
        f"node indices must lie in 0..{len(positions) - 1}",
    )
    return LayoutGraph(positions - positions[0], edge_array)


def radial_star(
    radial_count: int = 8,
    ring_count: int = 3,
    ring_spacing: float = 0.25,
    radius: float = 1.0,
    jaggedness: float = 0.1,
    segment_length: float = 0.04,
    ring_completeness: float = 0.75,
    seed: int = 0,
) -> LayoutGraph:
    """An impact star: ``radial_count`` spokes from the root and up to ``ring_count`` concentric
    rings ``ring_spacing`` apart joining neighbouring spokes (cycles, as closing arcs).

    Args:
        radial_count: spokes.
        ring_count: rings; each ring segment between two spokes exists with probability
            ``ring_completeness``.
        ring_spacing: distance between rings, pattern units.
        radius: spoke length (each spoke is 75-100 % of it).
        jaggedness: random displacement across a crack, relative to ``segment_length``.
        segment_length: distance between consecutive nodes.
        seed: random seed.
    """
    _count(radial_count, "radial_count")
    _count(ring_count, "ring_count", minimum=0)
    _positive(ring_spacing, "ring_spacing")
    _positive(radius, "radius")
    _fraction(jaggedness, "jaggedness")
    _positive(segment_length, "segment_length")
    _fraction(ring_completeness, "ring_completeness")
    _check(ring_spacing > 2 * segment_length, "ring_spacing", "must exceed twice segment_length so rings do not touch")
    _check(segment_length < radius / 2, "segment_length", "must be below radius / 2")
    rng = np.random.default_rng(seed)
    builder = _LayoutBuilder()
    sector = 2 * np.pi / radial_count
    spoke_angles = np.arange(radial_count) * sector + rng.uniform(-0.25, 0.25, radial_count) * sector
    spokes: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []  # node ids, radii, angles
    for angle in spoke_angles:
        length = radius * rng.uniform(0.75, 1.0)
        steps = max(2, math.ceil(length / segment_length))
        r = np.linspace(0.0, length, steps + 1)[1:]
        points = np.column_stack([r * np.cos(angle), r * np.sin(angle)])
        points = _jitter_perpendicular(np.vstack([[0.0, 0.0], points]), jaggedness * segment_length, rng)[1:]
        ids = builder.chain(0, points)
        spokes.append((ids, np.linalg.norm(points, axis=1), np.arctan2(points[:, 1], points[:, 0])))
    if radial_count >= 2:
        for ring in range(ring_count):
            ring_radius = ring_spacing * (ring + 1) * rng.uniform(0.92, 1.08)
            for k in range(radial_count):
                keep = rng.random() < ring_completeness
                left, right = spokes[k], spokes[(k + 1) % radial_count]
                if not keep or ring_radius > min(left[1][-1], right[1][-1]) - segment_length:
                    continue
                a = int(np.argmin(np.abs(left[1] - ring_radius)))
                b = int(np.argmin(np.abs(right[1] - ring_radius)))
                theta_a, theta_b = left[2][a], right[2][b]
                theta_b = theta_a + np.mod(theta_b - theta_a, 2 * np.pi)
                r_a, r_b = left[1][a], right[1][b]
                arc_length = 0.5 * (r_a + r_b) * (theta_b - theta_a)
                steps = max(2, math.ceil(arc_length / segment_length))
                s = np.linspace(0.0, 1.0, steps + 1)[1:-1]
                theta = theta_a + s * (theta_b - theta_a)
                rr = r_a + s * (r_b - r_a) + rng.normal(0.0, jaggedness * segment_length, len(s))
                points = np.column_stack([rr * np.cos(theta), rr * np.sin(theta)])
                builder.chain(int(left[0][a]), points, end=int(right[0][b]))
    return builder.layout()


def fibre_cracks(
    crack_count: int = 4,
    length: float = 1.0,
    fibre_angle: float = 0.0,
    spacing: float = 0.06,
    waviness: float = 0.01,
    jaggedness: float = 0.1,
    segment_length: float = 0.03,
    seed: int = 0,
) -> LayoutGraph:
    """Long cracks along a fibre direction (wood): a main split through the root and
    ``crack_count - 1`` parallel cracks ``spacing`` apart, each reached by a short bridge that
    steps across the grain from its neighbour nearer the main split.

    Args:
        crack_count: number of long cracks.
        length: length of the main split, pattern units.
        fibre_angle: fibre direction, degrees from the reference direction.
        spacing: distance between neighbouring cracks across the grain.
        waviness: amplitude of the slow sideways wave of a crack.
        jaggedness: random displacement across a crack, relative to ``segment_length``.
        segment_length: distance between consecutive nodes.
        seed: random seed.
    """
    _count(crack_count, "crack_count")
    _positive(length, "length")
    _check(is_number(fibre_angle), "fibre_angle", "must be a finite number of degrees")
    _positive(spacing, "spacing")
    _check(is_number(waviness) and 0 <= waviness < spacing / 2, "waviness", "must lie in [0, spacing / 2)")
    _fraction(jaggedness, "jaggedness")
    _positive(segment_length, "segment_length")
    _check(segment_length < length / 4, "segment_length", "must be below length / 4")
    rng = np.random.default_rng(seed)
    builder = _LayoutBuilder()
    along = np.array([math.cos(math.radians(fibre_angle)), math.sin(math.radians(fibre_angle))])
    across = np.array([-along[1], along[0]])

    def run(x0: float, x1: float, offset: float) -> np.ndarray:
        steps = max(2, math.ceil(abs(x1 - x0) / segment_length))
        x = np.linspace(x0, x1, steps + 1)[1:]
        phase = rng.uniform(0, 2 * np.pi)
        y = (
            offset
            + waviness * np.sin(phase + 2 * np.pi * x / (0.5 * length))
            - waviness * np.sin(phase + 2 * np.pi * x0 / (0.5 * length))
        )
        y += rng.normal(0.0, jaggedness * segment_length, len(x))
        return x[:, None] * along + y[:, None] * across

    # The main split runs both ways from the root.
    crack_nodes: dict[int, tuple[np.ndarray, np.ndarray]] = {}
    half = 0.5 * length
    forward = builder.chain(0, run(0.0, half * rng.uniform(0.8, 1.0), 0.0))
    backward = builder.chain(0, run(0.0, -half * rng.uniform(0.8, 1.0), 0.0))
    main_ids = np.concatenate([backward[::-1], [0], forward])
    main_x = builder_positions(builder)[main_ids] @ along
    crack_nodes[0] = (main_ids, main_x)
    for j in range(1, crack_count):
        side = 1 if j % 2 else -1
        level = (j + 1) // 2
        parent_ids, parent_x = crack_nodes[side * (level - 1)] if level > 1 else crack_nodes[0]
        inner = parent_ids[2:-2] if len(parent_ids) > 4 else parent_ids
        start = int(inner[rng.integers(len(inner))])
        start_point = builder_positions(builder)[start]
        x0 = float(start_point @ along)
        y0 = float(start_point @ across)
        direction = 1.0 if rng.random() < 0.5 else -1.0
        # The bridge: a short step across the grain at a shallow angle.
        target_y = side * spacing * level
        bridge_dx = direction * abs(target_y - y0) / math.tan(math.radians(rng.uniform(20.0, 35.0)))
        bridge_steps = max(2, math.ceil(math.hypot(bridge_dx, target_y - y0) / segment_length))
        s = np.linspace(0.0, 1.0, bridge_steps + 1)[1:]
        bridge = (x0 + s * bridge_dx)[:, None] * along + (y0 + s * (target_y - y0))[:, None] * across
        bridge_ids = builder.chain(start, bridge)
        x_start = x0 + bridge_dx
        run_length = length * rng.uniform(0.3, 0.55)
        run_ids = builder.chain(int(bridge_ids[-1]), run(x_start, x_start + direction * run_length, target_y))
        ids = np.concatenate([bridge_ids[-1:], run_ids])
        crack_nodes[side * level] = (ids, builder_positions(builder)[ids] @ along)
    return builder.layout()


def builder_positions(builder: _LayoutBuilder) -> np.ndarray:
    """All node positions added to ``builder`` so far: ``(n, 2)``."""
    return np.concatenate(builder.points)


def branching(
    branch_count: int = 3,
    generations: int = 3,
    length: float = 0.8,
    branch_probability: float = 0.15,
    branch_angle: float = 40.0,
    length_decay: float = 0.5,
    jaggedness: float = 0.25,
    segment_length: float = 0.04,
    seed: int = 0,
) -> LayoutGraph:
    """Random branching cracks (stone, metal): ``branch_count`` cracks leave the root; each
    grows as a random walk and, at each node, forks with ``branch_probability`` into a side
    crack of the next generation, ``length_decay`` times as long, about ``branch_angle`` off.

    Args:
        branch_count: cracks from the root.
        generations: levels of forking below them.
        length: length of a first-generation crack, pattern units.
        branch_probability: chance of a fork at each node.
        branch_angle: mean fork angle, degrees.
        length_decay: length ratio between generations.
        jaggedness: standard deviation of the turn at each node, relative to one radian.
        segment_length: distance between consecutive nodes.
        seed: random seed.
    """
    _count(branch_count, "branch_count")
    _count(generations, "generations", minimum=0, maximum=8)
    _positive(length, "length")
    _fraction(branch_probability, "branch_probability")
    _check(is_number(branch_angle) and 0 < branch_angle < 180, "branch_angle", "must lie in (0, 180) degrees")
    _check(is_number(length_decay) and 0 < length_decay <= 1, "length_decay", "must lie in (0, 1]")
    _fraction(jaggedness, "jaggedness")
    _positive(segment_length, "segment_length")
    _check(segment_length < length / 2, "segment_length", "must be below length / 2")
    rng = np.random.default_rng(seed)
    builder = _LayoutBuilder()
    sector = 2 * np.pi / branch_count
    # A stack of cracks to grow: (start node, start position, heading, length, generation).
    pending: list[tuple[int, np.ndarray, float, float, int]] = [
        (0, np.zeros(2), float(k * sector + rng.uniform(-0.3, 0.3) * sector), length * rng.uniform(0.8, 1.0), 0)
        for k in range(branch_count)
    ]
    pending.reverse()
    while pending:
        start, position, heading, crack_length, generation = pending.pop()
        steps = max(2, math.ceil(crack_length / segment_length))
        turns = rng.normal(0.0, jaggedness * 0.5, steps)
        # Pull the heading back towards the crack's mean direction so cracks do not curl up.
        headings = heading + np.cumsum(turns) * 0.6
        step = crack_length / steps
        points = position + np.cumsum(step * np.column_stack([np.cos(headings), np.sin(headings)]), axis=0)
        ids = builder.chain(start, points)
        if generation >= generations:
            continue
        forks = np.flatnonzero(rng.random(steps) < branch_probability)
        for f in forks[forks < steps - 1]:
            side = 1.0 if rng.random() < 0.5 else -1.0
            fork_heading = headings[f] + side * math.radians(branch_angle) * rng.uniform(0.7, 1.3)
            pending.append(
                (int(ids[f]), points[f], float(fork_heading), crack_length * length_decay * rng.uniform(0.7, 1.0), generation + 1)
            )
    return builder.layout()


def network(
    cell_count: int = 30, radius: float = 1.0, jaggedness: float = 0.15, segment_length: float = 0.05, seed: int = 0
) -> LayoutGraph:
    """A polygonal network (dried clay, mud): the Voronoi cells of ``cell_count`` random sites in
    a disc of ``radius``, edges subdivided every ``segment_length`` and displaced by
    ``jaggedness``. The cells are cycles: every edge beyond a spanning tree is a closing arc.

    Args:
        cell_count: Voronoi sites in the disc.
        radius: disc radius, pattern units.
        jaggedness: random displacement across an edge, relative to ``segment_length``.
        segment_length: distance between consecutive nodes.
        seed: random seed.
    """
    _count(cell_count, "cell_count", minimum=3)
    _positive(radius, "radius")
    _fraction(jaggedness, "jaggedness")
    _positive(segment_length, "segment_length")
    rng = np.random.default_rng(seed)
    r = radius * np.sqrt(rng.random(cell_count))
    t = rng.uniform(0, 2 * np.pi, cell_count)
    sites = np.column_stack([r * np.cos(t), r * np.sin(t)])
    # A ring of far sites closes the cells at the disc's edge.
    ring_t = np.linspace(0, 2 * np.pi, 16, endpoint=False)
    far = 2.0 * radius * np.column_stack([np.cos(ring_t), np.sin(ring_t)])
    diagram = scipy.spatial.Voronoi(np.vstack([sites, far]))
    vertices = diagram.vertices
    inside = np.linalg.norm(vertices, axis=1) <= radius
    ridge = np.array([rv for rv in diagram.ridge_vertices if rv[0] >= 0 and rv[1] >= 0], dtype=np.int64).reshape(-1, 2)
    ridge = ridge[inside[ridge].all(axis=1)]
    ridge = np.unique(np.sort(ridge, axis=1), axis=0)
    if len(ridge) == 0:
        raise SynthesisError("cell_count: too few cells inside the disc to form a network; raise cell_count")
    used = np.unique(ridge)
    # Keep the connected component of the vertex nearest the centre; it becomes the root.
    root = int(used[np.argmin(np.linalg.norm(vertices[used], axis=1))])
    graph = scipy.sparse.coo_matrix((np.ones(len(ridge)), (ridge[:, 0], ridge[:, 1])), shape=(len(vertices),) * 2)
    _, labels = scipy.sparse.csgraph.connected_components(graph, directed=False)
    keep = np.flatnonzero(labels == labels[root])
    keep = np.concatenate([[root], keep[keep != root]])
    remap = np.full(len(vertices), -1, dtype=np.int64)
    remap[keep] = np.arange(len(keep))
    edges = remap[ridge]
    edges = edges[(edges >= 0).all(axis=1)]
    positions = vertices[keep] - vertices[root]
    layout = LayoutGraph(positions, edges)
    return perturb(layout, segment_length=segment_length, jaggedness=jaggedness, seed=int(rng.integers(2**31)))


GENERATORS: dict[str, Callable[..., LayoutGraph]] = {
    "coarse": coarse,
    "radial_star": radial_star,
    "fibre_cracks": fibre_cracks,
    "branching": branching,
    "network": network,
}


# --- perturbing and smoothing -------------------------------------------------------------------


def perturb(
    layout: LayoutGraph,
    subdivisions: int | None = None,
    segment_length: float | None = None,
    jaggedness: float = 0.2,
    seed: int = 0,
) -> LayoutGraph:
    """Insert nodes on every edge and displace them at random across it.

    Give either ``subdivisions`` (new nodes per edge; 1 doubles the node count of a chain, as
    for the paper's eggshell) or ``segment_length`` (insert until no segment is longer).

    Args:
        layout: the pattern to perturb.
        subdivisions: nodes inserted per edge.
        segment_length: longest segment wanted, pattern units.
        jaggedness: standard deviation of the displacement, relative to the new segment length.
        seed: random seed.

    Returns:
        A new layout: the old nodes keep their indices (and positions), new ones follow.
    """
    if (subdivisions is None) == (segment_length is None):
        raise SynthesisError("perturb: give exactly one of subdivisions or segment_length")
    _fraction(jaggedness, "jaggedness")
    positions, edges = layout.positions, layout.edges
    if len(edges) == 0:
        return layout
    a, b = positions[edges[:, 0]], positions[edges[:, 1]]
    lengths = np.linalg.norm(b - a, axis=1)
    if subdivisions is not None:
        inserted = np.full(len(edges), _count(subdivisions, "subdivisions", minimum=0), dtype=np.int64)
    else:
        inserted = np.maximum(np.ceil(lengths / _positive(segment_length, "segment_length")).astype(np.int64) - 1, 0)
    rng = np.random.default_rng(seed)
    total = int(inserted.sum())
    edge_of = np.repeat(np.arange(len(edges)), inserted)
    # Position of each new node along its edge: k / (inserted + 1).
    first = np.concatenate([[0], np.cumsum(inserted)[:-1]])
    k = np.arange(total) - first[edge_of] + 1
    s = (k / (inserted[edge_of] + 1))[:, None]
    direction = (b - a)[edge_of]
    normal = np.column_stack([-direction[:, 1], direction[:, 0]]) / np.maximum(lengths[edge_of], 1e-300)[:, None]
    step = (lengths / (inserted + 1))[edge_of]
    new_points = a[edge_of] + s * direction + (rng.normal(0.0, 1.0, total) * jaggedness * step)[:, None] * normal
    new_ids = len(positions) + np.arange(total)
    # Each edge becomes the node sequence tail, new nodes..., head; consecutive entries are edges.
    sequence_start = np.concatenate([[0], np.cumsum(inserted + 2)[:-1]])
    sequence = np.empty(int((inserted + 2).sum()), dtype=np.int64)
    sequence[sequence_start] = edges[:, 0]
    sequence[sequence_start[edge_of] + k] = new_ids
    sequence[sequence_start + inserted + 1] = edges[:, 1]
    last_of_sequence = np.zeros(len(sequence), dtype=bool)
    last_of_sequence[sequence_start + inserted + 1] = True
    links = np.flatnonzero(~last_of_sequence)
    new_edges = np.column_stack([sequence[links], sequence[links + 1]])
    return LayoutGraph(np.vstack([positions, new_points]), new_edges)


def _turn_angles(positions: np.ndarray, neighbours: list[list[int]]) -> np.ndarray:
    """Turn (degrees) at every binary node; 0 elsewhere."""
    turns = np.zeros(len(positions))
    for node, around in enumerate(neighbours):
        if len(around) == 2:
            incoming = positions[node] - positions[around[0]]
            outgoing = positions[around[1]] - positions[node]
            cos = np.dot(incoming, outgoing) / max(np.linalg.norm(incoming) * np.linalg.norm(outgoing), 1e-300)
            turns[node] = math.degrees(math.acos(max(-1.0, min(1.0, cos))))
    return turns


def _chains(edges: np.ndarray, fixed: np.ndarray, neighbours: list[list[int]]) -> list[list[int]]:
    """Split the graph into chains of nodes that start and end at fixed nodes and pass only
    through free (binary, gently turning) nodes. A cycle of free nodes is cut at its first node."""
    edge_at: dict[tuple[int, int], int] = {}
    for e, (a, b) in enumerate(edges.tolist()):
        edge_at[(a, b)] = e
        edge_at[(b, a)] = e
    visited = np.zeros(len(edges), dtype=bool)
    chains: list[list[int]] = []

    def walk(start: int, first: int) -> list[int]:
        chain = [start, first]
        visited[edge_at[(start, first)]] = True
        previous, node = start, first
        while not fixed[node]:
            a, b = neighbours[node]
            following = b if a == previous else a
            e = edge_at[(node, following)]
            if visited[e]:
                break
            visited[e] = True
            chain.append(following)
            previous, node = node, following
        return chain

    for node in np.flatnonzero(fixed):
        for other in neighbours[node]:
            if not visited[edge_at[(node, other)]]:
                chains.append(walk(int(node), other))
    for e in np.flatnonzero(~visited):
        if visited[e]:
            continue
        a, b = edges[e]
        fixed[a] = True  # cut the free cycle here
        chains.append(walk(int(a), int(b)))
    return chains


def smooth(layout: LayoutGraph, iterations: int = 2, sharp_angle: float = 35.0) -> LayoutGraph:
    """Round the pattern by Chaikin corner cutting along chains of binary nodes.

    Leaves, branching nodes, the root and every binary node that turns by more than
    ``sharp_angle`` degrees stay where they are; each pass roughly doubles the nodes of a chain.

    Args:
        layout: the pattern to smooth.
        iterations: corner-cutting passes (0 returns the layout unchanged).
        sharp_angle: turn, in degrees, above which a corner is kept sharp.

    Returns:
        A new layout; fixed nodes come first in their old order (the root stays node 0).
    """
    _count(iterations, "iterations", minimum=0, maximum=10)
    _check(is_number(sharp_angle) and 0 <= sharp_angle <= 180, "sharp_angle", "must lie in [0, 180] degrees")
    if iterations == 0:
        return layout
    positions, edges = layout.positions, layout.edges
    neighbours: list[list[int]] = [[] for _ in range(len(positions))]
    for a, b in edges.tolist():
        neighbours[a].append(b)
        neighbours[b].append(a)
    degree = np.array([len(n) for n in neighbours])
    fixed = (degree != 2) | (_turn_angles(positions, neighbours) > sharp_angle)
    fixed[0] = True
    chains = _chains(edges, fixed, neighbours)
    kept = np.flatnonzero(fixed)
    remap = np.full(len(positions), -1, dtype=np.int64)
    remap[kept] = np.arange(len(kept))
    new_points: list[np.ndarray] = [positions[kept]]
    new_edges: list[np.ndarray] = []
    count = len(kept)
    for chain in chains:
        points = positions[chain]
        for _ in range(iterations if len(chain) > 2 else 0):
            q = 0.75 * points[:-1] + 0.25 * points[1:]
            r = 0.25 * points[:-1] + 0.75 * points[1:]
            cut = np.empty((2 * len(q), 2))
            cut[0::2], cut[1::2] = q, r
            points = np.vstack([points[:1], cut[1:-1], points[-1:]])
        inner = points[1:-1]
        ids = np.arange(count, count + len(inner))
        count += len(inner)
        new_points.append(inner)
        path = np.concatenate([[remap[chain[0]]], ids, [remap[chain[-1]]]])
        new_edges.append(np.column_stack([path[:-1], path[1:]]))
    return LayoutGraph(np.vstack(new_points), np.concatenate(new_edges))


# --- profiles and recipes -------------------------------------------------------------------------


@dataclass(frozen=True)
class SectionShape:
    """How a template's sections change along its pattern, beyond the taper from the root (a
    recipe's ``tips``, ``variation`` and ``widen`` tables; issue 36). All off by default.

    Attributes:
        tip_length: pattern units before each free tip (a leaf) over which sections narrow
            (0: no narrowing).
        tip_width: the share of its size a section keeps at the tip itself, in (0, 1]: a hairline.
        variation: amplitude of a seeded, smooth variation of the sections' size, in [0, 1): each
            node's size is multiplied by ``1 + variation * n`` with ``n`` in [-1, 1].
        variation_length: pattern units over which the variation is smooth (its correlation length).
        junctions: how much wider sections are at nodes where three or more arcs meet (0: not).
        root: how much wider sections are at the root, the impact node (0: not).
        lean: amplitude (degrees) of a seeded, smooth lean of the sections' planes from the
            surface normal (see :meth:`ProfileCurve.leaned`), in [0, 45].
        twist: degrees the lean turns per pattern unit away from the root (twist hackle: a
            fracture plane twists as the crack runs), in [-90, 90].
        lean_length: pattern units over which the lean is smooth.
    """

    tip_length: float = 0.0
    tip_width: float = 1.0
    variation: float = 0.0
    variation_length: float = 0.15
    junctions: float = 0.0
    root: float = 0.0
    lean: float = 0.0
    twist: float = 0.0
    lean_length: float = 0.3


#: The largest lean (degrees) a twist may reach: the sections' planes stay well clear of lying
#: along the surface (at 90 degrees a section would be a sheet under it).
LEAN_LIMIT = 60.0

#: Pattern units over which the lean returns to zero before a junction (three or more arcs) and
#: the root. A leaned section is not symmetric about the normal, and the chains meeting at a node
#: each place it in their own frame: with no lean there, they share one section, and a crack
#: growing out of its root never leaves the first frame's crater behind.
LEAN_SETTLE = 0.08


def section_shape(recipe: Mapping[str, Any], style: MaterialStyle) -> SectionShape:
    """A recipe's :class:`SectionShape`: ``tips = { length, width }``, ``variation = { amplitude,
    length }`` (amplitude: the material's, :attr:`MaterialStyle.variation`, when not given),
    ``widen = { junctions, root }`` and ``roll = { amplitude, twist, length }`` (amplitude in
    degrees: the material's, :attr:`MaterialStyle.roll`, when not given).

    Raises:
        SynthesisError: an unknown field or a value out of range, named.
    """

    def table(name: str, known: tuple[str, ...]) -> dict[str, Any]:
        value = recipe.get(name, {})
        if not isinstance(value, Mapping):
            raise SynthesisError(f"{name}: must be a table {{ {', '.join(known)} }}")
        unknown = sorted(set(value) - set(known))
        if unknown:
            raise SynthesisError(f"{name}: unknown field(s) {unknown}; known: {', '.join(known)}")
        return dict(value)

    tips = table("tips", ("length", "width"))
    variation = table("variation", ("amplitude", "length"))
    widen = table("widen", ("junctions", "root"))
    roll = table("roll", ("amplitude", "twist", "length"))
    shape = SectionShape(
        tip_length=tips.get("length", 0.0),
        tip_width=tips.get("width", 0.05 if tips else 1.0),
        variation=variation.get("amplitude", style.variation) if "variation" in recipe else 0.0,
        variation_length=variation.get("length", 0.15),
        junctions=widen.get("junctions", 0.0),
        root=widen.get("root", 0.0),
        lean=roll.get("amplitude", style.roll) if "roll" in recipe else 0.0,
        twist=roll.get("twist", 0.0),
        lean_length=roll.get("length", 0.3),
    )
    _check(
        is_number(shape.tip_length) and shape.tip_length >= 0, "tips.length", f"must be a number >= 0, got {shape.tip_length!r}"
    )
    _check(is_number(shape.tip_width) and 0 < shape.tip_width <= 1, "tips.width", f"must lie in (0, 1], got {shape.tip_width!r}")
    _check(
        is_number(shape.variation) and 0 <= shape.variation < 1,
        "variation.amplitude",
        f"must lie in [0, 1), got {shape.variation!r}",
    )
    _positive(shape.variation_length, "variation.length")
    for name, value in (("widen.junctions", shape.junctions), ("widen.root", shape.root)):
        _check(is_number(value) and 0 <= value <= 4, name, f"must lie in [0, 4], got {value!r}")
    _check(is_number(shape.lean) and 0 <= shape.lean <= 45, "roll.amplitude", f"must lie in [0, 45] degrees, got {shape.lean!r}")
    _check(
        is_number(shape.twist) and -90 <= shape.twist <= 90,
        "roll.twist",
        f"must lie in [-90, 90] degrees per pattern unit, got {shape.twist!r}",
    )
    _positive(shape.lean_length, "roll.length")
    return shape


def section_factors(pattern: CrackPattern, taper: float, shape: SectionShape = SectionShape(), seed: int = 0) -> np.ndarray:
    """``(n,)`` the size of each node's sections relative to the root profile: the taper from the
    root (1 at the root, ``taper`` at the farthest node), times the narrowing to each free tip, the
    seeded variation and the widening at junctions and the root (see :class:`SectionShape`).

    The tip narrowing follows the tree: a node's distance to a tip is the shortest way down its
    subtree to a leaf, so a short branch beside the root does not narrow the root. It is smooth
    (a cosine ramp) and reaches ``tip_width`` at the leaf. The variation is uniform noise per node
    smoothed over the pattern's graph (neighbour averaging, as many passes as ``variation_length``
    takes at the pattern's arc length) and rescaled to [-1, 1].
    """
    _check(is_number(taper) and 0 < taper <= 1, "taper", f"must lie in (0, 1], got {taper!r}")
    distance = pattern.distances_from(0)
    farthest = float(np.max(distance[np.isfinite(distance)])) or 1.0
    factors = 1.0 - (1.0 - taper) * distance / farthest
    count = pattern.node_count
    if shape.tip_length > 0 and count > 1:
        to_tip = np.full(count, np.inf)
        leaves = (pattern.degrees == 1) & (np.arange(count) > 0)
        to_tip[leaves] = 0.0
        for arc in reversed(pattern.arcs):  # tree arcs in traversal order: children after parents
            if not arc.closing:
                to_tip[arc.tail] = min(to_tip[arc.tail], to_tip[arc.head] + arc.length)
        ramp = np.clip(to_tip / shape.tip_length, 0.0, 1.0)
        narrowing = shape.tip_width + (1.0 - shape.tip_width) * 0.5 * (1.0 - np.cos(np.pi * ramp))
        factors = factors * np.where(np.isfinite(to_tip), narrowing, 1.0)
    if shape.variation > 0 and count > 1:
        factors = factors * (1.0 + shape.variation * smooth_noise(pattern, shape.variation_length, _step_seed(seed, 1_000)))
    if shape.junctions > 0:
        factors = np.where(pattern.degrees >= 3, factors * (1.0 + shape.junctions), factors)
    if shape.root > 0:
        factors = factors.copy()
        factors[0] *= 1.0 + shape.root
    return factors


def smooth_noise(pattern: CrackPattern, length: float, seed: int) -> np.ndarray:
    """``(n,)`` seeded noise over the pattern's nodes, in [-1, 1] (zero mean, peak 1): uniform
    noise per node smoothed by neighbour averaging over the graph, as many passes as ``length``
    pattern units take at the pattern's median arc length (random-walk spread grows as the square
    root of the passes)."""
    count = pattern.node_count
    noise = np.random.default_rng(seed).uniform(-1.0, 1.0, count)
    typical = float(np.median([a.length for a in pattern.arcs])) or 1.0
    passes = int(min(200, max(1, round((length / typical) ** 2))))
    tails = np.array([a.tail for a in pattern.arcs])
    heads = np.array([a.head for a in pattern.arcs])
    degree = np.bincount(np.concatenate([tails, heads]), minlength=count).astype(np.float64)
    for _ in range(passes):
        summed = noise.copy()
        np.add.at(summed, tails, noise[heads])
        np.add.at(summed, heads, noise[tails])
        noise = summed / (degree + 1.0)
    noise = noise - noise.mean()
    peak = float(np.max(np.abs(noise)))
    return noise / peak if peak > 0 else noise


def section_leans(pattern: CrackPattern, shape: SectionShape = SectionShape(), seed: int = 0) -> np.ndarray:
    """``(n,)`` each node's lean (radians) of its sections' plane from the surface normal: a
    seeded smooth variation of amplitude ``shape.lean`` (see :func:`smooth_noise`) plus
    ``shape.twist`` degrees per pattern unit of graph distance from the root, held within
    :data:`LEAN_LIMIT` and settled to zero at the root and the junctions (:data:`LEAN_SETTLE`).
    Zeros when the shape asks for neither. The sweep blends sections between
    nodes (paper, Section 3.2), so the plane turns smoothly along every arc."""
    count = pattern.node_count
    degrees = np.zeros(count)
    if (shape.lean == 0 and shape.twist == 0) or count < 2:
        return degrees
    if shape.lean > 0:
        degrees = degrees + shape.lean * smooth_noise(pattern, shape.lean_length, _step_seed(seed, 1_001))
    if shape.twist != 0:
        distance = pattern.distances_from(0)
        degrees = degrees + shape.twist * np.where(np.isfinite(distance), distance, 0.0)
    # Settled to zero at the root and the junctions (see LEAN_SETTLE), by a cosine ramp.
    to_meeting = pattern.distances_from_nearest(np.flatnonzero((pattern.degrees >= 3) | (np.arange(count) == 0)))
    ramp = np.clip(np.where(np.isfinite(to_meeting), to_meeting, np.inf) / LEAN_SETTLE, 0.0, 1.0)
    degrees = degrees * 0.5 * (1.0 - np.cos(np.pi * ramp))
    return np.radians(np.clip(degrees, -LEAN_LIMIT, LEAN_LIMIT))


def assign_profiles(
    pattern: CrackPattern, profile: ProfileCurve, taper: float, shape: SectionShape = SectionShape(), seed: int = 0
) -> tuple[NodeProfiles, ...]:
    """One profile per way through every node: ``profile`` scaled by :func:`section_factors`
    (from 1 at the root down to ``taper`` at the node farthest from it, by graph distance, and
    shaped by ``shape``), leaned by :func:`section_leans`.

    Args:
        pattern: the pattern.
        profile: cross section at the root.
        taper: width factor at the farthest node, in (0, 1].
        shape: tips, variation and widening (none by default).
        seed: the variation's seed.
    """
    factors = section_factors(pattern, taper, shape, seed)
    leans = section_leans(pattern, shape, seed)
    return tuple(
        NodeProfiles.uniform(
            pattern.ways(node),
            (profile if factors[node] == 1.0 else profile.scaled(float(factors[node]))).leaned(float(leans[node])),
        )
        for node in range(pattern.node_count)
    )


def _step_seed(seed: int, step: int) -> int:
    """The seed of recipe step ``step``: derived from the recipe's seed, independent per step."""
    return int(np.random.SeedSequence([seed, step]).generate_state(1)[0])


def synthesize(recipe: Mapping[str, Any]) -> CrackTemplate:
    """Build a template from a recipe.

    A recipe is a mapping::

        {"name": "star", "material": "glass", "description": "...", "seed": 7,
         "generator": "radial_star", "parameters": {...},
         "steps": [{"op": "perturb", "segment_length": 0.02}, {"op": "smooth", "iterations": 2}],
         "profile": "glass", "taper": 0.6}

    ``profile`` names an entry of :data:`NAMED_PROFILES` (default: the material's) or gives a
    curve of its own (see :func:`recipe_profile`), ``taper``
    overrides the material's; perturb and smooth steps take the material's jaggedness,
    iterations and sharp angle unless they give their own.

    Raises:
        SynthesisError: an unknown generator, step or parameter, or a bad value.
    """
    where = f"recipe {recipe.get('material', '?')}/{recipe.get('name', '?')}"
    try:
        return _synthesize(recipe)
    except CrackleError as error:
        raise SynthesisError([f"{where}: {problem}" for problem in error.problems]) from None


def _synthesize(recipe: Mapping[str, Any]) -> CrackTemplate:
    known = {
        "name",
        "material",
        "description",
        "seed",
        "generator",
        "parameters",
        "steps",
        "profile",
        "taper",
        "tips",
        "variation",
        "widen",
        "roll",
    }
    unknown = sorted(set(recipe) - known)
    if unknown:
        raise SynthesisError(f"unknown recipe field(s) {unknown}; known: {sorted(known)}")
    material = recipe.get("material")
    if material not in MATERIAL_STYLES:
        raise SynthesisError(f"material: unknown material {material!r}; known: {', '.join(MATERIALS)}")
    style = MATERIAL_STYLES[material]
    seed = recipe.get("seed", 0)
    _count(seed, "seed", minimum=0, maximum=2**63 - 1)
    generator_name = recipe.get("generator")
    if generator_name not in GENERATORS:
        raise SynthesisError(f"generator: unknown generator {generator_name!r}; known: {', '.join(GENERATORS)}")
    parameters = dict(recipe.get("parameters", {}))
    try:
        layout = GENERATORS[generator_name](**parameters, seed=_step_seed(seed, 0))
    except TypeError as error:
        raise SynthesisError(f"parameters: {error}") from None
    for index, step in enumerate(recipe.get("steps", ()), start=1):
        options = dict(step)
        op = options.pop("op", None)
        if op == "perturb":
            options.setdefault("jaggedness", style.jaggedness)
            layout = _call(perturb, f"steps[{index - 1}]", layout, seed=_step_seed(seed, index), **options)
        elif op == "smooth":
            options.setdefault("iterations", style.smooth_iterations)
            options.setdefault("sharp_angle", style.sharp_angle)
            layout = _call(smooth, f"steps[{index - 1}]", layout, **options)
        else:
            raise SynthesisError(f"steps[{index - 1}].op: unknown step {op!r}; known: perturb, smooth")
    pattern = CrackPattern.from_layout(layout)
    profile = recipe_profile(recipe.get("profile", material))
    profiles = assign_profiles(pattern, profile, recipe.get("taper", style.taper), section_shape(recipe, style), seed)
    synthesis = {
        k: recipe[k]
        for k in ("seed", "generator", "parameters", "steps", "profile", "taper", "tips", "variation", "widen", "roll")
        if k in recipe
    }
    return CrackTemplate(
        name=str(recipe.get("name", "")),
        material=material,
        pattern=pattern,
        profiles=profiles,
        description=str(recipe.get("description", "")),
        synthesis=synthesis,
    )


def recipe_profile(value: Any) -> ProfileCurve:
    """A recipe's ``profile``: a name of :data:`NAMED_PROFILES`, or a curve of its own
    ``{ points = [[u, v], ...], closed = false, corners = [...] }`` (the template editor's).

    Raises:
        SynthesisError: an unknown name, an unknown field, or a curve that is not a valid profile.
    """
    if isinstance(value, Mapping):
        unknown = sorted(set(value) - {"points", "closed", "corners"})
        if unknown:
            raise SynthesisError(f"profile: unknown field(s) {unknown}; known: points, closed, corners")
        try:
            return ProfileCurve(
                np.asarray(value.get("points", []), dtype=np.float64),
                bool(value.get("closed", False)),
                tuple(value.get("corners", ())),
            )
        except (ProfileError, ValueError, TypeError) as error:
            raise SynthesisError(f"profile.points: {error}") from None
    if not isinstance(value, str) or value not in NAMED_PROFILES:
        raise SynthesisError(f"profile: unknown profile {value!r}; known: {', '.join(NAMED_PROFILES)}, or a table of points")
    return NAMED_PROFILES[value]


def _call(function: Callable[..., LayoutGraph], where: str, *args: Any, **kwargs: Any) -> LayoutGraph:
    try:
        return function(*args, **kwargs)
    except TypeError as error:
        raise SynthesisError(f"{where}: {error}") from None
    except SynthesisError as error:
        raise SynthesisError([f"{where}.{p}" for p in error.problems]) from None
