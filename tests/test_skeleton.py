"""Mapping patterns onto meshes (paper, Section 3.1): straightest-geodesic marching and frames."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from conftest import REPO
from helpers.meshes import cube, grid, sphere
from hypothesis import given, settings
from hypothesis import strategies as st

from pipeline.crack.pattern import Arc, CrackPattern
from pipeline.errors import MeshError
from pipeline.geometry.skeleton import anchor_at, anchor_by_ray, map_pattern, walk
from pipeline.geometry.surface import SurfaceMesh


def test_on_a_plane_the_skeleton_is_the_plane_layout(y_pattern: CrackPattern) -> None:
    mesh = grid()
    anchor = anchor_at(mesh, [0.1, 0.05, 0.0])
    skeleton = map_pattern(mesh, y_pattern, anchor, np.array([1.0, 0.0, 0.0]), scale=0.7)
    expected = 0.7 * y_pattern.positions + [0.1, 0.05]
    np.testing.assert_allclose(skeleton.nodes[:, :2], expected, atol=1e-9)
    np.testing.assert_allclose(skeleton.nodes[:, 2], 0.0, atol=1e-12)
    for arc in skeleton.arcs:
        assert arc.length == pytest.approx(0.7 * y_pattern.arcs[arc.arc].length, rel=1e-9)
        assert len(arc.points) > 2  # crossed mesh edges
    assert skeleton.vertex_count > y_pattern.node_count


def test_frames_are_orthonormal_and_follow_the_surface() -> None:
    mesh = sphere()
    pattern = CrackPattern(3, (Arc(0, 1, 0.8, 0.0), Arc(1, 2, 0.6, 0.9)))
    skeleton = map_pattern(mesh, pattern, anchor_at(mesh, [0, 0, 1.0], tolerance=0.01), np.array([1.0, 0, 0]), 1.0)
    for arc in skeleton.arcs:
        n, d, t = arc.normals, arc.directions, arc.binormals
        np.testing.assert_allclose(np.linalg.norm(n, axis=1), 1.0, atol=1e-12)
        np.testing.assert_allclose(np.linalg.norm(d, axis=1), 1.0, atol=1e-12)
        np.testing.assert_allclose(np.einsum("ij,ij->i", n, d), 0.0, atol=1e-12)
        np.testing.assert_allclose(np.linalg.norm(t, axis=1), 1.0, atol=1e-12)
        # On the unit sphere the normal points away from the centre.
        assert np.all(np.einsum("ij,ij->i", n, arc.points) > 0.99)


def test_turns_are_counter_clockwise_seen_from_outside() -> None:
    mesh = grid()
    pattern = CrackPattern(3, (Arc(0, 1, 1.0, 0.0), Arc(1, 2, 1.0, np.pi / 2)))
    skeleton = map_pattern(mesh, pattern, anchor_at(mesh, [-0.5, -0.5, 0]), np.array([1.0, 0, 0]), 1.0)
    np.testing.assert_allclose(skeleton.nodes[2], [0.5, 0.5, 0.0], atol=1e-9)


def test_crossing_a_sharp_crease_keeps_the_length() -> None:
    mesh = cube()
    start = anchor_at(mesh, [0.0, 0.0, 1.0])
    result = walk(mesh, start, np.array([1.0, 0.0, 0.0]), 2.0)
    points = np.array(result.points)
    assert np.sum(np.linalg.norm(np.diff(points, axis=0), axis=1)) == pytest.approx(2.0)
    np.testing.assert_allclose(points[-1], [1.0, 0.0, 0.0], atol=1e-9)  # over the edge, down the side
    assert not result.truncated


def test_a_walk_wraps_around_a_closed_surface() -> None:
    mesh = cube()
    start = anchor_at(mesh, [0.0, 0.3, 1.0])
    result = walk(mesh, start, np.array([1.0, 0.0, 0.0]), 8.0)  # once around the cube
    np.testing.assert_allclose(result.points[-1], [0.0, 0.3, 1.0], atol=1e-9)


@settings(max_examples=40, deadline=None)
@given(theta=st.floats(0.2, 2.9), phi=st.floats(0.0, 6.28), heading=st.floats(0.0, 6.28), length=st.floats(0.05, 3.0))
def test_walks_on_a_sphere_stay_on_it_and_keep_their_length(theta: float, phi: float, heading: float, length: float) -> None:
    mesh = sphere(3)
    target = np.array([np.sin(theta) * np.cos(phi), np.sin(theta) * np.sin(phi), np.cos(theta)])
    start = anchor_at(mesh, target, tolerance=0.05)
    direction = np.array([np.cos(heading), np.sin(heading), 0.3])
    if np.linalg.norm(np.cross(direction, mesh.face_normals[start.face])) < 0.1:
        return
    result = walk(mesh, start, direction, length)
    points = np.array(result.points)
    assert np.sum(np.linalg.norm(np.diff(points, axis=0), axis=1)) == pytest.approx(length, rel=1e-9)
    radii = np.linalg.norm(points, axis=1)
    assert np.all(radii < 1.0 + 1e-9) and np.all(radii > 0.98)


def test_an_open_boundary_stops_the_crack() -> None:
    mesh = grid(n=4, size=2.0)
    pattern = CrackPattern(3, (Arc(0, 1, 3.0, 0.0), Arc(1, 2, 0.5, 0.0)))
    skeleton = map_pattern(mesh, pattern, anchor_at(mesh, [0.0, 0.1, 0.0]), np.array([1.0, 0, 0]), 1.0)
    assert skeleton.arcs[0].truncated
    np.testing.assert_allclose(skeleton.arcs[0].points[-1][:2], [1.0, 0.1], atol=1e-9)
    assert list(skeleton.reached) == [True, False, False]
    assert len(skeleton.arcs) == 1


def test_a_closing_arc_joins_its_mapped_end_nodes(square_pattern: CrackPattern) -> None:
    mesh = sphere()
    skeleton = map_pattern(mesh, square_pattern, anchor_at(mesh, [0, 0, 1.0], tolerance=0.01), np.array([1.0, 0, 0]), 0.3)
    closing = skeleton.arcs[3]
    np.testing.assert_allclose(closing.points[0], skeleton.nodes[3])
    np.testing.assert_allclose(closing.points[-1], skeleton.nodes[0])


def test_big_and_small_meshes() -> None:
    bunny = trimesh.load(REPO / "tests" / "data" / "bunny00.off", process=False)
    mesh = SurfaceMesh(bunny.vertices, bunny.faces)
    pattern = CrackPattern(2, (Arc(0, 1, 1.0, 0.0),))
    anchor = anchor_by_ray(mesh, mesh.vertices.mean(axis=0) + [0, 0, 10 * mesh.scale], [0, 0, -1.0])
    skeleton = map_pattern(mesh, pattern, anchor, np.array([1.0, 0, 0]), 0.3 * mesh.scale)
    assert skeleton.arcs[0].length == pytest.approx(0.3 * mesh.scale, rel=1e-9)
    assert len(skeleton.arcs[0].points) > 20


def test_anchor_errors() -> None:
    mesh = cube()
    with pytest.raises(MeshError, match="from the surface"):
        anchor_at(mesh, [0.0, 0.0, 1.5])
    with pytest.raises(MeshError, match="misses the mesh"):
        anchor_by_ray(mesh, [5.0, 5.0, 5.0], [1.0, 0.0, 0.0])
    hit = anchor_by_ray(mesh, [0.2, 0.1, 5.0], [0.0, 0.0, -1.0])
    np.testing.assert_allclose(hit.position(mesh), [0.2, 0.1, 1.0], atol=1e-12)
    with pytest.raises(MeshError, match="along the surface normal"):
        walk(mesh, anchor_at(mesh, [0, 0, 1.0]), np.array([0.0, 0.0, 1.0]), 1.0)
    with pytest.raises(MeshError, match="scale must be"):
        map_pattern(mesh, CrackPattern(1, ()), anchor_at(mesh, [0, 0, 1.0]), np.array([1.0, 0, 0]), 0.0)


def test_mesh_errors() -> None:
    with pytest.raises(MeshError, match="no faces"):
        SurfaceMesh(np.zeros((3, 3)), np.zeros((0, 3)))
    with pytest.raises(MeshError, match="not finite"):
        SurfaceMesh([[0, 0, 0], [1, 0, np.nan], [0, 1, 0]], [[0, 1, 2]])
    with pytest.raises(MeshError, match="outside"):
        SurfaceMesh([[0, 0, 0], [1, 0, 0], [0, 1, 0]], [[0, 1, 3]])
    with pytest.raises(MeshError, match="degenerate"):
        SurfaceMesh([[0, 0, 0], [1, 0, 0], [2, 0, 0]], [[0, 1, 2]])
    fan = SurfaceMesh([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1]], [[0, 1, 2], [1, 0, 3], [0, 1, 4]])
    with pytest.raises(MeshError, match="non-manifold"):
        fan.neighbours
    assert grid(2).boundary_edge_count == 8


BUNNY_FOR_CLOSEST: list[SurfaceMesh] = []


@settings(max_examples=60, deadline=None)
@given(
    shape=st.sampled_from(["sphere", "cube", "bunny"]),
    share=st.tuples(*[st.floats(-0.3, 1.3)] * 3),
    on_vertex=st.booleans(),
    index=st.integers(0, 10**6),
)
def test_the_closest_point_is_the_nearest_of_every_face(shape: str, share: tuple, on_vertex: bool, index: int) -> None:
    """SurfaceMesh.closest_point tests only faces whose boxes lie within the nearest vertex's
    distance; it must give exactly what testing every face gives (points inside, outside, on vertices)."""
    from pipeline.geometry.mesh_files import load_mesh
    from pipeline.geometry.surface import barycentric, closest_points_on_triangles

    if shape == "bunny":
        if not BUNNY_FOR_CLOSEST:
            BUNNY_FOR_CLOSEST.append(load_mesh(REPO / "tests" / "data" / "bunny00.off").mesh)
        mesh = BUNNY_FOR_CLOSEST[0]
    else:
        mesh = sphere(3) if shape == "sphere" else cube()
    low, high = mesh.vertices.min(axis=0), mesh.vertices.max(axis=0)
    point = mesh.vertices[index % len(mesh.vertices)] if on_vertex else low + np.array(share) * (high - low)
    face, weights, distance = mesh.closest_point(point)
    everywhere = closest_points_on_triangles(point, mesh.corners)
    distances = np.linalg.norm(everywhere - point, axis=1)
    assert face == int(np.argmin(distances)) and distance == distances[face]
    assert np.array_equal(weights, barycentric(mesh.corners[face], everywhere[face]))


@pytest.mark.parametrize("shape", ["grid", "sphere", "cube", "bunny"])
def test_each_edge_enters_the_same_edge_of_the_face_across_it(shape: str) -> None:
    """entry_edges comes from the half-edge pairing (not a search of the neighbour's three edges):
    edge k of a face is edge entry[k] of the face across it, run the other way; -1 exactly on a
    boundary (the grid's rim)."""
    from pipeline.geometry.mesh_files import load_mesh

    mesh = {
        "grid": grid,
        "sphere": sphere,
        "cube": cube,
        "bunny": lambda: load_mesh(REPO / "tests" / "data" / "bunny00.off").mesh,
    }[shape]()
    faces, across, entry = mesh.faces, mesh.neighbours, mesh.entry_edges
    assert np.array_equal(across < 0, entry < 0)
    assert (shape == "grid") == bool((across < 0).any())
    face, k = np.nonzero(across >= 0)
    other, e = across[face, k], entry[face, k]
    assert np.array_equal(faces[face, k], faces[other, (e + 1) % 3])
    assert np.array_equal(faces[face, (k + 1) % 3], faces[other, e])
