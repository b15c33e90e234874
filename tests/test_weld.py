"""Weld-safe output (issue 10, section 5): the report that counts what an importer's weld would do,
and the pass that makes a carved mesh one the weld leaves as it is."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial import cKDTree

from pipeline.geometry.surface import signed_volume
from pipeline.geometry.weld import LIFT_AREA, WeldReport, _areas, _Incidence, _lift, weld_report, weld_safe


def two_boxes_touching_along_an_edge(padding: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Two unit boxes meeting along one edge, each with its own vertices there (a pinch).
    ``padding`` unused far-away vertices come first, so the boxes' indices are large."""
    first = trimesh.creation.box(extents=(1, 1, 1))
    second = trimesh.creation.box(extents=(1, 1, 1))
    second.apply_translation([1.0, 1.0, 0.0])
    spare = 10.0 + np.arange(padding, dtype=np.float64)[:, None] * np.array([1.0, 0.0, 0.0])
    vertices = np.concatenate([spare, first.vertices, second.vertices])
    faces = np.concatenate([first.faces, second.faces + len(first.vertices)]) + padding
    return vertices, faces


def is_closed_manifold(faces: np.ndarray) -> bool:
    """Every edge in exactly two faces, running opposite ways."""
    a, b = faces.ravel(), np.roll(faces, -1, axis=1).ravel()
    directed = set(zip(a.tolist(), b.tolist()))
    return len(directed) == len(a) and all((j, i) in directed for i, j in directed)


def moved_at_most(before: np.ndarray, after: np.ndarray) -> float:
    """The farthest any output point lies from every input point."""
    return float(cKDTree(before).query(after)[0].max())


