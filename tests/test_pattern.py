"""Crack patterns (paper, Section 2.1): δ/α bookkeeping, layout, distances, ways, validation."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pipeline.crack.pattern import Arc, CrackPattern, LayoutGraph, wrap_angle
from pipeline.errors import PatternError


def test_lengths_and_angles_land_nodes_where_expected(y_pattern: CrackPattern) -> None:
    h = 0.5 / np.sqrt(2)
    np.testing.assert_allclose(y_pattern.positions, [[0, 0], [1, 0], [1 + h, h], [1 + h, -h]], atol=1e-15)


def test_angles_are_relative_to_the_incoming_arc() -> None:
    # A staircase: every arc turns +90 then -90 relative to the one before it.
    arcs = (Arc(0, 1, 1.0, 0.3), Arc(1, 2, 1.0, np.pi / 2), Arc(2, 3, 1.0, -np.pi / 2))
    pattern = CrackPattern(4, arcs)
    c, s = np.cos(0.3), np.sin(0.3)
    np.testing.assert_allclose(pattern.positions[1], [c, s])
    np.testing.assert_allclose(pattern.positions[2], [c - s, s + c])
    np.testing.assert_allclose(pattern.positions[3], [2 * c - s, 2 * s + c])
    np.testing.assert_allclose(pattern.headings, [0.3, 0.3 + np.pi / 2, 0.3])


def test_a_closing_arc_makes_a_cycle(square_pattern: CrackPattern) -> None:
    np.testing.assert_allclose(square_pattern.positions, [[0, 0], [1, 0], [1, 1], [0, 1]], atol=1e-15)
    assert square_pattern.has_cycles
    assert list(square_pattern.degrees) == [2, 2, 2, 2]
    assert square_pattern.parent_arc[0] == -1


def test_measured_fills_closing_arcs_from_the_layout() -> None:
    arcs = (Arc(0, 1, 1.0, 0.0), Arc(1, 2, 1.0, np.pi / 2), Arc(2, 0, 99.0, 5.0, closing=True))
    pattern = CrackPattern.measured(3, arcs)
    assert pattern.arcs[2].length == pytest.approx(np.sqrt(2))
    # Heading of the arc into node 2 is +90 deg; the chord to the root points at -135 deg.
    assert pattern.arcs[2].angle == pytest.approx(wrap_angle(-3 * np.pi / 4 - np.pi / 2))


def test_graph_distance_is_the_minimum_over_paths(square_pattern: CrackPattern, y_pattern: CrackPattern) -> None:
    assert square_pattern.distance(0, 3) == pytest.approx(1.0)  # through the closing arc
    assert square_pattern.distance(0, 2) == pytest.approx(2.0)
    assert y_pattern.distance(2, 3) == pytest.approx(1.0)
    np.testing.assert_allclose(y_pattern.distances_from(0), [0.0, 1.0, 1.5, 1.5])


def test_distances_of_a_single_node() -> None:
    assert list(CrackPattern(1, ()).distances_from(0)) == [0.0]


def test_kinds_of_nodes(y_pattern: CrackPattern) -> None:
    assert [y_pattern.node_kind(n) for n in range(4)] == ["leaf", "n-ary", "leaf", "leaf"]
    assert CrackPattern(1, ()).node_kind(0) == "isolated"


def test_ways_through_nodes(y_pattern: CrackPattern, square_pattern: CrackPattern) -> None:
    assert y_pattern.ways(0) == ((1, -1), (-1, 1))  # leaf: C_ij and C_ji
    assert y_pattern.ways(2) == ((1, -1), (-1, 1))
    three = y_pattern.ways(1)  # n-ary: one way per corner
    assert len(three) == 3
    assert sorted(a for a, _ in three) == [0, 2, 3] and sorted(b for _, b in three) == [0, 2, 3]
    # Counter-clockwise around node 1: towards 3 (-45), towards 2 (+45), towards 0 (180).
    assert three == ((3, 2), (2, 0), (0, 3))
    assert sorted(square_pattern.ways(2)) == [(1, 3), (3, 1)]  # binary
    assert CrackPattern(1, ()).ways(0) == ((-1, -1),)


def test_subtree(y_pattern: CrackPattern) -> None:
    assert list(y_pattern.subtree(1)) == [1, 2, 3]
    assert list(y_pattern.subtree(2)) == [2]


def test_from_layout_measures_lengths_and_angles() -> None:
    layout = LayoutGraph(np.array([[0, 0], [1, 0], [1, 1], [0, 1]]), np.array([[0, 1], [1, 2], [2, 3], [3, 0]]))
    pattern = CrackPattern.from_layout(layout)
    np.testing.assert_allclose(pattern.positions, layout.positions, atol=1e-15)
    assert sum(a.closing for a in pattern.arcs) == 1
    assert all(a.length == pytest.approx(1.0) for a in pattern.arcs)


@st.composite
def random_trees(draw: st.DrawFn) -> LayoutGraph:
    n = draw(st.integers(2, 40))
    parents = [draw(st.integers(0, i - 1)) for i in range(1, n)]
    coordinates = st.floats(-10, 10, allow_nan=False, allow_infinity=False)
    points = np.array([[draw(coordinates), draw(coordinates)] for _ in range(n)])
    points[1:] += np.arange(1, n)[:, None] * 1e-3  # keep joined nodes apart
    return LayoutGraph(points - points[0], np.array([[p, i] for i, p in enumerate(parents, start=1)]))


@settings(max_examples=60, deadline=None)
@given(layout=random_trees())
def test_layout_round_trip_through_lengths_and_angles(layout: LayoutGraph) -> None:
    pattern = CrackPattern.from_layout(layout)
    scale = max(1.0, float(np.abs(layout.positions).max()))
    np.testing.assert_allclose(pattern.positions, layout.positions, atol=1e-9 * scale)
    again = CrackPattern.from_layout(pattern.layout_graph())
    assert [(a.tail, a.head, a.closing) for a in again.arcs] == [(a.tail, a.head, a.closing) for a in pattern.arcs]
    np.testing.assert_allclose([a.length for a in again.arcs], [a.length for a in pattern.arcs], rtol=1e-9)
    np.testing.assert_allclose(np.cos([a.angle for a in again.arcs]), np.cos([a.angle for a in pattern.arcs]), atol=1e-9)


@pytest.mark.parametrize(
    "node_count,arcs,message",
    [
        (0, (), "at least one node"),
        (2, (Arc(0, 5, 1.0, 0.0),), r"arcs\[0\].head: node 5 does not exist"),
        (2, (Arc(-1, 1, 1.0, 0.0),), r"arcs\[0\].tail: node -1 does not exist"),
        (2, (Arc(0, 1, 0.0, 0.0),), r"arcs\[0\].length: must be a finite number > 0"),
        (2, (Arc(0, 1, 1.0, float("nan")),), r"arcs\[0\].angle"),
        (2, (Arc(0, 0, 1.0, 0.0), Arc(0, 1, 1.0, 0.0)), "cannot join node 0 to itself"),
        (2, (Arc(0, 1, 1.0, 0.0), Arc(1, 0, 1.0, 0.0, closing=True)), "already joined"),
        (3, (Arc(1, 2, 1.0, 0.0), Arc(0, 1, 1.0, 0.0)), r"arcs\[0\].tail: node 1 is not reached"),
        (3, (Arc(0, 1, 1.0, 0.0), Arc(1, 2, 1.0, 0.0, closing=True)), "closing arc must end on a node reached earlier"),
        (3, (Arc(0, 1, 1.0, 0.0), Arc(0, 2, 1.0, 0.0), Arc(1, 2, 1.0, 0.0)), "mark this arc `closes = true`"),
        (3, (Arc(0, 1, 1.0, 0.0),), r"1 node\(s\) are not reached"),
        (3, (Arc(0, 1, 1.0, 0.0), Arc(1, 2, 1.0, 1.0), Arc(2, 0, 5.0, 0.0, closing=True)), "disagree with the layout"),
    ],
)
def test_malformed_patterns_are_rejected(node_count: int, arcs: tuple, message: str) -> None:
    with pytest.raises(PatternError, match=message):
        CrackPattern(node_count, arcs)


@pytest.mark.parametrize(
    "positions,edges,message",
    [
        (np.zeros((0, 2)), np.zeros((0, 2)), "at least one node"),
        ([[0, 0], [1, 0]], [[0, 2]], "node indices must lie"),
        ([[0, 0], [0, 0]], [[0, 1]], "same position"),
        ([[0, 0], [1, 0], [2, 0]], [[0, 1]], "not connected to the root"),
    ],
)
def test_bad_layouts_are_rejected(positions: list, edges: list, message: str) -> None:
    with pytest.raises(PatternError, match=message):
        CrackPattern.from_layout(LayoutGraph(np.array(positions, dtype=float), np.array(edges)))


def test_unknown_nodes_in_queries_are_rejected(y_pattern: CrackPattern) -> None:
    with pytest.raises(PatternError, match="node 9 does not exist"):
        y_pattern.distances_from(9)
    with pytest.raises(PatternError, match="node 7 does not exist"):
        y_pattern.distance(0, 7)
    with pytest.raises(PatternError, match="node 4 does not exist"):
        y_pattern.subtree(4)


def test_wrap_angle() -> None:
    np.testing.assert_allclose(wrap_angle(np.array([3 * np.pi, -3 * np.pi / 2, 0.5])), [np.pi, np.pi / 2, 0.5])
