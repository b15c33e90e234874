"""The independent validity check of carving volumes: exact triangle-triangle crossings and the
generalized winding number, tested on cases whose answer is known by construction."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from hypothesis import given, settings
from hypothesis import strategies as st

from pipeline.geometry.solid_check import crossing_pairs, triangles_cross, winding_numbers

FLAT = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])

PAIRS = {
    # name: (second triangle, crosses?)
    "pierces": (np.array([[0.2, 0.2, -0.5], [0.2, 0.2, 0.5], [0.6, 0.3, 0.0]]), True),
    "above": (FLAT + [0.0, 0.0, 0.1], False),
    "touches at a corner": (np.array([[0.0, 0.0, 0.0], [-1.0, 0.0, 0.5], [0.0, -1.0, 0.5]]), False),
    "touches along an edge": (np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.5, 0.0, 1.0]]), False),
    "rests on the face": (np.array([[0.2, 0.2, 0.0], [0.3, 0.2, 1.0], [0.2, 0.3, 1.0]]), False),
    "coplanar, same way": (FLAT * 0.5 + [0.1, 0.1, 0.0], True),
    "coplanar, opposite way": ((FLAT * 0.5 + [0.1, 0.1, 0.0])[::-1], False),
    "coplanar, apart": (FLAT + [2.0, 0.0, 0.0], False),
}


@pytest.mark.parametrize("name", PAIRS)
def test_triangle_pairs_with_a_known_answer(name: str) -> None:
    second, expected = PAIRS[name]
    assert triangles_cross(FLAT[None], second[None], 1e-12)[0] == expected
    assert triangles_cross(second[None], FLAT[None], 1e-12)[0] == expected  # symmetric


def rotation(angles: tuple[float, float, float]) -> np.ndarray:
    a, b, c = angles
    rx = np.array([[1, 0, 0], [0, np.cos(a), -np.sin(a)], [0, np.sin(a), np.cos(a)]])
    ry = np.array([[np.cos(b), 0, np.sin(b)], [0, 1, 0], [-np.sin(b), 0, np.cos(b)]])
    rz = np.array([[np.cos(c), -np.sin(c), 0], [np.sin(c), np.cos(c), 0], [0, 0, 1]])
    return rx @ ry @ rz


@settings(max_examples=60, deadline=None)
@given(angles=st.tuples(*[st.floats(-np.pi, np.pi)] * 3), shift=st.tuples(*[st.floats(-100, 100)] * 3),
       scale=st.floats(1e-3, 1e3), name=st.sampled_from(sorted(PAIRS)))
def test_crossing_does_not_depend_on_placement(angles: tuple, shift: tuple, scale: float, name: str) -> None:
    second, expected = PAIRS[name]
    r = rotation(angles)
    move = lambda t: (t @ r.T) * scale + np.array(shift)  # noqa: E731
    tolerance = 1e-9 * scale * 4 + 1e-12 * max(np.abs(shift))
    assert triangles_cross(move(FLAT)[None], move(second)[None], tolerance)[0] == expected


def torus() -> trimesh.Trimesh:
    return trimesh.creation.torus(major_radius=1.0, minor_radius=0.3, major_sections=48, minor_sections=16)


@pytest.mark.parametrize("shape", ["icosphere", "torus", "box"])
def test_valid_solids_have_no_crossings(shape: str) -> None:
    mesh = {"icosphere": lambda: trimesh.creation.icosphere(3), "torus": torus, "box": lambda: trimesh.creation.box()}[shape]()
    report = crossing_pairs(mesh.vertices, mesh.faces)
    assert report.valid and report.summary()["crossing_triangle_pairs"] == 0


def test_overlapping_parts_and_folds_are_told_apart() -> None:
    a = trimesh.creation.box()
    b = trimesh.creation.box()
    b.apply_translation([0.5, 0.3, 0.2])
    vertices = np.vstack([a.vertices, b.vertices])
    faces = np.vstack([a.faces, b.faces + len(a.vertices)])
    parts = np.repeat([0, 1], [len(a.faces), len(b.faces)])
    report = crossing_pairs(vertices, faces, parts)
    assert not report.valid and len(report.overlaps) > 0 and len(report.self_intersections) == 0
    assert report.overlapping_parts().tolist() == [[0, 1]]
    # The same two boxes as one part: a self-intersection of that part.
    single = crossing_pairs(vertices, faces)
    assert len(single.self_intersections) == len(report.pairs) and single.folded_parts().tolist() == [0]
    # Apart, they are valid.
    b.apply_translation([5.0, 0.0, 0.0])
    apart = crossing_pairs(np.vstack([a.vertices, b.vertices]), faces, parts)
    assert apart.valid


def test_a_folded_sweep_is_found() -> None:
    """The paper's Fig. 7 case swept without resampling folds; with resampling it does not."""
    from test_volume import sharp_turn

    from pipeline.geometry.carving_volume import carving_volume
    from pipeline.geometry.volume import chain_tube

    skeleton, template = sharp_turn()
    folded = carving_volume(skeleton, template, 1.0, resample=False)
    assert folded.folds > 0
    assert any(not crossing_pairs(*chain_tube(chain)).valid for chain in folded.chains)
    resampled = carving_volume(skeleton, template, 1.0)
    assert crossing_pairs(resampled.vertices, resampled.faces, resampled.parts).valid


def test_winding_numbers_inside_outside_and_overlap() -> None:
    sphere = trimesh.creation.icosphere(3)
    points = np.array([[0.0, 0.0, 0.0], [0.5, 0.2, -0.3], [2.0, 0.0, 0.0], [0.0, -1.5, 0.4]])
    np.testing.assert_allclose(winding_numbers(sphere.vertices, sphere.faces, points), [1, 1, 0, 0], atol=1e-9)
    # Turned inside out: -1 inside.
    assert winding_numbers(sphere.vertices, sphere.faces[:, ::-1], points[:1])[0] == pytest.approx(-1.0)
    # Two overlapping spheres as one mesh: 2 where they overlap (what a Boolean engine gets wrong).
    other = sphere.vertices + [0.8, 0.0, 0.0]
    both_v = np.vstack([sphere.vertices, other])
    both_f = np.vstack([sphere.faces, sphere.faces + len(sphere.vertices)])
    w = winding_numbers(both_v, both_f, np.array([[0.4, 0.0, 0.0], [-0.5, 0.0, 0.0], [1.5, 0.0, 0.0]]), chunk=1000)
    np.testing.assert_allclose(w, [2, 1, 1], atol=1e-9)


def test_the_torus_hole_is_outside() -> None:
    mesh = torus()
    w = winding_numbers(mesh.vertices, mesh.faces, np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.1]]))
    np.testing.assert_allclose(w, [0, 1, 1], atol=1e-9)