def test_the_weld_report_sees_a_pinch() -> None:
    vertices, faces = two_boxes_touching_along_an_edge()
    report = weld_report(vertices, faces, 3e-7)
    # The shared edge: its two ends are pairs of distinct points at one place; welded, the edge
    # has four faces.
    assert (report.close_groups, report.non_manifold_edges, report.zero_area_faces, report.collapsed_faces) == (2, 1, 0, 0)
    assert not report.safe and report.open_edges == 0
    apart = vertices.copy()
    apart[len(vertices) // 2 :] += 1e-3
    assert weld_report(apart, faces, 3e-7).safe


def test_a_sliver_is_a_zero_area_face() -> None:
    vertices = np.array([[0, 0, 0], [1, 0, 0], [0.5, 1e-15, 0], [0, 1, 0.0]])
    report = weld_report(vertices, np.array([[0, 1, 2], [0, 1, 3]]), 1e-7)
    assert report.zero_area_faces == 1 and report.close_groups == 0 and not report.safe


@pytest.mark.parametrize("padding", [0, 120_000])
def test_a_pinch_is_parted_not_welded(padding: int) -> None:
    """Welding the two boxes' shared edge would give it four faces: the points move apart instead,
    by less than the weld distance. With 120,000 vertices before them the edge keys pass int32
    (the labels were int32 once, and the keys of the welded edges overflowed)."""
    vertices, faces = two_boxes_touching_along_an_edge(padding)
    tolerance = 3e-7
    safe = weld_safe(vertices, faces, np.zeros(len(faces), dtype=bool), tolerance)
    assert safe.report == WeldReport(0, 0, 0, 0, 0)
    assert safe.report == weld_report(safe.vertices, safe.faces, tolerance)
    # Moved along their normals first (0.86 tolerances apart then), along the line between them next.
    assert (safe.welded, safe.parted) == (0, 8)
    assert is_closed_manifold(safe.faces) and len(safe.faces) == len(faces)
    assert moved_at_most(vertices, safe.vertices) < tolerance
    assert signed_volume(safe.vertices, safe.faces) == pytest.approx(2.0, abs=1e-5)


def sphere_with_a_short_edge(tolerance: float) -> tuple[np.ndarray, np.ndarray, int]:
    """An icosphere with one vertex moved to within half the tolerance of a neighbour."""
    ball = trimesh.creation.icosphere(subdivisions=2)
    vertices, faces = np.array(ball.vertices), np.array(ball.faces)
    first, second = faces[0, 0], faces[0, 1]
    vertices[second] = vertices[first] + 0.5 * tolerance * (vertices[second] - vertices[first]) / np.linalg.norm(
        vertices[second] - vertices[first]
    )
    return vertices, faces, first


def test_a_short_edge_is_welded() -> None:
    tolerance = 1e-7
    vertices, faces, _ = sphere_with_a_short_edge(tolerance)
    before = weld_report(vertices, faces, tolerance)
    assert before.close_groups == 1 and before.collapsed_faces == 2 and before.non_manifold_edges == 0
    safe = weld_safe(vertices, faces, np.arange(len(faces)) % 2 == 0, tolerance)
    assert safe.report.safe and safe.welded == 1 and safe.parted == 0
    assert len(safe.faces) == len(faces) - 2 and len(safe.vertices) == len(vertices) - 1
    assert is_closed_manifold(safe.faces)
    assert len(safe.flags) == len(safe.faces)
    assert moved_at_most(vertices, safe.vertices) < tolerance


def sphere_with_a_cap() -> tuple[np.ndarray, np.ndarray]:
    """An icosphere whose face (a, b, c) is split at the midpoint m of its edge ab, with the
    zero-area cap (m, a, b) closing it: the shape the Boolean leaves where a cut ends on an edge."""
    ball = trimesh.creation.icosphere(subdivisions=1)
    vertices, faces = np.array(ball.vertices), np.array(ball.faces)
    a, b, c = faces[0]
    m = len(vertices)
    vertices = np.vstack([vertices, 0.5 * (vertices[a] + vertices[b])])
    faces = np.vstack([faces[1:], [[a, m, c], [m, b, c], [m, a, b]]])
    return vertices, faces


def test_a_zero_area_cap_is_flipped_away() -> None:
    vertices, faces = sphere_with_a_cap()
    tolerance = 1e-7
    assert weld_report(vertices, faces, tolerance).zero_area_faces == 1 and is_closed_manifold(faces)
    safe = weld_safe(vertices, faces, np.zeros(len(faces), dtype=bool), tolerance)
    assert safe.report.safe and safe.mended == 1 and safe.welded == safe.parted == 0
    assert is_closed_manifold(safe.faces) and len(safe.faces) == len(faces)
    np.testing.assert_array_equal(safe.vertices, vertices)  # a flip moves no point
    assert signed_volume(safe.vertices, safe.faces) == pytest.approx(signed_volume(vertices, faces), rel=1e-12)


def sphere_with_a_tiny_face(tolerance: float) -> tuple[np.ndarray, np.ndarray]:
    """An icosphere with one face split 1-to-3 twice, towards its first corner, until the face
    next to that corner has edges of about 1.4 tolerances and an area under tolerance**2."""
    ball = trimesh.creation.icosphere(subdivisions=1)
    vertices, faces = [*np.array(ball.vertices)], [list(f) for f in np.array(ball.faces)]
    a, b, c = faces.pop(0)
    direction_b = (vertices[b] - vertices[a]) / np.linalg.norm(vertices[b] - vertices[a])
    direction_c = (vertices[c] - vertices[a]) / np.linalg.norm(vertices[c] - vertices[a])
    p = vertices[a] + 1.4 * tolerance * direction_b
    q = vertices[a] + 1.4 * tolerance * direction_c
    vertices += [p, q]
    ip, iq = len(vertices) - 2, len(vertices) - 1
    # The face a-b-c as a tiny a-p-q, p-b-c-q as two faces; p lies on ab and q on ac, so the
    # neighbours across ab and ac are split there as well.
    faces += [[a, ip, iq], [ip, b, c], [ip, c, iq]]
    for edge, point in (((b, a), ip), ((a, c), iq)):
        index = next(i for i, f in enumerate(faces) if edge[0] in f and edge[1] in f and ip not in f and iq not in f)
        face = faces.pop(index)
        k = face.index(edge[0])
        assert face[(k + 1) % 3] == edge[1]
        other = face[(k + 2) % 3]
        faces += [[edge[0], point, other], [point, edge[1], other]]
    return np.array(vertices), np.array(faces)


def test_a_tiny_face_is_collapsed() -> None:
    tolerance = 1e-7
    vertices, faces = sphere_with_a_tiny_face(tolerance)
    before = weld_report(vertices, faces, tolerance)
    assert is_closed_manifold(faces) and before.close_groups == 0 and before.zero_area_faces == 1, before
    safe = weld_safe(vertices, faces, np.zeros(len(faces), dtype=bool), tolerance)
    assert safe.report.safe and safe.mended == 1
    assert is_closed_manifold(safe.faces) and len(safe.faces) == len(faces) - 2
    assert moved_at_most(vertices, safe.vertices) < tolerance


def test_an_empty_mesh_stays_empty() -> None:
    safe = weld_safe(np.zeros((0, 3)), np.zeros((0, 3), dtype=np.int64), np.zeros(0, dtype=bool), 1e-7)
    assert len(safe.faces) == 0 and safe.report.safe


@settings(max_examples=25, deadline=None)
@given(
    subdivisions=st.integers(1, 3),
    picks=st.lists(st.tuples(st.integers(0, 10_000), st.integers(0, 2), st.floats(0.0, 2.0)), min_size=1, max_size=12),
)
def test_weld_safe_leaves_nothing_to_weld(subdivisions: int, picks: list[tuple[int, int, float]]) -> None:
    """Points pulled to within 0-2 tolerances of a neighbour along an edge: the result is closed,
    edge-manifold, weld-safe by the independent report, and no point moves a tolerance or more."""
    ball = trimesh.creation.icosphere(subdivisions=subdivisions)
    vertices, faces = np.array(ball.vertices), np.array(ball.faces)
    tolerance = 1e-7
    for face, corner, share in picks:
        first, second = faces[face % len(faces), corner], faces[face % len(faces), (corner + 1) % 3]
        step = vertices[second] - vertices[first]
        if np.linalg.norm(step) > 0:  # an earlier pick may have put the two on one spot already
            vertices[second] = vertices[first] + share * tolerance * step / np.linalg.norm(step)
    safe = weld_safe(vertices, faces, np.zeros(len(faces), dtype=bool), tolerance)
    report = weld_report(safe.vertices, safe.faces, tolerance)
    assert report == safe.report and report.safe and report.non_manifold_edges == report.open_edges == 0
    assert is_closed_manifold(safe.faces)
    assert moved_at_most(vertices, safe.vertices) < tolerance
    assert signed_volume(safe.vertices, safe.faces) == pytest.approx(signed_volume(vertices, faces), abs=1e-5)


@pytest.mark.parametrize("mesh", ["tiny face", "cap"])
def test_a_face_no_flip_or_collapse_can_take_is_lifted(mesh: str) -> None:
    """The last resort of the mending (the camel with glass/star left one such face): the corner
    opposite the longest edge moves across it, in the surface round it, until the face has area."""
    tolerance = 1e-7
    vertices, faces = sphere_with_a_tiny_face(tolerance) if mesh == "tiny face" else sphere_with_a_cap()
    cap = int(np.argmin(_areas(vertices, faces)))
    assert _areas(vertices, faces)[cap] <= tolerance**2
    before = vertices.copy()
    normals = np.cross(vertices[faces[:, 1]] - vertices[faces[:, 0]], vertices[faces[:, 2]] - vertices[faces[:, 0]])
    assert not _lift(vertices, faces, _Incidence(faces, faces[cap]), cap, tolerance, {int(faces[cap, 0])})  # touched: later
    assert _lift(vertices, faces, _Incidence(faces, faces[cap]), cap, tolerance, set())
    areas = _areas(vertices, faces)
    assert areas[cap] == pytest.approx(LIFT_AREA * tolerance**2, rel=1e-6) and areas.min() > tolerance**2
    after = np.cross(vertices[faces[:, 1]] - vertices[faces[:, 0]], vertices[faces[:, 2]] - vertices[faces[:, 0]])
    others = np.arange(len(faces)) != cap
    assert np.all(np.einsum("ij,ij->i", normals[others], after[others]) > 0)  # nothing folded
    assert np.count_nonzero(np.any(vertices != before, axis=1)) == 1
    assert moved_at_most(before, vertices) < 3 * tolerance
    assert weld_report(vertices, faces, tolerance).safe


def defective_mesh(kind: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(vertices, faces, defect)``: a mesh with one thing a weld would change, and the points of it."""
    tolerance = 1e-7
    if kind == "pinch":
        vertices, faces = two_boxes_touching_along_an_edge()
        defect = np.flatnonzero(np.isclose(vertices[:, 0], 0.5) & np.isclose(vertices[:, 1], 0.5))
    elif kind == "short edge":
        vertices, faces, first = sphere_with_a_short_edge(tolerance)
        defect = np.array([first, faces[0, 1]])
    elif kind == "cap":
        vertices, faces = sphere_with_a_cap()
        defect = np.unique(faces[np.argmin(_areas(vertices, faces))])
    else:
        vertices, faces = sphere_with_a_tiny_face(tolerance)
        defect = np.unique(faces[np.argmin(_areas(vertices, faces))])
    return vertices, faces, defect


@pytest.mark.parametrize("kind", ["pinch", "short edge", "cap", "tiny face"])
def test_a_region_round_the_defect_gives_the_same_mesh(kind: str) -> None:
    """The region a carve passes (its crack's box) only saves searching: round the defect, the
    result is bit for bit the one the whole-mesh pass gives."""
    vertices, faces, defect = defective_mesh(kind)
    tolerance = 3e-7 if kind == "pinch" else 1e-7
    flags = np.arange(len(faces)) % 2 == 0
    whole = weld_safe(vertices, faces, flags, tolerance)
    local = weld_safe(vertices, faces, flags, tolerance, (vertices[defect].min(axis=0), vertices[defect].max(axis=0)))
    assert whole.welded + whole.parted + whole.mended > 0
    for field in ("vertices", "faces", "flags"):
        np.testing.assert_array_equal(getattr(local, field), getattr(whole, field))
    assert (local.welded, local.parted, local.mended, local.report) == (whole.welded, whole.parted, whole.mended, whole.report)


@pytest.mark.parametrize("kind", ["pinch", "short edge", "cap", "tiny face"])
def test_outside_the_region_the_mesh_is_passed_through(kind: str) -> None:
    """Away from the region (a box beyond the mesh) nothing is searched, so the defect stays, and the
    report, which covers the region, finds nothing there: the caller vouches for the rest (a carve's
    object, loaded and checked)."""
    vertices, faces, _ = defective_mesh(kind)
    far = (np.full(3, 50.0), np.full(3, 51.0))
    local = weld_safe(vertices, faces, np.zeros(len(faces), dtype=bool), 1e-7, far)
    np.testing.assert_array_equal(local.vertices, vertices)
    np.testing.assert_array_equal(local.faces, faces)
    assert local.report.safe and (local.welded, local.parted, local.mended) == (0, 0, 0)
    assert not weld_report(vertices, faces, 1e-7).safe
