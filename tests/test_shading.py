"""Shading attributes (crease-angle normals, box UVs), turned primitives and procedural images."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from hypothesis import given, settings
from hypothesis import strategies as st

from pipeline.errors import MeshError
from pipeline.geometry.carve import CrackedMesh
from pipeline.geometry.object_frame import posed
from pipeline.geometry.primitives import primitive_mesh, primitive_size_problem, turned
from pipeline.geometry.shading import box_uvs, crease_normals, shaded
from pipeline.geometry.surface import signed_volume
from pipeline.scene import procedural


def test_a_box_keeps_its_edges_hard() -> None:
    box = primitive_mesh("box", ())
    mesh = shaded(box.vertices, box.faces, smooth=True, crease_angle=40.0)
    assert len(mesh.vertices) == 24  # each corner split three ways: one normal per face it touches
    axis_aligned = np.isclose(np.abs(mesh.normals).max(axis=1), 1.0)
    assert axis_aligned.all()


def test_a_sphere_is_smooth_everywhere() -> None:
    sphere = primitive_mesh("sphere", (1.0,))
    mesh = shaded(sphere.vertices, sphere.faces, smooth=True, crease_angle=40.0)
    assert len(mesh.vertices) == len(sphere.vertices)  # nothing split
    radial = mesh.vertices / np.linalg.norm(mesh.vertices, axis=1, keepdims=True)
    assert np.min(np.einsum("ij,ij->i", radial, mesh.normals)) > 0.999


@pytest.mark.parametrize("angle,expected", [(0.0, 24), (89.0, 24), (91.0, 8), (180.0, 8)])
def test_the_crease_angle_decides(angle: float, expected: int) -> None:
    box = primitive_mesh("box", ())
    assert len(shaded(box.vertices, box.faces, True, angle).vertices) == expected


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 2**31 - 1), st.floats(0.0, 180.0))
def test_crease_normals_are_unit_and_face_their_face(seed: int, angle: float) -> None:
    rng = np.random.default_rng(seed)
    mesh = trimesh.creation.icosphere(subdivisions=2)
    vertices = np.asarray(mesh.vertices) * (1.0 + 0.2 * rng.random((len(mesh.vertices), 1)))
    normals, labels = crease_normals(vertices, np.asarray(mesh.faces), angle)
    assert np.allclose(np.linalg.norm(normals, axis=2), 1.0)
    corners = vertices[mesh.faces]
    face = np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0])
    face /= np.linalg.norm(face, axis=1, keepdims=True)
    # A corner's normal averages faces within the crease angle of its own face: never behind it.
    assert np.min(np.einsum("ijk,ik->ij", normals, face)) > -1e-9
    assert labels.shape == mesh.faces.shape


def test_box_uvs_project_along_the_dominant_axis() -> None:
    box = primitive_mesh("box", (2.0, 2.0, 2.0))
    uvs, labels = box_uvs(box.vertices, box.faces, scale=0.5)
    assert uvs.shape == (12, 3, 2) and set(np.unique(labels)) == set(range(6))
    assert np.allclose(np.abs(uvs), 2.0)  # corners at +-1 over 0.5 units per repeat
    mesh = shaded(box.vertices, box.faces, smooth=False, uv_scale=0.5)
    assert mesh.normals is None and mesh.uvs.shape == (24, 2)


def test_posed_crack_walls_stay_flat_and_surfaces_smooth() -> None:
    sphere = primitive_mesh("sphere", (1.0,))
    crack = np.zeros(len(sphere.faces), dtype=bool)
    crack[:40] = True
    cracked = CrackedMesh(sphere.vertices, sphere.faces, crack, signed_volume(sphere.vertices, sphere.faces))
    to_world = np.diag([2.0, 2.0, 2.0, 1.0])
    frame = posed("ball", cracked, to_world, smooth=True, surface_uv_scale=0.25, crack_uv_scale=0.25)
    assert frame.surface.normals is not None and frame.crack.normals is None
    assert len(frame.crack.faces) == 40 and frame.crack.uvs is not None
    assert np.isclose(np.linalg.norm(frame.surface.vertices, axis=1).max(), 2.0)


@pytest.mark.parametrize(
    "kind,size,message",
    [
        ("sphere", (1.0, 2.0, 3.0), "a sphere takes size = [radius] (1 number(s)), got 3"),
        ("box", (1.0,), "a box takes size = [x, y, z] extents"),
        ("vase", (0.5, 1.2, 0.3), "wall (0.3) must be thinner than half its radius"),
        ("vase", (0.5, 0.1, 0.06), "wall (0.06) must be thinner than half its height"),
        ("wineglass", (0.4, 1.0, 0.3), "wall (0.3) must be thinner than half its radius"),
        ("mushroom", (0.5, 0.8, 0.45), "stem (0.45) must be thinner than 0.8 of its cap radius"),
        ("egg", (0.35, -1.0), "sizes must be > 0"),
    ],
)
def test_primitive_sizes_that_make_no_solid(kind: str, size: tuple, message: str) -> None:
    assert message in primitive_size_problem(kind, size)
    with pytest.raises(MeshError, match="must|takes"):
        primitive_mesh(kind, size)


def test_unknown_primitive() -> None:
    with pytest.raises(MeshError, match="unknown primitive 'cone'"):
        primitive_mesh("cone", ())


def test_the_turned_vase_is_a_fine_closed_solid() -> None:
    vase = primitive_mesh("vase", ())
    assert vase.boundary_edge_count == 0 and signed_volume(vase.vertices, vase.faces) > 0
    assert len(vase.faces) > 10_000  # fine enough that smooth normals do not show facets in refraction
    egg = turned(np.array([[0.0, 0.0], [0.4, 0.3], [0.3, 1.0], [0.0, 1.2]]))
    assert egg.is_watertight and egg.volume > 0


@pytest.mark.parametrize("bake", [procedural.marble, procedural.wood, procedural.chessboard])
def test_procedural_textures_are_seeded_and_tile(bake) -> None:
    first = bake(64, 3, (0.6, 0.5, 0.4))
    assert first.shape == (64, 64, 3) and first.dtype == np.float32
    assert np.array_equal(first, bake(64, 3, (0.6, 0.5, 0.4)))
    assert not np.array_equal(first, bake(64, 4, (0.6, 0.5, 0.4)))
    assert 0.0 <= first.min() and first.max() <= 1.0 and first.std() > 0.01
    # Tiling: the jump across the wrap is no larger than between neighbouring rows and columns.
    inner = np.abs(np.diff(first, axis=0)).max()
    assert np.abs(first[0] - first[-1]).max() <= 2 * inner + 1e-6
    inner = np.abs(np.diff(first, axis=1)).max()
    assert np.abs(first[:, 0] - first[:, -1]).max() <= 2 * inner + 1e-6


def test_the_chessboard_has_eight_by_eight_squares() -> None:
    board = procedural.chessboard(64, 1, (0.9, 0.9, 0.9)).mean(axis=-1)
    light = board[4::8, 4::8] > 0.5  # the squares' centres
    assert light.shape == (8, 8) and np.array_equal(light, (np.add.outer(np.arange(8), np.arange(8)) % 2 == 0))
    # Dark squares are black marble (light veins on near black), not grey: a tenth of the light ones.
    row, column = np.mgrid[0:64, 0:64] // 8
    dark = (row + column) % 2 == 1
    assert np.median(board[dark]) < 0.1 * np.median(board[~dark])


def test_the_studio_environment() -> None:
    image = procedural.studio_environment(128, 64)
    assert image.shape == (64, 128, 3) and image.dtype == np.float32
    assert image[:32].mean() > 2 * image[32:].mean()  # lit from above, darker floor
    assert image.max() > 5.0  # soft boxes are HDR
    assert np.array_equal(image, procedural.studio_environment(128, 64))
